"""A sum of named, weighted cost terms l(x, u) = Σ_i w_i a_i(r_i(x, u)), with Gauss-Newton
derivatives, evaluated on a stack of nodes.

:meth:`CostSum.create_stack` lays the active terms out in stacks: ``r`` (n, nr), ``Z``
(n, nr, nz) = [Rx, Ru], ``Ar``, ``Arr`` (block diagonal), and each term's residual and
activation stacks as views into them, so that the Gauss-Newton sums of all nodes are a few
batched products (a compiled kernel for diagonal activation Hessians). A node's data is a
row of that stack; ``row.terms[name]`` reads one term's cost, residual and activation.

A multibody node runs :meth:`CostSum.readers` in its node loop (the contract of
:mod:`ddpkit.costs.residual`), then :meth:`CostSum.calc_batch` and
:meth:`CostSum.calc_diff_batch` with ``read=False``; a caller without a node loop passes
``read=True`` and the readers run first, node by node, on ``stack.pinocchio``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_count, as_instance, as_number
from ddpkit._jit import njit
from ddpkit.costs.activation import Activation, ActivationQuad
from ddpkit.costs.residual import KINEMATICS, Residual, one
from ddpkit.stack import OnePath, Row, Stack
from ddpkit.state import State

PHASES = ("calc", "calc_diff")


def _node_form(batch):
    """The per-node form of a batch-written cost sum: the batch on the node's stack of one."""
    def node(self, cdata: Row, x: np.ndarray, u: np.ndarray | None = None) -> None:
        batch(self, self._node(cdata), *one(x, u))
    node.__doc__ = f"One node: :meth:`{batch.__name__}` on the node as a stack of one."
    return node


@dataclass(eq=False)  # terms compare by identity: a stack's layout is a tuple of them
class CostTerm:
    """One term of a :class:`CostSum`: cost = weight · activation(residual(x, u)).
    Setting ``active``, ``residual`` or ``activation`` re-lays out its owner's stacks."""

    name: str
    residual: Residual
    weight: float
    activation: Activation
    active: bool = True
    owner: "CostSum | None" = field(default=None, repr=False)

    def __setattr__(self, name: str, value) -> None:
        object.__setattr__(self, name, value)
        owner = self.__dict__.get("owner")
        if owner is not None and name in ("active", "residual", "activation"):
            owner.version += 1


class _Terms(Stack):
    """The active terms' stacks by name (a name is any string, so not a field)."""

    def __init__(self, n: int, by_name: dict) -> None:
        super().__init__(n)
        self.by_name = by_name

    def rows(self, start: int, stop: int) -> "_Terms":
        view = _Terms(stop - start, {name: s.rows(start, stop) for name, s in
                                     self.by_name.items()})
        view._rows = self.nodes[start:stop]
        return view

    @property
    def nodes(self) -> list:
        if self._rows is None:
            self._rows = [TermsRow(self, k) for k in range(self.n)]
        return self._rows


class TermsRow(Row, Mapping):
    """One node's active terms: ``terms[name]`` has ``cost``, ``residual`` (r, Rx, Ru...)
    and ``activation`` (a, Ar, Arr)."""

    def __getitem__(self, name: str) -> Row:
        return self._stack.by_name[name].row(self._i)

    def __iter__(self):
        return iter(self._stack.by_name)

    def __len__(self) -> int:
        return len(self._stack.by_name)


