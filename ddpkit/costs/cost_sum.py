"""A sum of named, weighted cost terms l(x, u) = Σ_i w_i a_i(r_i(x, u)), with Gauss-Newton
derivatives."""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from ddpkit.costs.activation import Activation, ActivationData, ActivationQuad
from ddpkit.costs.residual import KINEMATICS, Residual, ResidualData, check_count, check_state
from ddpkit.state import State


@dataclass(eq=False)  # terms compare by identity: a CostSumData's layout is a tuple of them
class CostTerm:
    """One term of a :class:`CostSum`: cost = weight · activation(residual(x, u))."""

    name: str
    residual: Residual
    weight: float
    activation: Activation
    active: bool = True


class CostTermData:
    """Per-node results of one term: ``cost``, and the residual's and activation's data."""

    def __init__(self, term: CostTerm, pin_data: pin.Data | None) -> None:
        self.term = term  # the term these data were made for (a re-added name gets new data)
        self.residual: ResidualData = term.residual.create_data(pin_data)
        self.activation: ActivationData = term.activation.create_data()
        self.cost = 0.0


class CostSumData:
    """Per-node results of a :class:`CostSum`: ``cost``, Lx Lu Lxx Lxu Luu, ``terms`` by name.

    The active terms' r, Rx, Ru, Ar, Arr are views into stacked arrays (``Arr`` block
    diagonal), so the Gauss-Newton sums are a few products on whole stacks rather than a
    few per term: residuals and activations must write their arrays in place.
    """

    def __init__(self, costs: CostSum, pin_data: pin.Data | None) -> None:
        ndx, nu = costs.state.ndx, costs.nu
        self.ndx, self.nu = ndx, nu
        self.cost = 0.0
        self.Lx = np.zeros(ndx)
        self.Lu = np.zeros(nu)
        self.Lxx = np.zeros((ndx, ndx))
        self.Lxu = np.zeros((ndx, nu))
        self.Luu = np.zeros((nu, nu))
        self.pinocchio = pin_data
        self.terms = {name: CostTermData(term, pin_data) for name, term in costs.terms.items()}
        self.layout: tuple = ()  # the active terms the stacks below are laid out for
        self.rows: list = []  # (term, term data, rows of the stacks) for each active term
        self.r, self.Ar, self.w = np.zeros(0), np.zeros(0), np.zeros(0)
        self.Rx, self.Ru, self.Arr = np.zeros((0, ndx)), np.zeros((0, nu)), np.zeros((0, 0))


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
        return frozenset().union(*(t.residual.needs for t in self._terms.values() if t.active))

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

    def create_data(self, pin_data: pin.Data | None = None) -> CostSumData:
        """A fresh data object for one node, whose residuals read ``pin_data``."""
        return CostSumData(self, pin_data)

    def _sync(self, cdata: CostSumData) -> list:
        """``cdata.rows`` for the current active terms, laid out anew if they changed."""
        active = tuple(term for term in self._terms.values() if term.active)
        if active != cdata.layout:
            self._stack(cdata, active)
        return cdata.rows

    def _stack(self, cdata: CostSumData, active: tuple) -> None:
        """Lay ``cdata``'s stacks out for ``active`` and rebind those terms' arrays to views."""
        cdata.terms = {name: tdata for name, tdata in cdata.terms.items()
                       if self._terms.get(name) is tdata.term}  # drop removed terms
        nr = sum(term.residual.nr for term in active)
        cdata.r, cdata.Ar, cdata.w = np.zeros(nr), np.zeros(nr), np.zeros(nr)
        cdata.Rx, cdata.Ru = np.zeros((nr, cdata.ndx)), np.zeros((nr, cdata.nu))
        cdata.Arr = np.zeros((nr, nr))
        cdata.rows = []
        start = 0
        for term in active:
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
                                      (tdata.activation, "Arr", cdata.Arr[rows, rows])):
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
            tdata.cost = term.weight * tdata.activation.a
            cost += tdata.cost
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
