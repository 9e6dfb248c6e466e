"""Compiled (numba) kernels of the backward sweep and of FDDP's expected change.

They compute the backward pass of :mod:`ddpkit.solvers.backward`, the projected-Newton
box QP of each node and FDDP's expected change (tests/reference_sweep.py holds plain
numpy versions that the tests compare them with), over the stacked derivative arrays

    Fx (N, ndx, ndx)  Fu (N, ndx, nu)  Lx (N+1, ndx)  Lu (N, nu)
    Lxx (N+1, ndx, ndx)  Lxu (N, ndx, nu)  Luu (N, nu, nu)

and filling preallocated outputs in place.

All arrays should be C-contiguous float64 and the scalars Python floats/bools (or numpy
float64/bool_): other types compile another specialisation. Every kernel is
``@njit(cache=True)``: the machine code is stored next to this file (``__pycache__``) and
loaded by later processes; :func:`warm_up` triggers compilation or loading at a known
time.
"""

from __future__ import annotations

import numpy as np

from ddpkit._dense import cho_solve_inplace, cholesky
from ddpkit._jit import njit

_JIT = dict(cache=True, error_model="numpy", fastmath=False, nogil=True)

# Constants of the box QP.
BOXQP_MAXITER = 100
BOXQP_TOL = 1e-10
BOXQP_ARMIJO = 0.1
BOXQP_MIN_STEP = 1e-10
BOXQP_MIN_IMPROVEMENT = 1e-15


@njit(**_JIT)
def _half_quad(H, g, x, n):
    """0.5 * x' H x + g' x, associated as numpy's ``0.5 * x @ H @ x + g @ x``."""
    xHx = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += (0.5 * x[i]) * H[i, j]
        xHx += s * x[j]
    gx = 0.0
    for i in range(n):
        gx += g[i] * x[i]
    return xHx + gx


@njit(**_JIT)
def _gradient(H, g, x, n, out):
    """out = g + H x."""
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += H[i, j] * x[j]
        out[i] = g[i] + s


@njit(**_JIT)
def _free_set(x, grad, lb, ub, n, free, idx):
    """free = not pinned (held at a bound by an outward gradient); idx[:nf] the free
    indices; returns nf."""
    nf = 0
    for i in range(n):
        pinned = (x[i] <= lb[i] and grad[i] > 0.0) or (x[i] >= ub[i] and grad[i] < 0.0)
        free[i] = not pinned
        if not pinned:
            idx[nf] = i
            nf += 1
    return nf


@njit(**_JIT)
def _factor_free(H, idx, nf, Hff, L):
    """Cholesky factor of H on the free set into L[:nf, :nf]; False if not PD."""
    for a in range(nf):
        for b in range(nf):
            Hff[a, b] = H[idx[a], idx[b]]
    return cholesky(Hff, nf, L)


