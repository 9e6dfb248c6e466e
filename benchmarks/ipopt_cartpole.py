"""The cart-pole on a rail as a plain NLP for IPOPT (through casadi): an optimum that owes
nothing to ddpkit.

The same discretised problem as ``ddpkit.problems.cartpole_rail``, written here from its
equations (docs/problems.md, cart-pole swing-up): x = [p, theta, v, omega], theta = 0
upright, a point mass m = 0.1 on a massless rod l = 1 on a cart M = 1, g = 9.81,

    D = M + m sin^2 theta,
    pdd = (u + m sin theta (l omega^2 - g cos theta)) / D,
    thetadd = (-u cos theta - m l omega^2 cos theta sin theta + (M + m) g sin theta) / (l D),

semi-implicit Euler (v+ = v + dt a, q+ = q + dt v+) with dt = 0.02 over N = 100 nodes from
x0 = [0, pi, 0, 0]; cost sum_k 1/2 0.01 u_k^2 + 1/2 x_N' diag(1e3, 1e4, 1e2, 1e3) x_N (the
"upright" weights); |p_k| <= cart at every node and |u_k| <= force. Every state and control
is a variable, the dynamics equality constraints (a direct multiple-shooting NLP).

    python -m benchmarks.ipopt_cartpole          # prints the optimum

needs ``pip install casadi``.
"""

from __future__ import annotations

import math

import numpy as np

M_CART, M_POLE, LENGTH, GRAVITY = 1.0, 0.1, 1.0, 9.81
CONTROL_WEIGHT = 0.01
TERMINAL_WEIGHTS = (1e3, 1e4, 1e2, 1e3)


def cartpole_rail_ipopt(casadi=None, cart: float = 0.8, force: float | None = 20.0,
                        N: int = 100, dt: float = 0.02, tol: float = 1e-12):
    """(cost, xs (N+1, 4), us (N, 1)) of IPOPT's optimum, started from x0 at every node
    and zero force (as ddpkit's default guess)."""
    if casadi is None:
        import casadi
    ca = casadi
    opti = ca.Opti()
    X, U = opti.variable(4, N + 1), opti.variable(1, N)
    x0 = np.array([0.0, math.pi, 0.0, 0.0])
    opti.subject_to(X[:, 0] == x0)
    cost = 0
    for k in range(N):
        opti.subject_to(X[:, k + 1] == _step(ca, X[:, k], U[0, k], dt))
        cost += 0.5 * CONTROL_WEIGHT * U[0, k] ** 2
        if force is not None:
            opti.subject_to(opti.bounded(-force, U[0, k], force))
    for k in range(N + 1):
        opti.subject_to(opti.bounded(-cart, X[0, k], cart))
    cost += 0.5 * sum(w * X[i, N] ** 2 for i, w in enumerate(TERMINAL_WEIGHTS))
    opti.minimize(cost)
    opti.set_initial(X, np.tile(x0, (N + 1, 1)).T)
    opti.set_initial(U, np.zeros((1, N)))
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "tol": tol, "acceptable_tol": tol, "sb": "yes"})
    solution = opti.solve()
    xs = np.asarray(solution.value(X)).T
    us = np.asarray(solution.value(U)).reshape(N, 1)
    return float(solution.value(cost)), xs, us


def _step(ca, x, u, dt):
    """One semi-implicit Euler step of the module docstring's dynamics."""
    p, theta, v, omega = x[0], x[1], x[2], x[3]
    s, c = ca.sin(theta), ca.cos(theta)
    D = M_CART + M_POLE * s * s
    pdd = (u + M_POLE * s * (LENGTH * omega * omega - GRAVITY * c)) / D
    tdd = ((-u * c - M_POLE * LENGTH * omega * omega * c * s + (M_CART + M_POLE) * GRAVITY * s)
           / (LENGTH * D))
    v_next, omega_next = v + dt * pdd, omega + dt * tdd
    return ca.vertcat(p + dt * v_next, theta + dt * omega_next, v_next, omega_next)


if __name__ == "__main__":
    cost, xs, us = cartpole_rail_ipopt()
    print(f"IPOPT: cost {cost:.10f}, max |p| {np.abs(xs[:, 0]).max():.9f}, "
          f"max |u| {np.abs(us).max():.6f}, final theta {xs[-1, 1]:.3e}")
