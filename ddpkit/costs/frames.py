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
from ddpkit._jit import njit

from ddpkit import se3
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
    Jacobian in ``_JACOBIAN`` (the reference frame) in the stack's field ``J`` (6, nv)."""

    _JACOBIAN = pin.LOCAL

    def __init__(self, state: StateMultibody, frame, nr: int, nu: int | None) -> None:
        super().__init__(state, nr, nu)
        self.frame_id = as_frame(self.pin_model, frame)
        self.frame_name = self.pin_model.frames[self.frame_id].name

    def __repr__(self) -> str:
        return f"{type(self).__name__}(frame={self.frame_name!r}, nu={self.nu})"

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        """The residual's fields and the frame's Jacobian ``J`` (n, 6, nv)."""
        stack = super().create_stack(n, pin_data, **views)
        stack.add("J", (6, self.state.nv))
        return stack

    def placement(self, pin_data: pin.Data) -> pin.SE3:
        """The frame's oMf in ``pin_data``, recomputed from oMi by
        ``pin.updateFramePlacement`` (the node need not update every frame)."""
        return pin.updateFramePlacement(self.pin_model, pin_data, self.frame_id)

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.J, the frame's Jacobian (6, nv), from data.J."""
        rdata.J[:] = pin.getFrameJacobian(self.pin_model, pin_data, self.frame_id,
                                          self._JACOBIAN)


class ResidualFramePlacement(_FrameResidual):
    """r = log6(M_ref⁻¹ oMf) (6); Rx = [Jlog6(M_ref⁻¹ oMf) J_local, 0] (Crocoddyl's convention).

    Its stacks keep each node's ``oMf`` and ``error`` = M_ref⁻¹ oMf as homogeneous
    matrices (n, 4, 4), so that log6 and Jlog6 run compiled on the whole stack."""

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

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        """The frame residual's fields, ``oMf`` and ``error`` (n, 4, 4)."""
        stack = super().create_stack(n, pin_data, **views)
        stack.add("oMf", (4, 4))
        stack.add("error", (4, 4))
        return stack

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.oMf, the frame's placement."""
        rdata.oMf[:] = self.placement(pin_data).homogeneous

    def read_body(self, stack: Stack, phase: str, body) -> None:
        """The readers' work for all nodes at once from a free body's kinematics ``body``
        (:class:`ddpkit.multibody.freeflyer.BodyKinematics`): oMf, or the constant J."""
        if phase == "calc":
            body.frame_placements(self.frame_id, stack.oMf)
        else:
            stack.J[:] = body.frame_jacobian(self.frame_id)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        _placement_log6(stack.reference, stack.oMf, stack.error, stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        _jlog6_jacobian(stack.error, stack.J, stack.Rx)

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
            return super().calc_hessian_batch(stack, xs, us, w, H)  # raises: none known
        model = self.pin_model
        frame = model.frames[self.frame_id]
        J = np.zeros((6, self.state.nv))
        iv = model.idx_vs[frame.parentJoint]
        J[:, iv:iv + 6] = frame.placement.inverse().action
        add_log6_hessians(stack.r, np.ascontiguousarray(w), J, 0, H)


@njit(cache=True, error_model="numpy")
def _placement_log6(M_ref, oMf, error, r):
    """error[i] = M_ref[i]⁻¹ oMf[i] (Pinocchio's actInv: R_refᵀ R, R_refᵀ (p - p_ref)) and
    r[i] = log6(error[i]), homogeneous matrices (n, 4, 4)."""
    for i in range(oMf.shape[0]):
        A, B, E = M_ref[i], oMf[i], error[i]
        for a in range(3):
            for b in range(3):
                E[a, b] = A[0, a] * B[0, b] + A[1, a] * B[1, b] + A[2, a] * B[2, b]
            E[a, 3] = (A[0, a] * (B[0, 3] - A[0, 3]) + A[1, a] * (B[1, 3] - A[1, 3])
                       + A[2, a] * (B[2, 3] - A[2, 3]))
            E[3, a] = 0.0
        E[3, 3] = 1.0
        se3.log6(E[:3, :3], E[:3, 3], r[i])


@njit(cache=True, error_model="numpy")
def _jlog6_jacobian(error, J, Rx):
    """Rx[i, :, :nv] = Jlog6(error[i]) J[i] (the frame's Jacobian (6, nv))."""
    nv = J.shape[2]
    Jlog = np.empty((6, 6))
    for i in range(error.shape[0]):
        se3.jlog6(error[i, :3, :3], error[i, :3, 3], Jlog)
        for a in range(6):
            for b in range(nv):
                s = 0.0
                for k in range(6):
                    s += Jlog[a, k] * J[i, k, b]
                Rx[i, a, b] = s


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

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        """The frame residual's fields and the frame's position ``p`` (n, 3)."""
        stack = super().create_stack(n, pin_data, **views)
        stack.add("p", (3,))
        return stack

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.p, the frame's position in the world."""
        rdata.p[:] = self.placement(pin_data).translation

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        np.subtract(stack.p, stack.reference, out=stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        stack.Rx[:, :, :self.state.nv] = stack.J[:, :3]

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
        """r = log3(E) of each node's error E = rdata.error."""
        stack.r[:] = np.array([pin.log3(rdata.error) for rdata in stack.nodes])

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        """Rx = [Jlog3(E) J_ang, 0], J_ang the angular rows of J_local."""
        Jlog = np.array([pin.Jlog3(rdata.error) for rdata in stack.nodes])
        np.matmul(Jlog, stack.J[:, 3:], out=stack.Rx[:, :, :self.state.nv])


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

