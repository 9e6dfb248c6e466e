"""Projected-Newton box QP (Tassa, Mansard, Todorov 2014; Bertsekas 1982).

    min_x  1/2 x' H x + g' x   s.t.  lb <= x <= ub

At each step the variables pinned at a bound by the gradient are clamped; a Newton step on
the free ones, projected back into the box, is searched by Armijo backtracking. On exit
the Cholesky factor of H restricted to the free set gives the feedback gains.
"""

from __future__ import annotations

import numpy as np

from ddpkit.solvers.linalg import cho_solve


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