@njit(**_JIT)
def box_qp(H, g, lb, ub, x, free, idx, L, work_mat, work_vec):
    """Projected-Newton box QP (Tassa, Mansard, Todorov 2014; Bertsekas 1982), warm-started
    at x: min 1/2 x'Hx + g'x s.t. lb <= x <= ub. Each step clamps the variables pinned at
    a bound by the gradient, takes a Newton step on the free ones and searches it, projected
    into the box, by Armijo backtracking.

    ``x`` (n,) holds the warm start on entry and the solution on exit. Scratch: ``free``
    (n,) bool, ``idx`` (n,) int64, ``L`` and ``work_mat`` (n, n), ``work_vec`` (4, n).
    Returns (ok, nf): ok False when H on the free set is not positive definite (then L is
    meaningless); on success ``free``/``idx[:nf]`` give the final free set and
    ``L[:nf, :nf]`` the Cholesky factor of H on it.
    """
    n = g.shape[0]
    grad, step, trial, rhs = work_vec[0], work_vec[1], work_vec[2], work_vec[3]
    for i in range(n):
        x[i] = min(max(x[i], lb[i]), ub[i])  # np.clip(x0, lb, ub)
    value = _half_quad(H, g, x, n)
    for _ in range(BOXQP_MAXITER):
        _gradient(H, g, x, n, grad)
        nf = _free_set(x, grad, lb, ub, n, free, idx)
        if nf == 0:
            break
        if not _factor_free(H, idx, nf, work_mat, L):
            return False, nf
        gmax = 0.0  # np.abs(grad[free]).max(), NaN-propagating
        for a in range(nf):
            ga = abs(grad[idx[a]])
            if ga > gmax or ga != ga:
                gmax = ga
                if ga != ga:
                    break
        if gmax <= BOXQP_TOL:
            break
        for a in range(nf):
            rhs[a] = grad[idx[a]]
        cho_solve_inplace(L, nf, rhs.reshape((n, 1)), 1)
        for i in range(n):
            step[i] = 0.0
        for a in range(nf):
            step[idx[a]] = -rhs[a]
        alpha = 1.0
        accepted = False
        trial_value = 0.0
        while alpha > BOXQP_MIN_STEP:  # projected Armijo backtracking
            for i in range(n):
                trial[i] = min(max(x[i] + alpha * step[i], lb[i]), ub[i])
            trial_value = _half_quad(H, g, trial, n)
            decrease = 0.0
            for i in range(n):
                decrease += grad[i] * (trial[i] - x[i])
            if trial_value <= value + BOXQP_ARMIJO * decrease:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            break
        improvement = value - trial_value
        for i in range(n):
            x[i] = trial[i]
        value = trial_value
        if improvement <= BOXQP_MIN_IMPROVEMENT * max(1.0, abs(value)):
            break
    _gradient(H, g, x, n, grad)
    nf = _free_set(x, grad, lb, ub, n, free, idx)
    if nf == 0:
        return True, 0
    return _factor_free(H, idx, nf, work_mat, L), nf


# -- the backward sweep --------------------------------------------------------------------

# Small products as loops, the innermost one along contiguous rows; the sweep's large
# products go to BLAS through np.dot (five times faster at ndx = 14 than these loops),
# its small ones stay loops (a BLAS call costs more than a product of a few dozen terms).
_BLAS_MIN = 512  # the number of multiply-adds from which a product goes to BLAS


@njit(**_JIT)
def _gemm(A, B, out):
    """out = A B."""
    m, q, n = A.shape[0], A.shape[1], B.shape[1]
    if m * q * n >= _BLAS_MIN:
        np.dot(A, B, out)
        return
    for i in range(m):
        for j in range(n):
            s = 0.0
            for p in range(q):
                s += A[i, p] * B[p, j]
            out[i, j] = s


@njit(**_JIT)
def _gemv(A, v, out):
    """out = A v, by BLAS for a large A."""
    if A.shape[0] * A.shape[1] >= _BLAS_MIN:
        np.dot(A, v, out)
    else:
        _mv(A, v, out)


@njit(**_JIT)
def _atv(A, v, out):
    """out = A' v."""
    m, n = A.shape[0], A.shape[1]
    for i in range(n):
        out[i] = 0.0
    for p in range(m):
        a = v[p]
        for i in range(n):
            out[i] += A[p, i] * a


@njit(**_JIT)
def _mv(A, v, out):
    """out = A v."""
    n, m = A.shape[0], A.shape[1]
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += A[i, j] * v[j]
        out[i] = s


