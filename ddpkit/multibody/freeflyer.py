"""A free rigid body (a model whose only joint is a free flyer), compiled over a stack.

With one body on a free-flyer joint, Pinocchio's dynamics reduce to a few 6x6 products:
the mass matrix is the body's spatial inertia I (constant in the body frame), and with
``oMb = jointPlacement M(q)`` the body's placement, ``a_g = oMb⁻¹ (-gravity)`` the
gravity as a body acceleration and ``h = I v``::

    b = I a_g + v ×* h                       (pin.nonLinearEffects)
    a = I⁻¹ (tau - b)
    da/dq = -ad(a_g),   da/dv = -I⁻¹ (X*(v) I + F(h))

(right perturbations q ⊕ dq as Pinocchio's; ``X*(v)`` the matrix of ``v ×*`` and
``F(h) f = -(f ×* h)`` its derivative at fixed h). :class:`FreeBody` holds the constants
(M and I⁻¹ from Pinocchio itself, so that they are its values) and its kernels run a
whole stack in one call; tests/test_freeflyer.py pins them to Pinocchio's crba,
nonLinearEffects and computeABADerivatives at random points. A frame of the body has the
placement ``oMb fMb⁻¹...`` of :meth:`BodyKinematics.frame_placements` and a constant
LOCAL Jacobian.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from ddpkit._jit import njit

from ddpkit._dense import cholesky


class FreeBody:
    """The constants of ``model`` when it is one rigid body on a free flyer (joint 1, its
    only joint), with no rotor inertia (``model.armature`` zero); see :meth:`of`."""

    def __init__(self, model: pin.Model) -> None:
        data, q = model.createData(), pin.neutral(model)
        self.model = model
        self.M = np.array(pin.crba(model, data, q, pin.Convention.WORLD))
        #: The Cholesky factor of M, as affine_acceleration makes it at every node.
        self.L = np.zeros((6, 6))
        cholesky(self.M, 6, self.L)
        self.Minv = np.array(pin.computeMinverse(model, data, q))
        self.Minv = np.triu(self.Minv) + np.triu(self.Minv, 1).T  # Pinocchio fills the upper
        inertia, placement = model.inertias[1], model.jointPlacements[1]
        self.params = np.concatenate([
            [inertia.mass], inertia.lever, np.asarray(inertia.inertia).ravel(),
            placement.rotation.ravel(), placement.translation, model.gravity.vector])
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self._jacobians, self._frames = {}, {}
        self._data = data

    @staticmethod
    def of(model: pin.Model) -> "FreeBody | None":
        """A FreeBody of ``model``, or None when the model is not one (another joint, a
        non-zero armature)."""
        if model.njoints != 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
            return None
        if np.any(np.asarray(model.armature) != 0.0):
            return None
        return FreeBody(model)

    def frame(self, frame_id: int) -> tuple:
        """(its placement in the body (4, 4), whether it is a frame of the universe) of the
        frame ``frame_id``, kept (Pinocchio's ``model.frames`` copies them all)."""
        entry = self._frames.get(frame_id)
        if entry is None:
            frame = self.model.frames[frame_id]
            entry = self._frames[frame_id] = (frame.placement.homogeneous,
                                              frame.parentJoint == 0)
        return entry

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """The frame's LOCAL Jacobian (6, 6), the same at every configuration."""
        J = self._jacobians.get(frame_id)
        if J is None:
            J = self._jacobians[frame_id] = np.array(pin.getFrameJacobian(
                self.model, self._data, frame_id, pin.LOCAL))
        return J


class BodyKinematics:
    """A stack's body placements, ``R`` (n, 3, 3) and ``p`` (n, 3) (what the compiled
    dynamics leave in place of Pinocchio's workspace), for the frames' residuals."""

    def __init__(self, body: FreeBody, R: np.ndarray, p: np.ndarray) -> None:
        self.body, self.R, self.p = body, R, p

    def frame_placements(self, frame_id: int, out: np.ndarray) -> None:
        """``out[i]`` (4, 4) = the frame's placement oMf at node i (Pinocchio's
        updateFramePlacement: oMb times the frame's placement in the body)."""
        _frame_placements(self.R, self.p, *self.body.frame(frame_id), out)

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """The frame's LOCAL Jacobian (6, 6)."""
        return self.body.frame_jacobian(frame_id)


@njit(cache=True, error_model="numpy")
def _frame_placements(R, p, bMf, fixed, out):
    """out[i] = (R[i], p[i]) bMf, or bMf itself for a frame of the universe (fixed)."""
    for i in range(out.shape[0]):
        for a in range(4):
            for b in range(4):
                out[i, a, b] = bMf[a, b]
        if fixed:
            continue
        for a in range(3):
            for b in range(3):
                out[i, a, b] = R[i, a, 0] * bMf[0, b] + R[i, a, 1] * bMf[1, b] \
                    + R[i, a, 2] * bMf[2, b]
            out[i, a, 3] = (R[i, a, 0] * bMf[0, 3] + R[i, a, 1] * bMf[1, 3]
                            + R[i, a, 2] * bMf[2, 3]) + p[i, a]


@njit(cache=True, error_model="numpy")
def _inertia_times(params, m, out):
    """out = I m for the motion m = [v, w] (Pinocchio's Inertia * Motion):
    f = mass (v - c × w), tau = Ic w + c × f."""
    mass, c0, c1, c2 = params[0], params[1], params[2], params[3]
    v0, v1, v2, w0, w1, w2 = m[0], m[1], m[2], m[3], m[4], m[5]
    f0 = mass * (v0 - (c1 * w2 - c2 * w1))
    f1 = mass * (v1 - (c2 * w0 - c0 * w2))
    f2 = mass * (v2 - (c0 * w1 - c1 * w0))
    out[0], out[1], out[2] = f0, f1, f2
    for r in range(3):
        out[3 + r] = params[4 + 3 * r] * w0 + params[5 + 3 * r] * w1 + params[6 + 3 * r] * w2
    out[3] += c1 * f2 - c2 * f1
    out[4] += c2 * f0 - c0 * f2
    out[5] += c0 * f1 - c1 * f0


@njit(cache=True, error_model="numpy")
def body_nle(params, q, v, b, R, p, a_g, h):
    """b = I a_g + v ×* (I v) at (q, v), the body's placement (R, p) = jointPlacement M(q)
    and a_g = oMb⁻¹ (-gravity), h = I v (Pinocchio's nonLinearEffects of one body)."""
    x, y, z, w = q[3], q[4], q[5], q[6]
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    Rq = ((1.0 - (tyy + tzz), txy - twz, txz + twy),
          (txy + twz, 1.0 - (txx + tzz), tyz - twx),
          (txz - twy, tyz + twx, 1.0 - (txx + tyy)))
    Rj, pj, g = params[13:22], params[22:25], params[25:31]
    for r in range(3):
        for c in range(3):
            R[r, c] = Rj[3 * r] * Rq[0][c] + Rj[3 * r + 1] * Rq[1][c] + Rj[3 * r + 2] * Rq[2][c]
        p[r] = (Rj[3 * r] * q[0] + Rj[3 * r + 1] * q[1] + Rj[3 * r + 2] * q[2]) + pj[r]
    # a_g = oMb.actInv(-g) = [Rᵀ (-g_v - p × -g_w), Rᵀ (-g_w)]
    gv0 = -g[0] - (p[1] * -g[5] - p[2] * -g[4])
    gv1 = -g[1] - (p[2] * -g[3] - p[0] * -g[5])
    gv2 = -g[2] - (p[0] * -g[4] - p[1] * -g[3])
    for r in range(3):
        a_g[r] = R[0, r] * gv0 + R[1, r] * gv1 + R[2, r] * gv2
        a_g[3 + r] = R[0, r] * -g[3] + R[1, r] * -g[4] + R[2, r] * -g[5]
    _inertia_times(params, v, h)
    _inertia_times(params, a_g, b)
    # b += v ×* h = [w × h_v, w × h_w + v_v × h_v]
    b[0] += v[4] * h[2] - v[5] * h[1]
    b[1] += v[5] * h[0] - v[3] * h[2]
    b[2] += v[3] * h[1] - v[4] * h[0]
    b[3] += (v[4] * h[5] - v[5] * h[4]) + (v[1] * h[2] - v[2] * h[1])
    b[4] += (v[5] * h[3] - v[3] * h[5]) + (v[2] * h[0] - v[0] * h[2])
    b[5] += (v[3] * h[4] - v[4] * h[3]) + (v[0] * h[1] - v[1] * h[0])


@njit(cache=True, error_model="numpy")
def body_derivatives(params, M, Minv, q, v, Fx, a_g, h, X, D):
    """Fx (6, 12) = [da/dq, da/dv] of a = I⁻¹ (tau - b(q, v)) at (q, v), with a_g and
    h = I v from :func:`body_nle` at the same point (see the module docstring); X and D
    are (6, 6) scratch."""
    # da/dq = -ad(a_g) = -[[ [w]x, [v]x ], [0, [w]x]] with a_g = [v, w]
    for r in range(6):
        for c in range(12):
            Fx[r, c] = 0.0
    _skew_into(Fx, 0, 0, a_g[3], a_g[4], a_g[5], -1.0)
    _skew_into(Fx, 0, 3, a_g[0], a_g[1], a_g[2], -1.0)
    _skew_into(Fx, 3, 3, a_g[3], a_g[4], a_g[5], -1.0)
    # db/dv = X*(v) I + F(h), X*(v) = [[ [w]x, 0 ], [ [v]x, [w]x ]],
    # F(h) = [[0, -[h_v]x], [-[h_v]x, -[h_w]x]]
    X[:] = 0.0
    _skew_into(X, 0, 0, v[3], v[4], v[5], 1.0)
    _skew_into(X, 3, 0, v[0], v[1], v[2], 1.0)
    _skew_into(X, 3, 3, v[3], v[4], v[5], 1.0)
    for r in range(6):
        for c in range(6):
            s = 0.0
            for k in range(6):
                s += X[r, k] * M[k, c]
            D[r, c] = s
    _skew_into(D, 0, 3, h[0], h[1], h[2], -1.0)
    _skew_into(D, 3, 0, h[0], h[1], h[2], -1.0)
    _skew_into(D, 3, 3, h[3], h[4], h[5], -1.0)
    for r in range(6):
        for c in range(6):
            s = 0.0
            for k in range(6):
                s += Minv[r, k] * D[k, c]
            Fx[r, 6 + c] = -s


@njit(cache=True, error_model="numpy")
def _skew_into(A, r0, c0, x, y, z, sign):
    """A[r0:r0+3, c0:c0+3] += sign [x, y, z]x."""
    A[r0, c0 + 1] -= sign * z
    A[r0, c0 + 2] += sign * y
    A[r0 + 1, c0] += sign * z
    A[r0 + 1, c0 + 2] -= sign * x
    A[r0 + 2, c0] -= sign * y
    A[r0 + 2, c0 + 1] += sign * x


@njit(cache=True, error_model="numpy")
def stack_nle(params, xs, b, R, p):
    """body_nle at every node of xs (n, 13): b (n, 6), the placements R (n, 3, 3), p (n, 3)."""
    a_g, h = np.empty(6), np.empty(6)
    for i in range(xs.shape[0]):
        body_nle(params, xs[i, :7], xs[i, 7:], b[i], R[i], p[i], a_g, h)


@njit(cache=True, error_model="numpy")
def stack_derivatives(params, M, Minv, xs, Fx, Minvs):
    """body_derivatives at every node: Fx (n, 6, 12) and Minvs[i] = I⁻¹."""
    a_g, h, b = np.empty(6), np.empty(6), np.empty(6)
    R, p, X, D = np.empty((3, 3)), np.empty(3), np.empty((6, 6)), np.empty((6, 6))
    for i in range(xs.shape[0]):
        body_nle(params, xs[i, :7], xs[i, 7:], b, R, p, a_g, h)
        body_derivatives(params, M, Minv, xs[i, :7], xs[i, 7:], Fx[i], a_g, h, X, D)
        for r in range(6):
            for c in range(6):
                Minvs[i, r, c] = Minv[r, c]
