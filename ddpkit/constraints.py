"""Constraints of a node: named residuals with bounds, lb <= r(x, u) <= ub, on stacks.

A :class:`ConstraintSet` is built from the residual library of the costs (a state, a
control, a frame translation, a user's :class:`~ddpkit.costs.Residual`), each with its
bounds (an equality where lb = ub). Like a :class:`~ddpkit.costs.CostSum`, it lays its
residuals out in stacks (:meth:`ConstraintSet.create_stack`): the values ``g`` (n, ng),
their Jacobians ``Gx`` (n, ng, ndx) and ``Gu`` (n, ng, nu), each residual's stack a view
of its rows, the Jacobians from the residuals' analytic derivatives. A model's node data
exposes them as ``data.g``, ``data.Gx``, ``data.Gu``; the problem stacks them over the
horizon (``problem.g`` (N+1, ng), ...), padded to the widest node with rows bounded by
(-inf, inf), which no solver ever sees active.

A multibody node evaluates its constraints in its node loop, with its costs (the
contract of :mod:`ddpkit.costs.residual`): :meth:`ConstraintSet.readers` right after
node i's Pinocchio calls, then the batch phase with ``read=False``. A model without a
node loop (the analytic ones) calls :meth:`ConstraintSet.calc_batch` with ``read=True``.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_count, as_instance, as_vector
from ddpkit.costs.residual import KINEMATICS, Residual
from ddpkit.stack import Stack
from ddpkit.state import State, StateMultibody

PHASES = ("calc", "calc_diff")


@dataclass(frozen=True, eq=False)
class Constraint:
    """One constraint of a :class:`ConstraintSet`: ``lb <= residual(x, u) <= ub``, on the
    rows ``rows`` of the set's ``g``."""

    name: str
    residual: Residual
    lb: np.ndarray
    ub: np.ndarray
    rows: slice

    @property
    def equality(self) -> np.ndarray:
        """Which rows are equalities (lb = ub)."""
        return self.lb == self.ub


def same_state(a: State, b: State) -> bool:
    """True when ``a`` and ``b`` are the same manifold: one object, or states of one type
    and size (for a multibody state, of a Pinocchio model with the same joints)."""
    if a is b:
        return True
    if type(a) is not type(b) or (a.nx, a.ndx) != (b.nx, b.ndx):
        return False
    if isinstance(a, StateMultibody):
        return list(a.pin_model.names) == list(b.pin_model.names)
    return True


def as_constraint_bounds(lb, ub, nr: int) -> tuple[np.ndarray, np.ndarray]:
    """(lb, ub) as two vectors of ``nr`` entries (a number is repeated; None: unbounded),
    or ValueError naming the argument: no NaN, lb <= ub, lb < inf, ub > -inf, and at least
    one finite bound."""
    def vector(value, fill, name):
        if value is None:
            return np.full(nr, fill)
        if np.ndim(value) == 0 and not isinstance(value, (str, bytes)):
            value = np.full(nr, value, dtype=float) if np.isreal(value) else value
        return as_vector(value, nr, name, allow_inf=True)

    lb, ub = vector(lb, -np.inf, "lb"), vector(ub, np.inf, "ub")
    for name, bad in (("lb", lb == np.inf), ("ub", ub == -np.inf)):
        if bad.any():
            raise ValueError(f"{name}: infinite on the wrong side at index "
                             f"{np.flatnonzero(bad).tolist()} (nothing satisfies it)")
    if (lb > ub).any():
        raise ValueError(f"lb, ub: expected lb <= ub, violated at index "
                         f"{np.flatnonzero(lb > ub).tolist()}")
    if not (np.isfinite(lb).any() or np.isfinite(ub).any()):
        raise ValueError("lb, ub: every bound is infinite, the constraint bounds nothing")
    return lb, ub


