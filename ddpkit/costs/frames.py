"""Kinematic residuals of a multibody state: frame placement, translation, rotation,
velocity, and the centre of mass.

Each reads the kinematics that the node computed in its ``pin.Data`` (see
:data:`ddpkit.costs.residual.KINEMATICS`) in its ``read_kinematics`` and
``read_derivatives`` hooks only, and uses Pinocchio's per-frame queries and Lie group
derivatives (log6, Jlog6, log3, Jlog3) for the Jacobians. The batch methods work on what
the hooks kept, so a batch may compute its nodes' kinematics in one shared ``pin.Data``
(:attr:`ddpkit.costs.residual.Residual.shares_data`). Residuals depend on x only, so Ru = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_vector
from ddpkit.costs.residual import (Residual, ResidualData, check_state, default_nu,
                                   reads_through_hooks)
from ddpkit.state import StateMultibody


def resolve_frame(model: pin.Model, frame: str | int) -> int:
    """The id of ``frame`` (a name or an id) in ``model``, or raise ValueError."""
    if isinstance(frame, str):
        if not model.existFrame(frame):
            raise ValueError(f"frame: no frame named {frame!r} in model {model.name!r}")
        return model.getFrameId(frame)
    if isinstance(frame, (int, np.integer)) and not isinstance(frame, bool):
        if not 0 <= frame < model.nframes:
            raise ValueError(f"frame: id {frame} is not in [0, {model.nframes}) "
                             f"for model {model.name!r}")
        return int(frame)
    raise ValueError(f"frame: expected a frame name or id, got {frame!r}")


def as_rotation(value, name: str) -> np.ndarray:
    """Return ``value`` as a 3x3 rotation matrix (a copy), or raise ValueError."""
    try:
        R = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a 3x3 rotation matrix, got {value!r}") from None
    if R.shape != (3, 3):
        raise ValueError(f"{name}: expected a 3x3 rotation matrix, got shape {R.shape}")
    if not (np.isfinite(R).all() and np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            and np.linalg.det(R) > 0):
        raise ValueError(f"{name}: not a rotation matrix (R^T R != I or det R != 1)")
    return R


class _MultibodyResidual(Residual):
    """A residual that reads a multibody state's ``pin.Data``; Rx, Ru zero where not written."""

    def __init__(self, state: StateMultibody, nr: int, nu: int | None) -> None:
        check_state(state, StateMultibody)
        super().__init__(state, nr, default_nu(state, nu))
        self.pin_model = state.pin_model

    def create_data(self, pin_data: pin.Data | None = None) -> ResidualData:
        if not isinstance(pin_data, pin.Data):
            raise ValueError(f"pin_data: {type(self).__name__} reads the node's pinocchio.Data, "
                             f"got {type(pin_data).__name__}")
        return ResidualData(self, pin_data)


class _FrameResidual(_MultibodyResidual):
    """A residual of one frame, given by name or id."""

    def __init__(self, state: StateMultibody, frame, nr: int, nu: int | None) -> None:
        super().__init__(state, nr, nu)
        self.frame_id = resolve_frame(self.pin_model, frame)
        self.frame_name = self.pin_model.frames[self.frame_id].name

    def __repr__(self) -> str:
        return f"{type(self).__name__}(frame={self.frame_name!r}, nu={self.nu})"

    def placement(self, pin_data: pin.Data) -> pin.SE3:
        """The frame's oMf in ``pin_data``: ``pin.updateFramePlacement`` recomputes the one
        entry from oMi (the same product as updateFramePlacements) and returns it, three
        times faster than reading ``pin_data.oMf[frame_id]`` from Python."""
        return pin.updateFramePlacement(self.pin_model, pin_data, self.frame_id)


