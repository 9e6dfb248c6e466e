"""Discrete-time action models: x+ = f(x, u), cost l(x, u), and their derivatives.

A model is stateless; its per-node scratch and results live in an :class:`ActionData`.
The derivative arrays of a data object may be rebound by their owner (a
:class:`~ddpkit.problem.ShootingProblem` binds them to views into its stacks), so a model
always writes them in place (``data.Fx[:] = ...``) and never keeps aliases of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ddpkit._checks import as_bounds
from ddpkit._slots import ScalarSlot
from ddpkit.state import State

#: The derivative arrays of a node, with their shapes as functions of (ndx, nu).
DERIVATIVES = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")


class ActionData:
    """Results of one node: ``xnext``, ``cost`` and the derivatives Fx Fu Lx Lu Lxx Lxu Luu.

    ``Fx`` (ndx, ndx) and ``Fu`` (ndx, nu) are Jacobians of ``f`` in the tangent space;
    ``Lx`` ``Lu`` the cost gradient; ``Lxx`` ``Lxu`` ``Luu`` its Hessian blocks. ``cost``
    lives in a one-element array ``_cost`` that a problem binds to its cost stack.
    """

    def __init__(self, model: "ActionModel") -> None:
        ndx, nu = model.state.ndx, model.nu
        self.xnext = np.zeros(model.state.nx)
        self._cost = np.zeros(1)
        self.Fx = np.zeros((ndx, ndx))
        self.Fu = np.zeros((ndx, nu))
        self.Lx = np.zeros(ndx)
        self.Lu = np.zeros(nu)
        self.Lxx = np.zeros((ndx, ndx))
        self.Lxu = np.zeros((ndx, nu))
        self.Luu = np.zeros((nu, nu))

    cost = ScalarSlot()

    def bind(self, **views: np.ndarray) -> None:
        """Replace result arrays by caller-owned views of the same shape."""
        for name, view in views.items():
            if view.shape != getattr(self, name).shape:
                raise ValueError(f"{name}: view of shape {view.shape}, "
                                 f"expected {getattr(self, name).shape}")
            setattr(self, name, view)


@dataclass
class ActionBatch:
    """The stacked results of a run of consecutive nodes that share one model.

    Every array has a leading node axis: ``xnext`` (n, nx), ``cost`` (n,), ``Fx`` (n, ndx, ndx)...
    They are views into the problem's stacks; ``datas`` are the per-node data objects.
    ``bound_costs``: every node's ``cost`` is already a view of ``cost[i]`` (a problem
    binds them so), and a batched evaluation need not copy the costs to the nodes.
    """

    datas: list
    xnext: np.ndarray
    cost: np.ndarray
    Fx: np.ndarray
    Fu: np.ndarray
    Lx: np.ndarray
    Lu: np.ndarray
    Lxx: np.ndarray
    Lxu: np.ndarray
    Luu: np.ndarray
    extra: dict = field(default_factory=dict)
    bound_costs: bool = False


class ControlledModel:
    """What the discrete- and continuous-time models share: a ``state``, ``nu`` controls
    and their bounds ``u_lb <= u <= u_ub`` (infinite entries: unbounded)."""

    def __init__(self, state: State, nu: int, u_lb=None, u_ub=None) -> None:
        if not isinstance(state, State):
            raise ValueError(f"state: expected a ddpkit State, got {type(state).__name__}")
        if int(nu) != nu or nu < 0:
            raise ValueError(f"nu: expected a non-negative integer, got {nu!r}")
        self.state = state
        self.nu = int(nu)
        self.u_lb, self.u_ub = as_bounds(u_lb, u_ub, self.nu)

    @property
    def has_bounds(self) -> bool:
        """True when some control has a finite bound."""
        return bool(np.isfinite(self.u_lb).any() or np.isfinite(self.u_ub).any())


class ActionModel(ControlledModel):
    """Base class of discrete-time models ``x+ = f(x, u)`` with cost ``l(x, u)``.

    Subclasses implement :meth:`calc` and :meth:`calc_diff`; ``u`` is ``None`` on the
    terminal node, where only ``cost``, ``Lx`` and ``Lxx`` are meaningful. A subclass may
    override :meth:`calc_batch` / :meth:`calc_diff_batch` to evaluate a run of nodes at
    once; the defaults loop over the nodes.
    """

    def create_data(self) -> ActionData:
        """A fresh data object for one node."""
        return ActionData(self)

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        """Fill ``data.xnext`` (running nodes) and ``data.cost``."""
        raise NotImplementedError

    def calc_diff(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        """Fill Fx Fu Lx Lu Lxx Lxu Luu (after :meth:`calc` at the same point)."""
        raise NotImplementedError

    #: True when calc_diff gives the exact Hessian of the cost (quadratic or analytic
    #: costs); False when it is an approximation (Gauss-Newton cost sums), whose dropped
    #: curvature exact DDP then adds (:meth:`second_order_terms`).
    exact_cost_hessian = False

    def dynamics_hessian(self, data: ActionData, x: np.ndarray, u: np.ndarray,
                         lam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The dynamics' second-order terms of exact DDP, contracted with ``lam``:
        (lam·f_xx (ndx, ndx), lam·f_ux (nu, ndx), lam·f_uu (nu, nu)).

        They are the Hessian at zero of ``(dx, du) -> lam' (f(x ⊕ dx, u + du) ⊖ f(x, u))``.
        This default takes central differences of the analytic first derivatives in the
        tangent space (2 (ndx + nu) calls of calc and calc_diff on a scratch data object);
        analytic models override it with the exact contraction.
        """
        return self._hessian_by_differences(data, x, u, lam, with_cost=False)

    def second_order_terms(self, data: ActionData, x: np.ndarray, u: np.ndarray | None,
                           lam: np.ndarray | None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What exact DDP adds to a node's Lxx, Lxu', Luu (after :meth:`calc_diff` there):
        the dynamics' contraction lam·f_xx, lam·f_ux, lam·f_uu and, unless
        ``exact_cost_hessian``, the curvature that the cost Hessian of calc_diff drops
        (the exact Hessian of the cost minus the Gauss-Newton one). On the terminal node
        (u and lam None) only the cost part, as (Hxx, None, None).

        Without an exact cost Hessian, both parts come from one sweep of central differences
        of the analytic gradient of ``l + lam' (f ⊖ f(x, u))``.
        """
        if self.exact_cost_hessian:
            if u is None:
                return np.zeros_like(data.Lxx), None, None
            return self.dynamics_hessian(data, x, u, lam)
        Hxx, Hux, Huu = self._hessian_by_differences(data, x, u, lam, with_cost=True)
        if u is None:
            return Hxx - data.Lxx, None, None
        return Hxx - data.Lxx, Hux - data.Lxu.T, Huu - data.Luu

    def _hessian_by_differences(self, data, x, u, lam, with_cost: bool):
        """Hessian at zero of (dx, du) -> [l(x ⊕ dx, u + du) if with_cost] +
        [lam' (f(x ⊕ dx, u + du) ⊖ f(x, u)) on running nodes], by central differences of
        the analytic gradients, split into its (xx, ux, uu) blocks (None on a terminal)."""
        ndx = self.state.ndx
        probe = data.__dict__.get("hessian_probe")
        if probe is None:
            probe = data.hessian_probe = self.create_data()
        self.calc(probe, x, u)
        f0 = None if u is None else probe.xnext.copy()
        nz = ndx + (0 if u is None else self.nu)
        h = 1e-6
        H = np.zeros((nz, nz))
        for i in range(nz):
            dz = np.zeros(nz)
            dz[i] = h
            H[i] = (self._gradient_at(probe, x, u, dz, f0, lam, with_cost)
                    - self._gradient_at(probe, x, u, -dz, f0, lam, with_cost)) / (2 * h)
        H = 0.5 * (H + H.T)
        if u is None:
            return H, None, None
        return H[:ndx, :ndx], H[ndx:, :ndx], H[ndx:, ndx:]

    def _gradient_at(self, probe, x, u, dz, f0, lam, with_cost: bool) -> np.ndarray:
        """Gradient in (dx, du) at dz of [l] + [lam' (f(x ⊕ dx, u + du) ⊖ f0)], from the
        analytic first derivatives at the perturbed point."""
        state, ndx = self.state, self.state.ndx
        xp = state.integrate(x, dz[:ndx])
        up = None if u is None else u + dz[ndx:]
        self.calc(probe, xp, up)
        self.calc_diff(probe, xp, up)
        J_int = state.Jintegrate(x, dz[:ndx])[1]
        grad_x = probe.Lx @ J_int if with_cost else np.zeros(ndx)
        if u is None:
            return grad_x
        grad_u = probe.Lu.copy() if with_cost else np.zeros(self.nu)
        if lam is not None:
            row = lam @ state.Jdiff(f0, probe.xnext)[1]
            grad_x += row @ probe.Fx @ J_int
            grad_u += row @ probe.Fu
        return np.concatenate([grad_x, grad_u])

    def rollout_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray,
                      k: np.ndarray, K: np.ndarray, alpha: float, xs_out: np.ndarray,
                      us_out: np.ndarray, gaps: np.ndarray | None = None,
                      bounds: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """The forward pass over the run of nodes of ``batch`` (seed §3.9.5):
        ``u_i = us_i + alpha k_i + K_i (x_i ⊖ xs_i)`` (clamped into ``bounds``),
        ``x_{i+1} = f(x_i, u_i)`` (⊕ (alpha - 1) gaps_i when gaps are being closed).

        ``xs_out[0]`` holds the run's first state on entry; ``xs_out[1:]``, ``us_out``,
        ``batch.xnext`` and ``batch.cost`` (what :meth:`calc` gives at each node) are
        written. Returns False as soon as a state is not finite.
        A model may override this with a compiled loop; this default calls :meth:`calc`
        once per node.
        """
        state = self.state
        for i, data in enumerate(batch.datas):
            u = us[i] + alpha * k[i] + K[i] @ state.diff(xs[i], xs_out[i])
            if bounds is not None:
                np.clip(u, bounds[0][i], bounds[1][i], out=u)
            us_out[i] = u
            self.calc(data, xs_out[i], u)
            batch.cost[i] = data.cost
            if gaps is None:
                xs_out[i + 1] = data.xnext
            else:
                xs_out[i + 1] = state.integrate(data.xnext, (alpha - 1.0) * gaps[i])
            if not np.isfinite(xs_out[i + 1]).all():
                return False
        return True

    def calc_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray) -> None:
        """:meth:`calc` on every node of ``batch``; writes ``batch.cost``."""
        for i, data in enumerate(batch.datas):
            self.calc(data, xs[i], us[i])
            batch.cost[i] = data.cost

    def calc_diff_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray) -> None:
        """:meth:`calc_diff` on every node of ``batch``."""
        for i, data in enumerate(batch.datas):
            self.calc_diff(data, xs[i], us[i])


class NumDiff(ActionModel):
    """The same model with every derivative computed by central finite differences.

    States are perturbed on their manifold (``x ⊕ h e_i``) and next states compared in the
    tangent space (``f(x ⊕ h e_i, u) ⊖ f(x, u)``). Hessians are second differences of the
    cost, with a larger step because their error grows as eps / h^2.
    """

    def __init__(self, model: ActionModel, eps: float = 1e-6, eps_hessian: float = 1e-4) -> None:
        super().__init__(model.state, model.nu, model.u_lb, model.u_ub)
        self.model = model
        self.eps = float(eps)
        self.eps_hessian = float(eps_hessian)

    def create_data(self) -> ActionData:
        data = ActionData(self)
        data.inner = self.model.create_data()
        data.probe = self.model.create_data()
        return data

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        self.model.calc(data.inner, x, u)
        if u is not None:
            data.xnext[:] = data.inner.xnext
        data.cost = data.inner.cost

    def _eval(self, data: ActionData, x: np.ndarray, u: np.ndarray | None):
        self.model.calc(data.probe, x, u)
        return data.probe.xnext.copy(), data.probe.cost

    def _perturbed(self, x, u, dz):
        """(x ⊕ dz[:ndx], u + dz[ndx:])."""
        ndx = self.state.ndx
        xp = self.state.integrate(x, dz[:ndx])
        up = None if u is None else u + dz[ndx:]
        return xp, up

    def calc_diff(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        self.calc(data, x, u)
        ndx = self.state.ndx
        nz = ndx + (0 if u is None else self.nu)
        h = self.eps
        grad = np.zeros(nz)
        jac = np.zeros((ndx, nz))
        x0 = data.inner.xnext.copy()
        for i in range(nz):
            dz = np.zeros(nz)
            dz[i] = h
            xp, cp = self._eval(data, *self._perturbed(x, u, dz))
            xm, cm = self._eval(data, *self._perturbed(x, u, -dz))
            grad[i] = (cp - cm) / (2 * h)
            if u is not None:
                jac[:, i] = (self.state.diff(x0, xp) - self.state.diff(x0, xm)) / (2 * h)
        hess = self._hessian(data, x, u, nz)
        data.Lx[:] = grad[:ndx]
        data.Lxx[:] = hess[:ndx, :ndx]
        if u is not None:
            data.Fx[:] = jac[:, :ndx]
            data.Fu[:] = jac[:, ndx:]
            data.Lu[:] = grad[ndx:]
            data.Lxu[:] = hess[:ndx, ndx:]
            data.Luu[:] = hess[ndx:, ndx:]

    def _hessian(self, data, x, u, nz) -> np.ndarray:
        h = self.eps_hessian
        hess = np.zeros((nz, nz))
        for i in range(nz):
            for j in range(i, nz):
                total = 0.0
                for si, sj, sign in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
                    dz = np.zeros(nz)
                    dz[i] += si * h
                    dz[j] += sj * h
                    total += sign * self._eval(data, *self._perturbed(x, u, dz))[1]
                hess[i, j] = hess[j, i] = total / (4 * h * h)
        return hess


@dataclass
class DerivativeCheck:
    """Outcome of :func:`check_derivatives`: the relative error of each derivative."""

    errors: dict
    tolerance: dict

    @property
    def ok(self) -> bool:
        return all(self.errors[k] <= self.tolerance[k] for k in self.errors)

    def __str__(self) -> str:
        rows = [f"{k:>4}: {v:.2e} (tol {self.tolerance[k]:.0e})" for k, v in self.errors.items()]
        return "\n".join(rows)


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| scaled by max(1, max |b|)."""
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def check_derivatives(model: ActionModel, x: np.ndarray | None = None,
                      u: np.ndarray | None = None, terminal: bool = False,
                      hessians: bool = True, tol: float = 1e-6, tol_hessian: float = 1e-4,
                      rng: np.random.Generator | None = None,
                      raise_error: bool = True) -> DerivativeCheck:
    """Compare a model's analytic derivatives with :class:`NumDiff` at (x, u).

    x and u default to random points (``state.rand()`` and a standard normal u).
    ``terminal=True`` checks the terminal node (u is None: Lx and Lxx only).
    ``hessians=False`` skips Lxx Lxu Luu (for Gauss-Newton models, whose Hessians are
    approximations by design). Raises AssertionError listing the errors unless
    ``raise_error`` is False.
    """
    rng = np.random.default_rng() if rng is None else rng
    x = model.state.rand(rng) if x is None else np.asarray(x, dtype=float)
    if terminal:
        u = None
    elif u is None:
        u = rng.standard_normal(model.nu)
    analytic, numeric = model.create_data(), NumDiff(model)
    numeric_data = numeric.create_data()
    model.calc(analytic, x, u)
    model.calc_diff(analytic, x, u)
    numeric.calc_diff(numeric_data, x, u)
    names = ["Lx"] + (["Lxx"] if hessians else [])
    if u is not None:
        names = ["Fx", "Fu", "Lx", "Lu"] + (["Lxx", "Lxu", "Luu"] if hessians else [])
    errors = {n: relative_error(getattr(analytic, n), getattr(numeric_data, n)) for n in names}
    tolerance = {n: (tol_hessian if len(n) == 3 else tol) for n in names}
    check = DerivativeCheck(errors, tolerance)
    if raise_error and not check.ok:
        raise AssertionError(f"derivatives of {type(model).__name__} differ from finite "
                             f"differences:\n{check}")
    return check
