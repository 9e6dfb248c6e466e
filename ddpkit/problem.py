"""The shooting problem: N running nodes and a terminal node, with stacked derivatives.

The problem owns every node's results as arrays stacked over the horizon (``Fx`` of shape
(N, ndx, ndx), ``Lx`` of shape (N+1, ndx), ...). Each run of consecutive nodes that share
one model object is one of that model's stacks, made of views into the problem's arrays,
and each node's data is a row of it: a solver reads whole arrays, a model writes its run.

Nodes may have different control sizes (an impulse node of a gait has none). The stacks
are then ``nu = max_k nu_k`` wide and node k's model sees the first ``nu_k`` columns; the
rest is padding that no model writes: zero controls, zero derivatives, and a unit Luu so
that the backward pass's Quu stays positive definite with k = 0 and K = 0 there. Such a
problem takes and gives Crocoddyl-style lists of controls (a node's own size, an empty
vector at an impulse node) as well as padded (N, nu) arrays.

The nodes' constraints ``lb_k <= g_k(x_k, u_k) <= ub_k`` (each model's
:class:`~ddpkit.ConstraintSet`) are stacked the same way: ``g`` (N+1, ng), ``Gx``
(N+1, ng, ndx), ``Gu`` (N, ng, nu) and their bounds ``g_lb``, ``g_ub`` with
``ng = max_k ng_k``; a node's padding rows are bounded by (-inf, inf), so they never bind.

Nodes that differ only in their costs' references (a moving target) may share one model,
so one stack: :meth:`ShootingProblem.set_reference` gives a node its own reference, kept
in its row of the residual's stack (the model's own ``create_data`` has the model's).
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np

from ddpkit._checks import as_trajectory, as_vector
from ddpkit.action import ActionModel
from ddpkit.costs.cost_sum import CostSum
from ddpkit.stack import Row, Stack


class ShootingProblem:
    """``min sum_k l_k(x_k, u_k) + l_N(x_N)`` s.t. ``x_{k+1} = f_k(x_k, u_k)``, x_0 given.

    Parameters
    ----------
    x0: the initial state (size nx, on the state's manifold).
    running_models: N action models, one per running node (the same object may repeat).
    terminal_model: the terminal node's model, evaluated with ``u = None``.
    """

    def __init__(self, x0, running_models: Sequence[ActionModel],
                 terminal_model: ActionModel) -> None:
        self.running_models, self.terminal_model = _check_models(running_models, terminal_model)
        first = self.running_models[0]
        self.state = first.state
        self.N = len(self.running_models)
        #: Each running node's number of controls; ``nu`` is the largest, the stacks' width.
        self.nus = np.array([m.nu for m in self.running_models], dtype=int)
        self.nx, self.ndx, self.nu = self.state.nx, self.state.ndx, int(self.nus.max())
        #: True when every node has ``nu`` controls (controls are then plain (N, nu) arrays).
        self.uniform_nu = bool((self.nus == self.nu).all())
        #: Each node's number of constraint rows (N+1, the terminal last); ``ng`` the largest.
        self.ngs = np.array([m.ng for m in self.running_models + [self.terminal_model]],
                            dtype=int)
        self.ng = int(self.ngs.max())
        self._x0 = self.state.check(x0, "x0")
        #: Default controls of an initial guess (None: zeros). Problem builders may set it.
        self.default_us: np.ndarray | None = None
        #: Default states of a multiple-shooting guess: "rollout" (of the controls), "x0"
        #: (x0 at every node) or an (N+1, nx) array.
        self.default_xs: str | np.ndarray = "rollout"
        #: The references set per node, {(node, term name): value} (see set_reference).
        self._references: dict[tuple[int, str], object] = {}
        self._allocate()

    def __reduce__(self):
        """Pickled as its models and settings: the stacks (views, workspaces, caches) are
        made anew on loading, so a problem travels to another process at the size of its
        models."""
        extra = {key: value for key, value in self.__dict__.items()
                 if key in ("default_us", "default_xs", "info")}
        return (_rebuild, (self._x0, self.running_models, self.terminal_model, extra,
                           self._references))

    def _allocate(self) -> None:
        N, nx, ndx, nu = self.N, self.nx, self.ndx, self.nu
        self.xnext = np.zeros((N, nx))
        self.costs = np.zeros(N + 1)
        self.Fx = np.zeros((N, ndx, ndx))
        self.Fu = np.zeros((N, ndx, nu))
        self.Lx = np.zeros((N + 1, ndx))
        self.Lu = np.zeros((N, nu))
        self.Lxx = np.zeros((N + 1, ndx, ndx))
        self.Lxu = np.zeros((N, ndx, nu))
        self.Luu = np.zeros((N, nu, nu))
        self.u_lb = np.full((N, nu), -np.inf)
        self.u_ub = np.full((N, nu), np.inf)
        ng = self.ng
        self.g = np.zeros((N + 1, ng))
        self.Gx = np.zeros((N + 1, ng, ndx))
        self.Gu = np.zeros((N, ng, nu))
        self.g_lb = np.full((N + 1, ng), -np.inf)
        self.g_ub = np.full((N + 1, ng), np.inf)
        #: (model, start, stop, stack) for each run of nodes sharing one model object.
        self.runs: list[tuple[ActionModel, int, int, Stack]] = []
        for model, a, b in _runs(self.running_models):
            s, m = slice(a, b), model.nu
            self.u_lb[s, :m], self.u_ub[s, :m] = model.u_lb, model.u_ub
            padding = np.arange(m, nu)
            self.Luu[s, padding, padding] = 1.0  # k = 0, K = 0 on controls the node lacks
            c = model.ng
            stack = model.create_stack(
                b - a, xnext=self.xnext[s], cost=self.costs[s], Fx=self.Fx[s],
                Fu=self.Fu[s, :, :m], Lx=self.Lx[s], Lu=self.Lu[s, :m], Lxx=self.Lxx[s],
                Lxu=self.Lxu[s, :, :m], Luu=self.Luu[s, :m, :m], g=self.g[s, :c],
                Gx=self.Gx[s, :c], Gu=self.Gu[s, :c, :m])
            self.runs.append((model, a, b, stack))
        c = self.terminal_model.ng
        self.terminal_stack = self.terminal_model.create_stack(
            1, cost=self.costs[N:], Lx=self.Lx[N:], Lxx=self.Lxx[N:], g=self.g[N:, :c],
            Gx=self.Gx[N:, :c])
        self.terminal_data = self.terminal_stack.row(0)
        self._constraint_versions = self._versions()
        self.constraint_bounds()

    @functools.cached_property
    def running_datas(self) -> list[Row]:
        """Every running node's data (rows of the runs' stacks, made when first asked)."""
        return [row for _, _, _, stack in self.runs for row in stack.nodes]

    def set_reference(self, k: int, term: str, value) -> None:
        """Set node k's (0..N, N the terminal node) reference of its cost term ``term``, in
        the form its residual's reference takes (``p_ref``, ``c_ref``, ``M_ref``: see
        :attr:`ddpkit.costs.Residual.reference_attribute`), for this node alone. Nodes
        that differ only in such references may so share one model, and one stack."""
        residual, rstack, i = self._reference_row(k, term)
        rstack.reference[i] = residual.check_reference(value, "value")
        self._references[(int(k), term)] = value

    def reference(self, k: int, term: str):
        """Node k's reference of its cost term ``term`` (see :meth:`set_reference`)."""
        residual, rstack, i = self._reference_row(k, term)
        return residual.reference_of(rstack.reference[i])

    def _reference_row(self, k: int, term: str) -> tuple:
        """(residual, residual stack, row) of node k's cost term ``term``."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) \
                or not 0 <= k <= self.N:
            raise ValueError(f"k: expected a node in 0..{self.N}, got {k!r}")
        if k == self.N:
            model, stack, i = self.terminal_model, self.terminal_stack, 0
        else:
            model, a, _, stack = next(run for run in self.runs if run[1] <= k < run[2])
            i = k - a
        costs, cstack = _cost_sum(model, stack)
        if costs is None:
            raise ValueError(f"k: node {k}'s model has no cost sum")
        if term not in costs.terms or not costs.terms[term].active:
            raise ValueError(f"term: node {k} has no active cost term named {term!r} "
                             f"(active: {[t.name for t in costs.terms.values() if t.active]})")
        costs.readers(cstack, "calc")  # laid out at the current terms
        residual = costs.terms[term].residual
        if residual.reference_attribute is None:
            raise ValueError(f"term: the residual of {term!r}, {type(residual).__name__}, "
                             "keeps no reference per node")
        return residual, cstack.terms.by_name[term].residual, i

    @property
    def x0(self) -> np.ndarray:
        """The initial state; assigning it validates and copies (MPC moves it each step)."""
        return self._x0

    @x0.setter
    def x0(self, value) -> None:
        self._x0[:] = self.state.check(value, "x0")

    @property
    def has_bounds(self) -> bool:
        """True when some running node bounds its controls."""
        return bool(np.isfinite(self.u_lb).any() or np.isfinite(self.u_ub).any())

    @property
    def has_constraints(self) -> bool:
        """True when some node has constraints (a :class:`~ddpkit.ConstraintSet`)."""
        return self.ng > 0

    def _versions(self) -> list:
        """(set, version) of each run's constraint set (None without), the terminal last."""
        sets = [model.constraints for model, _, _, _ in self.runs]
        sets.append(self.terminal_model.constraints)
        return [None if c is None else (id(c), c.version) for c in sets]

    def constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(g_lb, g_ub) (N+1, ng), refreshed from the nodes' constraint sets (whose
        bounds ``set_bounds`` may have moved). Raises ValueError if a set gained rows
        since the problem was built: its stacks no longer fit."""
        if self._versions() != self._constraint_versions:
            raise ValueError("constraints: a node's constraint set changed (added rows) "
                             "after the problem was built: build the ShootingProblem again")
        N = self.N
        for model, a, b in [(m, a, b) for m, a, b, _ in self.runs] + [
                (self.terminal_model, N, N + 1)]:
            constraints = model.constraints
            if constraints is not None:
                self.g_lb[a:b, :constraints.ng] = constraints.lb
                self.g_ub[a:b, :constraints.ng] = constraints.ub
        return self.g_lb, self.g_ub

    def constraint_violation(self) -> float:
        """The largest constraint violation ``max(g_lb - g, g - g_ub, 0)`` over the nodes
        at the last :meth:`calc` (0 without constraints)."""
        if not self.ng:
            return 0.0
        lb, ub = self.constraint_bounds()
        return float(np.maximum(np.maximum(lb - self.g, self.g - ub), 0.0).max())

    def per_node_constraints(self, a: np.ndarray) -> list:
        """A padded per-node constraint array (N+1, ng, ...) such as ``g`` or the
        multipliers, as each node's rows ``a[k, :ng_k]`` (copies)."""
        return [np.array(a[k, :c]) for k, c in enumerate(self.ngs)]

    def check_xs(self, xs, name: str = "xs") -> np.ndarray:
        """``xs`` as an (N+1, nx) array of states on the manifold, or raise ValueError."""
        xs = as_trajectory(xs, self.N + 1, self.nx, name)
        if self.state.checks_points:
            for k, x in enumerate(xs):
                self.state.check(x, f"{name}[{k}]")
        return xs

    def check_us(self, us, name: str = "us") -> np.ndarray:
        """``us`` as an (N, nu) array, or raise ValueError. With different control sizes:
        N vectors of each node's size (Crocoddyl's lists), or an (N, nu) array whose
        padding is zero; returned padded."""
        if self.uniform_nu:
            return as_trajectory(us, self.N, self.nu, name)
        if isinstance(us, np.ndarray) and us.ndim == 2:
            padded = as_trajectory(us, self.N, self.nu, name)
            for k, m in enumerate(self.nus):
                if padded[k, m:].any():
                    raise ValueError(f"{name}[{k}]: node {k} has {m} controls, so entries "
                                     f"{m}.. are padding and must be zero")
            return padded
        try:
            count = len(us)
        except TypeError:
            raise ValueError(f"{name}: expected {self.N} control vectors") from None
        if count != self.N:
            raise ValueError(f"{name}: expected {self.N} control vectors, got {count}")
        padded = np.zeros((self.N, self.nu))
        for k, (u, m) in enumerate(zip(us, self.nus)):
            padded[k, :m] = as_vector(u, m, f"{name}[{k}]")
        return padded

    def per_node(self, a: np.ndarray):
        """A padded per-node array (N, nu, ...) such as ``us``, ``k`` or ``K`` as the user
        sees it: itself (a copy) when every node has nu controls, else a list of each
        node's rows ``a[k, :nu_k]``."""
        if self.uniform_nu:
            return np.array(a)
        return [np.array(a[k, :m]) for k, m in enumerate(self.nus)]

    def initial_us(self) -> np.ndarray:
        """The default controls of an initial guess: ``default_us`` or zeros (padded)."""
        if self.default_us is None:
            return np.zeros((self.N, self.nu))
        return self.check_us(self.default_us, "default_us")

    def quasi_static(self, xs=None) -> np.ndarray:
        """The controls (N, nu) that hold each running node still at its state of ``xs``
        (N or N+1 states; default x0 at every node): gravity compensation for multibody
        nodes, hover thrust for a level quadrotor. A guess for single shooting that does
        not fall; raises ValueError for a node whose model has no such controls."""
        xs = (np.tile(self.x0, (self.N, 1)) if xs is None
              else as_trajectory(xs, len(xs), self.nx, "xs"))
        if len(xs) not in (self.N, self.N + 1):
            raise ValueError(f"xs: expected {self.N} or {self.N + 1} states, got {len(xs)}")
        us = np.zeros((self.N, self.nu))
        for k, model in enumerate(self.running_models):
            try:
                us[k, :model.nu] = model.quasi_static(xs[k])
            except NotImplementedError as exc:
                raise ValueError(f"running_models[{k}]: {exc}") from None
        return self.per_node(us)

    def initial_xs(self, us) -> np.ndarray:
        """The default states of an initial guess, as ``default_xs`` says."""
        if isinstance(self.default_xs, str):
            if self.default_xs == "x0":
                return np.tile(self.x0, (self.N + 1, 1))
            if self.default_xs == "rollout":
                return self.rollout(us)
            raise ValueError("default_xs: expected 'rollout', 'x0' or an (N+1, nx) array, "
                             f"got {self.default_xs!r}")
        return self.check_xs(self.default_xs, "default_xs").copy()

    def rollout(self, us) -> np.ndarray:
        """States (N+1, nx) from x0 under the controls ``us``; also evaluates the costs."""
        us = self.check_us(us)
        xs = np.full((self.N + 1, self.nx), np.nan)  # NaN past a divergence
        xs[0] = self.x0
        no_k, no_K = np.zeros((self.N, self.nu)), np.zeros((self.N, self.nu, self.ndx))
        applied = np.empty_like(us)
        with np.errstate(all="ignore"):
            for model, a, b, stack in self.runs:  # the forward pass without feedback
                m = model.nu
                if not model.rollout(stack, xs[a:b], us[a:b, :m], no_k[a:b, :m],
                                     no_K[a:b, :m], 0.0, xs[a:b + 1], applied[a:b, :m]):
                    break
            self.calc_terminal(xs[-1])
        return xs

    def _point(self, xs, us) -> tuple[np.ndarray, np.ndarray]:
        """(xs, us) as the arrays the runs read: the solvers' own pass through untouched,
        anything else (lists, Crocoddyl-style controls) is checked and converted."""
        if not (type(xs) is np.ndarray and xs.shape == (self.N + 1, self.nx)):
            xs = self.check_xs(xs)
        if not (type(us) is np.ndarray and us.shape == (self.N, self.nu)):
            us = self.check_us(us)
        return xs, us

    def calc(self, xs, us) -> float:
        """Evaluate every node at (xs, us): next states and costs. Returns the total cost.
        ``us`` may be a list of each node's controls (see :meth:`check_us`)."""
        xs, us = self._point(xs, us)
        for model, start, stop, stack in self.runs:
            model.calc_batch(stack, xs[start:stop], us[start:stop, :model.nu])
        self.calc_terminal(xs[-1])
        return float(self.costs.sum())

    def calc_terminal(self, x: np.ndarray) -> None:
        """The terminal node's cost at x (into ``costs[-1]``)."""
        self.terminal_model.calc_batch(self.terminal_stack, x[None], None)

    def calc_diff(self, xs: np.ndarray, us: np.ndarray, recalc: bool = True) -> None:
        """Derivatives of every node at (xs, us), after :meth:`calc` unless ``recalc=False``
        promises that the last call of :meth:`calc` or :meth:`rollout` was at this point."""
        xs, us = self._point(xs, us)
        if recalc:
            self.calc(xs, us)
        for model, start, stop, stack in self.runs:
            model.calc_diff_batch(stack, xs[start:stop], us[start:stop, :model.nu])
        self.terminal_model.calc_diff_batch(self.terminal_stack, xs[-1:], None)

    def gaps(self, xs: np.ndarray) -> np.ndarray:
        """Defects ``f(x_k, u_k) ⊖ x_{k+1}`` (N+1, ndx) of the last :meth:`calc`; row 0 is
        ``x0 ⊖ xs[0]``."""
        gaps = np.empty((self.N + 1, self.ndx))
        self.state.diff_batch(xs[0], self._x0[None], gaps[:1])  # no concatenation
        self.state.diff_batch(xs[1:], self.xnext, gaps[1:])
        return gaps


