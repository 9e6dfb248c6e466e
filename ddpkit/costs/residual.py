"""Residuals r(x, u) with their Jacobians Rx, Ru, and the two that need no kinematics.

A residual is a model (stateless, may serve every node); its results live in a
:class:`ResidualData` created per node. Residuals of a multibody state read Pinocchio's
kinematics from the node's shared ``pin.Data``: the node computes, once per node, what the
union of its residuals' :attr:`Residual.needs` asks for (see :data:`KINEMATICS`), and a
residual never runs a whole-model Pinocchio algorithm itself. A residual that reads the
data only in :meth:`Residual.read_kinematics` and :meth:`Residual.read_derivatives`
(:func:`reads_through_hooks`) lets a batch of nodes compute their kinematics in one shared
``pin.Data``, the hooks called right after each node's Pinocchio calls.

Jacobian blocks that never change (zeros, identities) are written once by ``create_data``;
``calc_diff`` writes only the blocks that depend on the point.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_vector
from ddpkit.state import State, StateMultibody

#: Kinematics a residual may need beyond the forward kinematics (data.oMi, data.v) and frame
#: placements (data.oMf) that every node computes before ``calc``:
#:
#: - ``"frames"``: reads data.oMf (always computed, named so a residual says what it reads);
#: - ``"jacobians"``: ``pin.computeJointJacobians`` (data.J), before ``calc_diff``;
#: - ``"velocity_derivatives"``: ``pin.computeForwardKinematicsDerivatives``, before ``calc_diff``;
#: - ``"com"``: ``pin.centerOfMass(q, v)`` before ``calc`` and ``pin.jacobianCenterOfMass``
#:   before ``calc_diff``.
KINEMATICS = frozenset({"frames", "jacobians", "velocity_derivatives", "com"})


def check_state(state, kind: type = State) -> State:
    """Return ``state`` if it is a ``kind`` (a ddpkit State class), or raise ValueError."""
    if not isinstance(state, kind):
        raise ValueError(f"state: expected a ddpkit {kind.__name__}, got {type(state).__name__}")
    return state


def check_count(value, name: str, minimum: int = 0) -> int:
    """Return ``value`` as an int >= minimum, or raise ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


#: The methods through which a residual reads the node's Pinocchio data when it
#: :attr:`~Residual.shares_data` (see :func:`reads_through_hooks`).
_HOOKED_METHODS = ("calc", "calc_diff", "calc_batch", "calc_diff_batch")
_HOOKED: set = set()


def reads_through_hooks(cls: type) -> type:
    """Class decorator: ``cls``'s calc, calc_diff and their batch versions read the node's
    ``pin.Data`` only through :meth:`Residual.read_kinematics` and
    :meth:`Residual.read_derivatives` (or not at all), so a batch of nodes may compute
    their kinematics one after the other in one shared ``pin.Data``, calling the two hooks
    right after each node's Pinocchio calls (see :attr:`Residual.shares_data`)."""
    _HOOKED.add(cls)
    return cls


class ResidualData:
    """Results of one residual at one node: ``r`` (nr,), ``Rx`` (nr, ndx), ``Ru`` (nr, nu).

    ``pinocchio`` is the node's shared ``pin.Data`` (None for a state without one); a
    residual may add scratch attributes in its ``create_data``.
    """

    def __init__(self, residual: Residual, pin_data: pin.Data | None) -> None:
        self.r = np.zeros(residual.nr)
        self.Rx = np.zeros((residual.nr, residual.state.ndx))
        self.Ru = np.zeros((residual.nr, residual.nu))
        self.pinocchio = pin_data


