"""Kinematic residuals of a multibody state: frame placement, translation, rotation,
velocity, and the centre of mass.

Each writes the batch form with its node-loop readers (see :mod:`ddpkit.costs.residual`):
the readers keep in node i's row what Pinocchio's per-frame queries give in its workspace,
and the batch forms apply the Lie group maps (log6, Jlog6, log3, Jlog3) to what was kept.
Residuals depend on x only, so Ru = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_frame, as_instance, as_rotation, as_vector, checked_property
from ddpkit.costs.curvature import add_log6_hessians, column_ancestors, translation_hessian
from ddpkit.costs.residual import Residual, default_nu, done_by_readers, reference_property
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
    """A residual of one frame, given by name or id; its calc_diff reader keeps the frame's
    Jacobian in ``_JACOBIAN`` (the reference frame) as rdata.J."""

    _JACOBIAN = pin.LOCAL

    def __init__(self, state: StateMultibody, frame, nr: int, nu: int | None) -> None:
        super().__init__(state, nr, nu)
        self.frame_id = as_frame(self.pin_model, frame)
        self.frame_name = self.pin_model.frames[self.frame_id].name

    def __repr__(self) -> str:
        return f"{type(self).__name__}(frame={self.frame_name!r}, nu={self.nu})"

    def placement(self, pin_data: pin.Data) -> pin.SE3:
        """The frame's oMf in ``pin_data``, recomputed from oMi by
        ``pin.updateFramePlacement`` (the node need not update every frame)."""
        return pin.updateFramePlacement(self.pin_model, pin_data, self.frame_id)

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.J, the frame's Jacobian (6, nv), from data.J."""
        rdata.J = pin.getFrameJacobian(self.pin_model, pin_data, self.frame_id, self._JACOBIAN)

    def _log_batch(self, stack: Stack, log) -> None:
        """r = log(E) of each node's error E = rdata.error."""
        stack.r[:] = np.array([log(rdata.error) for rdata in stack.nodes])

    def _jlog_batch(self, stack: Stack, jlog, rows: slice) -> None:
        """Rx = [Jlog(E) J[rows], 0] of each node's error E and Jacobian J."""
        nodes = stack.nodes
        J = np.array([rdata.J for rdata in nodes])
        Jlog = np.array([jlog(rdata.error) for rdata in nodes])
        np.matmul(Jlog, J[:, rows], out=stack.Rx[:, :, :self.state.nv])


class ResidualFramePlacement(_FrameResidual):
    """r = log6(M_ref⁻¹ oMf) (6); Rx = [Jlog6(M_ref⁻¹ oMf) J_local, 0] (Crocoddyl's convention)."""

    needs = frozenset({"frames", "jacobians"})
    reference_attribute = "M_ref"  # a node's row: its homogeneous matrix (4, 4)

    def __init__(self, state: StateMultibody, frame, M_ref: pin.SE3,
                 nu: int | None = None) -> None:
        super().__init__(state, frame, 6, nu)
        self.M_ref = M_ref

    M_ref = reference_property("M_ref", "The reference placement of the frame in the world.")

    def check_reference(self, value, name: str = "value") -> np.ndarray:
        return as_instance(value, pin.SE3, name, "a pinocchio.SE3").homogeneous

    def reference_of(self, row: np.ndarray) -> pin.SE3:
        return pin.SE3(row)

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.error = M_ref⁻¹ oMf, with the node's M_ref (as a pin.SE3 kept in the row
        while the row's reference stays the same: made anew it costs more than the rest)."""
        key = rdata.reference.tobytes()
        if rdata.__dict__.get("M_ref_key") != key:
            rdata.M_ref_key, rdata.M_ref_se3 = key, pin.SE3(rdata.reference)
        rdata.error = rdata.M_ref_se3.actInv(self.placement(pin_data))

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        self._log_batch(stack, lambda M: pin.log6(M).vector)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        self._jlog_batch(stack, pin.Jlog6, slice(None))

    @property
    def has_hessian(self) -> bool:
        """When the frame moves with a free-flyer alone (a base frame): then
        oMf(q ⊕ d) = oMf exp6(J d), J the LOCAL Jacobian, and r = log6(E exp6(J d))."""
        model = self.pin_model
        support = list(model.supports[model.frames[self.frame_id].parentJoint])
        return (len(support) == 2 and model.joints[support[1]].shortname()
                == "JointModelFreeFlyer")

    def calc_hessian_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                           w: np.ndarray, H: np.ndarray) -> None:
        """Jᵀ (w·∂²log6(E exp6(d))/∂d²) J at each node from r = log6(E) (see
        :attr:`has_hessian`), J the frame's LOCAL Jacobian, on a base frame the constant
        Ad(fMj) on the free-flyer's columns."""
        if not self.has_hessian:
            super().calc_hessian_batch(stack, xs, us, w, H)
        model = self.pin_model
        frame = model.frames[self.frame_id]
        J = np.zeros((6, self.state.nv))
        iv = model.idx_vs[frame.parentJoint]
        J[:, iv:iv + 6] = frame.placement.inverse().action
        add_log6_hessians(stack.r, np.ascontiguousarray(w), J, 0, H)


