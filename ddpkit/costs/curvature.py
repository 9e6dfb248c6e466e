"""The curvature of residuals on a multibody state, for exact Hessians (exact DDP, a cost
sum with ``exact_hessian``): closed forms and directional differences of analytic
Jacobians, never differences of whole residuals.

- A frame's position on joints of one degree of freedom: :func:`translation_hessian`.
- The SE(3) log of a free-flyer's placement error (a state residual's base block, the
  placement of a frame on the base): :func:`log6_hessian`.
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
#: Step of the directional differences of Jlog6 (central: O(h^2)).
H_LOG = 1e-5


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
    """The Hessian (6, 6) at 0 of d -> w·log6(E exp6(d)): the symmetrised directional
    differences of its Jacobian Jlog6(E exp6(d)) Jexp6(d) (Jexp6's derivative at 0,
    -½ ad, is antisymmetric and cancels)."""
    H = np.empty((6, 6))
    step = np.zeros(6)
    for j in range(6):
        step[j] = H_LOG
        up = pin.Jlog6(E * pin.exp6(step))
        down = pin.Jlog6(E * pin.exp6(-step))
        H[j] = w @ (up - down) / (2 * H_LOG)
        step[j] = 0.0
    return 0.5 * (H + H.T)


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
