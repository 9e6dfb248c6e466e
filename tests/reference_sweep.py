"""Plain numpy reference implementations of the compiled sweeps in ddpkit.solvers.kernels.

They are written the way the equations read (one node at a time, numpy and scipy's
triangular solves) and serve the tests as an independent check of the kernels.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from ddpkit.solvers.backward import BackwardPass


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve (L L') X = B for a lower-triangular Cholesky factor L."""
    Y = solve_triangular(L, B, lower=True, check_finite=False)
    return solve_triangular(L.T, Y, lower=False, check_finite=False)


class BoxQPResult:
    """Solution ``x``, boolean ``free`` mask and the Cholesky factor ``L`` of H_ff
    (None if H_ff is not positive definite)."""

    __slots__ = ("x", "free", "L")

    def __init__(self, x, free, L):
        self.x, self.free, self.L = x, free, L


def _pinned(x, grad, lb, ub) -> np.ndarray:
    """Variables held at a bound by a gradient pointing out of the box."""
    return ((x <= lb) & (grad > 0)) | ((x >= ub) & (grad < 0))


def _factor(H, free):
    """Cholesky factor of H on the free set, or None if it is not positive definite."""
    try:
        return np.linalg.cholesky(H[np.ix_(free, free)])
    except np.linalg.LinAlgError:
        return None


def box_qp(H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray,
           x0: np.ndarray | None = None, maxiter: int = 100, tol: float = 1e-10,
           armijo: float = 0.1) -> BoxQPResult:
    """Solve the box QP from the warm start ``x0`` (clamped into the box)."""
    x = np.clip(np.zeros(g.size) if x0 is None else x0, lb, ub)
    value = 0.5 * x @ H @ x + g @ x
    for _ in range(maxiter):
        grad = g + H @ x
        free = ~_pinned(x, grad, lb, ub)
        if not free.any():
            break
        L = _factor(H, free)
        if L is None:
            return BoxQPResult(x, free, None)
        if np.abs(grad[free]).max() <= tol:
            break
        step = np.zeros(g.size)
        step[free] = -cho_solve(L, grad[free])
        alpha = 1.0
        while alpha > 1e-10:  # projected Armijo backtracking
            trial = np.clip(x + alpha * step, lb, ub)
            trial_value = 0.5 * trial @ H @ trial + g @ trial
            if trial_value <= value + armijo * grad @ (trial - x):
                break
            alpha *= 0.5
        else:
            break
        improvement, x, value = value - trial_value, trial, trial_value
        if improvement <= 1e-15 * max(1.0, abs(value)):
            break
    free = ~_pinned(x, g + H @ x, lb, ub)
    return BoxQPResult(x, free, _factor(H, free) if free.any() else np.zeros((0, 0)))


class NumpyBackwardPass(BackwardPass):
    """The sweep of :class:`ddpkit.solvers.backward.BackwardPass` (whose workspace it
    shares: ``k`` ``K`` ``Vx`` ``Vxx`` ``Qu`` ``Quu``, ``d1 = sum k'Qu``, ``d2 = sum
    k'Quu k`` after :meth:`run`), written again in numpy node by node."""

    def run(self, problem, mu: float, gaps: np.ndarray | None = None,
            hessian_terms=None, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """Sweep over ``problem``'s stacked derivatives; False if some Quu is not positive
        definite (``failed_node`` says where), in which case the caller raises mu."""
        Fx, Fu, Lx, Lu = problem.Fx, problem.Fu, problem.Lx, problem.Lu
        Lxx, Lxu, Luu = problem.Lxx, problem.Lxu, problem.Luu
        k, K, Vx, Vxx = self.k, self.K, self.Vx, self.Vxx
        state_reg = self.regularisation == "state" and mu > 0
        Vx[-1] = Lx[-1]
        Vxx[-1] = Lxx[-1]
        d1 = d2 = 0.0
        self.active = 0
        for t in range(self.N - 1, -1, -1):
            Vx_next = Vx[t + 1] if gaps is None else Vx[t + 1] + Vxx[t + 1] @ gaps[t + 1]
            Vxx_next = Vxx[t + 1] + (mu * np.eye(self.ndx) if state_reg else 0.0)
            Qx = Lx[t] + Fx[t].T @ Vx_next
            Qu = Lu[t] + Fu[t].T @ Vx_next
            Qxx = Lxx[t] + Fx[t].T @ Vxx_next @ Fx[t]
            Qux = Lxu[t].T + Fu[t].T @ Vxx_next @ Fx[t]
            Quu = Luu[t] + Fu[t].T @ Vxx_next @ Fu[t]
            if hessian_terms is not None:
                Hxx, Hux, Huu = hessian_terms(t, Vx_next)
                Qxx, Qux, Quu = Qxx + Hxx, Qux + Hux, Quu + Huu
            if self.regularisation == "control" and mu > 0:
                Quu = Quu + mu * np.eye(self.nu)
            if bounds is None:
                ok = self._free_gains(t, Quu, Qu, Qux)
            else:
                ok = self._box_gains(t, Quu, Qu, Qux, bounds[0][t], bounds[1][t])
            if not ok:
                self.failed_node = t
                return False
            Quu_k = Quu @ k[t]
            Vx[t] = Qx + K[t].T @ (Quu_k + Qu) + Qux.T @ k[t]
            KT_Quu = K[t].T @ Quu
            Vxx_t = Qxx + KT_Quu @ K[t] + K[t].T @ Qux + Qux.T @ K[t]
            Vxx[t] = 0.5 * (Vxx_t + Vxx_t.T)
            self.Qu[t] = Qu
            self.Quu[t] = Quu
            d1 += k[t] @ Qu
            d2 += k[t] @ Quu_k
        self.d1, self.d2 = float(d1), float(d2)
        self.failed_node = -1
        return True

    def _free_gains(self, t, Quu, Qu, Qux) -> bool:
        """k = -Quu^-1 Qu, K = -Quu^-1 Qux by Cholesky; False if Quu is not PD."""
        try:
            L = np.linalg.cholesky(Quu)
        except np.linalg.LinAlgError:
            return False
        gains = cho_solve(L, np.column_stack([Qu, Qux]))
        if not np.isfinite(gains).all():
            return False
        self.k[t] = -gains[:, 0]
        self.K[t] = -gains[:, 1:]
        return True

    def _box_gains(self, t, Quu, Qu, Qux, lower, upper) -> bool:
        """k from the box QP warm-started at the previous k; K on the free subspace."""
        qp = box_qp(Quu, Qu, lower, upper, x0=self.k[t])
        if qp.L is None or not np.isfinite(qp.x).all():
            return False
        self.k[t] = qp.x
        self.K[t] = 0.0
        if qp.free.any():
            self.K[t][qp.free] = -cho_solve(qp.L, Qux[qp.free])
        self.active += int((~qp.free).sum())
        return True


def expected_terms(p, k, K, gaps):
    """(d1, d2) of FDDP's linearised rollout (see SolverDDPFamily._expected_terms)."""
    dx = gaps[0].copy()
    d1 = d2 = 0.0
    for t in range(p.N):
        du = k[t] + K[t] @ dx
        d1 += p.Lx[t] @ dx + p.Lu[t] @ du
        d2 += dx @ (p.Lxx[t] @ dx) + 2 * dx @ (p.Lxu[t] @ du) + du @ (p.Luu[t] @ du)
        dx = p.Fx[t] @ dx + p.Fu[t] @ du + gaps[t + 1]
    return float(d1 + p.Lx[-1] @ dx), float(d2 + dx @ (p.Lxx[-1] @ dx))
