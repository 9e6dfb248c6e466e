"""The QP of one SQP iteration, solved by a primal-dual interior point whose Newton steps
are Riccati recursions (the DDP family's one backward pass).

The QP at a linearised point, in the step d_k = (dx_k, du_k),

    min  sum_k 1/2 d_k' H_k d_k + q_k' d_k
    s.t. dx_{k+1} = Fx_k dx_k + Fu_k du_k + gap_{k+1},   dx_0 = gap_0,
         lo_k <= C_k d_k <= hi_k,      C_k = [Gx_k  Gu_k],  lo = lb - g,  hi = ub - g,

has, for its one-sided rows a' d <= b (a = C_i, b = hi_i on an upper bound; a = -C_i,
b = -lo_i on a lower one), slacks s >= 0 with a' d + s = b and multipliers z >= 0 with
s z = c along the central path (Mehrotra 1992; Nocedal and Wright 2006, section 16.6).
From a step d that meets the dynamics, with residuals r = a' d + s - b, the Newton step dd
of the KKT system, the slacks and multipliers eliminated row by row, is the LQ problem of
the dynamics without gaps (dx_0 = 0) whose cost has

    curvature  H + C' D C,  D = z/s (both sides summed),
    gradient   H d + q + C' w,  w = c/s + D r  (signed: + on upper, - on lower bounds),

one backward pass and one linear rollout, and then, row by row,

    ds = -r - a' dd,      dz = -z + c/s - D ds.

Written in dd rather than in d + dd, the right-hand side carries no D b, whose cancellation
would cost digits as D grows without bound on the active rows. Mehrotra's predictor
(c = 0) and corrector (c = sigma mu - ds dz of the predictor, sigma = (mu_aff / mu)^3)
share the curvature; the step keeps s, z positive (fraction to the boundary 0.995), and r
falls as (1 - alpha) r.

Equality rows (lo = hi) are held by a proximal multiplier y (the method of multipliers
with penalty 1/delta inside the interior point): curvature 1/delta, gradient term
y + (C d - lo)/delta, and y += alpha (C d + C dd - lo)/delta at every Newton step.

The start is the Gauss-Newton step of the costs alone (the rows left out), with slacks
max(b - a' d, 1) and multipliers 1.

The QP is solved when the complementarity mu = mean(s z), the primal residuals
(C d + s - b, C d - lo on equalities) and the dual residual (the QP Lagrangian's
gradient in the controls, from the adjoint recursion of :mod:`ddpkit.solvers.kkt`) are
within tolerances. The signed multipliers of the rows of C, z_hi - z_lo + y, are the
constraint multipliers of the solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


#: Fraction of the step to the boundary the interior point takes at most.
FRACTION_TO_BOUNDARY = 0.995
NO_STEP = "interior point: no Newton step (the backward pass failed or its terms overflowed)"


@dataclass
class QPResult:
    """The QP's step (dxs, dus), the signed multipliers of its rows, the Newton steps it
    took, and whether it met its tolerances (``status`` says why not)."""

    dxs: np.ndarray
    dus: np.ndarray
    multipliers: np.ndarray
    iterations: int
    solved: bool
    status: str


@dataclass
class QPRows:
    """The rows lo <= Gx dx + Gu du <= hi of the QP's nodes: Gx (N+1, m, ndx), Gu (N, m, nu),
    lo, hi (N+1, m); padding rows have infinite bounds."""

    Gx: np.ndarray
    Gu: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def apply(self, dxs: np.ndarray, dus: np.ndarray) -> np.ndarray:
        """C d (N+1, m) at the step (dxs, dus)."""
        Cd = np.matmul(self.Gx, dxs[:, :, None])[:, :, 0]
        if dus.shape[1]:
            Cd[:-1] += np.matmul(self.Gu, dus[:, :, None])[:, :, 0]
        return Cd


def linear_rollout(Fx: np.ndarray, Fu: np.ndarray, k: np.ndarray, K: np.ndarray,
                   gaps: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(dxs, dus) of du_k = k_k + K_k dx_k, dx_{k+1} = Fx_k dx_k + Fu_k du_k + gap_{k+1},
    dx_0 = gap_0 (zero gaps when ``gaps`` is None), by the compiled :func:`_rollout`."""
    N, ndx = Fx.shape[0], Fx.shape[1]
    dxs, dus = np.zeros((N + 1, ndx)), np.zeros(k.shape)
    _rollout(Fx, Fu, k, K, np.zeros((N + 1, ndx)) if gaps is None else gaps, dxs, dus)
    return dxs, dus


