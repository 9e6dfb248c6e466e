"""Residuals r(x, u) with their Jacobians Rx, Ru, and the two that need no kinematics.

A residual is a stateless model; its results are rows of a stack
(:meth:`Residual.create_stack`) whose scratch ``pinocchio`` is the ``pin.Data`` workspace
of the node that owns them. The node runs the Pinocchio algorithms that its residuals'
:attr:`Residual.needs` ask for (see :data:`KINEMATICS`).

The node loop contract. A multibody node computes the kinematics node after node in its
one workspace; right after node i's Pinocchio calls it calls the readers
``read_calc(rdata_i, i, xs, us, pin_data)`` (``read_calc_diff`` for the derivatives), and
after the loop the batch forms ``calc_batch(stack, xs, us)`` and ``calc_diff_batch``:

- a built-in residual writes the batch form; its readers keep in the node's row what the
  batch form needs from the workspace (a frame's placement, its Jacobian); its per-node
  ``calc(rdata, x, u)`` is derived (the reader on ``rdata.pinocchio``, then the batch form
  on the node as a stack of one);
- a user residual may write the per-node ``calc(rdata, x, u)`` (reading
  ``rdata.pinocchio``, writing ``rdata.r`` in place) and ``calc_diff`` (``rdata.Rx``,
  ``rdata.Ru``): it then runs as the node's reader, while the workspace holds node i.

Residuals with nothing to read (:attr:`Residual.reads_in_loop`) are left out of the loop;
Jacobian blocks that never change are written once by ``create_stack``.
"""

from __future__ import annotations

import weakref
from operator import attrgetter

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_count, as_instance, as_vector, checked_property, unwritten
from ddpkit.costs.curvature import add_log6_hessians, free_flyer_joint
from ddpkit.stack import OnePath, Row, Stack, inherited_unless
from ddpkit.state import State, StateMultibody

#: Kinematics a residual may need beyond the forward kinematics (data.oMi, data.v) that
#: every node computes before the calc readers: ``"frames"``, frame placements (a built-in
#: updates its own; a per-node residual gets all of them, see
#: :attr:`ddpkit.costs.CostSum.frames_in_loop`); before the calc_diff readers,
#: ``"jacobians"`` (``pin.computeJointJacobians``, data.J) and ``"velocity_derivatives"``
#: (``pin.computeForwardKinematicsDerivatives``); ``"com"``, ``pin.centerOfMass(q, v)``
#: before the calc readers and ``pin.jacobianCenterOfMass`` before the calc_diff readers.
KINEMATICS = frozenset({"frames", "jacobians", "velocity_derivatives", "com"})


def one(x, u) -> tuple:
    """(x, u) of one node as a batch of one (u None stays None)."""
    return np.asarray(x)[None], None if u is None else np.asarray(u)[None]


def _node_form(name: str, read, batch):
    """The per-node form of a batch-written phase: its reader, then its batch form."""
    def node(self, rdata: Row, x: np.ndarray, u: np.ndarray | None) -> None:
        xs, us = one(x, u)
        read(self, rdata, 0, xs, us, rdata.pinocchio)
        batch(self, rdata.one(), xs, us)  # its rows keep their scratch
    node.__doc__ = f"One node: ``read_{name}`` then :meth:`{name}_batch` on it."
    return node


def _reader_form(node):
    """The reader of a per-node-written phase: the per-node form itself."""
    def read(self, rdata: Row, i: int, xs: np.ndarray, us: np.ndarray | None,
             pin_data) -> None:
        node(self, rdata, xs[i], None if us is None else us[i])  # the workspace holds node i
    read.__doc__ = f"Runs :meth:`{node.__name__}` on node i, inside the node loop."
    return read


