"""Actuation models: the map from controls u (nu) to generalised forces tau (nv).

An actuation model gives ``tau(x, u)`` and its Jacobians ``dtau_du`` (nv, nu) and
``dtau_dx`` (nv, ndx). Every model here is linear and constant, ``tau = S u``: the
selection or allocation matrix ``S`` is built once at construction and written into each
stack, so :meth:`LinearActuation.calc_diff_batch` has nothing left to do.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from ddpkit._checks import unwritten
from ddpkit._jit import njit
from ddpkit.stack import OnePath, Row, Stack, inherited_unless
from ddpkit.state import State, StateMultibody

SPINS = ("cw", "ccw")


class ActuationModel(OnePath):
    """Base class of actuation models ``tau = tau(x, u)``, written per node (``calc(data,
    x, u)`` filling ``data.tau``, ``calc_diff`` filling ``data.dtau_du``, ``data.dtau_dx``)
    or for a stack of nodes (``calc_batch(stack, xs, us)``, ``calc_diff_batch``).

    ``depends_on_x`` is False when ``dtau_dx`` is identically zero, which lets the dynamics
    skip the product ``Minv dtau_dx``.
    """

    PAIRS = (("calc", "calc_batch"), ("calc_diff", "calc_diff_batch"))

    depends_on_x = True

    #: ``S`` when ``dtau_du`` is the constant matrix S and ``dtau_dx`` is zero (then the
    #: dynamics chain the actuation with one product), else None.
    constant_dtau_du: np.ndarray | None = None

    #: True when calc gives exactly ``tau = S u`` with S = constant_dtau_du, so that a
    #: compiled forward pass may compute the product itself.
    computes_S_u = False

    def __init__(self, state: State, nu: int) -> None:
        if not isinstance(state, State):
            raise ValueError(f"state: expected a ddpkit State, got {type(state).__name__}")
        if state.ndx % 2:
            raise ValueError(f"state: expected x = [q, v] with ndx = 2 nv, got ndx={state.ndx}")
        self.state = state
        self.nv = state.ndx // 2
        self.nu = int(nu)

    @classmethod
    def defined(cls, written: frozenset) -> None:
        # A subclass's own equations void the claims that let the dynamics bypass them.
        inherited_unless(cls, written, {"calc", "calc_batch"}, "computes_S_u", False)
        inherited_unless(cls, written, {"calc_diff", "calc_diff_batch"}, "constant_dtau_du",
                         None)
        inherited_unless(cls, written, {"calc_diff", "calc_diff_batch"}, "depends_on_x", True)

    def create_stack(self, n: int) -> Stack:
        """``tau`` (n, nv), ``dtau_du`` (n, nv, nu), ``dtau_dx`` (n, nv, ndx)."""
        return Stack(n, tau=(self.nv,), dtau_du=(self.nv, self.nu),
                     dtau_dx=(self.nv, self.state.ndx))

    def create_data(self) -> Row:
        """A fresh data object for one node."""
        return self.create_stack(1).row(0)

    def calc(self, data: Row, x: np.ndarray, u: np.ndarray) -> None:
        """Fill ``data.tau``."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff(self, data: Row, x: np.ndarray, u: np.ndarray) -> None:
        """Fill ``data.dtau_du`` and ``data.dtau_dx`` (after :meth:`calc`)."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray) -> None:
        """:meth:`calc` on every node of ``stack``: fills ``stack.tau``."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray) -> None:
        """:meth:`calc_diff` on every node of ``stack``."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")


@njit(cache=True, error_model="numpy", nogil=True)
def linear_torque(S, u, tau):
    """tau = S u, each entry summed over u in order: the one product of every path (per
    node, batched, the compiled forward pass), so that they agree to the last bit."""
    for r in range(S.shape[0]):
        s = 0.0
        for c in range(S.shape[1]):
            s += S[r, c] * u[c]
        tau[r] = s


@njit(cache=True, error_model="numpy", nogil=True)
def _linear_torques(S, us, taus):
    for i in range(us.shape[0]):
        linear_torque(S, us[i], taus[i])


class LinearActuation(ActuationModel):
    """Constant linear actuation ``tau = S u`` with a fixed (nv, nu) matrix S.

    The Jacobians are constant (``dtau_du = S``, ``dtau_dx = 0``) and written once in
    :meth:`create_stack`.
    """

    depends_on_x = False
    computes_S_u = True

    def __init__(self, state: State, S: np.ndarray) -> None:
        S = np.array(S, dtype=float)
        super().__init__(state, S.shape[1] if S.ndim == 2 else 0)
        if S.shape != (self.nv, self.nu):
            raise ValueError(f"S: expected a matrix with {self.nv} rows, got shape {S.shape}")
        self.S = S
        self.S.setflags(write=False)

    @property
    def constant_dtau_du(self) -> np.ndarray:
        return self.S

    def create_stack(self, n: int) -> Stack:
        stack = super().create_stack(n)
        stack.dtau_du[:] = self.S
        return stack

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray) -> None:
        _linear_torques(self.S, us, stack.tau)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray) -> None:
        pass  # dtau_du = S and dtau_dx = 0 were written by create_stack


class ActuationFull(LinearActuation):
    """Every velocity dof driven: ``tau = u`` (nu = nv)."""

    computes_S_u = True  # S = I: a copy of u is S u to the bit

    def __init__(self, state: State) -> None:
        # A non-State gets an empty S and is then rejected by ActuationModel's check.
        super().__init__(state, np.eye(getattr(state, "ndx", 0) // 2))

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray) -> None:
        stack.tau[:] = us


class ActuationFloatingBase(LinearActuation):
    """A free-flyer base left unactuated: ``tau = [0_6; u]`` (nu = nv - 6)."""

    computes_S_u = True  # S = [0; I]

    def __init__(self, state: StateMultibody) -> None:
        _require_free_flyer(state, type(self).__name__)
        nv = state.nv
        super().__init__(state, np.vstack([np.zeros((6, nv - 6)), np.eye(nv - 6)]))

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray) -> None:
        stack.tau[:, :6] = 0.0
        stack.tau[:, 6:] = us


@dataclass(frozen=True)
class Thruster:
    """A rotor at ``placement`` in the base frame: thrust f along its z axis and a drag
    torque ``ctorque * f`` about it, positive for ``spin="cw"``, negative for "ccw"."""

    placement: pin.SE3
    ctorque: float
    spin: str = "cw"

    def __post_init__(self) -> None:
        if not isinstance(self.placement, pin.SE3):
            raise ValueError("placement: expected a pinocchio.SE3, "
                             f"got {type(self.placement).__name__}")
        if not np.isfinite(self.ctorque):
            raise ValueError(f"ctorque: expected a finite number, got {self.ctorque!r}")
        if self.spin not in SPINS:
            raise ValueError(f"spin: expected one of {SPINS}, got {self.spin!r}")

    @property
    def wrench(self) -> np.ndarray:
        """The base wrench [force; torque] (6,) of a unit thrust."""
        z = self.placement.rotation[:, 2]
        sign = 1.0 if self.spin == "cw" else -1.0
        return np.concatenate([z, np.cross(self.placement.translation, z)
                               + sign * self.ctorque * z])


class ActuationThrusters(LinearActuation):
    """Thrusters on a free-flyer base, remaining joints fully actuated:
    ``tau = [W f; u_joints]``, W (6, n_thrusters) the constant allocation matrix.

    As Crocoddyl's ActuationModelFloatingBaseThrusters: u = [f_1..f_n, tau_joints],
    nu = n_thrusters + nv - 6.
    """

    def __init__(self, state: StateMultibody, thrusters: Sequence[Thruster]) -> None:
        _require_free_flyer(state, type(self).__name__)
        thrusters = list(thrusters)
        if not thrusters or not all(isinstance(t, Thruster) for t in thrusters):
            raise ValueError("thrusters: expected a non-empty sequence of Thruster")
        self.thrusters = tuple(thrusters)
        nv, n = state.nv, len(thrusters)
        S = np.zeros((nv, n + nv - 6))
        S[:6, :n] = np.column_stack([t.wrench for t in thrusters])
        S[6:, n:] = np.eye(nv - 6)
        super().__init__(state, S)
        self.n_thrusters = n


class ActuationSelect(LinearActuation):
    """Only the named joints driven: ``tau[idx_v(j)] = u_j``, zero elsewhere (nu = sum of
    their nv, in the order given)."""

    def __init__(self, state: StateMultibody, joints: Sequence[str] | str) -> None:
        _require_multibody(state, type(self).__name__)
        model = state.pin_model
        names = [joints] if isinstance(joints, str) else list(joints)
        unknown = [j for j in names if not isinstance(j, str) or not model.existJointName(j)]
        if unknown:
            raise ValueError(f"joints: unknown joint(s) {unknown} in model '{model.name}'; "
                             f"its joints are {list(model.names)[1:]}")
        if not names:
            raise ValueError("joints: expected at least one joint name")
        if len(set(names)) != len(names):
            raise ValueError(f"joints: duplicate names in {names}")
        columns = []
        for name in names:
            joint = model.joints[model.getJointId(name)]
            columns.extend(range(joint.idx_v, joint.idx_v + joint.nv))
        S = np.zeros((state.nv, len(columns)))
        S[columns, np.arange(len(columns))] = 1.0
        super().__init__(state, S)
        self.joints = tuple(names)
        self.dofs = np.array(columns)

    computes_S_u = True  # S selects: a scatter of u is S u to the bit

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray) -> None:
        stack.tau[:] = 0.0
        stack.tau[:, self.dofs] = us


def _require_multibody(state, owner: str) -> None:
    if not isinstance(state, StateMultibody):
        raise ValueError(f"state: {owner} needs a StateMultibody, got {type(state).__name__}")


def _require_free_flyer(state, owner: str) -> None:
    _require_multibody(state, owner)
    model = state.pin_model
    first = model.joints[1].shortname() if model.njoints > 1 else "no joint"
    if first != "JointModelFreeFlyer":
        raise ValueError(f"state: {owner} needs a free-flyer first joint, but model "
                         f"'{model.name}' starts with {first}")