@njit(cache=True, error_model="numpy", nogil=True)
def _rollout(Fx, Fu, k, K, gaps, dxs, dus):
    """The loop of :func:`linear_rollout`, into dxs (N+1, ndx) and dus (N, nu)."""
    N, ndx, nu = Fx.shape[0], Fx.shape[1], Fu.shape[2]
    for i in range(ndx):
        dxs[0, i] = gaps[0, i]
    for t in range(N):
        for j in range(nu):
            s = k[t, j]
            for i in range(ndx):
                s += K[t, j, i] * dxs[t, i]
            dus[t, j] = s
        for i in range(ndx):
            s = gaps[t + 1, i]
            for j in range(ndx):
                s += Fx[t, i, j] * dxs[t, j]
            for j in range(nu):
                s += Fu[t, i, j] * dus[t, j]
            dxs[t + 1, i] = s


def warm_up() -> None:
    """Compile (or load from numba's cache) :func:`_rollout` on tiny arrays of the
    production types."""
    linear_rollout(np.zeros((2, 2, 2)), np.zeros((2, 2, 1)), np.zeros((2, 1)),
                   np.zeros((2, 1, 2)), None)


def _max_step(v: np.ndarray, dv: np.ndarray, mask: np.ndarray) -> float:
    """The largest alpha in (0, 1] keeping v + alpha dv >= 0 on ``mask``."""
    shrink = mask & (dv < 0.0)
    if not shrink.any():
        return 1.0
    return float(min(1.0, np.min(-v[shrink] / dv[shrink])))