def done_by_readers(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
    """Nothing more: the readers wrote each node's results, inside the node loop."""


class Residual(OnePath):
    """Base class of residuals r(x, u) ∈ R^nr, with Rx = ∂r/∂x (tangent space) and Ru = ∂r/∂u.

    ``state`` is the :class:`~ddpkit.State`, ``nr`` the residual's size, ``nu`` the control
    size; ``u`` (``us``) is None on a terminal node, where a residual that depends on u
    raises ValueError. Subclasses set ``needs`` (a subset of :data:`KINEMATICS`) and write
    the batch pair with the readers :meth:`read_calc` / :meth:`read_calc_diff`, or the
    per-node pair (see the module docstring), in place: a cost sum gives views.
    """

    PAIRS = (("calc", "calc_batch"), ("calc_diff", "calc_diff_batch"))
    needs: frozenset = frozenset()
    #: True when Rx and Ru never change after create_stack (a cost sum skips calc_diff).
    constant_jacobians = False
    #: Whether (read_calc, read_calc_diff) read anything (else left out of the node loop).
    reads_in_loop = (False, False)
    #: True when some phase is written per node, reading ``rdata.pinocchio`` itself.
    reads_pinocchio = False
    #: True when the class writes :meth:`calc_hessian_batch` (set when it is defined).
    has_hessian = False
    #: The attribute holding the residual's reference (such as ``"p_ref"``) when its
    #: stacks keep one per node, in the field ``reference`` (see
    #: :func:`reference_property`); None when it has no such reference.
    reference_attribute: str | None = None
    #: ``read_body(stack, phase, body)``: the readers' work of ``phase`` for all nodes at
    #: once from a free body's compiled kinematics (a
    #: :class:`~ddpkit.multibody.freeflyer.BodyKinematics`), or None (this default: the
    #: residual reads Pinocchio's workspace node by node, and the node keeps Pinocchio).
    read_body = None

    def __init__(self, state: State, nr: int, nu: int) -> None:
        self.state = as_instance(state, State, "state", "a ddpkit State")
        self.nr = as_count(nr, "nr", 1)
        self.nu = as_count(nu, "nu", 0)

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        """Results of n nodes: ``r`` (n, nr), ``Rx`` (n, nr, ndx), ``Ru`` (n, nr, nu), each
        allocated or given as a view in ``views``; ``stack.pinocchio = pin_data``."""
        shapes = dict(r=(self.nr,), Rx=(self.nr, self.state.ndx), Ru=(self.nr, self.nu))
        stack = Stack(n, **{**shapes, **views})
        stack.pinocchio = pin_data
        if self.reference_attribute is not None:
            row = self.check_reference(getattr(self, self.reference_attribute))
            stack.add("reference", np.array([row] * n))
            self.__dict__.setdefault("_stacks", weakref.WeakSet()).add(stack)
        return stack

    def check_reference(self, value, name: str = "value") -> np.ndarray:
        """``value``, a reference as :attr:`reference_attribute` takes it, as one node's
        row of ``stack.reference``; raises ValueError naming ``name`` if it is not one."""
        raise ValueError(f"{name}: {type(self).__name__} has no reference")

    def reference_of(self, row: np.ndarray):
        """The reference a row of ``stack.reference`` holds, as the attribute gives it."""
        return row.copy()

    def __getstate__(self) -> dict:
        """Pickled without the registry of its stacks (a stack is made anew)."""
        state = self.__dict__.copy()
        state.pop("_stacks", None)
        return state

    def create_data(self, pin_data: pin.Data | None = None) -> Row:
        """One node's data: a row of a stack of one, reading kinematics from ``pin_data``."""
        return self.create_stack(1, pin_data).row(0)

    def read_calc(self, rdata: Row, i: int, xs: np.ndarray, us: np.ndarray | None,
                  pin_data) -> None:
        """Keep in node i's ``rdata`` what :meth:`calc_batch` needs from its kinematics in
        ``pin_data``, among the pass's ``xs``, ``us``. This default reads nothing."""

    def read_calc_diff(self, rdata: Row, i: int, xs: np.ndarray, us: np.ndarray | None,
                       pin_data) -> None:
        """Keep in ``rdata`` what :meth:`calc_diff_batch` needs from node i's kinematics.
        This default reads nothing."""

    def calc(self, rdata: Row, x: np.ndarray, u: np.ndarray | None) -> None:
        """Fill ``rdata.r``."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff(self, rdata: Row, x: np.ndarray, u: np.ndarray | None) -> None:
        """Fill ``rdata.Rx`` and ``rdata.Ru`` (after :meth:`calc` at the same point)."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        """``stack.r`` at states ``xs`` (n, nx) and controls ``us`` (n, nu) or None, after
        the readers of every node."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        """``stack.Rx`` and ``stack.Ru`` (after :meth:`calc_batch` at the same points)."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")

    def calc_hessian_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                           w: np.ndarray, H: np.ndarray) -> None:
        """Add the residual's curvature contracted with ``w`` (n, nr), Σ_i w_i ∇²r_i in the
        tangent space of (x, u), to ``H`` (n, ndx + nu, ndx + nu) — only its x block when
        ``us`` is None — after :meth:`calc_diff_batch` at the same points. Optional: a
        residual that writes it (``has_hessian``) lets a cost sum with ``exact_hessian``
        give the exact cost Hessian instead of Gauss-Newton's."""
        raise NotImplementedError(f"{type(self).__name__} gives no residual Hessian")

    @classmethod
    def defined(cls, written: frozenset) -> None:
        if "calc_hessian_batch" in cls.__dict__ and "has_hessian" not in cls.__dict__:
            cls.has_hessian = True
        reads = list(cls.reads_in_loop)
        for k, (node, batch) in enumerate(cls.PAIRS):
            reader = "read_" + node
            if node in written:  # per node: run in the loop, where the workspace is node i's
                setattr(cls, reader, _reader_form(cls.__dict__[node]))
                setattr(cls, batch, done_by_readers)
                reads[k] = cls.reads_pinocchio = True
            elif batch in written or reader in cls.__dict__:
                # Resolved now: a per-node subclass's super().calc reaches this class's reader.
                setattr(cls, node, _node_form(node, getattr(cls, reader), getattr(cls, batch)))
                reads[k] = reads[k] or reader in cls.__dict__
        cls.reads_in_loop = tuple(reads)
        diff = written | ({"read_calc_diff"} & cls.__dict__.keys())
        inherited_unless(cls, diff, {"calc_diff", "calc_diff_batch", "read_calc_diff"},
                         "constant_jacobians", False)
        # A batch reader describes the parent's readers and batch forms, not a subclass's.
        inherited_unless(cls, written | ({"read_calc", "read_calc_diff"} & cls.__dict__.keys()),
                         {"calc", "calc_batch", "calc_diff", "calc_diff_batch", "read_calc",
                          "read_calc_diff"}, "read_body", None)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(nr={self.nr}, nu={self.nu})"


