"""The curvature of residuals on a multibody state, for exact Hessians (exact DDP, a cost
sum with ``exact_hessian``): closed forms and directional differences of analytic
Jacobians, never differences of whole residuals.

- A frame's position on joints of one degree of freedom: :func:`translation_hessian`.
- The SE(3) log of a free-flyer's placement error (a state residual's base block, the
  placement of a frame on the base): :func:`add_log6_hessians` over a stack from the
  residual's own logs, through the series of exp6's right Jacobian
  (:func:`exp_jacobian_series`, also the Euler step's).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from ddpkit._jit import njit

#: Joints whose tangent map has no curvature (q ⊕ dq adds on their coordinates).
FLAT_JOINTS = frozenset({"JointModelRX", "JointModelRY", "JointModelRZ",
                         "JointModelRevoluteUnaligned", "JointModelPX", "JointModelPY",
                         "JointModelPZ", "JointModelPrismaticUnaligned",
                         "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
                         "JointModelRevoluteUnboundedUnaligned"})


def free_flyer_joint(model: pin.Model) -> int | None:
    """The index of the model's free-flyer joint if every other joint is flat
    (:data:`FLAT_JOINTS`), 0 when all joints are flat, None when some joint's Lie group
    curves otherwise (a spherical joint, a second free-flyer, ...)."""
    found = 0
    for j in range(1, model.njoints):
        name = model.joints[j].shortname()
        if name == "JointModelFreeFlyer" and found == 0:
            found = j
        elif name not in FLAT_JOINTS:
            return None
    return found


def log6_hessian(E: pin.SE3, w: np.ndarray) -> np.ndarray:
    """The Hessian (6, 6) at 0 of d -> w·log6(E exp6(d)) (:func:`add_log6_hessians`)."""
    H = np.zeros((1, 6, 6))
    add_log6_hessians(pin.log6(E).vector[None], np.asarray(w, dtype=float)[None], np.eye(6),
                      0, H)
    return H[0]


@njit(cache=True, error_model="numpy")
def add_log6_hessians(l, w, J, offset, H):
    """Add J' (w[i]·∂²log6(E_i exp6(d))/∂d²) J to H[i, o:o+m, o:o+m] (o = ``offset``, J
    (6, m)) at each node i, from the logs l[i] = log6(E_i) (n, 6) alone.

    With l(d) = log6(E exp6(d)), l0 = l(0) and Jr the right Jacobian of exp6 (its inverse
    at l0 is Jlog6(E)): dl/dd = Jr(l)^-1 Jr(d), and differentiating once more at 0,
    d²l/dd_i dd_j = -Jr^-1 (Σ_m dJr/dl_m Jr^-1[m, j]) Jr^-1 e_i plus Jr^-1 dJr(0)/dd_j e_i,
    antisymmetric in (i, j) (dJr(0) = -½ ad), which the symmetric Hessian drops. Jr(l0)
    and the contraction of dJr there come from Jr's series (:func:`exp_jacobian_series`),
    so no Jlog6 of E is needed."""
    m = J.shape[1]
    Jr = np.empty((6, 6))
    Jinv = np.empty((6, 6))
    u = np.empty(6)
    Y = np.empty((6, 6))
    YJ = np.empty((6, 6))
    Hl = np.empty((6, 6))
    HJ = np.empty((6, m))
    for i in range(l.shape[0]):
        A, Q = exp_jacobian_series(l[i])
        for r in range(6):  # Jr = I + A Q_0
            for c in range(6):
                acc = 1.0 if r == c else 0.0
                for t in range(6):
                    acc += A[r, t] * Q[0, t, c]
                Jr[r, c] = acc
        _inverse(Jr, Jinv)
        for c in range(6):
            acc = 0.0
            for r in range(6):
                acc += Jinv[r, c] * w[i, r]
            u[c] = acc
        series_contraction(A, Q, u, Y)
        for r in range(6):  # Hl = -Jinv' Y Jinv, symmetrised
            for c in range(6):
                acc = 0.0
                for t in range(6):
                    acc += Y[r, t] * Jinv[t, c]
                YJ[r, c] = acc
        for r in range(6):
            for c in range(6):
                acc = 0.0
                for t in range(6):
                    acc += Jinv[t, r] * YJ[t, c]
                Hl[r, c] = -acc
        for r in range(6):
            for c in range(r):
                h = 0.5 * (Hl[r, c] + Hl[c, r])
                Hl[r, c] = h
                Hl[c, r] = h
        for r in range(6):
            for c in range(m):
                acc = 0.0
                for t in range(6):
                    acc += Hl[r, t] * J[t, c]
                HJ[r, c] = acc
        for a in range(m):
            for b in range(m):
                acc = 0.0
                for t in range(6):
                    acc += J[t, a] * HJ[t, b]
                H[i, offset + a, offset + b] += acc


@njit(cache=True, error_model="numpy")
def _inverse(A, out):
    """out = A^-1 (Gauss-Jordan with partial pivoting; A is not modified)."""
    n = A.shape[0]
    M = A.copy()
    for r in range(n):
        for c in range(n):
            out[r, c] = 1.0 if r == c else 0.0
    for k in range(n):
        p = k
        for r in range(k + 1, n):
            if abs(M[r, k]) > abs(M[p, k]):
                p = r
        if p != k:
            for c in range(n):
                M[k, c], M[p, c] = M[p, c], M[k, c]
                out[k, c], out[p, c] = out[p, c], out[k, c]
        d = M[k, k]
        for c in range(n):
            M[k, c] /= d
            out[k, c] /= d
        for r in range(n):
            if r != k:
                f = M[r, k]
                if f != 0.0:
                    for c in range(n):
                        M[r, c] -= f * M[k, c]
                        out[r, c] -= f * out[k, c]


def exp_jacobian_contraction(eta: np.ndarray, u: np.ndarray, Y: np.ndarray) -> None:
    """Y (6, 6): Y[c, j] = u · dJr(eta)[:, c]/d eta_j, Jr the right Jacobian of SE(3)'s
    exp6 (Pinocchio's Jexp6) at the twist eta (6), from its series
    Jr = Σ_k c_k A^k (A = ad eta, c_k = (-1)^k / (k + 1)!), whose derivative along
    B = ad e_j is Σ_k c_k Σ_{m<k} A^m B A^(k-1-m): so u'(dJr/d eta_j) = Σ_m r_m' B Q_m with
    r_m = (A')^m u and Q_m = Σ_p c_(m+1+p) A^p = c_(m+1) I + A Q_(m+1), summed until the
    terms vanish (Jexp6's closed form loses digits at small eta, which differences of it
    would amplify)."""
    A, Q = exp_jacobian_series(eta)
    series_contraction(A, Q, u, Y)


@njit(cache=True, error_model="numpy")
def exp_jacobian_series(eta):
    """(A, Q): A = ad eta and the Horner terms Q (K, 6, 6) of Jr's series, Q_m =
    c_(m+1) I + A Q_(m+1), as many as keep c_k |A|^k k above 1e-17 (|A| its largest
    row sum; see :func:`exp_jacobian_contraction`)."""
    A = np.empty((6, 6))
    _ad(eta, A)
    norm = 0.0  # bounds the row sums of A^k by norm^k
    for r in range(6):
        row = 0.0
        for c in range(6):
            row += abs(A[r, c])
        norm = max(norm, row)
    K, c, term = 1, 1.0, 1.0  # terms k < K kept: c_k norm^k k below 1e-17 after
    while K < 200:
        c = -c / (K + 1)
        term = abs(c) * norm ** K * K
        if term < 1e-17:
            break
        K += 1
    coef = np.empty(K + 1)
    coef[0] = 1.0
    for k in range(1, K + 1):
        coef[k] = -coef[k - 1] / (k + 1)
    Q = np.zeros((K, 6, 6))
    for r in range(6):
        Q[K - 1, r, r] = coef[K]
    for m in range(K - 2, -1, -1):
        for r in range(6):
            for s in range(6):
                acc = 0.0
                for t in range(6):
                    acc += A[r, t] * Q[m + 1, t, s]
                Q[m, r, s] = acc
            Q[m, r, r] += coef[m + 1]
    return A, Q


@njit(cache=True, error_model="numpy")
def series_contraction(A, Q, u, Y):
    """Y[c, j] = u · dJr/d eta_j [:, c] from :func:`exp_jacobian_series`'s (A, Q)."""
    K = Q.shape[0]
    rm = u.copy()
    nxt = np.empty(6)
    rB = np.empty(6)
    Y[:] = 0.0
    for m in range(K):
        for j in range(6):
            row_times_ad_unit(rm, j, rB)  # r_m' ad(e_j)
            for s in range(6):
                acc = 0.0
                for t in range(6):
                    acc += rB[t] * Q[m, t, s]
                Y[s, j] += acc
        for s in range(6):  # r_(m+1) = A' r_m
            acc = 0.0
            for t in range(6):
                acc += A[t, s] * rm[t]
            nxt[s] = acc
        rm[:] = nxt


@njit(cache=True, error_model="numpy")
def row_times_ad_unit(r, j, out):
    """out = r' ad(e_j): ad(e_j) = [[0, [e_j]x], [0, 0]] for j < 3 (linear), else
    [[[e]x, 0], [0, [e]x]] with e = e_(j-3) (angular)."""
    out[:] = 0.0
    k = j % 3
    a, b = (k + 1) % 3, (k + 2) % 3  # [e_k]x: (a, b) entry -1, (b, a) entry +1
    if j < 3:  # rows 0..2 of [e_k]x placed in columns 3..5
        out[3 + b] += -r[a]
        out[3 + a] += r[b]
    else:
        for base in (0, 3):
            out[base + b] += -r[base + a]
            out[base + a] += r[base + b]


@njit(cache=True, error_model="numpy")
def _ad(x, out):
    """out (6, 6) = ad(x) of a twist x = [v; w]: [[w×, v×], [0, w×]]."""
    v0, v1, v2, w0, w1, w2 = x[0], x[1], x[2], x[3], x[4], x[5]
    out[:] = 0.0
    for b in (0, 3):
        out[b, b + 1], out[b, b + 2] = -w2, w1
        out[b + 1, b], out[b + 1, b + 2] = w2, -w0
        out[b + 2, b], out[b + 2, b + 1] = -w1, w0
    out[0, 4], out[0, 5] = -v2, v1
    out[1, 3], out[1, 5] = v2, -v0
    out[2, 3], out[2, 4] = -v1, v0


def column_ancestors(model: pin.Model) -> np.ndarray:
    """(nv, nv) booleans: [j, i] when velocity column j's joint is a strict ancestor of
    column i's (moving q_j then moves the axis of column i)."""
    joint = np.zeros(model.nv, dtype=int)
    for j in range(1, model.njoints):
        joint[model.idx_vs[j]:model.idx_vs[j] + model.nvs[j]] = j
    support = [set(model.supports[j]) for j in range(model.njoints)]
    return np.array([[joint[j] != joint[i] and joint[j] in support[joint[i]]
                      for i in range(model.nv)] for j in range(model.nv)])


@njit(cache=True, error_model="numpy")
def translation_hessian(J, p, ancestors, w, H):
    """Add Σ_k w[i, k] ∂²p_k/∂q² to the q block of H[i] for each node i: p (n, 3) a
    frame's position and J (n, 6, nv) its LOCAL_WORLD_ALIGNED Jacobian on joints of one
    degree of freedom. With the world twists (at the origin) of the columns,
    S_c = [J_lin,c + p × J_ang,c; J_ang,c], column i moves with an ancestor's q_j as
    dS_i/dq_j = S_j × S_i (the motion cross product) and not otherwise, so
    ∂²p/∂q_i∂q_j = (dS_i/dq_j)_lin + (dS_i/dq_j)_ang × p + J_ang,i × J_lin,j."""
    n, nv = J.shape[0], J.shape[2]
    S = np.empty((6, nv))
    for node in range(n):
        px, py, pz = p[node, 0], p[node, 1], p[node, 2]
        wx, wy, wz = w[node, 0], w[node, 1], w[node, 2]
        for c in range(nv):
            ax, ay, az = J[node, 3, c], J[node, 4, c], J[node, 5, c]
            S[0, c] = J[node, 0, c] + py * az - pz * ay
            S[1, c] = J[node, 1, c] + pz * ax - px * az
            S[2, c] = J[node, 2, c] + px * ay - py * ax
            S[3, c], S[4, c], S[5, c] = ax, ay, az
        for i in range(nv):
            ax, ay, az = S[3, i], S[4, i], S[5, i]
            for j in range(nv):
                # J_ang,i × J_lin,j
                lx, ly, lz = J[node, 0, j], J[node, 1, j], J[node, 2, j]
                hx = ay * lz - az * ly
                hy = az * lx - ax * lz
                hz = ax * ly - ay * lx
                if ancestors[j, i]:
                    bx, by, bz = S[3, j], S[4, j], S[5, j]  # S_j × S_i: angular, linear
                    cx = by * az - bz * ay
                    cy = bz * ax - bx * az
                    cz = bx * ay - by * ax
                    vx, vy, vz = S[0, i], S[1, i], S[2, i]
                    ux, uy, uz = S[0, j], S[1, j], S[2, j]
                    hx += by * vz - bz * vy + uy * az - uz * ay + cy * pz - cz * py
                    hy += bz * vx - bx * vz + uz * ax - ux * az + cz * px - cx * pz
                    hz += bx * vy - by * vx + ux * ay - uy * ax + cx * py - cy * px
                H[node, i, j] += 0.5 * (wx * hx + wy * hy + wz * hz)
                H[node, j, i] += 0.5 * (wx * hx + wy * hy + wz * hz)