class ResidualFrameTranslation(_FrameResidual):
    """r = p_f - p_ref (3, world frame); Rx = [linear rows of the LOCAL_WORLD_ALIGNED J, 0]."""

    needs = frozenset({"frames", "jacobians"})
    _JACOBIAN = pin.LOCAL_WORLD_ALIGNED
    reference_attribute = "p_ref"

    def __init__(self, state: StateMultibody, frame, p_ref, nu: int | None = None) -> None:
        super().__init__(state, frame, 3, nu)
        self.p_ref = p_ref

    p_ref = reference_property("p_ref", "The reference position of the frame in the world.")

    def check_reference(self, value, name: str = "value") -> np.ndarray:
        return as_vector(value, 3, name)

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.p, the frame's position in the world."""
        rdata.p = self.placement(pin_data).translation

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        np.subtract(np.array([rdata.p for rdata in stack.nodes]), stack.reference,
                    out=stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        stack.Rx[:, :, :self.state.nv] = np.array([rdata.J[:3] for rdata in stack.nodes])

    @property
    def has_hessian(self) -> bool:
        """On joints of one degree of freedom (revolute, prismatic: q Euclidean), where
        each Jacobian column moves only with its ancestors' coordinates."""
        return self.state.configuration_euclidean and all(n == 1 for n in self.pin_model.nvs[1:])

    def calc_hessian_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                           w: np.ndarray, H: np.ndarray) -> None:
        """Σ_k w_k ∂²p_k/∂q² from each node's Jacobian (:func:`translation_hessian`)."""
        if not self.has_hessian:
            super().calc_hessian_batch(stack, xs, us, w, H)
        if "ancestors" not in self.__dict__:
            self.ancestors = column_ancestors(self.pin_model)
        nodes = stack.nodes
        J = np.array([rdata.J for rdata in nodes])
        p = np.array([rdata.p for rdata in nodes])
        translation_hessian(J, p, self.ancestors, np.ascontiguousarray(w), H)


class ResidualFrameRotation(_FrameResidual):
    """r = log3(R_refᵀ R_f) (3); Rx = [Jlog3(R_refᵀ R_f) (angular rows of J_local), 0]."""

    needs = frozenset({"frames", "jacobians"})

    def __init__(self, state: StateMultibody, frame, R_ref, nu: int | None = None) -> None:
        super().__init__(state, frame, 3, nu)
        self.R_ref = R_ref

    R_ref = checked_property("R_ref", lambda self, value: as_rotation(value, "R_ref"),
                             "The reference orientation of the frame in the world (3x3).")

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.error = R_refᵀ R_f."""
        rdata.error = self._R_ref.T @ self.placement(pin_data).rotation

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        self._log_batch(stack, pin.log3)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        self._jlog_batch(stack, pin.Jlog3, slice(3, None))  # the angular rows of J_local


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

    motion_ref = checked_property(
        "motion_ref", lambda self, value: as_vector(
            value.vector if isinstance(value, pin.Motion) else value, 6, "motion_ref"),
        "The reference velocity as a 6-vector [linear; angular] (pin.Motion's order).")

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.v, the frame's velocity in ``reference``; for LOCAL_WORLD_ALIGNED also the
        frame's rotation rdata.R and LOCAL velocity rdata.v_local, for read_calc_diff (the
        rotation is oMf's, and computeABADerivatives does not refresh data.v)."""
        model, fid = self.pin_model, self.frame_id
        if self.reference != pin.LOCAL:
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
        R, v, J_ang = rdata.R, rdata.v_local, dv_dv[3:]
        Rx[:3, :nv] = R @ (dv_dq[:3] - pin.skew(v.linear) @ J_ang)
        Rx[3:, :nv] = R @ (dv_dq[3:] - pin.skew(v.angular) @ J_ang)
        Rx[:3, nv:] = R @ dv_dv[:3]
        Rx[3:, nv:] = R @ J_ang

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        np.subtract(np.array([rdata.v for rdata in stack.nodes]), self._motion_ref,
                    out=stack.r)

    calc_diff_batch = done_by_readers


class ResidualCoMPosition(_MultibodyResidual):
    """r = c(q) - c_ref (3, world frame); Rx = [Jcom, 0]."""

    needs = frozenset({"com"})
    reference_attribute = "c_ref"

    def __init__(self, state: StateMultibody, c_ref, nu: int | None = None) -> None:
        super().__init__(state, 3, nu)
        self.c_ref = c_ref

    c_ref = reference_property("c_ref",
                               "The reference position of the centre of mass in the world.")

    def check_reference(self, value, name: str = "value") -> np.ndarray:
        return as_vector(value, 3, name)

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """r = c - c_ref itself (a view of the stack's row), with the node's c_ref."""
        np.subtract(pin_data.com[0], rdata.reference, out=rdata.r)

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """Rx = [Jcom, 0] itself."""
        rdata.Rx[:, :self.state.nv] = pin_data.Jcom

    calc_batch = calc_diff_batch = done_by_readers