class CostSum(OnePath):
    """l(x, u) = Σ over active terms of w · a(r(x, u)), in the order the terms were added,
    on a ``state`` with controls of size ``nu``.

    Derivatives are Gauss-Newton, with Z = [Rx, Ru] and W = diag(w) repeated over each
    term's rows: [Lx; Lu] = Zᵀ W Ar and [[Lxx, Lxu], [Lux, Luu]] = Zᵀ W Arr Z (the
    residuals' second derivatives are dropped). With ``exact_hessian=True`` the Hessian is
    exact: each term adds its residual's curvature Σ_i w Ar_i ∇²r_i
    (:meth:`Residual.calc_hessian_batch`, which every term's residual must then write).
    On a terminal node (u None) Lu, Lxu and Luu are zero. ``version`` counts the changes of the active terms; a stack laid out at
    another version is laid out anew when next used.
    """

    PAIRS = (("calc", "calc_batch"), ("calc_diff", "calc_diff_batch"))
    #: The phases a subclass wrote per node: they run whole as the node's reader.
    _node_forms: dict = {}

    def __init__(self, state: State, nu: int, exact_hessian: bool = False) -> None:
        self.state = as_instance(state, State, "state", "a ddpkit State")
        self.nu = as_count(nu, "nu", 0)
        self._terms: dict[str, CostTerm] = {}
        self.version = 0
        self._summary = (-1, frozenset(), False)
        self.exact_hessian = exact_hessian

    @property
    def exact_hessian(self) -> bool:
        """Whether calc_diff adds the residuals' curvature (the exact Hessian) to the
        Gauss-Newton one; setting True checks that every term's residual writes it."""
        return self._exact

    @exact_hessian.setter
    def exact_hessian(self, value: bool) -> None:
        if value:
            for term in self._terms.values():
                _require_hessian(term.residual)
        self._exact = bool(value)

    @property
    def terms(self) -> MappingProxyType:
        """The terms by name, in the order they were added (read-only; use add / remove)."""
        return MappingProxyType(self._terms)

    def _summarise(self) -> tuple:
        if self._summary[0] != self.version:
            active = self._active()
            self._summary = (self.version,
                             frozenset().union(*(t.residual.needs for t in active)),
                             bool(self._node_forms)
                             or any(t.residual.reads_pinocchio for t in active))
        return self._summary

    @property
    def needs(self) -> frozenset:
        """The kinematics the node must compute: the union over active terms."""
        return self._summarise()[1]

    @property
    def frames_in_loop(self) -> bool:
        """True when some active term reads ``rdata.pinocchio`` itself (it is written per
        node): the node must then call ``pin.updateFramePlacements`` in its loop."""
        return self._summarise()[2]

    def add(self, name: str, residual: Residual, weight: float = 1.0,
            activation: Activation | None = None, active: bool = True) -> CostTerm:
        """Add the term ``weight · activation(residual)``; activation defaults to ½‖r‖²."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        if name in self._terms:
            raise ValueError(f"name: a cost term named {name!r} exists already")
        as_instance(residual, Residual, "residual", "a ddpkit Residual")
        if (residual.state.nx, residual.state.ndx) != (self.state.nx, self.state.ndx):
            raise ValueError(f"residual: its state has (nx, ndx) = "
                             f"{(residual.state.nx, residual.state.ndx)}, the cost sum's "
                             f"{(self.state.nx, self.state.ndx)}")
        if residual.nu != self.nu:
            raise ValueError(f"residual: has nu = {residual.nu}, the cost sum nu = {self.nu}")
        if self._exact:
            _require_hessian(residual)
        if not residual.needs <= KINEMATICS:
            raise ValueError(f"residual: needs {sorted(residual.needs - KINEMATICS)}, not "
                             f"among the kinematics a node provides {sorted(KINEMATICS)}")
        weight = as_number(weight, "weight", strict=False, what="a finite number >= 0")
        activation = ActivationQuad(residual.nr) if activation is None else activation
        as_instance(activation, Activation, "activation", "a ddpkit Activation")
        if activation.nr != residual.nr:
            raise ValueError(f"activation: has nr = {activation.nr}, the residual nr = "
                             f"{residual.nr}")
        term = CostTerm(name, residual, weight, activation, bool(active), self)
        self._terms[name] = term
        self.version += 1
        return term

    def _term(self, name: str) -> CostTerm:
        if name not in self._terms:
            raise ValueError(f"name: no cost term named {name!r} (terms: {list(self._terms)})")
        return self._terms[name]

    def set_active(self, name: str, active: bool) -> None:
        """Switch the term ``name`` on or off."""
        self._term(name).active = bool(active)

    def remove(self, name: str) -> None:
        """Remove the term ``name``."""
        del self._terms[self._term(name).name]
        self.version += 1

    def _active(self) -> tuple:
        return tuple(term for term in self._terms.values() if term.active)

    # -- stacks ------------------------------------------------------------------------------

    def create_stack(self, n: int, pin_data: pin.Data | None = None) -> Stack:
        """Results of n nodes, whose residuals read ``pin_data`` (the node's workspace):
        ``cost`` (n,), ``g`` (n, nz) = [Lx; Lu] and ``H`` (n, nz, nz) with nz = ndx + nu,
        ``Lx`` ... ``Luu`` views of them, and the active terms' layout (module docstring)."""
        ndx, nz = self.state.ndx, self.state.ndx + self.nu
        stack = Stack(n, cost=(), g=(nz,), H=(nz, nz))
        g, H = stack.g, stack.H
        for name, view in (("Lx", g[:, :ndx]), ("Lu", g[:, ndx:]), ("Lxx", H[:, :ndx, :ndx]),
                           ("Lxu", H[:, :ndx, ndx:]), ("Luu", H[:, ndx:, ndx:])):
            stack.add(name, view)
        stack.pinocchio, stack.root = pin_data, stack
        self._lay_out(stack)
        return stack

    def create_data(self, pin_data: pin.Data | None = None) -> Row:
        """One node's data: a row of a stack of one."""
        return self.create_stack(1, pin_data).row(0)

    def _lay_out(self, stack: Stack) -> None:
        """The active terms' arrays (not g, H, cost: a dynamics model's stack shares them)."""
        active, n, ndx = self._active(), stack.n, self.state.ndx
        nr = sum(term.residual.nr for term in active)
        stack.add("r", (nr,))
        stack.add("Z", (nr, ndx + self.nu))
        stack.add("Rx", stack.Z[:, :, :ndx])
        stack.add("Ru", stack.Z[:, :, ndx:])
        stack.add("Ar", (nr,))
        stack.add("Arr", (nr, nr))
        stack.add("Arr_diag", stack.Arr.reshape(n, nr * nr)[:, ::nr + 1])  # a view
        stack.add("a", (len(active),))
        stack.add("term_cost", (len(active),))
        by_name, start = {}, 0
        kept = _node_references(stack)
        for j, term in enumerate(active):
            rows = slice(start, start + term.residual.nr)
            start = rows.stop
            rstack = term.residual.create_stack(n, stack.pinocchio, r=stack.r[:, rows],
                                                Rx=stack.Rx[:, rows], Ru=stack.Ru[:, rows])
            if kept.get(term.name, (None,))[0] is term.residual:
                rstack.reference[:] = kept[term.name][1]
            astack = term.activation.create_stack(n, a=stack.a[:, j], Ar=stack.Ar[:, rows],
                                                  Arr=stack.Arr[:, rows, rows])
            by_name[term.name] = Stack(n, cost=stack.term_cost[:, j], residual=rstack,
                                       activation=astack)
        stack.add("terms", _Terms(n, by_name))
        stack.residuals = {term.name: term.residual for term in active}
        stack.layout, stack.version = active, self.version
        stack.diagonal = all(term.activation.diagonal_hessian for term in active)
        stack.nr_terms = np.array([term.residual.nr for term in active], dtype=int)
        self._index(stack)

    def _index(self, stack: Stack) -> None:
        """``stack``'s plan (term, residual stack, activation stack) and readers, bound once."""
        stack.plan, term_read = [], ([], [])
        for term in stack.layout:
            tstack, residual = stack.terms.by_name[term.name], term.residual
            stack.plan.append((term, tstack.residual, tstack.activation))
            rows = tstack.residual.nodes
            if residual.reads_in_loop[0]:
                term_read[0].append((residual.read_calc, rows))
            if residual.reads_in_loop[1] and not residual.constant_jacobians:
                term_read[1].append((residual.read_calc_diff, rows))
        stack.term_read = dict(zip(PHASES, term_read))
        stack.read = dict(stack.term_read)
        for phase, node in self._node_forms.items():
            stack.read[phase] = [(lambda row, i, xs, us, pin_data, node=node:
                                  node(self, row, xs[i], None if us is None else us[i]),
                                  stack.nodes)]
        stack.indexed = stack

    def _sync(self, stack: Stack) -> None:
        """Lay ``stack`` out anew if the active terms changed (a view: its root, then again)."""
        if stack.version != self.version:
            root = stack.root
            if root is stack:
                self._lay_out(stack)
                return
            self._sync(root)
            start = (stack.cost.__array_interface__["data"][0]
                     - root.cost.__array_interface__["data"][0]) // root.cost.strides[0]
            stack.__dict__.update(root.rows(start, start + stack.n).__dict__)
        if stack.indexed is not stack:  # a view made by Stack.rows: its own rows
            self._index(stack)

    def readers(self, stack: Stack, phase: str) -> list:
        """The readers of ``phase`` ("calc" or "calc_diff"): ``(fn, rows)`` pairs, to call as
        ``fn(rows[i], i, xs, us, pin_data)`` right after node i's Pinocchio calls."""
        self._sync(stack)
        return stack.read[phase]

    def body_readers(self, stack: Stack, phase: str) -> list | None:
        """The terms' batch readers of ``phase`` on a free body's compiled kinematics:
        ``(read_body, residual stack)`` pairs, to call as ``read_body(rstack, phase, body)``
        in place of :meth:`readers`; None when some term reads Pinocchio's workspace
        itself (the node then keeps Pinocchio's loop)."""
        self._sync(stack)
        if self._node_forms:
            return None
        k, out = PHASES.index(phase), []
        for term, rstack, _ in stack.plan:
            residual = term.residual
            if not residual.reads_in_loop[k] or (k == 1 and residual.constant_jacobians):
                continue
            if residual.read_body is None:
                return None
            out.append((residual.read_body, rstack))
        return out

    # -- evaluation --------------------------------------------------------------------------

    def _run(self, phase: str, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
             read: bool) -> np.ndarray:
        """The readers of ``phase`` on every node when ``read``, then every active term's
        batch form; returns the term weights (read each time: a user may change them)."""
        self._sync(stack)
        if read:
            pin_data = stack.pinocchio
            for i in range(stack.n):
                for fn, rows in stack.term_read[phase]:
                    fn(rows[i], i, xs, us, pin_data)
        weights, batch = np.empty(len(stack.plan)), phase + "_batch"
        for j, (term, rstack, astack) in enumerate(stack.plan):
            if phase == "calc" or not term.residual.constant_jacobians:
                getattr(term.residual, batch)(rstack, xs, us)
            getattr(term.activation, batch)(astack, rstack.r)
            weights[j] = term.weight
        return weights

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                   read: bool = True) -> None:
        """``stack.cost`` and the terms' costs and residuals at states ``xs`` (n, nx) and
        controls ``us`` (n, nu) or None; ``read=False`` when the caller's node loop ran
        :meth:`readers`."""
        weights = self._run("calc", stack, xs, us, read)
        np.multiply(stack.a, weights, out=stack.term_cost)
        stack.term_cost.sum(axis=1, out=stack.cost)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                        read: bool = True) -> None:
        """``stack.g`` and ``stack.H`` (so Lx ... Luu), after :meth:`calc_batch` at the same
        points; ``read`` as there."""
        weights = self._run("calc_diff", stack, xs, us, read)
        Z, Ar, H, g = stack.Z, stack.Ar, stack.H, stack.g
        if stack.diagonal:
            _gauss_newton_diagonal(Z, weights, stack.nr_terms, Ar, stack.Arr_diag, H, g)
        else:
            w = np.repeat(weights, stack.nr_terms)
            ZT = Z.transpose(0, 2, 1)
            np.matmul(ZT, np.matmul(w[:, None] * stack.Arr, Z), out=H)
            np.matmul(ZT, (w * Ar)[:, :, None], out=g[:, :, None])
        if self._exact:
            self._add_curvature(stack, xs, us, weights, H)
        if us is None:
            stack.Lu[:], stack.Lxu[:], stack.Luu[:] = 0.0, 0.0, 0.0

    @property
    def has_curvature(self) -> bool:
        """Whether every term's residual writes its curvature (:meth:`curvature_batch`)."""
        return all(term.residual.has_hessian for term in self._terms.values())

    def curvature_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                        H: np.ndarray) -> None:
        """Add to ``H`` (n, ndx + nu, ndx + nu), or its x block when ``us`` is None, the
        curvature that the Gauss-Newton Hessian drops, Σ over active terms of
        w Σ_i Ar_i ∇²r_i, after :meth:`calc_diff_batch` at the same points (exact DDP's
        cost part; every term's residual must write it, :attr:`has_curvature`)."""
        self._sync(stack)
        weights = np.array([term.weight for term, _, _ in stack.plan])
        self._add_curvature(stack, xs, us, weights, H)

    @staticmethod
    def _add_curvature(stack: Stack, xs, us, weights, H) -> None:
        for j, (term, rstack, astack) in enumerate(stack.plan):
            term.residual.calc_hessian_batch(rstack, xs, us, weights[j] * astack.Ar, H)

    def _node(self, cdata: Row) -> Stack:
        """``cdata``'s node as a stack of one (its stack laid out first)."""
        self._sync(cdata.stack)
        return cdata.one()

    calc = _node_form(calc_batch)
    calc_diff = _node_form(calc_diff_batch)

    @classmethod
    def defined(cls, written: frozenset) -> None:
        forms = dict(cls._node_forms)
        for node, batch in cls.PAIRS:
            if node in written:  # runs whole as the node's reader, in the loop
                forms[node] = cls.__dict__[node]
                setattr(cls, batch, _loop_unless_read(cls.__dict__[node]))
            elif batch in written:
                forms.pop(node, None)
                setattr(cls, node, _node_form(cls.__dict__[batch]))
        cls._node_forms = forms