@reads_through_hooks
class ResidualFramePlacement(_FrameResidual):
    """r = log6(M_ref⁻¹ oMf) (6); Rx = [Jlog6(M_ref⁻¹ oMf) J_local, 0] (Crocoddyl's convention)."""

    needs = frozenset({"frames", "jacobians"})

    def __init__(self, state: StateMultibody, frame, M_ref: pin.SE3,
                 nu: int | None = None) -> None:
        super().__init__(state, frame, 6, nu)
        self.M_ref = M_ref

    @property
    def M_ref(self) -> pin.SE3:
        """The reference placement of the frame in the world."""
        return self._M_ref

    @M_ref.setter
    def M_ref(self, value: pin.SE3) -> None:
        if not isinstance(value, pin.SE3):
            raise ValueError(f"M_ref: expected a pinocchio.SE3, got {type(value).__name__}")
        self._M_ref = pin.SE3(value)

    def create_data(self, pin_data: pin.Data | None = None) -> ResidualData:
        rdata = super().create_data(pin_data)
        rdata.rMf = pin.SE3.Identity()  # error placement, kept from calc for Jlog6
        return rdata

    def read_kinematics(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """rdata.rMf = M_ref⁻¹ oMf, the error placement."""
        rdata.rMf = self._M_ref.actInv(self.placement(pin_data))

    def read_derivatives(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """rdata.J, the frame's LOCAL Jacobian."""
        rdata.J = pin.getFrameJacobian(self.pin_model, pin_data, self.frame_id, pin.LOCAL)

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_kinematics(rdata, rdata.pinocchio)
        rdata.r[:] = pin.log6(rdata.rMf).vector

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_derivatives(rdata, rdata.pinocchio)
        rdata.Rx[:, :self.state.nv] = pin.Jlog6(rdata.rMf) @ rdata.J

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        """calc on every node, whose read_kinematics has run."""
        if type(self).calc is not ResidualFramePlacement.calc:
            return super().calc_batch(rdatas, xs, us, r)
        log6 = pin.log6
        r[:] = np.array([log6(rdata.rMf).vector for rdata in rdatas])

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        """calc_diff on every node, whose read_derivatives has run."""
        if type(self).calc_diff is not ResidualFramePlacement.calc_diff:
            return super().calc_diff_batch(rdatas, xs, us, Rx, Ru)
        jlog6 = pin.Jlog6
        J = np.array([rdata.J for rdata in rdatas])
        Jlog = np.array([jlog6(rdata.rMf) for rdata in rdatas])
        np.matmul(Jlog, J, out=Rx[:, :, :self.state.nv])


@reads_through_hooks
class ResidualFrameTranslation(_FrameResidual):
    """r = p_f - p_ref (3, world frame); Rx = [linear rows of the LOCAL_WORLD_ALIGNED J, 0]."""

    needs = frozenset({"frames", "jacobians"})

    def __init__(self, state: StateMultibody, frame, p_ref, nu: int | None = None) -> None:
        super().__init__(state, frame, 3, nu)
        self.p_ref = p_ref

    @property
    def p_ref(self) -> np.ndarray:
        """The reference position of the frame in the world."""
        return self._p_ref

    @p_ref.setter
    def p_ref(self, value) -> None:
        self._p_ref = as_vector(value, 3, "p_ref")

    def read_kinematics(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """rdata.p, the frame's position in the world."""
        rdata.p = self.placement(pin_data).translation

    def read_derivatives(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """rdata.J, the frame's LOCAL_WORLD_ALIGNED Jacobian."""
        rdata.J = pin.getFrameJacobian(self.pin_model, pin_data, self.frame_id,
                                       pin.LOCAL_WORLD_ALIGNED)

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_kinematics(rdata, rdata.pinocchio)
        np.subtract(rdata.p, self._p_ref, out=rdata.r)

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_derivatives(rdata, rdata.pinocchio)
        rdata.Rx[:, :self.state.nv] = rdata.J[:3]

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        """calc on every node, whose read_kinematics has run."""
        if type(self).calc is not ResidualFrameTranslation.calc:
            return super().calc_batch(rdatas, xs, us, r)
        np.subtract(np.array([rdata.p for rdata in rdatas]), self._p_ref, out=r)

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        """calc_diff on every node, whose read_derivatives has run."""
        if type(self).calc_diff is not ResidualFrameTranslation.calc_diff:
            return super().calc_diff_batch(rdatas, xs, us, Rx, Ru)
        Rx[:, :, :self.state.nv] = np.array([rdata.J[:3] for rdata in rdatas])


@reads_through_hooks
class ResidualFrameRotation(_FrameResidual):
    """r = log3(R_refᵀ R_f) (3); Rx = [Jlog3(R_refᵀ R_f) (angular rows of J_local), 0]."""

    needs = frozenset({"frames", "jacobians"})

    def __init__(self, state: StateMultibody, frame, R_ref, nu: int | None = None) -> None:
        super().__init__(state, frame, 3, nu)
        self.R_ref = R_ref

    @property
    def R_ref(self) -> np.ndarray:
        """The reference orientation of the frame in the world (3x3)."""
        return self._R_ref

    @R_ref.setter
    def R_ref(self, value) -> None:
        self._R_ref = as_rotation(value, "R_ref")

    def create_data(self, pin_data: pin.Data | None = None) -> ResidualData:
        rdata = super().create_data(pin_data)
        rdata.rRf = np.eye(3)  # error rotation, kept from calc for Jlog3
        return rdata

    def read_kinematics(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """rdata.rRf = R_refᵀ R_f, the error rotation."""
        np.matmul(self._R_ref.T, self.placement(pin_data).rotation, out=rdata.rRf)

    def read_derivatives(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """rdata.J, the frame's LOCAL Jacobian."""
        rdata.J = pin.getFrameJacobian(self.pin_model, pin_data, self.frame_id, pin.LOCAL)

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_kinematics(rdata, rdata.pinocchio)
        rdata.r[:] = pin.log3(rdata.rRf)

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_derivatives(rdata, rdata.pinocchio)
        rdata.Rx[:, :self.state.nv] = pin.Jlog3(rdata.rRf) @ rdata.J[3:]

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        """calc on every node, whose read_kinematics has run."""
        if type(self).calc is not ResidualFrameRotation.calc:
            return super().calc_batch(rdatas, xs, us, r)
        log3 = pin.log3
        r[:] = np.array([log3(rdata.rRf) for rdata in rdatas])

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        """calc_diff on every node, whose read_derivatives has run."""
        if type(self).calc_diff is not ResidualFrameRotation.calc_diff:
            return super().calc_diff_batch(rdatas, xs, us, Rx, Ru)
        jlog3 = pin.Jlog3
        J = np.array([rdata.J for rdata in rdatas])
        Jlog = np.array([jlog3(rdata.rRf) for rdata in rdatas])
        np.matmul(Jlog, J[:, 3:], out=Rx[:, :, :self.state.nv])


@reads_through_hooks
class ResidualFrameVelocity(_FrameResidual):
    """r = v_f - v_ref (6: linear, angular) in ``reference``; Rx = [∂v_f/∂q, ∂v_f/∂v].

    ``reference`` is ``pin.LOCAL`` (the frame's own axes) or ``pin.LOCAL_WORLD_ALIGNED``
    (at the frame's origin, world axes).
    """

    needs = frozenset({"frames", "velocity_derivatives"})
    REFERENCES = (pin.LOCAL, pin.LOCAL_WORLD_ALIGNED)

    def __init__(self, state: StateMultibody, frame, motion_ref,
                 reference: pin.ReferenceFrame = pin.LOCAL, nu: int | None = None) -> None:
        super().__init__(state, frame, 6, nu)
        if reference not in self.REFERENCES:
            raise ValueError(f"reference: expected pin.LOCAL or pin.LOCAL_WORLD_ALIGNED, "
                             f"got {reference!r}")
        self.reference = reference
        self.motion_ref = motion_ref

    @property
    def motion_ref(self) -> np.ndarray:
        """The reference velocity as a 6-vector [linear; angular] (pin.Motion's order)."""
        return self._motion_ref

    @motion_ref.setter
    def motion_ref(self, value) -> None:
        if isinstance(value, pin.Motion):
            value = value.vector
        self._motion_ref = as_vector(value, 6, "motion_ref")

    def read_kinematics(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """rdata.v, the frame's velocity in ``reference``; for LOCAL_WORLD_ALIGNED also
        the frame's rotation rdata.R and its LOCAL velocity rdata.v_local, which Rx needs."""
        model, fid = self.pin_model, self.frame_id
        if self.reference != pin.LOCAL:
            # kept for read_derivatives: the rotation (that getFrameVelocity reads in oMf)
            # and the local velocity (the derivatives' pass may not leave data.v).
            rdata.R = self.placement(pin_data).rotation
            rdata.v_local = pin.getFrameVelocity(model, pin_data, fid, pin.LOCAL)
        rdata.v = pin.getFrameVelocity(model, pin_data, fid, self.reference).vector

    def read_derivatives(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """Rx itself, from the velocity derivatives in the node's data."""
        dv_dq, dv_dv = pin.getFrameVelocityDerivatives(self.pin_model, pin_data,
                                                        self.frame_id, pin.LOCAL)
        nv = self.state.nv
        if self.reference == pin.LOCAL:
            rdata.Rx[:, :nv] = dv_dq
            rdata.Rx[:, nv:] = dv_dv
            return
        # Pinocchio 4.0.0's LOCAL_WORLD_ALIGNED dv/dq differs from finite differences in its
        # linear rows (by -[w]x J_lin; Crocoddyl 3.2.1 inherits this), so differentiate
        # v_lwa = diag(R, R) v_local instead, with dR a = -R [a]x J_ang dq.
        R, v = rdata.R, rdata.v_local
        J_ang = dv_dv[3:]
        rdata.Rx[:3, :nv] = R @ (dv_dq[:3] - pin.skew(v.linear) @ J_ang)
        rdata.Rx[3:, :nv] = R @ (dv_dq[3:] - pin.skew(v.angular) @ J_ang)
        rdata.Rx[:3, nv:] = R @ dv_dv[:3]
        rdata.Rx[3:, nv:] = R @ J_ang

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_kinematics(rdata, rdata.pinocchio)
        np.subtract(rdata.v, self._motion_ref, out=rdata.r)

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_derivatives(rdata, rdata.pinocchio)

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        """calc on every node, whose read_kinematics has run."""
        if type(self).calc is not ResidualFrameVelocity.calc:
            return super().calc_batch(rdatas, xs, us, r)
        np.subtract(np.array([rdata.v for rdata in rdatas]), self._motion_ref, out=r)

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        """Nothing more: read_derivatives wrote each node's Rx (a view of Rx[i])."""
        if type(self).calc_diff is not ResidualFrameVelocity.calc_diff:
            super().calc_diff_batch(rdatas, xs, us, Rx, Ru)


@reads_through_hooks
class ResidualCoMPosition(_MultibodyResidual):
    """r = c(q) - c_ref (3, world frame); Rx = [Jcom, 0]."""

    needs = frozenset({"com"})

    def __init__(self, state: StateMultibody, c_ref, nu: int | None = None) -> None:
        super().__init__(state, 3, nu)
        self.c_ref = c_ref

    @property
    def c_ref(self) -> np.ndarray:
        """The reference position of the centre of mass in the world."""
        return self._c_ref

    @c_ref.setter
    def c_ref(self, value) -> None:
        self._c_ref = as_vector(value, 3, "c_ref")

    def read_kinematics(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """r = c - c_ref itself (rdata.r is a view of the batch stack)."""
        np.subtract(pin_data.com[0], self._c_ref, out=rdata.r)

    def read_derivatives(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """Rx = [Jcom, 0] itself."""
        rdata.Rx[:, :self.state.nv] = pin_data.Jcom

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_kinematics(rdata, rdata.pinocchio)

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.read_derivatives(rdata, rdata.pinocchio)

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        """Nothing more: read_kinematics wrote each node's r (a view of r[i])."""
        if type(self).calc is not ResidualCoMPosition.calc:
            super().calc_batch(rdatas, xs, us, r)

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        """Nothing more: read_derivatives wrote each node's Rx (a view of Rx[i])."""
        if type(self).calc_diff is not ResidualCoMPosition.calc_diff:
            super().calc_diff_batch(rdatas, xs, us, Rx, Ru)
