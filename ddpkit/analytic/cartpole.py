"""The analytic cart-pole (a point mass on a massless pole, on a cart driven by a horizontal
force), with exact derivatives.

x = [p, theta, v, omega], theta = 0 upright; a point mass m at the tip of a massless rod of
length l on a cart of mass M driven by a horizontal force u:

    D = M + m sin^2(theta)
    pdd     = (u + m sin(theta) (l omega^2 - g cos(theta))) / D
    thetadd = (-u cos(theta) - m l omega^2 cos(theta) sin(theta) + (M + m) g sin(theta)) / (l D)

Discretised by explicit Euler (q+ = q + dt v, v+ = v + dt a) or semi-implicit Euler
(v+ = v + dt a, q+ = q + dt v+). The cost of a node is 1/2 (x - x_ref)' Q (x - x_ref)
+ 1/2 R u^2, with no dt factor; the terminal node drops the u term.
"""

from __future__ import annotations

import math

import numpy as np

from ddpkit._checks import as_choice, as_dt, as_number
from ddpkit._jit import njit
from ddpkit.policy import control_law
from ddpkit.action import ActionModel
from ddpkit.stack import Stack
from ddpkit.state import StateVector

INTEGRATORS = ("euler", "semi-implicit")


class CartPoleModel(ActionModel):
    """Discrete-time analytic cart-pole with a quadratic cost (see the module docstring).

    Parameters: ``dt`` the time step; ``integrator`` "semi-implicit" or "euler";
    ``Q`` a 4x4 matrix or 4 diagonal weights; ``R`` the control weight; ``x_ref`` the goal;
    the physical constants ``M m l g``; optional bounds ``u_lb u_ub``; ``constraints``, a
    :class:`~ddpkit.ConstraintSet` on a 4-dimensional :class:`~ddpkit.StateVector` with
    one control.
    """

    exact_cost_hessian = True  # quadratic costs
    evaluates_constraints = True  # in calc_batch, calc_diff_batch and the rollout

    def __init__(self, dt: float = 0.02, integrator: str = "semi-implicit", Q=None,
                 R: float = 0.01, x_ref=None, M: float = 1.0, m: float = 0.1,
                 l: float = 1.0, g: float = 9.81, u_lb=None, u_ub=None,
                 constraints=None) -> None:
        super().__init__(StateVector(4), 1, u_lb, u_ub, constraints)
        self.dt = as_dt(dt)
        self.integrator = as_choice(integrator, INTEGRATORS, "integrator")
        self.M, self.m, self.l = (as_number(M, "M"), as_number(m, "m"), as_number(l, "l"))
        self.g = as_number(g, "g", -np.inf, what="a finite number")
        R = as_number(R, "R", strict=False)
        Q = np.zeros(4) if Q is None else np.array(Q, dtype=float)
        self.Q = np.diag(Q) if Q.shape == (4,) else Q
        if self.Q.shape != (4, 4) or not np.allclose(self.Q, self.Q.T):
            raise ValueError(f"Q: expected 4 weights or a symmetric 4x4 matrix, got {Q.shape}")
        self.R = R
        self.x_ref = np.zeros(4) if x_ref is None else self.state.check(x_ref, "x_ref")

    # -- continuous dynamics, vectorised over nodes -------------------------------------

    def acceleration(self, theta, omega, u):
        """(pdd, thetadd) for arrays of theta, omega, u."""
        theta, omega, u = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                                for a in (theta, omega, u)))
        out = np.empty((2,) + theta.shape)
        _accelerations(theta.ravel(), omega.ravel(), u.ravel(), self.M, self.m, self.l,
                       self.g, out.reshape(2, -1))
        return out[0], out[1]

    def acceleration_diff(self, theta, omega, u):
        """Jacobians of (pdd, thetadd) with respect to theta, omega and u, each (2, n)."""
        M, m, l, g = self.M, self.m, self.l, self.g
        s, c = np.sin(theta), np.cos(theta)
        D = M + m * s * s
        D_theta = 2 * m * s * c
        pdd, thetadd = self.acceleration(theta, omega, u)
        a_theta = np.array([
            (m * l * omega ** 2 * c - m * g * (c * c - s * s)) / D - pdd * D_theta / D,
            (u * s - m * l * omega ** 2 * (c * c - s * s) + (M + m) * g * c) / (l * D)
            - thetadd * D_theta / D])
        a_omega = np.array([2 * m * l * omega * s / D, -2 * m * omega * c * s / D])
        a_u = np.array([1.0 / D, -c / (l * D)])
        return a_theta, a_omega, a_u

    def acceleration_hessian(self, theta, omega, u):
        """Second derivatives of (pdd, thetadd) in z = (theta, omega, u): two 3x3 arrays.

        Writing each acceleration as N / D' (D' = D for pdd, l D for thetadd), the quotient
        rule gives a_ij = (N_ij - a_i D'_j - a_j D'_i - a D'_ij) / D' (D' depends on theta).
        """
        M, m, l, g = self.M, self.m, self.l, self.g
        s, c = np.sin(theta), np.cos(theta)
        s2, c2 = np.sin(2 * theta), np.cos(2 * theta)
        D = M + m * s * s
        pdd, thetadd = self.acceleration(theta, omega, u)
        a_theta, a_omega, a_u = self.acceleration_diff(theta, omega, u)
        grads = np.array([a_theta, a_omega, a_u]).T  # (2 accelerations, 3 variables)
        # Numerator Hessians in (theta, omega, u); they vanish in (omega, u) and (u, u).
        Np = np.array([[-m * l * omega ** 2 * s + 2 * m * g * s2, 2 * m * l * omega * c, 0.0],
                       [2 * m * l * omega * c, 2 * m * l * s, 0.0],
                       [0.0, 0.0, 0.0]])
        Nt = np.array([[u * c + 2 * m * l * omega ** 2 * s2 - (M + m) * g * s,
                        -2 * m * l * omega * c2, s],
                       [-2 * m * l * omega * c2, -m * l * s2, 0.0],
                       [s, 0.0, 0.0]])
        hessians = []
        for N_zz, a, grad, scale in ((Np, pdd, grads[0], 1.0), (Nt, thetadd, grads[1], l)):
            Dz = np.array([scale * m * s2, 0.0, 0.0])       # dD'/dz
            Dzz = np.zeros((3, 3))
            Dzz[0, 0] = scale * 2 * m * c2
            H = (N_zz - np.outer(grad, Dz) - np.outer(Dz, grad) - a * Dzz) / (scale * D)
            hessians.append(H)
        return hessians

    def dynamics_hessian(self, data, x, u, lam):
        """Exact lam·f_xx, lam·f_ux, lam·f_uu: f is linear but for dt a (explicit Euler) or
        dt^2 a and dt a (semi-implicit), so only the accelerations' curvature remains."""
        dt = self.dt
        w = dt * lam[2:]
        if self.integrator == "semi-implicit":
            w = w + dt * dt * lam[:2]
        H_p, H_t = self.acceleration_hessian(x[1], x[3], u[0])
        H = w[0] * H_p + w[1] * H_t      # in (theta, omega, u)
        idx = [1, 3]                    # theta and omega in x
        Hxx = np.zeros((4, 4))
        Hxx[np.ix_(idx, idx)] = H[:2, :2]
        Hux = np.zeros((1, 4))
        Hux[0, idx] = H[2, :2]
        return Hxx, Hux, H[2:, 2:].copy()

    # -- discrete model -----------------------------------------------------------------

    def _constants(self) -> tuple:
        return (self.dt, self.integrator == "semi-implicit", self.M, self.m, self.l, self.g,
                self.Q, self.R, self.x_ref)

    def _jacobians(self, xs, us, Fx, Fu) -> None:
        dt, n = self.dt, len(xs)
        a_theta, a_omega, a_u = self.acceleration_diff(xs[:, 1], xs[:, 3], us[:, 0])
        A = np.zeros((n, 2, 4))  # da/dx
        A[:, :, 1], A[:, :, 3] = a_theta.T, a_omega.T
        Fx[:] = np.eye(4)
        Fx[:, 0, 2] = Fx[:, 1, 3] = dt
        Fx[:, 2:, :] += dt * A
        Fu[:, 2:, 0] = dt * a_u.T
        if self.integrator == "semi-implicit":
            Fx[:, :2, :] += dt * dt * A
            Fu[:, :2, 0] = dt * dt * a_u.T
        else:
            Fu[:, :2, 0] = 0.0

    def rollout(self, stack, xs, us, k, K, alpha, xs_out, us_out, gaps=None,
                bounds=None) -> bool:
        """The forward pass over this run of nodes as one compiled loop."""
        none = np.empty((0, 0))
        ok = _rollout(xs, us, k, K, float(alpha), xs_out, us_out, stack.xnext, stack.cost,
                      none if gaps is None else gaps, gaps is not None,
                      none if bounds is None else bounds[0],
                      none if bounds is None else bounds[1], bounds is not None,
                      *self._constants())
        if ok:
            self.calc_constraints(stack, xs_out[:len(us_out)], us_out)
        return ok

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None) -> None:
        _calc(xs, np.empty((0, 1)) if us is None else us, us is not None, stack.xnext,
              stack.cost, *self._constants())
        self.calc_constraints(stack, xs, us)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray,
                        us: np.ndarray | None = None) -> None:
        self.calc_diff_constraints(stack, xs, us)
        stack.Lx[:] = (xs - self.x_ref) @ self.Q
        stack.Lxx[:] = self.Q
        if us is None:
            return
        self._jacobians(xs, us, stack.Fx, stack.Fu)
        stack.Lu[:] = self.R * us
        stack.Lxu[:] = 0.0
        stack.Luu[:] = self.R


