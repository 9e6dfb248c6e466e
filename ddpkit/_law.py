"""The control law of every rollout, the MPC and the simulators, written once:

    u = ū + α k + K (x ⊖ x̄),   clamped into [u_lb, u_ub] by the box solvers.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy", nogil=True)
def control_law(u_bar, k, K, dx, alpha, lb, ub, clamp, out):
    """out = (u_bar + alpha k) + K dx, each row of K dx summed in order from 0, then
    clamped into [lb, ub] when ``clamp``; dx = x ⊖ x̄ computed by the caller (a compiled
    rollout computes it itself and calls this from its own kernel)."""
    for r in range(out.shape[0]):
        s = 0.0
        for c in range(dx.shape[0]):
            s += K[r, c] * dx[c]
        u = (u_bar[r] + alpha * k[r]) + s
        if clamp:
            u = min(max(u, lb[r]), ub[r])
        out[r] = u


_NONE = np.zeros(0)


def control(u_bar: np.ndarray, k: np.ndarray, K: np.ndarray, dx: np.ndarray,
            alpha: float = 1.0, lb: np.ndarray | None = None,
            ub: np.ndarray | None = None) -> np.ndarray:
    """The control law at one node, as a new vector (clamped when bounds are given)."""
    out = np.empty(u_bar.shape[0])
    clamp = lb is not None
    control_law(u_bar, k, K, dx, float(alpha), lb if clamp else _NONE,
                ub if clamp else _NONE, clamp, out)
    return out