def _rebuild(x0, running_models, terminal_model, extra: dict,
             references: dict) -> ShootingProblem:
    """A pickled problem, built anew (with its nodes' references)."""
    problem = ShootingProblem(x0, running_models, terminal_model)
    problem.__dict__.update(extra)
    for (k, term), value in references.items():
        problem.set_reference(k, term, value)
    return problem


def _cost_sum(model: ActionModel, stack: Stack) -> tuple:
    """(cost sum, its stack) of a node's model and stack, its own or its differential
    model's; (None, None) when it has none."""
    for owner, owned in ((model, stack), (getattr(model, "differential", None),
                                          getattr(stack, "differential", None))):
        costs = getattr(owner, "costs", None)
        if isinstance(costs, CostSum):
            return costs, owned.costs
    return None, None


def _check_models(running_models, terminal_model) -> tuple[list[ActionModel], ActionModel]:
    try:
        running = list(running_models)
    except TypeError:
        raise ValueError("running_models: expected a sequence of ActionModel") from None
    if not running:
        raise ValueError("running_models: expected at least one running model, got none")
    for k, model in enumerate(running):
        if not isinstance(model, ActionModel):
            raise ValueError(f"running_models[{k}]: expected an ActionModel, "
                             f"got {type(model).__name__}")
    if not isinstance(terminal_model, ActionModel):
        raise ValueError("terminal_model: expected one ActionModel, "
                         f"got {type(terminal_model).__name__}")
    first = running[0]
    for k, model in enumerate(running[1:] + [terminal_model], start=1):
        name = "terminal_model" if model is terminal_model and k == len(running) \
            else f"running_models[{k}]"
        if (model.state.nx, model.state.ndx) != (first.state.nx, first.state.ndx):
            raise ValueError(f"{name}: state of size (nx={model.state.nx}, "
                             f"ndx={model.state.ndx}), expected that of running_models[0] "
                             f"(nx={first.state.nx}, ndx={first.state.ndx})")
    return running, terminal_model


def _runs(models: list[ActionModel]):
    """Maximal runs of consecutive nodes that share one model object: (model, start, stop)."""
    start = 0
    for k in range(1, len(models) + 1):
        if k == len(models) or models[k] is not models[start]:
            yield models[start], start, k
            start = k