@njit(cache=True, error_model="numpy", inline="always")
def _acceleration(theta, omega, u, M, m, l, g):
    """(pdd, thetadd) of one node: the module docstring's equations."""
    s, co = math.sin(theta), math.cos(theta)
    D = M + m * s * s
    pdd = (u + m * s * (l * omega * omega - g * co)) / D
    tdd = (-u * co - m * l * omega * omega * co * s + (M + m) * g * s) / (l * D)
    return pdd, tdd


@njit(cache=True, error_model="numpy")
def _accelerations(theta, omega, u, M, m, l, g, out):
    for i in range(theta.shape[0]):
        out[0, i], out[1, i] = _acceleration(theta[i], omega[i], u[i], M, m, l, g)


@njit(cache=True, error_model="numpy", inline="always")
def _node(x, u, running, f, dt, semi_implicit, M, m, l, g, Q, R, x_ref):
    """One node: its cost 1/2 (x - x_ref)' Q (x - x_ref) (+ 1/2 R u^2 when running) and,
    when running, the Euler step f = x+."""
    c = 0.5 * R * u * u if running else 0.0
    for a in range(4):
        for b in range(4):
            c += 0.5 * (x[a] - x_ref[a]) * Q[a, b] * (x[b] - x_ref[b])
    if running:
        pdd, tdd = _acceleration(x[1], x[3], u, M, m, l, g)
        v, w = x[2] + dt * pdd, x[3] + dt * tdd
        f[0] = x[0] + dt * (v if semi_implicit else x[2])
        f[1] = x[1] + dt * (w if semi_implicit else x[3])
        f[2], f[3] = v, w
    return c


