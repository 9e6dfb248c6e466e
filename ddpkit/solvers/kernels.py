"""Compiled (numba) kernels: the backward sweep, each node's box QP and FDDP's expected change.

They work in place on preallocated outputs, over the stacked derivative arrays

    Fx (N, ndx, ndx)  Fu (N, ndx, nu)  Lx (N+1, ndx)  Lu (N, nu)
    Lxx (N+1, ndx, ndx)  Lxu (N, ndx, nu)  Luu (N, nu, nu)

(tests/reference_sweep.py holds the plain numpy versions the tests compare them with).
Arrays should be C-contiguous float64 and scalars Python or numpy floats/bools: other types
compile another specialisation. The machine code is cached on disk (``cache=True``);
:func:`warm_up` compiles or loads it at a known time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ddpkit._dense import cho_solve_inplace, cholesky

_JIT = dict(cache=True, error_model="numpy", fastmath=False, nogil=True)

# Constants of the box QP.
BOXQP_MAXITER = 100
BOXQP_TOL = 1e-10
BOXQP_ARMIJO = 0.1
BOXQP_MIN_STEP = 1e-10
BOXQP_MIN_IMPROVEMENT = 1e-15


@njit(**_JIT)
def _dot(a, b):
    """a' b, summed in index order."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(**_JIT)
def _half_quad(H, g, x, n):
    """0.5 * x' H x + g' x, associated as numpy's ``0.5 * x @ H @ x + g @ x``."""
    xHx = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += (0.5 * x[i]) * H[i, j]
        xHx += s * x[j]
    return xHx + _dot(g, x)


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
    at x: min 1/2 x'Hx + g'x s.t. lb <= x <= ub.

    Each iteration: x <- clip(x, lb, ub), gradient g + Hx; the variables pinned at a bound
    by the gradient are clamped, the others take the Newton step -H_ff^-1 g_f; the step is
    projected into the box and backtracked (Armijo) until it decreases the objective.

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
        step[:] = 0.0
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
        x[:] = trial
        value = trial_value
        if improvement <= BOXQP_MIN_IMPROVEMENT * max(1.0, abs(value)):
            break
    _gradient(H, g, x, n, grad)
    nf = _free_set(x, grad, lb, ub, n, free, idx)
    if nf == 0:
        return True, 0
    return _factor_free(H, idx, nf, work_mat, L), nf


# -- the backward sweep --------------------------------------------------------------------

# Large products go to BLAS through np.dot, small ones stay loops (innermost along
# contiguous rows): a BLAS call costs more than a product of a few dozen terms.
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
    regularised Q gives both the gains and the value update. ``gaps`` (N+1, ndx) are used
    when ``use_gaps``; the step bounds ``lower``/``upper`` (N, nu) when ``use_box``, in which
    case ``k`` holds the warm start of each node's box QP on entry. Unused arrays may be any
    2-D float64 arrays (e.g. ``np.empty((0, 0))``).

    Outputs k (N, nu), K (N, nu, ndx), Vx (N+1, ndx), Vxx (N+1, ndx, ndx), Qu (N, nu),
    Quu (N, nu, nu) are written in place. On failure (a Quu, or Quu on the free set, not
    positive definite, or non-finite gains) ``ok`` is False, ``failed_node`` the node, the
    outputs of the nodes above it are written and those at and below it are not; d1, d2,
    active are then the partial sums over the nodes above it. On success failed_node is -1.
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
    x_qp = np.empty(nu)
    free = np.zeros(nu, dtype=np.bool_)
    idx = np.zeros(nu, dtype=np.int64)
    work_mat = np.empty((nu, nu))
    work_vec = np.empty((4, nu))
    Bf = np.empty((nu, ndx))

    Vx[N] = Lx[N]
    Vxx[N] = Lxx[N]
    d1 = 0.0
    d2 = 0.0
    active = 0
    for t in range(N - 1, -1, -1):
        Fx_t, Fu_t, Vxx_next = Fx[t], Fu[t], Vxx[t + 1]
        # Vx_next = Vx[t+1] (+ Vxx[t+1] @ gaps[t+1])
        if use_gaps:
            _mv(Vxx_next, gaps[t + 1], Vx_next)
            Vx_next += Vx[t + 1]
        else:
            Vx_next[:] = Vx[t + 1]
        # The state regularisation V'xx + mu I enters every second-order product.
        V[:] = Vxx_next
        if state_reg:
            for i in range(ndx):
                V[i, i] += mu
        _gemm(Fx_t.T, V, FxT_V)
        _gemm(Fu_t.T, V, FuT_V)
        # Qx = Lx + Fx' Vx_next, Qu = Lu + Fu' Vx_next
        _gemv(Fx_t.T, Vx_next, Qx)
        _gemv(Fu_t.T, Vx_next, Qu_t)
        Qx += Lx[t]
        Qu_t += Lu[t]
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
        Qux += Lxu[t].T
        Quu_t += Luu[t]
        if control_reg and mu > 0.0:
            for i in range(nu):
                Quu_t[i, i] += mu
        # gains: k = -Quu^-1 Qu, K = -Quu^-1 Qux (with a box: k from the box QP, K on
        # its free set, zero rows for the clamped controls)
        if not use_box:
            if not cholesky(Quu_t, nu, L):
                return False, t, d1, d2, active
            B[:, 0] = Qu_t
            B[:, 1:] = Qux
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
            x_qp[:] = k[t]
            qp_ok, nf = box_qp(Quu_t, Qu_t, lower[t], upper[t], x_qp, free, idx, L,
                               work_mat, work_vec)
            if not qp_ok:
                return False, t, d1, d2, active
            for i in range(nu):
                if not np.isfinite(x_qp[i]):
                    return False, t, d1, d2, active
            k[t] = x_qp
            K[t] = 0.0
            if nf > 0:
                for a in range(nf):
                    Bf[a] = Qux[idx[a]]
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
        T += Qux
        _gemm(K_t.T, T, Vxx_a)
        _gemm(Qux.T, K_t, Vxx_b)
        Vxx_t = Vxx[t]
        for i in range(ndx):
            for j in range(i, ndx):
                v = Qxx[i, j] + 0.5 * (Vxx_a[i, j] + Vxx_a[j, i] + Vxx_b[i, j] + Vxx_b[j, i])
                Vxx_t[i, j] = v
                Vxx_t[j, i] = v
        Qu[t] = Qu_t
        Quu[t] = Quu_t
        # the expected change's terms: d1 = sum k'Qu, d2 = sum k'Quu k
        d1 += _dot(k[t], Qu_t)
        d2 += _dot(k[t], Quu_k)
    return True, -1, d1, d2, active