def _node_references(stack: Stack) -> dict:
    """{term name: (residual, its nodes' references)} of the terms of ``stack``'s last
    layout whose residuals keep references per node: a new layout keeps them for the
    terms that keep their residual (set per node, they are not the residual's own)."""
    if "terms" not in stack.__dict__:
        return {}
    return {name: (residual, stack.terms.by_name[name].residual.reference)
            for name, residual in stack.residuals.items()
            if residual.reference_attribute is not None}


def _require_hessian(residual: Residual) -> None:
    if not residual.has_hessian:
        raise ValueError(f"residual: {type(residual).__name__} writes no calc_hessian_batch, "
                         "which a cost sum with exact_hessian=True needs")


def _loop_unless_read(node):
    """The batch form of a per-node phase: a loop over the nodes, unless read=False (the
    caller's node loop ran it as the reader)."""
    def batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
              read: bool = True) -> None:
        if read:
            for i, row in enumerate(stack.nodes):
                node(self, row, xs[i], None if us is None else us[i])
    batch.__doc__ = f"The batch form of :meth:`{node.__name__}` (see readers)."
    return batch


@njit(cache=True, error_model="numpy")
def _gauss_newton_diagonal(Z, weights, nr_terms, Ar, Arr_diag, H, g):
    """The Gauss-Newton sums of n nodes with diagonal activation Hessians: H[i] = Zᵀ W Z
    and g[i] = Zᵀ w Ar[i] with Z = Z[i] = [Rx, Ru] (nr, nz), W = diag(w Arr_diag[i]) and w
    the term weights repeated over their ``nr_terms`` rows. Each residual row adds only
    the products of its non-zero entries a to the row a of H's lower triangle (a state or
    control residual row has one; the row's sum runs over contiguous columns, so it
    vectorises); a row of zero weight (a barrier's inactive row) adds nothing. H's upper
    triangle is mirrored from the lower one."""
    n, nr, nz = Z.shape
    for i in range(n):
        for a in range(nz):
            g[i, a] = 0.0
            for b in range(a + 1):
                H[i, a, b] = 0.0
        r = 0
        for t in range(weights.shape[0]):
            w = weights[t]
            for _ in range(nr_terms[t]):
                wa, wd = w * Ar[i, r], w * Arr_diag[i, r]
                if wa == 0.0 and wd == 0.0:  # adds nothing (a barrier's inactive row)
                    r += 1
                    continue
                for a in range(nz):
                    za = Z[i, r, a]
                    if za != 0.0:
                        g[i, a] += za * wa
                        zd = za * wd
                        for b in range(a + 1):  # zero entries add zeros
                            H[i, a, b] += zd * Z[i, r, b]
                r += 1
        for a in range(nz):
            for b in range(a):
                H[i, b, a] = H[i, a, b]