def reference_property(name: str, doc: str) -> property:
    """A residual's reference ``name`` (its :attr:`Residual.reference_attribute`), kept as
    ``_name``: setting it checks the value (``check_reference``) and sets it at every node
    of the residual's stacks made so far; a node's own may then be set again
    (:meth:`ddpkit.ShootingProblem.set_reference`)."""
    attr = "_" + name

    def put(self, value) -> None:
        row = self.check_reference(value, name)
        setattr(self, attr, self.reference_of(row))
        for stack in self.__dict__.get("_stacks", ()):
            stack.reference[:] = row
    return property(attrgetter(attr), put, doc=doc)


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


class ResidualState(Residual):
    """r = x ⊖ x_ref (size ndx); Rx = ∂(x ⊖ x_ref)/∂x, Ru = 0.

    ``x_ref`` defaults to ``state.zero()``; ``nu`` to ``state.nv`` for a multibody state.
    """

    def __init__(self, state: State, x_ref=None, nu: int | None = None) -> None:
        as_instance(state, State, "state", "a ddpkit State")
        super().__init__(state, state.ndx, default_nu(state, nu))
        self.x_ref = state.zero() if x_ref is None else x_ref
        # For a plain StateMultibody only the q block of Rx varies: pin.dDifference gives it
        # alone. On a Euclidean state Rx = I, written once by create_stack.
        self._multibody, self._euclidean = type(state) is StateMultibody, state.euclidean
        # The free-flyer's (q, v) indices when it is the only curved joint, else None.
        self._free_flyer = None
        if self._multibody and not self._euclidean:
            model = state.pin_model
            joint = free_flyer_joint(model)
            if joint:
                self._free_flyer = (model.idx_qs[joint], model.idx_vs[joint])

    @property
    def constant_jacobians(self) -> bool:
        return self._euclidean

    @property
    def has_hessian(self) -> bool:
        """On a Euclidean state x - x_ref is affine (no curvature); on a multibody state
        whose joints are flat but for a free-flyer, only the free-flyer's log6 curves
        (:func:`~ddpkit.costs.curvature.add_log6_hessians`); other Lie groups are not
        written."""
        return self._euclidean or self._free_flyer is not None

    def calc_hessian_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                           w: np.ndarray, H: np.ndarray) -> None:
        """The free-flyer block's curvature, w·∂²log6(M_ref⁻¹ M exp6(d))/∂d² (none on a
        Euclidean state)."""
        if self._euclidean:
            return
        if self._free_flyer is None:
            super().calc_hessian_batch(stack, xs, us, w, H)
        iv = self._free_flyer[1]  # r's block there is log6(M_ref⁻¹ M), by calc
        block = slice(iv, iv + 6)
        add_log6_hessians(np.ascontiguousarray(stack.r[:, block]),
                          np.ascontiguousarray(w[:, block]), np.eye(6), iv, H)

    x_ref = checked_property("x_ref", lambda self, value: self.state.check(value, "x_ref"),
                             "The reference state (a point of the manifold).")

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        stack = super().create_stack(n, pin_data, **views)
        if self._euclidean:
            stack.Rx[:] = np.eye(self.state.ndx)
        elif self._multibody:  # ∂(v - v_ref)/∂v = I
            nv = self.state.nv
            stack.Rx[:, nv:, nv:] = np.eye(nv)
        return stack

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        self.state.diff_batch(self._x_ref, xs, stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        if self._euclidean:
            return
        if self._multibody:  # the q block, ∂(q ⊖ q_ref)/∂q
            nv = self.state.nv
            self.state.ddifference_batch(self._x_ref, xs, stack.Rx[:, :nv, :nv])
        else:
            for Rx, x in zip(stack.Rx, xs):
                Rx[:] = self.state.Jdiff(self._x_ref, x)[1]


class ResidualControl(Residual):
    """r = u - u_ref (size nu); Rx = 0, Ru = I. ``u_ref`` defaults to zero."""

    constant_jacobians = True  # Rx = 0 and Ru = I, written by create_stack

    def __init__(self, state: State, nu: int, u_ref=None) -> None:
        super().__init__(state, as_count(nu, "nu", 1), nu)
        self.u_ref = np.zeros(self.nu) if u_ref is None else u_ref

    u_ref = checked_property("u_ref", lambda self, value: as_vector(value, self.nu, "u_ref"),
                             "The reference control.")

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        stack = super().create_stack(n, pin_data, **views)
        stack.Ru[:] = np.eye(self.nu)
        return stack

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        require_u(self, us)
        np.subtract(us, self._u_ref, out=stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        require_u(self, us)

    def calc_hessian_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                           w: np.ndarray, H: np.ndarray) -> None:
        """Affine in u: no curvature."""
