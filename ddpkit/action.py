"""Discrete-time action models: x+ = f(x, u), cost l(x, u), and their derivatives.

A model is stateless; its results live in a stack of nodes (:class:`~ddpkit.stack.Stack`
with ``xnext cost Fx Fu Lx Lu Lxx Lxu Luu``), and a node's data is a row of it
(:class:`~ddpkit.stack.Row`, whose arrays are views). A model writes either the per-node
pair ``calc(data, x, u)`` / ``calc_diff`` or the batch pair ``calc_batch(stack, xs, us)`` /
``calc_diff_batch``; the other pair is derived when the class is defined
(:class:`~ddpkit.stack.OnePath`). Results are written in place (``data.Fx[:] = ...``):
the problem's solver reads the stacks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddpkit._checks import as_bounds
from ddpkit.policy import apply_policy
from ddpkit.stack import OnePath, Row, Stack, inherited_unless
from ddpkit.state import State

#: The derivative arrays of a node, with their shapes as functions of (ndx, nu).
DERIVATIVES = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")

#: A node's data (a row of its model's stack) and a run of nodes' results (the stack).
ActionData, ActionBatch = Row, Stack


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


class ActionModel(ControlledModel, OnePath):
    """Base class of discrete-time models ``x+ = f(x, u)`` with cost ``l(x, u)``.

    Subclasses write :meth:`calc` and :meth:`calc_diff` for one node, or
    :meth:`calc_batch` and :meth:`calc_diff_batch` for a run of nodes sharing the model
    (xs (n, nx), us (n, nu)); the other form is derived. ``u`` (``us``) is None on the
    terminal node, where only ``cost``, ``Lx`` and ``Lxx`` are meaningful.
    """

    PAIRS = (("calc", "calc_batch"), ("calc_diff", "calc_diff_batch"))

    def calc(self, data: Row, x: np.ndarray, u: np.ndarray | None = None) -> None:
        """Fill ``data.xnext`` (running nodes) and ``data.cost``."""
        raise NotImplementedError(f"{type(self).__name__} writes neither calc nor calc_batch")

    def calc_diff(self, data: Row, x: np.ndarray, u: np.ndarray | None = None) -> None:
        """Fill Fx Fu Lx Lu Lxx Lxu Luu (after :meth:`calc` at the same point)."""
        raise NotImplementedError(f"{type(self).__name__} writes neither calc_diff nor "
                                  "calc_diff_batch")

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None) -> None:
        """:meth:`calc` on every node of ``stack``: fills ``stack.xnext`` and ``stack.cost``."""
        raise NotImplementedError(f"{type(self).__name__} writes neither calc nor calc_batch")

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray,
                        us: np.ndarray | None = None) -> None:
        """:meth:`calc_diff` on every node of ``stack``."""
        raise NotImplementedError(f"{type(self).__name__} writes neither calc_diff nor "
                                  "calc_diff_batch")

    @classmethod
    def defined(cls, written: frozenset) -> None:
        # A subclass's own equations void its parent's compiled rollout and exact terms.
        inherited_unless(cls, written, {"calc", "calc_batch"}, "rollout",
                         ActionModel.rollout)
        both = {"calc", "calc_batch", "calc_diff", "calc_diff_batch"}
        inherited_unless(cls, written, both, "dynamics_hessian", ActionModel.dynamics_hessian)
        inherited_unless(cls, written, both, "exact_cost_hessian", False)

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """The results of n nodes: ``xnext`` (n, nx), ``cost`` (n,), ``Fx`` (n, ndx, ndx),
        ``Fu`` (n, ndx, nu), ``Lx`` ... ``Luu``; ``views`` replaces some by a caller's arrays
        (the problem's stacks). Subclasses add their scratch."""
        nx, ndx, nu = self.state.nx, self.state.ndx, self.nu
        shapes = dict(xnext=(nx,), cost=(), Fx=(ndx, ndx), Fu=(ndx, nu), Lx=(ndx,), Lu=(nu,),
                      Lxx=(ndx, ndx), Lxu=(ndx, nu), Luu=(nu, nu))
        return Stack(n, **{name: views.get(name, shape) for name, shape in shapes.items()})

    def create_data(self) -> Row:
        """A fresh data object for one node (a stack of one)."""
        return self.create_stack(1).row(0)

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        """The controls that hold the system still at ``x`` (Crocoddyl's quasiStatic):
        multibody nodes balance gravity; models without such controls raise."""
        raise NotImplementedError(f"{type(self).__name__} has no quasi-static controls")

    #: True when calc_diff gives the exact Hessian of the cost (quadratic or analytic
    #: costs); False when it is an approximation (Gauss-Newton cost sums), whose dropped
    #: curvature exact DDP then adds (:meth:`second_order_terms`).
    exact_cost_hessian = False

    def dynamics_hessian(self, data: Row, x: np.ndarray, u: np.ndarray,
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

    def rollout(self, stack: Stack, xs: np.ndarray, us: np.ndarray, k: np.ndarray,
                K: np.ndarray, alpha: float, xs_out: np.ndarray, us_out: np.ndarray,
                gaps: np.ndarray | None = None,
                bounds: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """The forward pass over the nodes of ``stack`` (Mayne 1966; Mastalli et al. 2020
        for the gaps): ``u_i = us_i + alpha k_i + K_i (x_i ⊖ xs_i)`` (clamped into
        ``bounds``), ``x_{i+1} = f(x_i, u_i)`` (⊕ (alpha - 1) gaps_i when gaps are being
        closed).

        ``xs_out[0]`` holds the run's first state on entry; ``xs_out[1:]``, ``us_out``,
        ``stack.xnext`` and ``stack.cost`` are written. Returns False as soon as a state is
        not finite. This default calls :meth:`calc` node after node; a model may give a
        compiled loop of the same equations.
        """
        state = self.state
        for i, data in enumerate(stack.nodes):
            u = apply_policy(state, xs_out[i], xs[i], us[i], k[i], K[i], alpha,
                             None if bounds is None else (bounds[0][i], bounds[1][i]))
            us_out[i] = u
            self.calc(data, xs_out[i], u)
            if gaps is None:
                xs_out[i + 1] = stack.xnext[i]
            else:
                xs_out[i + 1] = state.integrate(stack.xnext[i], (alpha - 1.0) * gaps[i])
            if not np.isfinite(xs_out[i + 1]).all():
                return False
        return True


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

    @staticmethod
    def _scratch(data: Row) -> None:
        """The node's own data of the wrapped model: ``inner`` (the point) and ``probe``
        (the perturbed points), made on first use."""
        if "inner" not in data.__dict__:
            model = data.numdiff_model
            data.inner, data.probe = model.create_data(), model.create_data()

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        stack = super().create_stack(n, **views)
        stack.numdiff_model = self.model
        return stack

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        self._scratch(data)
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
