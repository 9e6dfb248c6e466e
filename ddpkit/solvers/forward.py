"""The forward pass: a nonlinear rollout under the policy of the backward pass.

    u_k = u_bar_k + alpha k_k + K_k (x_k ⊖ x_bar_k)        (K is not scaled by alpha)
    x_{k+1} = f(x_k, u_k)

For multiple shooting (FDDP, Mastalli et al. 2020) the rollout closes only a fraction alpha
of each gap: x_{k+1} = f(x_k, u_k) ⊕ (alpha - 1) gap_{k+1}, with x_0 = x_bar_0 ⊕ alpha gap_0.
With control bounds, u_k is clamped into [u_lb, u_ub].
"""

from __future__ import annotations

import numpy as np


def forward_pass(problem, xs: np.ndarray, us: np.ndarray, k: np.ndarray, K: np.ndarray,
                 alpha: float, xs_out: np.ndarray, us_out: np.ndarray,
                 gaps: np.ndarray | None = None, clamp: bool = False) -> float:
    """Roll out the policy (k, K) at step ``alpha`` around (xs, us) into ``xs_out``/``us_out``,
    closing the ``gaps`` (N+1, ndx) if given and clamping the controls if ``clamp``; return
    the new total cost (inf if the rollout leaves the finite numbers)."""
    try:
        with np.errstate(all="ignore"):
            return _rollout(problem, xs, us, k, K, alpha, xs_out, us_out, gaps, clamp)
    except (OverflowError, FloatingPointError, ValueError):
        return np.inf


def _rollout(problem, xs, us, k, K, alpha, xs_out, us_out, gaps, clamp) -> float:
    """:func:`forward_pass` without the guard, one model run at a time."""
    if gaps is None:
        xs_out[0] = problem.x0
    else:
        xs_out[0] = problem.state.integrate(xs[0], alpha * gaps[0])
    closing = gaps is not None and alpha != 1.0
    for model, a, b, stack in problem.runs:
        m = model.nu  # the node's own controls; the padding of the rest stays zero
        ok = model.rollout(
            stack, xs[a:b], us[a:b, :m], k[a:b, :m], K[a:b, :m], alpha, xs_out[a:b + 1],
            us_out[a:b, :m], gaps[a + 1:b + 1] if closing else None,
            (problem.u_lb[a:b, :m], problem.u_ub[a:b, :m]) if clamp else None)
        if not ok:
            return np.inf
    problem.calc_terminal(xs_out[-1])
    cost = float(problem.costs.sum())
    return cost if np.isfinite(cost) else np.inf