# -- FDDP's expected change ----------------------------------------------------------------

@njit(**_JIT)
def expected_terms(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, k, K, gaps):
    """(d1, d2) of the linearised rollout dx_{t+1} = Fx dx + Fu du + gap_{t+1},
    du = k + K dx, dx_0 = gap_0, as ``SolverDDPFamily._expected_terms`` with gaps:
    d1 = sum Lx'dx + Lu'du, d2 = sum dx'Lxx dx + 2 dx'Lxu du + du'Luu du."""
    N = Fx.shape[0]
    ndx = Fx.shape[1]
    nu = Fu.shape[2]
    dx = gaps[0].copy()
    du = np.empty(nu)
    Ax = np.empty(ndx)
    Bx = np.empty(ndx)
    Au = np.empty(nu)
    d1 = 0.0
    d2 = 0.0
    for t in range(N):
        _mv(K[t], dx, du)
        du += k[t]
        d1 += _dot(Lx[t], dx) + _dot(Lu[t], du)
        _mv(Lxx[t], dx, Ax)
        q1 = _dot(dx, Ax)
        _mv(Lxu[t], du, Ax)
        q2 = _dot(dx, Ax)
        _mv(Luu[t], du, Au)
        d2 += q1 + 2.0 * q2 + _dot(du, Au)
        _mv(Fx[t], dx, Ax)
        _mv(Fu[t], du, Bx)
        for i in range(ndx):
            dx[i] = Ax[i] + Bx[i] + gaps[t + 1, i]
    d1 += _dot(Lx[N], dx)
    _mv(Lxx[N], dx, Ax)
    d2 += _dot(dx, Ax)
    return d1, d2


@njit(**_JIT)
def predicted_violations(Fx, Fu, k, K, gaps, use_gaps, us, u_lb, u_ub, lower, out):
    """Mark in ``out`` (N, nu) the controls not yet bounded (``lower`` infinite) whose
    value along the linearised closed-loop rollout, u + k + K dx with
    dx_{t+1} = Fx dx + Fu du (+ gap_{t+1}), leaves [u_lb, u_ub]; return their count."""
    N = Fx.shape[0]
    ndx = Fx.shape[1]
    nu = Fu.shape[2]
    dx = gaps[0].copy() if use_gaps else np.zeros(ndx)
    dx_new = np.empty(ndx)
    du = np.empty(nu)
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
        dx[:] = dx_new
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
    expected_terms(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, k, K, gaps)
    predicted_violations(Fx, Fu, k, K, gaps, True, k, lower, upper, lower,
                         np.zeros((N, nu), dtype=np.bool_))