@njit(**_JIT)
def backward_sweep(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, mu, control_reg, gaps, use_gaps,
                   lower, upper, use_box, k, K, Vx, Vxx, Qu, Quu):
    """One Gauss-Newton backward pass, as ``BackwardPass.run(problem, mu, gaps, None,
    bounds)``; returns ``(ok, failed_node, d1, d2, active)``.

    mu >= 0 is the regularisation: ``control_reg`` False is Tassa's state regularisation
    V'xx + mu I (Qxx + mu Fx'Fx, Qux + mu Fu'Fx, Quu + mu Fu'Fu), True is Quu + mu I; the
    regularised Q gives both the gains and the value update. ``gaps`` (N+1, ndx) are used when ``use_gaps``; the step
    bounds ``lower``/``upper`` (N, nu) when ``use_box``, in which case ``k`` holds the
    warm start of each node's box QP on entry. Unused arrays may be any 2-D float64
    arrays (e.g. ``np.empty((0, 0))``); ``lower`` None (the solvers without bounds) leaves
    the box QP out of the compiled sweep (numba prunes the branch): a third less to
    compile for a solver without bounds.

    Outputs k (N, nu), K (N, nu, ndx), Vx (N+1, ndx), Vxx (N+1, ndx, ndx), Qu (N, nu),
    Quu (N, nu, nu) are written in place. On failure (a Quu, or Quu on the free set, not
    positive definite, or non-finite gains) ``ok`` is False, ``failed_node`` the node, the
    outputs of the nodes above it are written and those at and below it are not;
    d1, d2, active are then the partial sums over the nodes above it. On success
    failed_node is -1.
    """
    N = Fx.shape[0]
    ndx = Fx.shape[1]
    nu = Fu.shape[2]
    state_reg = (not control_reg) and mu > 0.0

    Vx_next = np.empty(ndx)
    V = np.empty((ndx, ndx))  # V'xx (+ mu I)
    FxT_V = np.empty((ndx, ndx))
    FuT_V = np.empty((nu, ndx))
    Qx = np.empty(ndx)
    Qu_t = np.empty(nu)
    Qxx = np.empty((ndx, ndx))
    P = np.empty((ndx, ndx))  # Fx' V Fx
    Qux = np.empty((nu, ndx))
    Quu_t = np.empty((nu, nu))
    L = np.zeros((nu, nu))
    B = np.empty((nu, ndx + 1))  # column_stack([Qu, Qux]), then the solution
    Quu_k = np.empty(nu)
    Qu_k = np.empty(nu)
    Vx_a = np.empty(ndx)
    Vx_b = np.empty(ndx)
    T = np.empty((nu, ndx))  # Quu K + Qux
    Vxx_a = np.empty((ndx, ndx))
    Vxx_b = np.empty((ndx, ndx))
    # box QP scratch
    x_qp = np.empty(nu)
    free = np.zeros(nu, dtype=np.bool_)
    idx = np.zeros(nu, dtype=np.int64)
    work_mat = np.empty((nu, nu))
    work_vec = np.empty((4, nu))
    Bf = np.empty((nu, ndx))

    for i in range(ndx):
        Vx[N, i] = Lx[N, i]
        for j in range(ndx):
            Vxx[N, i, j] = Lxx[N, i, j]
    d1 = 0.0
    d2 = 0.0
    active = 0
    for t in range(N - 1, -1, -1):
        Fx_t, Fu_t, Vxx_next = Fx[t], Fu[t], Vxx[t + 1]
        # Vx_next = Vx[t+1] (+ Vxx[t+1] @ gaps[t+1])
        if use_gaps:
            _mv(Vxx_next, gaps[t + 1], Vx_next)
            for i in range(ndx):
                Vx_next[i] = Vx[t + 1, i] + Vx_next[i]
        else:
            for i in range(ndx):
                Vx_next[i] = Vx[t + 1, i]
        # The state regularisation V'xx + mu I enters every second-order product; the
        # regularised Q serves the gains and the value update alike, so V' + mu I keeps
        # its curvature positive along the sweep (Tassa, Erez, Todorov 2012).
        for i in range(ndx):
            for j in range(ndx):
                V[i, j] = Vxx_next[i, j]
            if state_reg:
                V[i, i] += mu
        _gemm(Fx_t.T, V, FxT_V)
        _gemm(Fu_t.T, V, FuT_V)
        # Qx = Lx + Fx' Vx_next, Qu = Lu + Fu' Vx_next
        _gemv(Fx_t.T, Vx_next, Qx)
        _gemv(Fu_t.T, Vx_next, Qu_t)
        for i in range(ndx):
            Qx[i] = Lx[t, i] + Qx[i]
        for i in range(nu):
            Qu_t[i] = Lu[t, i] + Qu_t[i]
        # Qxx = Lxx + Fx' V Fx (symmetrised), Qux = Lxu' + Fu' V Fx,
        # Quu = Luu + Fu' V Fu (+ mu I for the control regularisation)
        _gemm(FxT_V, Fx_t, P)
        for i in range(ndx):
            for j in range(i, ndx):
                v = 0.5 * ((Lxx[t, i, j] + Lxx[t, j, i]) + (P[i, j] + P[j, i]))
                Qxx[i, j] = v
                Qxx[j, i] = v
        _gemm(FuT_V, Fx_t, Qux)
        _gemm(FuT_V, Fu_t, Quu_t)
        for i in range(nu):
            for j in range(ndx):
                Qux[i, j] = Lxu[t, j, i] + Qux[i, j]
            for j in range(nu):
                Quu_t[i, j] = Luu[t, i, j] + Quu_t[i, j]
            if control_reg and mu > 0.0:
                Quu_t[i, i] += mu
        # gains
        if lower is None or not use_box:
            if not cholesky(Quu_t, nu, L):
                return False, t, d1, d2, active
            for i in range(nu):
                B[i, 0] = Qu_t[i]
                for j in range(ndx):
                    B[i, j + 1] = Qux[i, j]
            cho_solve_inplace(L, nu, B, ndx + 1)
            for i in range(nu):
                for j in range(ndx + 1):
                    if not np.isfinite(B[i, j]):
                        return False, t, d1, d2, active
            for i in range(nu):
                k[t, i] = -B[i, 0]
                for j in range(ndx):
                    K[t, i, j] = -B[i, j + 1]
        else:
            for i in range(nu):
                x_qp[i] = k[t, i]
            qp_ok, nf = box_qp(Quu_t, Qu_t, lower[t], upper[t], x_qp, free, idx, L,
                               work_mat, work_vec)
            if not qp_ok:
                return False, t, d1, d2, active
            for i in range(nu):
                if not np.isfinite(x_qp[i]):
                    return False, t, d1, d2, active
            for i in range(nu):
                k[t, i] = x_qp[i]
                for j in range(ndx):
                    K[t, i, j] = 0.0
            if nf > 0:
                for a in range(nf):
                    for j in range(ndx):
                        Bf[a, j] = Qux[idx[a], j]
                cho_solve_inplace(L, nf, Bf, ndx)
                for a in range(nf):
                    for j in range(ndx):
                        K[t, idx[a], j] = -Bf[a, j]
            active += nu - nf
        # value update: Vx = Qx + K'(Quu k + Qu) + Qux' k,
        # Vxx = Qxx + K'(Quu K + Qux) + Qux' K, symmetrised
        K_t = K[t]
        _mv(Quu_t, k[t], Quu_k)
        for i in range(nu):
            Qu_k[i] = Quu_k[i] + Qu_t[i]
        _atv(K_t, Qu_k, Vx_a)
        _atv(Qux, k[t], Vx_b)
        for i in range(ndx):
            Vx[t, i] = Qx[i] + Vx_a[i] + Vx_b[i]
        _gemm(Quu_t, K_t, T)
        for i in range(nu):
            for j in range(ndx):
                T[i, j] += Qux[i, j]
        _gemm(K_t.T, T, Vxx_a)
        _gemm(Qux.T, K_t, Vxx_b)
        Vxx_t = Vxx[t]
        for i in range(ndx):
            for j in range(i, ndx):
                v = Qxx[i, j] + 0.5 * (Vxx_a[i, j] + Vxx_a[j, i] + Vxx_b[i, j] + Vxx_b[j, i])
                Vxx_t[i, j] = v
                Vxx_t[j, i] = v
        for i in range(nu):
            Qu[t, i] = Qu_t[i]
            for j in range(nu):
                Quu[t, i, j] = Quu_t[i, j]
        s1 = 0.0
        s2 = 0.0
        for i in range(nu):
            s1 += k[t, i] * Qu_t[i]
            s2 += k[t, i] * Quu_k[i]
        d1 += s1
        d2 += s2
    return True, -1, d1, d2, active


