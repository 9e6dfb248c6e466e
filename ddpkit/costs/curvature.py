"""The curvature of residuals on a multibody state, for exact Hessians (exact DDP, a cost
sum with ``exact_hessian``): closed forms and directional differences of analytic
Jacobians, never differences of whole residuals.

- A frame's position on joints of one degree of freedom: :func:`translation_hessian`.
- The SE(3) log of a free-flyer's placement error (a state residual's base block, the
  placement of a frame on the base): :func:`log6_hessian`, from the derivatives of the
  right Jacobian of exp6 (:func:`exp_jacobian_derivatives`, also the Euler step's).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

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
    """The Hessian (6, 6) at 0 of d -> w·log6(E exp6(d)).

    With l(d) = log6(E exp6(d)), l0 = l(0) and Jr the right Jacobian of exp6 (its inverse
    at l0 is Jlog6(E)): dl/dd = Jr(l)^-1 Jr(d), and differentiating once more at 0,
    d²l/dd_i dd_j = -Jr^-1 (Σ_m dJr/dl_m Jr^-1[m, j]) Jr^-1 e_i plus Jr^-1 dJr(0)/dd_j e_i,
    antisymmetric in (i, j) (dJr(0) = -½ ad), which the symmetric Hessian drops. dJr
    at l0 comes from Jr's series (:func:`exp_jacobian_derivatives`)."""
    l0 = pin.log6(E).vector
    Jinv = pin.Jlog6(E)
    dJr = np.empty((1, 6, 6, 6))
    exp_jacobian_derivatives(l0[None], dJr)
    K = np.einsum("r,rcm->cm", Jinv.T @ w, dJr[0])
    H = -Jinv.T @ K @ Jinv
    return 0.5 * (H + H.T)


@njit(cache=True, error_model="numpy")
def exp_jacobian_derivatives(etas, out):
    """``out[i]`` (6, 6, 6): [:, c, j] = d Jr(eta)[:, c] / d eta_j at etas[i] (6), Jr the
    right Jacobian of SE(3)'s exp6 (Pinocchio's Jexp6), by its series
    Jr = Σ_k (-ad eta)^k / (k + 1)! and d(ad^(k+1)) = ad(e_j) ad^k + ad d(ad^k), summed
    until the terms vanish (Jexp6's closed form loses digits at small eta, which its
    differences would amplify)."""
    n = etas.shape[0]
    ad, adj = np.zeros((6, 6)), np.zeros((6, 6))
    P, D, Pn, Dn = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    e = np.zeros(6)
    for i in range(n):
        _ad(etas[i], ad)
        norm = 1.0  # bounds |ad^k| (row sums) by norm^k
        for r in range(6):
            row = 0.0
            for c in range(6):
                row += abs(ad[r, c])
            norm = max(norm, row)
        for j in range(6):
            e[:] = 0.0
            e[j] = 1.0
            _ad(e, adj)
            P[:] = 0.0  # ad^k
            for r in range(6):
                P[r, r] = 1.0
            D[:] = 0.0  # d(ad^k)/d eta_j
            out[i, :, :, j] = 0.0
            c = 1.0  # (-1)^k / (k + 1)!
            for k in range(200):
                if k > 0:
                    for r in range(6):
                        for s in range(6):
                            out[i, r, s, j] += c * D[r, s]
                    if (k + 1) * norm ** k * abs(c) < 1e-18:
                        break
                _matmul6(adj, P, Pn)
                _matmul6(ad, D, Dn)
                for r in range(6):
                    for s in range(6):
                        D[r, s] = Pn[r, s] + Dn[r, s]
                _matmul6(ad, P, Pn)
                P[:] = Pn
                c = -c / (k + 2)


@njit(cache=True, error_model="numpy")
def _matmul6(A, B, out):
    """out = A B for 6 x 6 matrices, skipping A's zeros (ad matrices are sparse)."""
    for r in range(6):
        for s in range(6):
            out[r, s] = 0.0
        for m in range(6):
            a = A[r, m]
            if a != 0.0:
                for s in range(6):
                    out[r, s] += a * B[m, s]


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
