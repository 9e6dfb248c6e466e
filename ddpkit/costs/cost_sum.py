"""A sum of named, weighted cost terms l(x, u) = Σ_i w_i a_i(r_i(x, u)), with Gauss-Newton
derivatives.

A run of nodes is evaluated at once on a :class:`CostSumBatch`: each residual and
activation fills its rows of the stacks r (n, nr), [Rx, Ru] (n, nr, ndx + nu), Ar, Arr for
all nodes (vectorised where it can, node by node for Pinocchio's per-frame queries), and the
Gauss-Newton sums of all nodes are two batched products. The per-term and per-node values
(``cost``, ``a``, r, Rx...) stay readable in every node's data, which are views.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pinocchio as pin
from numba import njit

from ddpkit._slots import ScalarSlot
from ddpkit.costs.activation import Activation, ActivationData, ActivationQuad
from ddpkit.costs.residual import KINEMATICS, Residual, ResidualData, check_count, check_state
from ddpkit.state import State, bind_rows

#: Bumped whenever some cost sum may have changed its active terms (add, remove, a term's
#: ``active`` set): data laid out at the current epoch need no check of their layout.
_EPOCH = [0]


def _bump_epoch() -> None:
    _EPOCH[0] += 1


@dataclass(eq=False)  # terms compare by identity: a CostSumData's layout is a tuple of them
class CostTerm:
    """One term of a :class:`CostSum`: cost = weight · activation(residual(x, u))."""

    name: str
    residual: Residual
    weight: float
    activation: Activation
    active: bool = True

    def __setattr__(self, name: str, value) -> None:
        object.__setattr__(self, name, value)
        if name in ("active", "residual", "activation"):
            _bump_epoch()


class CostTermData:
    """Per-node results of one term: ``cost``, and the residual's and activation's data.

    ``cost`` is stored in a one-element array that a batch of nodes may rebind to a view
    into its stacks (as the residual's and activation's arrays).
    """

    def __init__(self, term: CostTerm, pin_data: pin.Data | None) -> None:
        self.term = term  # the term these data were made for (a re-added name gets new data)
        self.residual: ResidualData = term.residual.create_data(pin_data)
        self.activation: ActivationData = term.activation.create_data()
        self._cost = np.zeros(1)

    cost = ScalarSlot()


class CostSumData:
    """Per-node results of a :class:`CostSum`: ``cost``, Lx Lu Lxx Lxu Luu, ``terms`` by name.

    The active terms' r, Rx, Ru, Ar, Arr are views into stacked arrays (``Arr`` block
    diagonal), so the Gauss-Newton sums are a few products on whole stacks rather than a
    few per term: residuals and activations must write their arrays in place.
    """

    def __init__(self, costs: CostSum, pin_data: pin.Data | None) -> None:
        ndx, nu = costs.state.ndx, costs.nu
        self.ndx, self.nu = ndx, nu
        self._cost = np.zeros(1)
        self.Lx = np.zeros(ndx)
        self.Lu = np.zeros(nu)
        self.Lxx = np.zeros((ndx, ndx))
        self.Lxu = np.zeros((ndx, nu))
        self.Luu = np.zeros((nu, nu))
        self.pinocchio = pin_data
        self.terms = {name: CostTermData(term, pin_data) for name, term in costs.terms.items()}
        self.layout: tuple = ()  # the active terms the stacks below are laid out for
        self.epoch = -1  # the value of _EPOCH when the layout was last checked
        self.rows: list = []  # (term, term data, rows of the stacks) for each active term
        self.r, self.Ar, self.w = np.zeros(0), np.zeros(0), np.zeros(0)
        self.Rx, self.Ru, self.Arr = np.zeros((0, ndx)), np.zeros((0, nu)), np.zeros((0, 0))

    cost = ScalarSlot()


class CostSumBatch:
    """The stacked results of a run of nodes' :class:`CostSumData`, made by
    :meth:`CostSum.create_batch`: each node's data hold views into these stacks.

    With nz = ndx + nu and nr the active terms' residual rows: ``r`` (n, nr), ``Z``
    (n, nr, nz) = [Rx, Ru], ``Ar`` (n, nr), ``Arr`` (n, nr, nr) (block diagonal), ``a`` and
    ``term_cost`` (n, n_terms), ``cost`` (n,), ``g`` (n, nz) = [Lx; Lu] and ``H``
    (n, nz, nz) = [[Lxx, Lxu], [Lux, Luu]]. ``Lx`` ... ``Luu`` are views of g and H.
    """

    def __init__(self, costs: CostSum, cdatas: list) -> None:
        self.costs = costs
        self.cdatas = list(cdatas)
        self.n = len(self.cdatas)
        ndx, nu = costs.state.ndx, costs.nu
        self.ndx, self.nu = ndx, nu
        n, nz = self.n, ndx + nu
        self.cost = np.zeros(n)
        self.g = np.zeros((n, nz))
        self.H = np.zeros((n, nz, nz))
        self.Lx, self.Lu = self.g[:, :ndx], self.g[:, ndx:]
        self.Lxx, self.Lxu, self.Luu = self.H[:, :ndx, :ndx], self.H[:, :ndx, ndx:], \
            self.H[:, ndx:, ndx:]
        self.layout: tuple | None = None
        self.epoch = -1
        for name, stack in (("_cost", self.cost.reshape(n, 1)), ("Lx", self.Lx),
                            ("Lu", self.Lu), ("Lxx", self.Lxx), ("Lxu", self.Lxu),
                            ("Luu", self.Luu)):
            bind_rows(self.cdatas, name, stack)


class CostSum:
    """l(x, u) = Σ over active terms of w · a(r(x, u)), in the order the terms were added.

    Derivatives are Gauss-Newton: Lx = Σ w Rxᵀ Ar, Lxx = Σ w Rxᵀ Arr Rx, Lxu = Σ w Rxᵀ Arr Ru,
    Lu = Σ w Ruᵀ Ar, Luu = Σ w Ruᵀ Arr Ru (the residuals' second derivatives are dropped).
    On a terminal node (u is None) Lu, Lxu and Luu stay zero.
    """

    def __init__(self, state: State, nu: int) -> None:
        self.state = check_state(state)
        self.nu = check_count(nu, "nu", 0)
        self._terms: dict[str, CostTerm] = {}

    @property
    def terms(self) -> MappingProxyType:
        """The terms by name, in the order they were added (read-only; use add / remove)."""
        return MappingProxyType(self._terms)

    @property
    def needs(self) -> frozenset:
        """The kinematics the node must compute: the union over active terms."""
        cached = self.__dict__.get("_needs")
        if cached is None or cached[0] != _EPOCH[0]:
            needs = frozenset().union(*(t.residual.needs for t in self._terms.values()
                                        if t.active))
            cached = self._needs = (_EPOCH[0], needs)
        return cached[1]

    def add(self, name: str, residual: Residual, weight: float = 1.0,
            activation: Activation | None = None, active: bool = True) -> CostTerm:
        """Add the term ``weight · activation(residual)``; activation defaults to ½‖r‖²."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        if name in self._terms:
            raise ValueError(f"name: a cost term named {name!r} exists already")
        if not isinstance(residual, Residual):
            raise ValueError(f"residual: expected a ddpkit Residual, got "
                             f"{type(residual).__name__}")
        if (residual.state.nx, residual.state.ndx) != (self.state.nx, self.state.ndx):
            raise ValueError(f"residual: its state has (nx, ndx) = "
                             f"{(residual.state.nx, residual.state.ndx)}, the cost sum's "
                             f"{(self.state.nx, self.state.ndx)}")
        if residual.nu != self.nu:
            raise ValueError(f"residual: has nu = {residual.nu}, the cost sum nu = {self.nu}")
        if not residual.needs <= KINEMATICS:
            raise ValueError(f"residual: needs {sorted(residual.needs - KINEMATICS)}, not "
                             f"among the kinematics a node provides {sorted(KINEMATICS)}")
        try:
            weight = float(weight)
        except (TypeError, ValueError):
            raise ValueError(f"weight: expected a number, got {weight!r}") from None
        if not (math.isfinite(weight) and weight >= 0):
            raise ValueError(f"weight: expected a finite number >= 0, got {weight!r}")
        activation = ActivationQuad(residual.nr) if activation is None else activation
        if not isinstance(activation, Activation):
            raise ValueError(f"activation: expected a ddpkit Activation, got "
                             f"{type(activation).__name__}")
        if activation.nr != residual.nr:
            raise ValueError(f"activation: has nr = {activation.nr}, the residual nr = "
                             f"{residual.nr}")
        term = CostTerm(name, residual, weight, activation, bool(active))
        self._terms[name] = term
        _bump_epoch()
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
        _bump_epoch()

    def create_data(self, pin_data: pin.Data | None = None) -> CostSumData:
        """A fresh data object for one node, whose residuals read ``pin_data``."""
        return CostSumData(self, pin_data)

    def _active(self) -> tuple:
        return tuple(term for term in self._terms.values() if term.active)

    def _sync(self, cdata: CostSumData) -> list:
        """``cdata.rows`` for the current active terms, laid out anew if they changed."""
        if cdata.epoch != _EPOCH[0]:
            active = self._active()
            if active != cdata.layout:
                self._stack(cdata, active)
            cdata.epoch = _EPOCH[0]
        return cdata.rows

    def _stack(self, cdata: CostSumData, active: tuple) -> None:
        """Lay ``cdata``'s stacks out for ``active`` and rebind those terms' arrays to views."""
        cdata.terms = {name: tdata for name, tdata in cdata.terms.items()
                       if self._terms.get(name) is tdata.term}  # drop removed terms
        nr = sum(term.residual.nr for term in active)
        cdata.r, cdata.Ar = np.zeros(nr), np.zeros(nr)
        cdata.Rx, cdata.Ru = np.zeros((nr, cdata.ndx)), np.zeros((nr, cdata.nu))
        cdata.Arr = np.zeros((nr, nr))
        a, term_cost = np.zeros(len(active)), np.zeros(len(active))
        cdata.w = np.zeros(nr)
        cdata.rows = []
        start = 0
        for j, term in enumerate(active):
            rows = slice(start, start + term.residual.nr)
            start = rows.stop
            tdata = cdata.terms.get(term.name)
            if tdata is None:  # a term added after create_data
                tdata = cdata.terms[term.name] = CostTermData(term, cdata.pinocchio)
            # Copy before rebinding: create_data wrote constant blocks calc_diff never rewrites.
            for owner, name, view in ((tdata.residual, "r", cdata.r[rows]),
                                      (tdata.residual, "Rx", cdata.Rx[rows]),
                                      (tdata.residual, "Ru", cdata.Ru[rows]),
                                      (tdata.activation, "Ar", cdata.Ar[rows]),
                                      (tdata.activation, "Arr", cdata.Arr[rows, rows]),
                                      (tdata.activation, "_a", a[j:j + 1]),
                                      (tdata, "_cost", term_cost[j:j + 1])):
                if name in ("_a", "_cost") and not hasattr(owner, name):
                    continue  # an activation data of its own kind keeps its ``a``
                view[...] = getattr(owner, name)
                setattr(owner, name, view)
            cdata.rows.append((term, tdata, rows))
        cdata.layout = active

    def calc(self, cdata: CostSumData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        """Fill ``cdata.cost`` and each active term's cost and residual."""
        cost = 0.0
        for term, tdata, _ in self._sync(cdata):
            term.residual.calc(tdata.residual, x, u)
            term.activation.calc(tdata.activation, tdata.residual.r)
            tdata.cost = c = term.weight * tdata.activation.a
            cost += c
        cdata.cost = cost

    def calc_diff(self, cdata: CostSumData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        """Fill Lx Lu Lxx Lxu Luu (after :meth:`calc` at the same point)."""
        w = cdata.w
        for term, tdata, rows in self._sync(cdata):
            term.residual.calc_diff(tdata.residual, x, u)
            term.activation.calc_diff(tdata.activation, tdata.residual.r)
            w[rows] = term.weight  # read each time: a user may change a term's weight
        wAr = w * cdata.Ar
        wArr = w[:, None] * cdata.Arr
        wArr_Rx = wArr @ cdata.Rx
        np.matmul(cdata.Rx.T, wAr, out=cdata.Lx)
        np.matmul(cdata.Rx.T, wArr_Rx, out=cdata.Lxx)
        if u is None:
            cdata.Lu[:], cdata.Lxu[:], cdata.Luu[:] = 0.0, 0.0, 0.0
            return
        np.matmul(cdata.Ru.T, wAr, out=cdata.Lu)
        np.matmul(wArr_Rx.T, cdata.Ru, out=cdata.Lxu)  # Rxᵀ W Arr Ru, as Arr is symmetric
        np.matmul(cdata.Ru.T, wArr @ cdata.Ru, out=cdata.Luu)

    # -- a run of nodes at once ------------------------------------------------------------

    def create_batch(self, cdatas: list) -> CostSumBatch:
        """Stacks for the nodes' data ``cdatas`` (made by :meth:`create_data`), which are
        rebound to views into them; pass the result to :meth:`calc_batch` and
        :meth:`calc_diff_batch`."""
        return CostSumBatch(self, cdatas)

    def _sync_batch(self, batch: CostSumBatch) -> list:
        """The batch's plan for the current active terms, its stacks laid out anew when
        they changed or some node was laid out elsewhere."""
        if batch.epoch != _EPOCH[0]:
            active = self._active()
            if active != batch.layout or any(c.layout is not batch.layout
                                             for c in batch.cdatas):
                self._stack_batch(batch, active)
            batch.epoch = _EPOCH[0]
        return batch.plan

    def _stack_batch(self, batch: CostSumBatch, active: tuple) -> None:
        """Lay the batch's stacks out for ``active``: every node's data as :meth:`_stack`
        lays them out, with views into the batch's stacks."""
        n, ndx, nu, cdatas = batch.n, batch.ndx, batch.nu, batch.cdatas
        nr, nt = sum(term.residual.nr for term in active), len(active)
        batch.r, batch.Ar = np.zeros((n, nr)), np.zeros((n, nr))
        batch.Z = np.zeros((n, nr, ndx + nu))
        batch.Rx, batch.Ru = batch.Z[:, :, :ndx], batch.Z[:, :, ndx:]
        batch.Arr = np.zeros((n, nr, nr))
        batch.Arr_diag = batch.Arr.reshape(n, nr * nr)[:, ::nr + 1]  # a view
        batch.a, batch.term_cost = np.zeros((n, nt)), np.zeros((n, nt))
        for name, stack in (("r", batch.r), ("Ar", batch.Ar), ("Rx", batch.Rx),
                            ("Ru", batch.Ru), ("Arr", batch.Arr)):
            for cdata, row in zip(cdatas, stack):
                setattr(cdata, name, row)
        batch.plan = []
        start = 0
        for j, term in enumerate(active):
            rows = slice(start, start + term.residual.nr)
            start = rows.stop
            tdatas = []
            for cdata in cdatas:
                tdata = cdata.terms.get(term.name)
                if tdata is None or tdata.term is not term:  # added after create_data
                    tdata = cdata.terms[term.name] = CostTermData(term, cdata.pinocchio)
                tdatas.append(tdata)
            rdatas, adatas = [t.residual for t in tdatas], [t.activation for t in tdatas]
            # Copy before rebinding: create_data wrote constant blocks calc_diff never rewrites.
            bind_rows(rdatas, "r", batch.r[:, rows])
            bind_rows(rdatas, "Rx", batch.Rx[:, rows])
            bind_rows(rdatas, "Ru", batch.Ru[:, rows])
            bind_rows(adatas, "Ar", batch.Ar[:, rows])
            bind_rows(adatas, "Arr", batch.Arr[:, rows, rows])
            if all(hasattr(a, "_a") for a in adatas):
                bind_rows(adatas, "_a", batch.a[:, j:j + 1])
            bind_rows(tdatas, "_cost", batch.term_cost[:, j:j + 1])
            batch.plan.append((term, rows, rdatas, adatas))
        rows_of = [plan[1] for plan in batch.plan]
        for i, cdata in enumerate(cdatas):
            cdata.terms = {name: tdata for name, tdata in cdata.terms.items()
                           if self._terms.get(name) is tdata.term}  # drop removed terms
            cdata.w = np.zeros(nr)
            cdata.rows = [(term, cdata.terms[term.name], rows)
                          for term, rows in zip(active, rows_of)]
            cdata.layout = active  # this very tuple, for _sync_batch's identity test
            cdata.epoch = _EPOCH[0]
        batch.layout = active
        # One shared pin.Data may serve every node when no term reads the node's own; the
        # hooks that read a node's kinematics, right after them (see node_readers).
        batch.shared = all(term.residual.shares_data for term in active)
        batch.readers = tuple(
            [(getattr(term.residual, hook), rdatas) for term, _, rdatas, _ in batch.plan
             if getattr(type(term.residual), hook) is not getattr(Residual, hook)]
            for hook in ("read_kinematics", "read_derivatives"))
        batch.diagonal = all(term.activation.diagonal_hessian for term in active)
        batch.nr_terms = np.array([term.residual.nr for term in active], dtype=int)

    def node_readers(self, batch: CostSumBatch) -> tuple[list, list] | None:
        """For a caller that computes the kinematics of the batch's nodes one after the
        other in one shared ``pin.Data``: the active terms' hooks ``(read, rdatas)`` to
        call as ``read(rdatas[i], pin_data)`` right after node i's kinematics for calc
        (first list) and for calc_diff (second list); then :meth:`calc_batch` and
        :meth:`calc_diff_batch` with ``read=False``. None when some active term reads the
        node's own ``pin.Data`` (:attr:`~ddpkit.costs.residual.Residual.shares_data`) or a
        subclass redefines calc or calc_diff."""
        self._sync_batch(batch)
        if type(self).calc is not CostSum.calc or type(self).calc_diff is not CostSum.calc_diff:
            return None  # a subclass's own calc runs node by node on the nodes' data
        return batch.readers if batch.shared else None

    @staticmethod
    def _read_own(readers: list) -> None:
        """The hooks of ``readers`` on each node's own pin.Data."""
        for read, rdatas in readers:
            for rdata in rdatas:
                read(rdata, rdata.pinocchio)

    def calc_batch(self, batch: CostSumBatch, xs: np.ndarray, us: np.ndarray | None,
                   read: bool = True) -> None:
        """:meth:`calc` on every node of ``batch`` at states ``xs`` (n, nx) and controls
        ``us`` (n, nu) or None: fills ``batch.cost``, the terms' costs and residuals.
        ``read=False``: the caller has run the hooks of :meth:`node_readers`."""
        if type(self).calc is not CostSum.calc:  # a subclass's own calc: node by node
            for i, cdata in enumerate(batch.cdatas):
                self.calc(cdata, xs[i], None if us is None else us[i])
                batch.cost[i] = cdata.cost
            return
        plan = self._sync_batch(batch)
        if read:
            self._read_own(batch.readers[0])
        r, a = batch.r, batch.a
        weights = np.empty(len(plan))
        for j, (term, rows, rdatas, adatas) in enumerate(plan):
            term.residual.calc_batch(rdatas, xs, us, r[:, rows])
            term.activation.calc_batch(adatas, r[:, rows], a[:, j])
            weights[j] = term.weight
        np.multiply(a, weights, out=batch.term_cost)
        batch.term_cost.sum(axis=1, out=batch.cost)

    def calc_diff_batch(self, batch: CostSumBatch, xs: np.ndarray,
                        us: np.ndarray | None, read: bool = True) -> None:
        """:meth:`calc_diff` on every node of ``batch`` (after :meth:`calc_batch` at the
        same points): fills ``batch.g`` and ``batch.H``, hence each node's Lx ... Luu.
        ``read=False``: the caller has run the hooks of :meth:`node_readers`."""
        if type(self).calc_diff is not CostSum.calc_diff:
            for i, cdata in enumerate(batch.cdatas):
                self.calc_diff(cdata, xs[i], None if us is None else us[i])
                for name in ("Lx", "Lu", "Lxx", "Lxu", "Luu"):
                    getattr(batch, name)[i] = getattr(cdata, name)
            return
        plan = self._sync_batch(batch)
        if read:
            self._read_own(batch.readers[1])
        r, Ar, Arr, Rx, Ru = batch.r, batch.Ar, batch.Arr, batch.Rx, batch.Ru
        weights = np.empty(len(plan))
        for j, (term, rows, rdatas, adatas) in enumerate(plan):
            residual = term.residual
            if not residual.constant_jacobians:
                residual.calc_diff_batch(rdatas, xs, us, Rx[:, rows], Ru[:, rows])
            term.activation.calc_diff_batch(adatas, r[:, rows], Ar[:, rows], Arr[:, rows, rows])
            weights[j] = term.weight
        Z = batch.Z
        if batch.diagonal:
            _gauss_newton_diagonal(Z, weights, batch.nr_terms, Ar, batch.Arr_diag, batch.H,
                                   batch.g)
        else:
            w = np.repeat(weights, batch.nr_terms)
            ZT = Z.transpose(0, 2, 1)
            np.matmul(ZT, np.matmul(w[:, None] * Arr, Z), out=batch.H)
            np.matmul(ZT, (w * Ar)[:, :, None], out=batch.g[:, :, None])
        if us is None:
            batch.Lu[:], batch.Lxu[:], batch.Luu[:] = 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def _gauss_newton_diagonal(Z, weights, nr_terms, Ar, Arr_diag, H, g):
    """The Gauss-Newton sums of n nodes with diagonal activation Hessians: H[i] = Zᵀ W Z
    and g[i] = Zᵀ w Ar[i] with Z = Z[i] = [Rx, Ru] (nr, nz), W = diag(w Arr_diag[i]) and w
    the term weights repeated over their ``nr_terms`` rows. Each residual row adds only
    the products of its non-zero entries (a state or control residual row has one), and
    H's upper triangle is mirrored from the lower one."""
    n, nr, nz = Z.shape
    nonzero = np.empty(nz, np.int64)
    for i in range(n):
        for a in range(nz):
            g[i, a] = 0.0
            for b in range(a + 1):
                H[i, a, b] = 0.0
        r = 0
        for t in range(weights.shape[0]):
            w = weights[t]
            for _ in range(nr_terms[t]):
                m = 0
                for a in range(nz):
                    if Z[i, r, a] != 0.0:
                        nonzero[m] = a
                        m += 1
                wa, wd = w * Ar[i, r], w * Arr_diag[i, r]
                for p in range(m):
                    a = nonzero[p]
                    za = Z[i, r, a]
                    g[i, a] += za * wa
                    zd = za * wd
                    for q in range(p + 1):
                        b = nonzero[q]
                        H[i, a, b] += zd * Z[i, r, b]
                r += 1
        for a in range(nz):
            for b in range(a):
                H[i, b, a] = H[i, a, b]