# -- FDDP's expected change ----------------------------------------------------------------

@njit(**_JIT)
def expected_terms(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, k, K, gaps):
    """(d1, d2) of the linearised rollout dx_{t+1} = Fx dx + Fu du + gap_{t+1},
    du = k + K dx, dx_0 = gap_0, as ``SolverDDPFamily._expected_terms`` with gaps."""
    N = Fx.shape[0]
    ndx = Fx.shape[1]
    nu = Fu.shape[2]
    dx = np.empty(ndx)
    dx_new = np.empty(ndx)
    du = np.empty(nu)
    Lxx_dx = np.empty(ndx)
    for i in range(ndx):
        dx[i] = gaps[0, i]
    d1 = 0.0
    d2 = 0.0
    for t in range(N):
        for i in range(nu):
            s = 0.0
            for j in range(ndx):
                s += K[t, i, j] * dx[j]
            du[i] = k[t, i] + s
        for i in range(ndx):
            s = 0.0
            for j in range(ndx):
                s += Lxx[t, i, j] * dx[j]
            Lxx_dx[i] = s
        a = 0.0
        for i in range(ndx):
            a += Lx[t, i] * dx[i]
        b = 0.0
        for i in range(nu):
            b += Lu[t, i] * du[i]
        d1 += a + b
        q1 = 0.0
        for i in range(ndx):
            q1 += dx[i] * Lxx_dx[i]
        q2 = 0.0
        for i in range(ndx):
            s = 0.0
            for j in range(nu):
                s += Lxu[t, i, j] * du[j]
            q2 += dx[i] * s
        q3 = 0.0
        for i in range(nu):
            s = 0.0
            for j in range(nu):
                s += Luu[t, i, j] * du[j]
            q3 += du[i] * s
        d2 += q1 + 2.0 * q2 + q3
        for i in range(ndx):
            s1 = 0.0
            for j in range(ndx):
                s1 += Fx[t, i, j] * dx[j]
            s2 = 0.0
            for j in range(nu):
                s2 += Fu[t, i, j] * du[j]
            dx_new[i] = s1 + s2 + gaps[t + 1, i]
        for i in range(ndx):
            dx[i] = dx_new[i]
    a = 0.0
    for i in range(ndx):
        a += Lx[N, i] * dx[i]
    d1 += a
    q1 = 0.0
    for i in range(ndx):
        s = 0.0
        for j in range(ndx):
            s += Lxx[N, i, j] * dx[j]
        q1 += dx[i] * s
    d2 += q1
    return d1, d2