class ConstraintSet:
    """Named constraints ``lb_j <= r_j(x, u) <= ub_j`` of a node on ``state`` with ``nu``
    controls (the module docstring). Rows are numbered in the order of :meth:`add`:
    ``g = [r_1; r_2; ...]`` (size :attr:`ng`), bounded by :attr:`lb` and :attr:`ub`.

    On a terminal node (u None) a residual that needs u raises ValueError.
    """

    def __init__(self, state: State, nu: int) -> None:
        self.state = as_instance(state, State, "state", "a ddpkit State")
        self.nu = as_count(nu, "nu", 0)
        self._items: dict[str, Constraint] = {}
        self.ng = 0
        self._lb, self._ub = np.zeros(0), np.zeros(0)
        #: Bumped by :meth:`add` (a new layout); stacks made before refuse to run.
        self.version = 0
        self.needs: frozenset = frozenset()
        #: True when some residual reads ``rdata.pinocchio`` itself (written per node): the
        #: node loop then updates every frame placement, as for such a cost.
        self.frames_in_loop = False

    def __repr__(self) -> str:
        return f"ConstraintSet(ng={self.ng}, constraints={list(self._items)})"

    @property
    def constraints(self) -> MappingProxyType:
        """The constraints by name, in the order they were added (read-only)."""
        return MappingProxyType(self._items)

    @property
    def lb(self) -> np.ndarray:
        """The lower bounds of ``g`` (ng,), -inf where unbounded (read-only)."""
        return self._lb

    @property
    def ub(self) -> np.ndarray:
        """The upper bounds of ``g`` (ng,), inf where unbounded (read-only)."""
        return self._ub

    def add(self, name: str, residual: Residual, lb=None, ub=None) -> Constraint:
        """Add ``lb <= residual(x, u) <= ub`` as ``name``. ``lb`` and ``ub`` are nr numbers
        or one number for every row; None (or ∓inf) leaves a side unbounded; lb = ub makes
        an equality. Raises ValueError naming the argument on bad input."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        if name in self._items:
            raise ValueError(f"name: a constraint named {name!r} exists already")
        as_instance(residual, Residual, "residual", "a ddpkit Residual")
        if not same_state(residual.state, self.state):
            raise ValueError(f"residual: built on another state ({type(residual.state).__name__}"
                             f" with nx={residual.state.nx}, ndx={residual.state.ndx}) than "
                             f"the constraint set's ({type(self.state).__name__} with "
                             f"nx={self.state.nx}, ndx={self.state.ndx})")
        if residual.nu != self.nu:
            raise ValueError(f"residual: has nu = {residual.nu}, the constraint set nu = "
                             f"{self.nu}")
        if not residual.needs <= KINEMATICS:
            raise ValueError(f"residual: needs {sorted(residual.needs - KINEMATICS)}, not "
                             f"among the kinematics a node provides {sorted(KINEMATICS)}")
        lb, ub = as_constraint_bounds(lb, ub, residual.nr)
        for bound in (lb, ub):
            bound.setflags(write=False)
        item = Constraint(name, residual, lb, ub, slice(self.ng, self.ng + residual.nr))
        self._items[name] = item
        self.ng += residual.nr
        self._bounds()
        self.needs = self.needs | residual.needs
        self.frames_in_loop = self.frames_in_loop or residual.reads_pinocchio
        self.version += 1
        return item

    def set_bounds(self, name: str, lb=None, ub=None) -> None:
        """New bounds of the constraint ``name`` (same rules as :meth:`add`); the layout is
        unchanged, so problems built on this set keep working (they read the bounds at
        each linearisation)."""
        if name not in self._items:
            raise ValueError(f"name: no constraint named {name!r} (constraints: "
                             f"{list(self._items)})")
        item = self._items[name]
        lb, ub = as_constraint_bounds(lb, ub, item.residual.nr)
        for bound in (lb, ub):
            bound.setflags(write=False)
        self._items[name] = Constraint(name, item.residual, lb, ub, item.rows)
        self._bounds()

    def _bounds(self) -> None:
        items = list(self._items.values())
        self._lb = np.concatenate([c.lb for c in items]) if items else np.zeros(0)
        self._ub = np.concatenate([c.ub for c in items]) if items else np.zeros(0)
        for bound in (self._lb, self._ub):
            bound.setflags(write=False)

    def violation(self, g: np.ndarray) -> np.ndarray:
        """Each row's distance to its bounds, ``max(lb - g, g - ub, 0)``, for values ``g``
        (..., ng)."""
        return np.maximum(np.maximum(self._lb - g, g - self._ub), 0.0)

    # -- stacks ----------------------------------------------------------------------------

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        """Results of n nodes, read from ``pin_data`` (the node's workspace): ``g`` (n, ng),
        ``Gx`` (n, ng, ndx), ``Gu`` (n, ng, nu), each allocated or one of ``views``, and
        each constraint's residual stack (``residual_0``, ...) as views of its rows."""
        ng, ndx = self.ng, self.state.ndx
        shapes = dict(g=(ng,), Gx=(ng, ndx), Gu=(ng, self.nu))
        stack = Stack(n, **{name: views.get(name, shape) for name, shape in shapes.items()})
        stack.pinocchio, stack.version = pin_data, self.version
        stack.evaluations = [0, 0]  # calc and calc_diff passes run (shared by its views)
        for j, item in enumerate(self._items.values()):
            rows = item.rows
            stack.add(f"residual_{j}", item.residual.create_stack(
                n, pin_data, r=stack.g[:, rows], Rx=stack.Gx[:, rows], Ru=stack.Gu[:, rows]))
        stack.index = None
        return stack

    def _plan(self, stack: Stack) -> tuple:
        """(items with their residual stacks, readers by phase) of ``stack``, made once per
        stack (a view made by ``Stack.rows`` gets its own, on its own rows)."""
        if stack.version != self.version:
            raise ValueError(f"constraints: the set changed ({self.ng} rows now) since this "
                             "stack was made: build the model's data (or the problem) again")
        index = stack.index
        if index is None or index[0] is not stack:
            items, read = [], ([], [])
            for j, item in enumerate(self._items.values()):
                rstack, residual = getattr(stack, f"residual_{j}"), item.residual
                items.append((residual, rstack))
                if residual.reads_in_loop[0]:
                    read[0].append((residual.read_calc, rstack.nodes))
                if residual.reads_in_loop[1] and not residual.constant_jacobians:
                    read[1].append((residual.read_calc_diff, rstack.nodes))
            index = stack.index = (stack, items, dict(zip(PHASES, read)))
        return index[1], index[2]

    def readers(self, stack: Stack, phase: str) -> list:
        """The readers of ``phase`` ("calc" or "calc_diff"): ``(fn, rows)`` pairs, called as
        ``fn(rows[i], i, xs, us, pin_data)`` right after node i's Pinocchio calls."""
        return self._plan(stack)[1][phase]

    def body_readers(self, stack: Stack, phase: str) -> list | None:
        """No batch readers (see :meth:`ddpkit.costs.CostSum.body_readers`): [] when no
        residual reads in the node loop, else None."""
        return None if self.readers(stack, phase) else []

    def _run(self, phase: str, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
             read: bool) -> None:
        items, readers = self._plan(stack)
        stack.evaluations[PHASES.index(phase)] += 1
        if read:
            pin_data = stack.pinocchio
            for i in range(stack.n):
                for fn, rows in readers[phase]:
                    fn(rows[i], i, xs, us, pin_data)
        for residual, rstack in items:
            if phase == "calc":
                residual.calc_batch(rstack, xs, us)
            elif not residual.constant_jacobians:
                residual.calc_diff_batch(rstack, xs, us)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                   read: bool = True) -> None:
        """``stack.g`` at states ``xs`` (n, nx) and controls ``us`` (n, nu) or None;
        ``read=False`` when the caller's node loop ran :meth:`readers`."""
        self._run("calc", stack, xs, us, read)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                        read: bool = True) -> None:
        """``stack.Gx`` and ``stack.Gu`` (after :meth:`calc_batch` at the same points);
        ``read`` as there. On a terminal node (us None) Gu is not meaningful."""
        self._run("calc_diff", stack, xs, us, read)


def as_constraints(constraints, state: State, nu: int, name: str = "constraints"
                   ) -> ConstraintSet | None:
    """``constraints`` if it is None or a ConstraintSet on ``state`` with ``nu`` controls,
    else ValueError naming ``name``."""
    if constraints is None:
        return None
    as_instance(constraints, ConstraintSet, name, "a ddpkit ConstraintSet or None")
    if not same_state(constraints.state, state):
        raise ValueError(f"{name}: built on another state (nx={constraints.state.nx}, "
                         f"ndx={constraints.state.ndx}) than the model's (nx={state.nx}, "
                         f"ndx={state.ndx})")
    if constraints.nu != nu:
        raise ValueError(f"{name}: built for nu = {constraints.nu}, the model has nu = {nu}")
    return constraints