@njit(cache=True, error_model="numpy")
def _calc(xs, us, running, xnext, cost, dt, semi_implicit, M, m, l, g, Q, R, x_ref):
    for i in range(xs.shape[0]):
        u = us[i, 0] if running else 0.0
        # xnext[i] is written only when running (a terminal stack has one row of it)
        cost[i] = _node(xs[i], u, running, xnext[i], dt, semi_implicit, M, m, l, g, Q, R,
                        x_ref)


@njit(cache=True, error_model="numpy")
def _rollout(xs, us, k, K, alpha, xs_out, us_out, xnext, cost, gaps, use_gaps, lb, ub,
             use_bounds, dt, semi_implicit, M, m, l, g, Q, R, x_ref):
    """CartPoleModel.rollout compiled: the control law and _node, node after node."""
    dx = np.empty(4)
    for i in range(us.shape[0]):
        x = xs_out[i]
        for j in range(4):
            dx[j] = x[j] - xs[i, j]
        control_law(us[i], k[i], K[i], dx, alpha, lb[i] if use_bounds else dx[:0],
                    ub[i] if use_bounds else dx[:0], use_bounds, us_out[i])
        cost[i] = _node(x, us_out[i, 0], True, xnext[i], dt, semi_implicit, M, m, l, g, Q, R,
                        x_ref)
        for j in range(4):
            xs_out[i + 1, j] = xnext[i, j] + (alpha - 1.0) * gaps[i, j] if use_gaps \
                else xnext[i, j]
            if not math.isfinite(xs_out[i + 1, j]):
                return False
    return True