@njit(**_JIT)
def predicted_violations(Fx, Fu, k, K, gaps, use_gaps, us, u_lb, u_ub, lower, out):
    """Mark in ``out`` (N, nu) the controls not yet bounded (``lower`` infinite) whose
    value along the linearised closed-loop rollout, u + k + K dx with
    dx_{t+1} = Fx dx + Fu du (+ gap_{t+1}), leaves [u_lb, u_ub]; return their count."""
    N = Fx.shape[0]
    ndx = Fx.shape[1]
    nu = Fu.shape[2]
    dx = np.zeros(ndx)
    dx_new = np.empty(ndx)
    du = np.empty(nu)
    if use_gaps:
        for i in range(ndx):
            dx[i] = gaps[0, i]
    count = 0
    for t in range(N):
        for i in range(nu):
            s = k[t, i]
            for j in range(ndx):
                s += K[t, i, j] * dx[j]
            du[i] = s
            u = us[t, i] + s
            # a margin of rounding size: a control predicted at its bound is no violation
            margin = 1e-9 * (1.0 + abs(us[t, i]))
            hit = ((u < u_lb[t, i] - margin or u > u_ub[t, i] + margin)
                   and not np.isfinite(lower[t, i]))
            out[t, i] = hit
            count += hit
        for i in range(ndx):
            s = gaps[t + 1, i] if use_gaps else 0.0
            for j in range(ndx):
                s += Fx[t, i, j] * dx[j]
            for j in range(nu):
                s += Fu[t, i, j] * du[j]
            dx_new[i] = s
        for i in range(ndx):
            dx[i] = dx_new[i]
    return count


# -- compilation at a known time -----------------------------------------------------------

def warm_up() -> None:
    """Call each kernel once on tiny arrays of the production types (C-contiguous float64,
    float mu, bool flags): compiles them, or loads them from the on-disk cache."""
    N, ndx, nu = 2, 2, 1
    Fx = np.tile(np.eye(ndx), (N, 1, 1))
    Fu = np.ones((N, ndx, nu))
    Lx = np.ones((N + 1, ndx))
    Lu = np.ones((N, nu))
    Lxx = np.tile(np.eye(ndx), (N + 1, 1, 1))
    Lxu = np.zeros((N, ndx, nu))
    Luu = np.tile(np.eye(nu), (N, 1, 1))
    gaps = np.zeros((N + 1, ndx))
    lower, upper = -np.ones((N, nu)), np.ones((N, nu))
    k, K = np.zeros((N, nu)), np.zeros((N, nu, ndx))
    Vx, Vxx = np.zeros((N + 1, ndx)), np.zeros((N + 1, ndx, ndx))
    Qu, Quu = np.zeros((N, nu)), np.zeros((N, nu, nu))
    backward_sweep(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, 0.0, False, gaps, True, lower, upper,
                   True, k, K, Vx, Vxx, Qu, Quu)
    backward_sweep(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, 0.0, False, gaps, True, None, None,
                   False, k, K, Vx, Vxx, Qu, Quu)  # the solvers without bounds
    expected_terms(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, k, K, gaps)
    predicted_violations(Fx, Fu, k, K, gaps, True, k, lower, upper, lower,
                         np.zeros((N, nu), dtype=np.bool_))


