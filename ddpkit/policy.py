"""The control law of the DDP family, written once (Mayne 1966; Jacobson and Mayne 1970):

    u = ū + α k + K (x ⊖ x̄)          clipped into [u_lb, u_ub] for the box solvers

The forward pass, the MPC feedback and the closed-loop simulators all apply it, so it
lives here in one compiled function, :func:`control_law`, on one node and with the
tangent difference dx = x ⊖ x̄ already computed (that difference belongs to the state's
Lie group, the law itself is plain arithmetic). :func:`apply_policy` is its thin wrapper
for per-node Python callers.
"""

from __future__ import annotations

import numpy as np

from ddpkit._jit import njit


@njit(cache=True, error_model="numpy", inline="always")
def control_law(u_bar: np.ndarray, k: np.ndarray, K: np.ndarray, dx: np.ndarray,
                alpha: float, lb: np.ndarray, ub: np.ndarray, clamp: bool,
                out: np.ndarray) -> bool:
    """out[r] = (u_bar[r] + alpha k[r]) + sum_c K[r, c] dx[c], then
    min(max(out[r], lb[r]), ub[r]) when ``clamp``; returns False if some control was not
    finite before the clamp (a diverged policy that clamping would hide).

    The floating-point order is fixed, and is the one of the compiled rollouts: the sum
    over c runs in increasing c from 0.0 and is added last to ū + α k. A BLAS product
    K @ dx may sum in another order (and differ in the last bit), so callers that must
    agree with the forward pass bit for bit call this function instead.

    Compiled with numba (``cache=True``, ``error_model="numpy"``): other ``@njit``
    functions can call it directly on rows of their arrays, e.g.
    ``control_law(us[i], k[i], K[i], d, alpha, lb[i], ub[i], clamp, us_out[i])``.
    ``lb`` and ``ub`` are read only when ``clamp`` (pass empty arrays otherwise); ``out``
    may be ``u_bar`` itself.
    """
    finite = True
    for r in range(out.shape[0]):
        s = 0.0
        for c in range(dx.shape[0]):
            s += K[r, c] * dx[c]
        u = (u_bar[r] + alpha * k[r]) + s
        if not np.isfinite(u):
            finite = False
        if clamp:
            u = min(max(u, lb[r]), ub[r])
        out[r] = u
    return finite


_EMPTY = np.zeros(0)


def apply_policy(state, x: np.ndarray, x_bar: np.ndarray, u_bar: np.ndarray,
                 k: np.ndarray | None, K: np.ndarray, alpha: float = 1.0,
                 bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The control ``u = ū + α k + K (x ⊖ x̄)`` at one node, clipped into ``bounds =
    (lb, ub)`` if given; a new array.

    ``state`` supplies the difference x ⊖ x̄ (``state.diff(x_bar, x)``); ``k=None`` is a
    zero feedforward step (the policy around a converged trajectory, where only the
    feedback K acts). A diverged policy gives non-finite controls, which the clamp may turn
    into a bound: callers that must detect divergence use :func:`control_law`'s return
    value.
    """
    u_bar = np.asarray(u_bar, dtype=float)
    dx = np.ascontiguousarray(state.diff(x_bar, x), dtype=float)
    K = np.asarray(K, dtype=float)
    if K.shape != (u_bar.shape[0], dx.shape[0]):
        raise ValueError(f"K: expected shape {(u_bar.shape[0], dx.shape[0])}, got {K.shape}")
    k = np.zeros_like(u_bar) if k is None else np.asarray(k, dtype=float)
    if k.shape != u_bar.shape:
        raise ValueError(f"k: expected shape {u_bar.shape}, got {k.shape}")
    out = np.empty_like(u_bar)
    if bounds is None:
        control_law(u_bar, k, K, dx, float(alpha), _EMPTY, _EMPTY, False, out)
    else:
        lb = np.asarray(bounds[0], dtype=float)
        ub = np.asarray(bounds[1], dtype=float)
        control_law(u_bar, k, K, dx, float(alpha), lb, ub, True, out)
    return out


__all__ = ["apply_policy", "control_law"]
