"""Kinematic residuals of a multibody state: frame placement, translation, rotation,
velocity, and the centre of mass.

Each is written in the batch form with its node-loop readers (see
:mod:`ddpkit.costs.residual`): ``read_calc`` and ``read_calc_diff`` query node i's
workspace right after its Pinocchio calls (Pinocchio's per-frame queries; a frame's
placement through ``pin.updateFramePlacement``, so the node need not update every frame)
and keep the result in node i's row; the batch forms then apply Pinocchio's Lie group maps
(log6, Jlog6, log3, Jlog3) to what was kept. Residuals depend on x only, so Ru = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_frame, as_instance, as_rotation, as_vector
from ddpkit.costs.residual import Residual, default_nu
from ddpkit.stack import Row, Stack
from ddpkit.state import StateMultibody


class _MultibodyResidual(Residual):
    """A residual that reads a multibody state's ``pin.Data``; Rx, Ru zero where not written."""

    def __init__(self, state: StateMultibody, nr: int, nu: int | None) -> None:
        as_instance(state, StateMultibody, "state", "a ddpkit StateMultibody")
        super().__init__(state, nr, default_nu(state, nu))
        self.pin_model = state.pin_model

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        if not isinstance(pin_data, pin.Data):
            raise ValueError(f"pin_data: {type(self).__name__} reads the node's pinocchio.Data, "
                             f"got {type(pin_data).__name__}")
        return super().create_stack(n, pin_data, **views)


class _FrameResidual(_MultibodyResidual):
    """A residual of one frame, given by name or id."""

    def __init__(self, state: StateMultibody, frame, nr: int, nu: int | None) -> None:
        super().__init__(state, nr, nu)
        self.frame_id = as_frame(self.pin_model, frame)
        self.frame_name = self.pin_model.frames[self.frame_id].name

    def __repr__(self) -> str:
        return f"{type(self).__name__}(frame={self.frame_name!r}, nu={self.nu})"

    def placement(self, pin_data: pin.Data) -> pin.SE3:
        """The frame's oMf in ``pin_data``: ``pin.updateFramePlacement`` recomputes the one
        entry from oMi (the same product as updateFramePlacements) and returns it, three
        times faster than reading ``pin_data.oMf[frame_id]`` from Python."""
        return pin.updateFramePlacement(self.pin_model, pin_data, self.frame_id)

    def jacobian(self, pin_data: pin.Data, reference: pin.ReferenceFrame) -> np.ndarray:
        """The frame's Jacobian (6, nv) in ``reference``, from data.J."""
        return pin.getFrameJacobian(self.pin_model, pin_data, self.frame_id, reference)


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

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.rMf = M_ref⁻¹ oMf, the error placement (also for Jlog6 in calc_diff)."""
        rdata.rMf = self._M_ref.actInv(self.placement(pin_data))

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.J, the frame's LOCAL Jacobian."""
        rdata.J = self.jacobian(pin_data, pin.LOCAL)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        log6 = pin.log6
        stack.r[:] = np.array([log6(rdata.rMf).vector for rdata in stack.nodes])

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        jlog6, nodes = pin.Jlog6, stack.nodes
        J = np.array([rdata.J for rdata in nodes])
        Jlog = np.array([jlog6(rdata.rMf) for rdata in nodes])
        np.matmul(Jlog, J, out=stack.Rx[:, :, :self.state.nv])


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

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.p, the frame's position in the world."""
        rdata.p = self.placement(pin_data).translation

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.J, the frame's LOCAL_WORLD_ALIGNED Jacobian."""
        rdata.J = self.jacobian(pin_data, pin.LOCAL_WORLD_ALIGNED)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        np.subtract(np.array([rdata.p for rdata in stack.nodes]), self._p_ref, out=stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        stack.Rx[:, :, :self.state.nv] = np.array([rdata.J[:3] for rdata in stack.nodes])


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

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.rRf = R_refᵀ R_f, the error rotation (also for Jlog3 in calc_diff)."""
        rdata.rRf = self._R_ref.T @ self.placement(pin_data).rotation

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.J, the frame's LOCAL Jacobian."""
        rdata.J = self.jacobian(pin_data, pin.LOCAL)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        log3 = pin.log3
        stack.r[:] = np.array([log3(rdata.rRf) for rdata in stack.nodes])

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        jlog3, nodes = pin.Jlog3, stack.nodes
        J = np.array([rdata.J for rdata in nodes])
        Jlog = np.array([jlog3(rdata.rRf) for rdata in nodes])
        np.matmul(Jlog, J[:, 3:], out=stack.Rx[:, :, :self.state.nv])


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

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.v, the frame's velocity in ``reference``; for LOCAL_WORLD_ALIGNED also
        the frame's rotation rdata.R and its LOCAL velocity rdata.v_local, which Rx needs."""
        model, fid = self.pin_model, self.frame_id
        if self.reference != pin.LOCAL:
            # Kept for read_calc_diff: the rotation (that getFrameVelocity reads in oMf) and
            # the local velocity (computeABADerivatives does not refresh data.v).
            rdata.R = self.placement(pin_data).rotation
            rdata.v_local = pin.getFrameVelocity(model, pin_data, fid, pin.LOCAL)
        rdata.v = pin.getFrameVelocity(model, pin_data, fid, self.reference).vector

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """Rx itself (a view of the stack's row), from the velocity derivatives."""
        dv_dq, dv_dv = pin.getFrameVelocityDerivatives(self.pin_model, pin_data,
                                                        self.frame_id, pin.LOCAL)
        nv, Rx = self.state.nv, rdata.Rx
        if self.reference == pin.LOCAL:
            Rx[:, :nv] = dv_dq
            Rx[:, nv:] = dv_dv
            return
        # Pinocchio 4.0.0's LOCAL_WORLD_ALIGNED dv/dq differs from finite differences in its
        # linear rows (by -[w]x J_lin; Crocoddyl 3.2.1 inherits this), so differentiate
        # v_lwa = diag(R, R) v_local instead, with dR a = -R [a]x J_ang dq.
        R, v = rdata.R, rdata.v_local
        J_ang = dv_dv[3:]
        Rx[:3, :nv] = R @ (dv_dq[:3] - pin.skew(v.linear) @ J_ang)
        Rx[3:, :nv] = R @ (dv_dq[3:] - pin.skew(v.angular) @ J_ang)
        Rx[:3, nv:] = R @ dv_dv[:3]
        Rx[3:, nv:] = R @ J_ang

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        np.subtract(np.array([rdata.v for rdata in stack.nodes]), self._motion_ref,
                    out=stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        """Nothing more: read_calc_diff wrote each node's Rx."""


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

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """r = c - c_ref itself (a view of the stack's row)."""
        np.subtract(pin_data.com[0], self._c_ref, out=rdata.r)

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """Rx = [Jcom, 0] itself."""
        rdata.Rx[:, :self.state.nv] = pin_data.Jcom

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        """Nothing more: read_calc wrote each node's r."""

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        """Nothing more: read_calc_diff wrote each node's Rx."""