class Residual:
    """Base class of residuals r(x, u) ∈ R^nr, with Rx = ∂r/∂x (tangent space) and Ru = ∂r/∂u.

    ``u`` is None on a terminal node; a residual that depends on u then raises ValueError.
    Subclasses set ``needs`` to the kinematics they read (a subset of :data:`KINEMATICS`)
    and implement :meth:`calc` and :meth:`calc_diff`, writing ``rdata``'s arrays in place
    (never rebinding them: a CostSum binds them to views into its stacks).
    """

    needs: frozenset = frozenset()

    def __init__(self, state: State, nr: int, nu: int) -> None:
        self.state = check_state(state)
        self.nr = check_count(nr, "nr", 1)
        self.nu = check_count(nu, "nu", 0)

    def create_data(self, pin_data: pin.Data | None = None) -> ResidualData:
        """A fresh data object for one node, reading kinematics from ``pin_data``."""
        return ResidualData(self, pin_data)

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        """Fill ``rdata.r``."""
        raise NotImplementedError

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        """Fill ``rdata.Rx`` and ``rdata.Ru`` (after :meth:`calc` at the same point)."""
        raise NotImplementedError

    # -- reading the node's kinematics -----------------------------------------------------

    def read_kinematics(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """Keep in ``rdata`` what :meth:`calc` needs from the node's kinematics ``pin_data``
        (computed as :data:`KINEMATICS` says for calc). This default reads nothing."""

    def read_derivatives(self, rdata: ResidualData, pin_data: pin.Data) -> None:
        """Keep in ``rdata`` what :meth:`calc_diff` needs from the node's kinematics
        ``pin_data`` (computed as :data:`KINEMATICS` says for calc_diff). This default
        reads nothing."""

    @property
    def shares_data(self) -> bool:
        """True when this residual reads the node's ``pin.Data`` only in
        :meth:`read_kinematics` and :meth:`read_derivatives`: a batch then evaluates the
        kinematics of all its nodes in one shared ``pin.Data`` (a whole horizon of Data
        does not fit in the caches), calls these hooks right after each node's Pinocchio
        calls and :meth:`calc_batch`, :meth:`calc_diff_batch` with what they kept. True for
        the classes marked by :func:`reads_through_hooks` and their subclasses that do not
        redefine calc, calc_diff or their batch versions."""
        cls = type(self)
        owner = next((c for c in cls.__mro__ if c in _HOOKED), None)
        return owner is not None and all(getattr(cls, m) is getattr(owner, m)
                                         for m in _HOOKED_METHODS)

    # -- a run of nodes at once ------------------------------------------------------------

    #: True when Rx and Ru never change after create_data (calc_diff writes nothing).
    constant_jacobians = False

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        """:meth:`calc` on n nodes: ``xs`` (n, nx), ``us`` (n, nu) or None (terminal
        nodes), ``r`` (n, nr) receives the residuals. A CostSum binds each node's
        ``rdatas[i].r`` to ``r[i]``; this default calls :meth:`calc` per node."""
        for i, rdata in enumerate(rdatas):
            self.calc(rdata, xs[i], None if us is None else us[i])
            r[i] = rdata.r  # a no-op copy when rdata.r is a view of r[i]

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        """:meth:`calc_diff` on n nodes into ``Rx`` (n, nr, ndx) and ``Ru`` (n, nr, nu)
        (of which the nodes' Rx and Ru are views); this default calls it per node."""
        for i, rdata in enumerate(rdatas):
            self.calc_diff(rdata, xs[i], None if us is None else us[i])
            Rx[i] = rdata.Rx
            Ru[i] = rdata.Ru

    def __repr__(self) -> str:
        return f"{type(self).__name__}(nr={self.nr}, nu={self.nu})"


def require_u(residual: Residual, u: np.ndarray | None) -> None:
    """Raise ValueError if ``u`` is None (a terminal node) for a residual that needs it."""
    if u is None:
        raise ValueError(f"u: {type(residual).__name__} needs a control, got None "
                         "(a terminal node has no control)")


def default_nu(state: State, nu: int | None) -> int:
    """``nu``, or Crocoddyl's default ``state.nv`` for a multibody state."""
    if nu is not None:
        return nu
    if isinstance(state, StateMultibody):
        return state.nv
    raise ValueError("nu: required for a state that is not a StateMultibody")


@reads_through_hooks
class ResidualState(Residual):
    """r = x ⊖ x_ref (size ndx); Rx = ∂(x ⊖ x_ref)/∂x, Ru = 0.

    ``x_ref`` defaults to ``state.zero()``; ``nu`` to ``state.nv`` for a multibody state.
    """

    def __init__(self, state: State, x_ref=None, nu: int | None = None) -> None:
        check_state(state)
        super().__init__(state, state.ndx, default_nu(state, nu))
        self.x_ref = state.zero() if x_ref is None else x_ref
        # State.Jdiff returns both Jacobians; for a plain StateMultibody only the q block of the
        # second one varies, and pin.dDifference can give it alone at a third of the cost.
        self._multibody = type(state) is StateMultibody
        # On a Euclidean state x ⊖ x_ref = x - x_ref: Rx = I, written once by create_data.
        self._euclidean = state.euclidean

    @property
    def constant_jacobians(self) -> bool:
        return self._euclidean and type(self).calc_diff is ResidualState.calc_diff

    @property
    def x_ref(self) -> np.ndarray:
        """The reference state (a point of the manifold)."""
        return self._x_ref

    @x_ref.setter
    def x_ref(self, value) -> None:
        self._x_ref = self.state.check(value, "x_ref")

    def create_data(self, pin_data: pin.Data | None = None) -> ResidualData:
        rdata = ResidualData(self, pin_data)
        if self._euclidean:
            rdata.Rx[:] = np.eye(self.state.ndx)
        elif self._multibody:
            nv = self.state.nv
            rdata.Rx[nv:, nv:] = np.eye(nv)
        return rdata

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.state.diff_into(self._x_ref, x, rdata.r)  # = state.diff(x_ref, x), in place

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        if self._euclidean:
            return  # Rx = I was written by create_data
        if self._multibody:
            nq, nv = self.state.nq, self.state.nv
            rdata.Rx[:nv, :nv] = pin.dDifference(self.state.pin_model, self._x_ref[:nq],
                                                 x[:nq], pin.ARG1)
        else:
            rdata.Rx[:] = self.state.Jdiff(self._x_ref, x)[1]

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        if type(self).calc is not ResidualState.calc:
            return super().calc_batch(rdatas, xs, us, r)
        self.state.diff_batch(self._x_ref, xs, r)

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        if type(self).calc_diff is not ResidualState.calc_diff or not self._multibody:
            return super().calc_diff_batch(rdatas, xs, us, Rx, Ru)
        if self._euclidean:
            return
        nq, nv = self.state.nq, self.state.nv
        model, q_ref, ddifference, arg1 = self.state.pin_model, self._x_ref[:nq], \
            pin.dDifference, pin.ARG1
        Rx[:, :nv, :nv] = np.array([ddifference(model, q_ref, q, arg1) for q in xs[:, :nq]])


@reads_through_hooks
class ResidualControl(Residual):
    """r = u - u_ref (size nu); Rx = 0, Ru = I. ``u_ref`` defaults to zero."""

    def __init__(self, state: State, nu: int, u_ref=None) -> None:
        super().__init__(state, check_count(nu, "nu", 1), nu)
        self.u_ref = np.zeros(self.nu) if u_ref is None else u_ref

    @property
    def u_ref(self) -> np.ndarray:
        """The reference control."""
        return self._u_ref

    @u_ref.setter
    def u_ref(self, value) -> None:
        self._u_ref = as_vector(value, self.nu, "u_ref")

    def create_data(self, pin_data: pin.Data | None = None) -> ResidualData:
        rdata = ResidualData(self, pin_data)
        rdata.Ru[:] = np.eye(self.nu)
        return rdata

    def calc(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        require_u(self, u)
        np.subtract(u, self._u_ref, out=rdata.r)

    def calc_diff(self, rdata: ResidualData, x: np.ndarray, u: np.ndarray | None) -> None:
        require_u(self, u)
        # Rx = 0 and Ru = I were written by create_data.

    @property
    def constant_jacobians(self) -> bool:
        return type(self).calc_diff is ResidualControl.calc_diff

    def calc_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                   r: np.ndarray) -> None:
        if type(self).calc is not ResidualControl.calc:
            return super().calc_batch(rdatas, xs, us, r)
        require_u(self, us)
        np.subtract(us, self._u_ref, out=r)

    def calc_diff_batch(self, rdatas: list, xs: np.ndarray, us: np.ndarray | None,
                        Rx: np.ndarray, Ru: np.ndarray) -> None:
        if type(self).calc_diff is not ResidualControl.calc_diff:
            return super().calc_diff_batch(rdatas, xs, us, Rx, Ru)
        require_u(self, us)