def solve_qp(model, rows: QPRows, tol_mu: float = 1e-11, tol_primal: float = 1e-9,
             tol_dual: float = 1e-8, delta: float = 1e-6, maxiter: int = 60) -> QPResult:
    """The interior point of the module docstring on ``rows``, in Newton steps dd from
    the current step d (which keeps the right-hand sides free of the cancellation of
    D b when D = z/s grows without bound).

    ``model`` gives the QP's cost and dynamics: ``model.gradient(dxs, dus)`` is H d + q
    as (qx (N+1, ndx), qu (N, nu)); ``model.newton_step(qx, qu, w, D)`` solves the LQ of
    curvature H + C' D C, gradient (qx, qu) + C' w and dynamics without gaps from dx_0 = 0,
    returning (ddxs, ddus) or None when the backward pass fails; ``model.dual_residual(
    qx, qu, nu)`` is the QP Lagrangian's largest control gradient with row multipliers
    nu; ``model.start()`` is the first step (dxs, dus), one that meets the dynamics
    with their gaps."""
    lo, hi = rows.lo, rows.hi
    eq = np.isfinite(lo) & (lo == hi)
    up, low = np.isfinite(hi) & ~eq, np.isfinite(lo) & ~eq
    count = int(up.sum() + low.sum())
    lo0, hi0 = np.where(low | eq, lo, 0.0), np.where(up, hi, 0.0)  # no inf in products
    dxs, dus = model.start()
    Cd = rows.apply(dxs, dus)
    # Slacks: those of the start where it meets a row, 1 where it does not; the primal
    # residuals r = a' d + s - b are then tracked as they fall, (1 - alpha) r per step.
    s_up = np.where(up, np.maximum(hi0 - Cd, 1.0), 1.0)
    s_lo = np.where(low, np.maximum(Cd - lo0, 1.0), 1.0)
    r_up = np.where(up, Cd + s_up - hi0, 0.0)
    r_lo = np.where(low, lo0 + s_lo - Cd, 0.0)
    r_eq = np.where(eq, Cd - lo0, 0.0)
    z_up, z_lo = up.astype(float), low.astype(float)
    y = np.zeros_like(lo0)
    inv_delta = np.where(eq, 1.0 / delta, 0.0)

    def newton(qx, qu, c_up, c_lo):
        """The Newton step (dd, ds, dz, dy) for the targets c of s z; None if the backward
        pass fails or the terms overflow (slacks that underflowed: no step is left)."""
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            D_up, D_lo = z_up / s_up * up, z_lo / s_lo * low
            w = ((c_up / s_up + D_up * r_up) * up - (c_lo / s_lo + D_lo * r_lo) * low
                 + (y + r_eq * inv_delta) * eq)
        if not (np.isfinite(w).all() and np.isfinite(D_up).all() and np.isfinite(D_lo).all()):
            return None
        step = model.newton_step(qx, qu, w, D_up + D_lo + inv_delta)
        if step is None:
            return None
        Cdd = rows.apply(*step)
        ds_up = np.where(up, -r_up - Cdd, 0.0)
        ds_lo = np.where(low, -r_lo + Cdd, 0.0)
        dz_up = np.where(up, -z_up + c_up / s_up - D_up * ds_up, 0.0)
        dz_lo = np.where(low, -z_lo + c_lo / s_lo - D_lo * ds_lo, 0.0)
        dy = (r_eq + Cdd) * inv_delta
        return step, Cdd, ds_up, ds_lo, dz_up, dz_lo, dy

    def step_to_boundary(new, fraction):
        _, _, ds_up, ds_lo, dz_up, dz_lo, _ = new
        return fraction * min(_max_step(s_up, ds_up, up), _max_step(s_lo, ds_lo, low),
                              _max_step(z_up, dz_up, up), _max_step(z_lo, dz_lo, low))

    zero = np.zeros_like(lo0)
    status = f"interior point: {maxiter} Newton steps without meeting its tolerances"
    solved, alpha = False, 0.0
    for it in range(maxiter + 1):
        mu = float((s_up * z_up * up).sum() + (s_lo * z_lo * low).sum()) / max(count, 1)
        qx, qu = model.gradient(dxs, dus)
        primal = max(float(np.abs(r_up).max(initial=0.0)),
                     float(np.abs(r_lo).max(initial=0.0)),
                     float(np.abs(r_eq).max(initial=0.0)))
        nu = z_up - z_lo + y
        dual = model.dual_residual(qx, qu, nu)
        if mu <= tol_mu and primal <= tol_primal and dual <= tol_dual:
            solved, status = True, "QP solved"
            break
        if it == maxiter:
            break
        sigma_mu, cross_up, cross_lo = 0.0, zero, zero
        if count:  # Mehrotra's predictor: the centring and the second-order term
            affine = newton(qx, qu, zero, zero)
            if affine is None:
                status = NO_STEP
                break
            a = step_to_boundary(affine, 1.0)
            _, _, ds_up, ds_lo, dz_up, dz_lo, _ = affine
            mu_aff = float(((s_up + a * ds_up) * (z_up + a * dz_up) * up).sum()
                           + ((s_lo + a * ds_lo) * (z_lo + a * dz_lo) * low).sum()) / count
            sigma_mu = (mu_aff / mu) ** 3 * mu if mu > 0 else 0.0
            cross_up, cross_lo = ds_up * dz_up, ds_lo * dz_lo
        new = newton(qx, qu, sigma_mu - cross_up, sigma_mu - cross_lo)
        if new is None:
            status = NO_STEP
            break
        alpha = step_to_boundary(new, FRACTION_TO_BOUNDARY) if count else 1.0
        (ddxs, ddus), Cdd, ds_up, ds_lo, dz_up, dz_lo, dy = new
        dxs, dus = dxs + alpha * ddxs, dus + alpha * ddus
        s_up, s_lo = s_up + alpha * ds_up, s_lo + alpha * ds_lo
        z_up, z_lo = z_up + alpha * dz_up, z_lo + alpha * dz_lo
        y = y + alpha * dy
        r_up, r_lo = (1.0 - alpha) * r_up, (1.0 - alpha) * r_lo
        r_eq = r_eq + alpha * Cdd * eq
    return QPResult(dxs, dus, z_up - z_lo + y, it, solved, status)