# -- exact DDP with terms linear in lambda ---------------------------------------------------

@njit(**_JIT)
def exact_sweep(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, H0, W, T, mu, control_reg, gaps, use_gaps,
                lower, upper, use_box, k, K, Vx, Vxx, Qu, Quu):
    """``BackwardPass._sweep_exact`` in one call, for exact-DDP terms of the form
    H_t(lam) = H0[t] + Σ_k (W[t] lam)_k T[t, k] (nz = ndx + nu; H0 (N+1, nz, nz), the
    terminal's x block in H0[N]; W (N, nk, ndx); T (N, nk, nz, nz)), lam = Vx' (+ Vxx'
    gap'). Node by node from N-1 down to 0, its blocks Lxx + Hxx, Lxu + Hux', Luu + Huu
    go through :func:`backward_sweep` on the one-node window; where they make Quu
    indefinite, the node's Gauss-Newton blocks instead. Returns ``(ok, failed_node, d1,
    d2, active)`` as backward_sweep."""
    N, ndx, nu = Fx.shape[0], Fx.shape[1], Fu.shape[2]
    nv = W.shape[1]
    Lx2 = np.empty((2, ndx))
    Lxx2 = np.empty((2, ndx, ndx))
    Lxu1 = np.empty((1, ndx, nu))
    Luu1 = np.empty((1, nu, nu))
    lam = np.empty(ndx)
    w = np.empty(nv)
    for i in range(ndx):
        Vx[N, i] = Lx[N, i]
        for j in range(ndx):
            Vxx[N, i, j] = Lxx[N, i, j] + H0[N, i, j]
    d1 = 0.0
    d2 = 0.0
    active = 0
    for t in range(N - 1, -1, -1):
        for i in range(ndx):
            lam[i] = Vx[t + 1, i]
        if use_gaps:
            for i in range(ndx):
                for j in range(ndx):
                    lam[i] += Vxx[t + 1, i, j] * gaps[t + 1, j]
        for a in range(nv):
            s = 0.0
            for i in range(ndx):
                s += W[t, a, i] * lam[i]
            w[a] = s
        for i in range(ndx):
            Lx2[0, i] = Lx[t, i]
            Lx2[1, i] = Vx[t + 1, i]
            for j in range(ndx):
                Lxx2[1, i, j] = Vxx[t + 1, i, j]
        for attempt in range(2):
            exact = attempt == 0
            for a in range(ndx + nu):
                for b in range(ndx + nu):
                    h = 0.0
                    if exact:
                        h = H0[t, a, b]
                        for c in range(nv):
                            h += w[c] * T[t, c, a, b]
                    if a < ndx and b < ndx:
                        Lxx2[0, a, b] = Lxx[t, a, b] + h
                    elif a >= ndx and b < ndx:
                        Lxu1[0, b, a - ndx] = Lxu[t, b, a - ndx] + h
                    elif a >= ndx:
                        Luu1[0, a - ndx, b - ndx] = Luu[t, a - ndx, b - ndx] + h
            ok, node, d1_t, d2_t, active_t = backward_sweep(
                Fx[t:t + 1], Fu[t:t + 1], Lx2, Lu[t:t + 1], Lxx2, Lxu1, Luu1, mu, control_reg,
                gaps[t:t + 2] if use_gaps else gaps, use_gaps,
                lower[t:t + 1] if use_box else lower, upper[t:t + 1] if use_box else upper,
                use_box, k[t:t + 1], K[t:t + 1], Vx[t:t + 2], Vxx[t:t + 2], Qu[t:t + 1],
                Quu[t:t + 1])
            if ok:
                break
        if not ok:
            return False, t, d1, d2, active
        d1 += d1_t
        d2 += d2_t
        active += active_t
    return True, -1, d1, d2, active
