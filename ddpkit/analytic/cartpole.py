"""The analytic cart-pole of BENCHMARKS.md §3, with exact derivatives.

x = [p, theta, v, omega], theta = 0 upright; a point mass m at the tip of a massless rod of
length l on a cart of mass M driven by a horizontal force u:

    D = M + m sin^2(theta)
    pdd     = (u + m sin(theta) (l omega^2 - g cos(theta))) / D
    thetadd = (-u cos(theta) - m l omega^2 cos(theta) sin(theta) + (M + m) g sin(theta)) / (l D)

Discretised by explicit Euler (q+ = q + dt v, v+ = v + dt a) or semi-implicit Euler
(v+ = v + dt a, q+ = q + dt v+). The cost of a node is 1/2 (x - x_ref)' Q (x - x_ref)
+ 1/2 R u^2, with no dt factor (the seed's convention); the terminal node drops the u term.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ddpkit.action import ActionBatch, ActionData, ActionModel
from ddpkit.state import StateVector

INTEGRATORS = ("euler", "semi-implicit")


class CartPoleModel(ActionModel):
    """Discrete-time analytic cart-pole with a quadratic cost (see the module docstring).

    Parameters: ``dt`` the time step; ``integrator`` "semi-implicit" or "euler";
    ``Q`` a 4x4 matrix or 4 diagonal weights; ``R`` the control weight; ``x_ref`` the goal;
    the physical constants ``M m l g``; optional bounds ``u_lb u_ub``.
    """

    exact_cost_hessian = True  # quadratic costs

    def __init__(self, dt: float = 0.02, integrator: str = "semi-implicit", Q=None,
                 R: float = 0.01, x_ref=None, M: float = 1.0, m: float = 0.1,
                 l: float = 1.0, g: float = 9.81, u_lb=None, u_ub=None) -> None:
        super().__init__(StateVector(4), 1, u_lb, u_ub)
        if not dt > 0:
            raise ValueError(f"dt: expected a positive time step, got {dt!r}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: expected one of {INTEGRATORS}, got {integrator!r}")
        for name, value in (("M", M), ("m", m), ("l", l)):
            if not value > 0:
                raise ValueError(f"{name}: expected a positive value, got {value!r}")
        self.dt, self.integrator = float(dt), integrator
        self.M, self.m, self.l, self.g = float(M), float(m), float(l), float(g)
        Q = np.zeros(4) if Q is None else np.array(Q, dtype=float)
        self.Q = np.diag(Q) if Q.shape == (4,) else Q
        if self.Q.shape != (4, 4) or not np.allclose(self.Q, self.Q.T):
            raise ValueError(f"Q: expected 4 weights or a symmetric 4x4 matrix, got {Q.shape}")
        self.R = float(R)
        self.x_ref = np.zeros(4) if x_ref is None else self.state.check(x_ref, "x_ref")

    # -- continuous dynamics, vectorised over nodes -------------------------------------

    def acceleration(self, theta, omega, u):
        """(pdd, thetadd) for arrays of theta, omega, u."""
        M, m, l, g = self.M, self.m, self.l, self.g
        s, c = np.sin(theta), np.cos(theta)
        D = M + m * s * s
        pdd = (u + m * s * (l * omega ** 2 - g * c)) / D
        thetadd = (-u * c - m * l * omega ** 2 * c * s + (M + m) * g * s) / (l * D)
        return pdd, thetadd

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

    def _step(self, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        q, v = xs[:, :2], xs[:, 2:]
        a = np.stack(self.acceleration(xs[:, 1], xs[:, 3], us[:, 0]), axis=1)
        v_next = v + self.dt * a
        q_next = q + self.dt * (v_next if self.integrator == "semi-implicit" else v)
        return np.hstack([q_next, v_next])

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

    def _state_cost(self, xs: np.ndarray) -> np.ndarray:
        e = xs - self.x_ref
        return 0.5 * np.einsum("ki,ij,kj->k", e, self.Q, e)

    def rollout_batch(self, batch, xs, us, k, K, alpha, xs_out, us_out, gaps=None,
                      bounds=None) -> bool:
        """The forward pass over this run of nodes as one compiled loop (the generic loop
        when a subclass redefines :meth:`calc`)."""
        if type(self).calc is not CartPoleModel.calc:
            return super().rollout_batch(batch, xs, us, k, K, alpha, xs_out, us_out, gaps,
                                         bounds)
        none = np.empty((0, 0))
        return _rollout(xs, us, k, K, float(alpha), xs_out, us_out, batch.xnext, batch.cost,
                        none if gaps is None else gaps, gaps is not None,
                        none if bounds is None else bounds[0],
                        none if bounds is None else bounds[1], bounds is not None,
                        self.dt, self.integrator == "semi-implicit", self.M, self.m, self.l,
                        self.g, self.Q, self.R, self.x_ref)

    def calc_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray) -> None:
        batch.xnext[:] = self._step(xs, us)
        batch.cost[:] = self._state_cost(xs) + 0.5 * self.R * us[:, 0] ** 2

    def calc_diff_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray) -> None:
        self._jacobians(xs, us, batch.Fx, batch.Fu)
        batch.Lx[:] = (xs - self.x_ref) @ self.Q
        batch.Lu[:] = self.R * us
        batch.Lxx[:] = self.Q
        batch.Lxu[:] = 0.0
        batch.Luu[:] = self.R

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        data.cost = float(self._state_cost(x[None])[0])
        if u is not None:
            data.xnext[:] = self._step(x[None], np.reshape(u, (1, 1)))[0]
            data.cost += 0.5 * self.R * u[0] * u[0]

    def calc_diff(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        data.Lx[:] = (x - self.x_ref) @ self.Q
        data.Lxx[:] = self.Q
        if u is not None:
            self._jacobians(x[None], np.reshape(u, (1, 1)), data.Fx[None], data.Fu[None])
            data.Lu[:] = self.R * u
            data.Lxu[:] = 0.0
            data.Luu[:] = self.R


@njit(cache=True, error_model="numpy")
def _rollout(xs, us, k, K, alpha, xs_out, us_out, xnext, cost, gaps, use_gaps, lb, ub,
             use_bounds, dt, semi_implicit, M, m, l, g, Q, R, x_ref):
    """CartPoleModel.rollout_batch compiled: the same equations as acceleration and
    _step, node after node."""
    for i in range(us.shape[0]):
        x = xs_out[i]
        u = us[i, 0] + alpha * k[i, 0]
        for j in range(4):
            u += K[i, 0, j] * (x[j] - xs[i, j])
        if use_bounds:
            u = min(max(u, lb[i, 0]), ub[i, 0])
        us_out[i, 0] = u
        c = 0.5 * R * u * u
        for a in range(4):
            for b in range(4):
                c += 0.5 * (x[a] - x_ref[a]) * Q[a, b] * (x[b] - x_ref[b])
        cost[i] = c
        s, co = math.sin(x[1]), math.cos(x[1])
        D = M + m * s * s
        pdd = (u + m * s * (l * x[3] * x[3] - g * co)) / D
        tdd = (-u * co - m * l * x[3] * x[3] * co * s + (M + m) * g * s) / (l * D)
        v, w = x[2] + dt * pdd, x[3] + dt * tdd
        f = xnext[i]
        f[0] = x[0] + dt * (v if semi_implicit else x[2])
        f[1] = x[1] + dt * (w if semi_implicit else x[3])
        f[2], f[3] = v, w
        for j in range(4):
            xs_out[i + 1, j] = f[j] + (alpha - 1.0) * gaps[i, j] if use_gaps else f[j]
            if not math.isfinite(xs_out[i + 1, j]):
                return False
    return True
