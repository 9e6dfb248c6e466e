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

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ddpkit._checks import as_bounds, as_number, as_vector
from ddpkit.constraints import PHASES as PHASES_EVALUATED
from ddpkit.constraints import ConstraintSet, as_constraints
from ddpkit.policy import control_law
from ddpkit.stack import OnePath, Row, Stack, inherited_unless
from ddpkit.state import State

if TYPE_CHECKING:  # imported by check_derivatives when called (they import this module)
    from ddpkit.costs.residual import Residual
    from ddpkit.multibody.free_fwd import DifferentialActionModel

#: The derivative arrays of a node, with their shapes as functions of (ndx, nu).
DERIVATIVES = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")

_NO_BOUNDS = np.zeros(0)  # the control law's bounds when it does not clamp

#: A node's data (a row of its model's stack) and a run of nodes' results (the stack).
ActionData, ActionBatch = Row, Stack


class ControlledModel:
    """What the discrete- and continuous-time models share: a ``state``, ``nu`` controls,
    their bounds ``u_lb <= u <= u_ub`` (infinite entries: unbounded) and the node's
    ``constraints`` (a :class:`~ddpkit.ConstraintSet` or None), evaluated with the model:
    ``calc`` fills ``data.g``, ``calc_diff`` ``data.Gx`` and ``data.Gu``.

    The library's models evaluate their constraints themselves
    (``evaluates_constraints``); for a subclass that writes its own calc or calc_diff
    (either form) the base class evaluates them right after it, on the node's stack."""

    #: True when the class's calc and calc_diff fill g, Gx, Gu themselves; a subclass that
    #: rewrites them loses the claim and has the constraints evaluated after its methods.
    evaluates_constraints = False

    def __init__(self, state: State, nu: int, u_lb=None, u_ub=None,
                 constraints: ConstraintSet | None = None) -> None:
        if not isinstance(state, State):
            raise ValueError(f"state: expected a ddpkit State, got {type(state).__name__}")
        if int(nu) != nu or nu < 0:
            raise ValueError(f"nu: expected a non-negative integer, got {nu!r}")
        self.state = state
        self.nu = int(nu)
        self.u_lb, self.u_ub = as_bounds(u_lb, u_ub, self.nu)
        self._constraints = as_constraints(constraints, state, self.nu)

    @property
    def has_bounds(self) -> bool:
        """True when some control has a finite bound."""
        return bool(np.isfinite(self.u_lb).any() or np.isfinite(self.u_ub).any())

    @property
    def constraints(self) -> ConstraintSet | None:
        """The node's constraints ``lb <= g(x, u) <= ub`` (None: none)."""
        return self._constraints

    @property
    def ng(self) -> int:
        """The number of constraint rows (0 without constraints)."""
        constraints = self.constraints
        return 0 if constraints is None else constraints.ng

    def add_constraint_fields(self, stack: Stack, views: dict, constraints=None,
                              pin_data=None, lay_out: bool = True) -> None:
        """Give ``stack`` the constraint fields ``g`` (n, ng), ``Gx`` (n, ng, ndx), ``Gu``
        (n, ng, nu) (or the caller's arrays in ``views``) and, with ``lay_out``, the
        stack ``constraints`` of the set ``constraints`` (default :attr:`constraints`)
        laid out on them, reading ``pin_data``."""
        constraints = self.constraints if constraints is None else constraints
        ng, ndx = (0 if constraints is None else constraints.ng), self.state.ndx
        for name, shape in (("g", (ng,)), ("Gx", (ng, ndx)), ("Gu", (ng, self.nu))):
            stack.add(name, views.get(name, shape))
        stack.constraint_set = constraints
        if constraints is not None and lay_out:
            stack.add("constraints", constraints.create_stack(
                stack.n, pin_data, g=stack.g, Gx=stack.Gx, Gu=stack.Gu))

    def calc_constraints(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                         read: bool = True) -> None:
        """``stack.g`` at (xs, us) from the stack's constraint set (nothing without one);
        ``read=False`` when a node loop ran the readers."""
        if "constraints" in stack.fields:
            stack.constraint_set.calc_batch(stack.constraints, xs, us, read)

    def calc_diff_constraints(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                              read: bool = True) -> None:
        """``stack.Gx``, ``stack.Gu`` at (xs, us), after :meth:`calc_constraints`."""
        if "constraints" in stack.fields:
            stack.constraint_set.calc_diff_batch(stack.constraints, xs, us, read)


def _then_constraints(method, phase: str, batch: bool):
    """``method`` (a calc or calc_diff, per node or batch) followed by the evaluation of
    the constraints on its stack (on a node's stack of one for the per-node form), unless
    the method evaluated them itself (a subclass of a model that runs them in its node
    loop); a differential model's ``with_cost=False`` (RK4's inner stages) skips them.

    After a batch method, constraints that read a multibody node's workspace cannot be
    evaluated (it holds the last node only): that is a NotImplementedError saying so."""
    evaluate = "calc_constraints" if phase == "calc" else "calc_diff_constraints"
    count = PHASES_EVALUATED.index(phase)

    def wrapped(self, data, x, u=None, *args, **kwargs):
        stack = data if batch else data.stack
        constrained = "constraints" in stack.fields
        before = stack.constraints.evaluations[count] if constrained else 0
        method(self, data, x, u, *args, **kwargs)
        if (not constrained or stack.constraints.evaluations[count] != before
                or not kwargs.get("with_cost", args[0] if args else True)):
            return
        cset = stack.constraint_set
        if batch and stack.constraints.pinocchio is not None and any(
                cset.readers(stack.constraints, name) for name in PHASES_EVALUATED):
            raise NotImplementedError(
                f"constraints: {type(self).__name__} writes its own {method.__name__} but "
                "does not evaluate its constraints, which read the node's kinematics: call "
                "their readers in its node loop (ConstraintSet.readers, then calc_batch "
                "with read=False), as FreeFwdDynamics does")
        if batch:
            getattr(self, evaluate)(data, x, u)
        else:
            getattr(self, evaluate)(data.one(), np.asarray(x)[None],
                                    None if u is None else np.asarray(u)[None])

    wrapped.__name__, wrapped.__doc__ = method.__name__, method.__doc__
    wrapped.__wrapped__ = method
    return wrapped


def constraints_after(cls, written: frozenset) -> None:
    """For a subclass that writes calc or calc_diff (either form) without claiming
    ``evaluates_constraints``: both forms of each pair then evaluate the constraints after
    the model's own equations (each form once: they are wrapped separately)."""
    pairs = {"calc": ("calc", "calc_batch"), "calc_diff": ("calc_diff", "calc_diff_batch")}
    inherited_unless(cls, written, {"calc", "calc_batch", "calc_diff", "calc_diff_batch"},
                     "evaluates_constraints", False)
    if cls.evaluates_constraints:
        return
    for phase, (node, batch) in pairs.items():
        if written & {node, batch}:
            setattr(cls, node, _then_constraints(getattr(cls, node), phase, batch=False))
            setattr(cls, batch, _then_constraints(getattr(cls, batch), phase, batch=True))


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
        inherited_unless(cls, written, both, "second_order_batch",
                         ActionModel.second_order_batch)
        inherited_unless(cls, written, both, "exact_cost_hessian", False)
        constraints_after(cls, written)

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """The results of n nodes: ``xnext`` (n, nx), ``cost`` (n,), ``Fx`` (n, ndx, ndx),
        ``Fu`` (n, ndx, nu), ``Lx`` ... ``Luu``, the constraints' ``g`` (n, ng), ``Gx``
        (n, ng, ndx), ``Gu`` (n, ng, nu) (:meth:`add_constraint_fields`); ``views``
        replaces some by a caller's arrays (the problem's stacks), and may give
        ``pin_data`` (the workspace the constraints' residuals read: a multibody node's).
        Subclasses add their scratch."""
        nx, ndx, nu = self.state.nx, self.state.ndx, self.nu
        shapes = dict(xnext=(nx,), cost=(), Fx=(ndx, ndx), Fu=(ndx, nu), Lx=(ndx,), Lu=(nu,),
                      Lxx=(ndx, ndx), Lxu=(ndx, nu), Luu=(nu, nu))
        stack = Stack(n, **{name: views.get(name, shape) for name, shape in shapes.items()})
        self.add_constraint_fields(stack, views, pin_data=views.get("pin_data"),
                                   lay_out=not self.constraints_wrapped)
        return stack

    #: True when a wrapped model (an integrator's differential model, NumDiff's model)
    #: lays out and evaluates the constraints rather than this model's stack.
    constraints_wrapped = False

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
        if self._exact_costs():
            if u is None:
                return np.zeros_like(data.Lxx), None, None
            return self.dynamics_hessian(data, x, u, lam)
        Hxx, Hux, Huu = self._hessian_by_differences(data, x, u, lam, with_cost=True)
        if u is None:
            return Hxx - data.Lxx, None, None
        return Hxx - data.Lxx, Hux - data.Lxu.T, Huu - data.Luu

    def second_order_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None):
        """Exact DDP's terms of the nodes of ``stack`` at (xs, us) (us None: terminal),
        after calc_diff there, as a function ``terms(i, lam) -> (Hxx, Hux, Huu)`` of node i
        and its lam (None on a terminal), the values of :meth:`second_order_terms`. A
        model may compute here, for all its nodes at once, what does not depend on lam;
        this default leaves each node to :meth:`second_order_terms`."""
        nodes = stack.nodes
        return lambda i, lam: self.second_order_terms(nodes[i], xs[i],
                                                      None if us is None else us[i], lam)

    def _exact_costs(self) -> bool:
        """Whether calc_diff's cost Hessian is exact (:attr:`exact_cost_hessian`)."""
        return self.exact_cost_hessian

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
        state, clamp, alpha = self.state, bounds is not None, float(alpha)
        for i, data in enumerate(stack.nodes):
            u = us_out[i]  # the one control law, without apply_policy's argument checks
            dx = np.ascontiguousarray(state.diff(xs[i], xs_out[i]), dtype=float)
            control_law(us[i], k[i], K[i], dx, alpha, bounds[0][i] if clamp else _NO_BOUNDS,
                        bounds[1][i] if clamp else _NO_BOUNDS, clamp, u)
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
    cost, with a larger step because their error grows as eps / h^2. The constraints are
    the wrapped model's: ``g`` is its values, ``Gx`` and ``Gu`` central differences of them.
    """

    evaluates_constraints = constraints_wrapped = True  # g copied, Gx and Gu differenced

    def __init__(self, model: ActionModel, eps: float = 1e-6, eps_hessian: float = 1e-4) -> None:
        super().__init__(model.state, model.nu, model.u_lb, model.u_ub,
                         constraints=model.constraints)
        self.model = model
        self.eps = as_number(eps, "eps")
        self.eps_hessian = as_number(eps_hessian, "eps_hessian")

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
        data.g[:] = data.inner.g

    def _eval(self, data: ActionData, x: np.ndarray, u: np.ndarray | None):
        self.model.calc(data.probe, x, u)
        return data.probe.xnext.copy(), data.probe.cost, data.probe.g.copy()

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
        G = np.zeros((self.ng, nz))
        x0 = data.inner.xnext.copy()
        for i in range(nz):
            dz = np.zeros(nz)
            dz[i] = h
            xp, cp, gp = self._eval(data, *self._perturbed(x, u, dz))
            xm, cm, gm = self._eval(data, *self._perturbed(x, u, -dz))
            grad[i] = (cp - cm) / (2 * h)
            G[:, i] = (gp - gm) / (2 * h)
            if u is not None:
                jac[:, i] = (self.state.diff(x0, xp) - self.state.diff(x0, xm)) / (2 * h)
        hess = self._hessian(data, x, u, nz)
        data.Lx[:] = grad[:ndx]
        data.Lxx[:] = hess[:ndx, :ndx]
        data.Gx[:] = G[:, :ndx]
        if u is not None:
            data.Gu[:] = G[:, ndx:]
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


#: The two finite-difference steps of :func:`check_derivatives`: a small one, whose error is
#: mostly round-off (~ eps |f| / h), and a large one, whose error is mostly truncation
#: (~ h^2 |f'''| / 6); each entry keeps the one of smaller estimated error.
CHECK_STEPS = (1e-6, 1e-3)

#: The scale floor of :func:`block_error`, relative to the largest derivative checked: a
#: block that is exactly zero is compared absolutely, against this floor.
SCALE_FLOOR = 1e-12

_EPS = float(np.finfo(float).eps)
HESSIANS = ("Lxx", "Lxu", "Luu")


@dataclass
class WorstEntry:
    """The entry of a block where analytic and finite-difference values differ most."""

    block: str
    index: tuple
    analytic: float
    numeric: float

    @property
    def label(self) -> str:
        """The entry as ``Lu[3]`` or ``Fx[2, 5]``."""
        return f"{self.block}[{', '.join(str(i) for i in self.index)}]"

    def __str__(self) -> str:
        return self.label


@dataclass
class DerivativeCheck:
    """Outcome of :func:`check_derivatives`, one entry per derivative block.

    ``errors[name]`` is the block's relative error (:func:`block_error`), ``tolerance[name]``
    the tolerance it was held to, ``worst[name]`` its :class:`WorstEntry` (None for an
    empty block). ``raised`` names the blocks whose tolerance was raised to the finite
    differences' own estimated error; ``floor`` is the absolute scale floor of the check;
    ``analytic`` and ``numeric`` hold the compared arrays. ``str(check)`` is a table.
    """

    errors: dict
    tolerance: dict
    worst: dict = field(default_factory=dict)
    raised: frozenset = frozenset()
    floor: float = 0.0
    subject: str = ""
    analytic: dict = field(default_factory=dict, repr=False)
    numeric: dict = field(default_factory=dict, repr=False)

    @property
    def failed(self) -> list:
        """The names of the blocks whose error exceeds their tolerance (NaN included)."""
        return [k for k, e in self.errors.items() if not e <= self.tolerance[k]]

    @property
    def ok(self) -> bool:
        """True when every block is within its tolerance."""
        return not self.failed

    def __str__(self) -> str:
        failed = self.failed
        verdict = "OK" if not failed else f"FAIL ({', '.join(failed)})"
        lines = [f"{self.subject or 'derivatives'}: {verdict}",
                 f"{'block':<14} {'error':>9} {'tol':>9}  {'status':<6} {'worst entry':<20} "
                 f"{'analytic':>12} {'finite diff':>12}"]
        for name, error in self.errors.items():
            status = "FAIL" if name in failed else "OK"
            tol = f"{self.tolerance[name]:.1e}" + ("*" if name in self.raised else " ")
            w = self.worst.get(name)
            entry = (f"{w.label:<20} {w.analytic:>12.4e} {w.numeric:>12.4e}" if w is not None
                     else f"{'(empty)':<20}")
            lines.append(f"{name:<14} {error:>9.2e} {tol:>10} {status:<6} {entry}".rstrip())
        lines.append(f"error = max|analytic - finite diff| / max(max|finite diff|, "
                     f"{self.floor:.1e}) per block")
        if self.raised:
            lines.append("* tolerance raised to the finite differences' estimated error")
        if any(n in failed for n in ("Lx", "Lu")) and any(n in self.errors for n in HESSIANS):
            lines.append("(the Hessians are differences of the analytic Lx, Lu: fix those "
                         "first)")
        return "\n".join(lines)


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| scaled by max(1, max |b|)."""
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def block_error(a: np.ndarray, b: np.ndarray, floor: float) -> float:
    """The relative error of a block ``a`` against its reference ``b``, scaled by the
    block's own size:

        max |a - b| / max(max |b|, floor)

    ``floor`` (> 0) only matters for a block whose reference is (nearly) zero, which is
    then compared absolutely: :func:`check_derivatives` passes ``SCALE_FLOOR`` (1e-12)
    times the largest derivative it checks. An empty block has error 0; NaN propagates.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), floor))


def _jacobian_by_differences(fn, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """(D, err): the Jacobian at 0 of ``fn(dz) -> (y, m)`` (y flat, in tangent
    coordinates; m the magnitudes of the computed values behind each y, for round-off)
    by central differences ``D_h = (y(h e_i) - y(-h e_i)) / 2h``, and each entry's
    estimated error ``2 |D_h - D_2h| + 4 eps m / h``, for each step of ``CHECK_STEPS``;
    each entry keeps the step of smaller estimated error."""
    best = err = None
    for h in CHECK_STEPS:
        columns = {}
        for step in (h, 2 * h):
            cols, mags = [], []
            for i in range(nz):
                dz = np.zeros(nz)
                dz[i] = step
                yp, mp = fn(dz)
                ym, mm = fn(-dz)
                cols.append((yp - ym) / (2 * step))
                mags.append(np.maximum(mp, mm))
            columns[step] = np.array(cols).T, np.array(mags).T
        D, m = columns[h]
        e = 2 * np.abs(D - columns[2 * h][0]) + 4 * _EPS * m / h
        if best is None:
            best, err = D, e
        else:
            take = e < err
            best, err = np.where(take, D, best), np.where(take, e, err)
    if best is None or best.size == 0:
        return np.zeros((0, nz)), np.zeros((0, nz))
    return best, err


def _perturb(state: State, x, u, dz):
    """(x ⊕ dz[:ndx], u + dz[ndx:])."""
    ndx = state.ndx
    return state.integrate(x, dz[:ndx]), None if u is None else u + dz[ndx:]


def _model_blocks(model, x, u, hessians: bool, discrete: bool):
    """Analytic and finite-difference blocks of an ActionModel (``discrete``, next state
    ``xnext`` compared by ⊖) or a DifferentialActionModel (``xout`` compared by -):
    {name: (analytic, numeric, estimated error, is a Hessian)}."""
    state, ndx = model.state, model.state.ndx
    nz = ndx + (0 if u is None else model.nu)
    out = "xnext" if discrete else "xout"
    data, probe = model.create_data(), model.create_data()
    model.calc(data, x, u)
    model.calc_diff(data, x, u)
    analytic = {n: np.array(getattr(data, n), dtype=float) for n in DERIVATIVES + ("Gx", "Gu")}
    f0 = None if u is None else np.array(getattr(data, out), dtype=float)
    ng = data.g.shape[0]

    def values(dz):
        """[f ⊖ f0 (running), cost, g] at the perturbed point, and their magnitudes."""
        xp, up = _perturb(state, x, u, dz)
        model.calc(probe, xp, up)
        cost, g = probe.cost, np.array(probe.g, dtype=float)
        if u is None:
            return np.append(cost, g), np.append(abs(cost), np.abs(g))
        f = getattr(probe, out)
        y = state.diff(f0, f) if discrete else np.array(f, dtype=float)
        m = np.full(y.size, np.max(np.abs(f))) if discrete else np.abs(f)
        return np.concatenate([y, [cost], g]), np.concatenate([m, [abs(cost)], np.abs(g)])

    J, E = _jacobian_by_differences(values, nz)
    blocks = {}
    nf = J.shape[0] - 1 - ng  # the rows of f (0 on a terminal node), then cost, then g
    if u is not None:
        blocks["Fx"] = (analytic["Fx"], J[:nf, :ndx], E[:nf, :ndx], False)
        blocks["Fu"] = (analytic["Fu"], J[:nf, ndx:], E[:nf, ndx:], False)
    blocks["Lx"] = (analytic["Lx"], J[nf, :ndx], E[nf, :ndx], False)
    if u is not None:
        blocks["Lu"] = (analytic["Lu"], J[nf, ndx:], E[nf, ndx:], False)
    if ng:
        blocks["Gx"] = (analytic["Gx"], J[nf + 1:, :ndx], E[nf + 1:, :ndx], False)
        if u is not None:
            blocks["Gu"] = (analytic["Gu"], J[nf + 1:, ndx:], E[nf + 1:, ndx:], False)
    if not hessians:
        return blocks

    def gradient(dz):
        xp, up = _perturb(state, x, u, dz)
        model.calc(probe, xp, up)
        model.calc_diff(probe, xp, up)
        J_int = state.Jintegrate(x, dz[:ndx])[1]
        g, m = probe.Lx @ J_int, np.abs(probe.Lx) @ np.abs(J_int)
        if u is None:
            return g, m
        return np.concatenate([g, probe.Lu]), np.concatenate([m, np.abs(probe.Lu)])

    H, E = _jacobian_by_differences(gradient, nz)
    blocks["Lxx"] = (analytic["Lxx"], H[:ndx, :ndx], E[:ndx, :ndx], True)
    if u is not None:
        blocks["Lxu"] = (analytic["Lxu"], H[:ndx, ndx:], E[:ndx, ndx:], True)
        blocks["Luu"] = (analytic["Luu"], H[ndx:, ndx:], E[ndx:, ndx:], True)
    return blocks


def _residual_blocks(residual, x, u):
    """Rx, Ru of a Residual against differences of r(x ⊕ dx, u + du); on a multibody state
    the node's kinematics (the contract of :mod:`ddpkit.costs.residual`) are computed in
    a fresh ``pinocchio.Data`` at every point."""
    from ddpkit.multibody.kinematics import NEEDS, calc_calls, diff_calls
    from ddpkit.state import StateMultibody

    state = residual.state
    before_calc = before_diff = None
    pin_data = None
    if isinstance(state, StateMultibody):
        pin_data = state.pin_model.createData()
        before_calc = calc_calls(state.pin_model, NEEDS, True, running=False)
        before_diff = diff_calls(state.pin_model, NEEDS, True, running=False)
    rdata = residual.create_data(pin_data)

    def calc(xp, up):
        if before_calc is not None:
            before_calc(pin_data, xp[:state.nq], xp[state.nq:])
        residual.calc(rdata, xp, up)

    calc(x, u)
    if before_diff is not None:
        before_diff(pin_data, x[:state.nq], x[state.nq:])
    residual.calc_diff(rdata, x, u)
    Rx, Ru = np.array(rdata.Rx, dtype=float), np.array(rdata.Ru, dtype=float)
    ndx = state.ndx

    def values(dz):
        calc(*_perturb(state, x, u, dz))
        return np.array(rdata.r, dtype=float), np.abs(rdata.r)

    J, E = _jacobian_by_differences(values, ndx + (0 if u is None else residual.nu))
    blocks = {"Rx": (Rx, J[:, :ndx], E[:, :ndx], False)}
    if u is not None:
        blocks["Ru"] = (Ru, J[:, ndx:], E[:, ndx:], False)
    return blocks


def _state_blocks(state: State, x0, x1, dx):
    """The two Jacobians of Jdiff(x0, x1) and of Jintegrate(x0, dx), against differences
    of ``x1 ⊖ x0`` and ``x0 ⊕ dx`` in the tangent space."""
    ndx = state.ndx
    J0, J1 = state.Jdiff(x0, x1)
    Jx, Jdx = state.Jintegrate(x0, dx)
    y0 = state.integrate(x0, dx)
    size = max(np.max(np.abs(x0)), np.max(np.abs(x1)), np.max(np.abs(y0)))

    def of(fn):
        return lambda dz: (fn(dz), np.full(ndx, size))

    fns = {"Jdiff_x0": (J0, of(lambda dz: state.diff(state.integrate(x0, dz), x1))),
           "Jdiff_x1": (J1, of(lambda dz: state.diff(x0, state.integrate(x1, dz)))),
           "Jintegrate_x": (Jx, of(lambda dz: state.diff(
               y0, state.integrate(state.integrate(x0, dz), dx)))),
           "Jintegrate_dx": (Jdx, of(lambda dz: state.diff(y0, state.integrate(x0, dx + dz))))}
    blocks = {}
    for name, (analytic, fn) in fns.items():
        D, E = _jacobian_by_differences(fn, ndx)
        blocks[name] = (np.array(analytic, dtype=float), D, E, False)
    return blocks


def _worst(name: str, a: np.ndarray, b: np.ndarray) -> WorstEntry | None:
    if a.size == 0:
        return None
    diff = np.abs(a - b)
    flat = int(np.nanargmax(diff)) if np.isfinite(diff).any() else 0
    index = np.unravel_index(flat, a.shape)
    return WorstEntry(name, tuple(int(i) for i in index), float(a[index]), float(b[index]))


def check_derivatives(obj: ActionModel | DifferentialActionModel | Residual | State,
                      x: np.ndarray | None = None, u: np.ndarray | None = None,
                      terminal: bool = False, hessians: bool = True, tol: float = 1e-6,
                      tol_hessian: float = 1e-4, rng: np.random.Generator | None = None,
                      raise_error: bool = True) -> DerivativeCheck:
    """Compare analytic derivatives with central finite differences at (x, u).

    ``obj`` is one of:

    - an :class:`ActionModel`: Fx, Fu (of ``f(x ⊕ dx, u + du) ⊖ f(x, u)``), Lx, Lu, the
      constraint Jacobians Gx, Gu (of g, when the model has constraints) and, unless
      ``hessians=False``, Lxx, Lxu, Luu;
    - a :class:`~ddpkit.multibody.DifferentialActionModel`: Fx = ∂xout/∂x, Fu = ∂xout/∂u
      and the same cost and constraint derivatives;
    - a :class:`~ddpkit.costs.Residual`: Rx, Ru of r(x ⊕ dx, u + du); on a multibody state
      the kinematics of the node contract (forward kinematics, frame placements, centre of
      mass; then joint Jacobians, velocity derivatives, Jcom) are computed in a fresh
      ``pinocchio.Data`` given to ``create_data``;
    - a :class:`~ddpkit.state.State`: ``Jdiff_x0``, ``Jdiff_x1`` of ``x1 ⊖ x0`` (x0 = x,
      x1 random) and ``Jintegrate_x``, ``Jintegrate_dx`` of ``x ⊕ dx`` (dx random), against
      differences of ``diff`` and ``integrate`` in the tangent space (u must be None).

    States are perturbed on their manifold (``x ⊕ h e_i``) and points compared in the
    tangent space. First derivatives are differences of calc; Hessians are differences of
    the analytic gradient, ``∂/∂z [Jintegrate(x, z)ᵀ Lx(x ⊕ z), Lu]`` (so a Gauss-Newton
    model needs ``hessians=False``). Each entry uses the step of ``CHECK_STEPS`` (1e-6 or
    1e-3) of smaller estimated error ``err = 2 |D_h - D_2h| + 4 eps |f| / h``.

    Each block B is judged by its own size (:func:`block_error`):

        error_B = max |a - b| / max(max |b|, floor),  floor = 1e-12 · max over blocks |b|

    (a block that is exactly zero is thus compared absolutely), against
    ``tol_B = max(tol, max err / max(max |b|, floor))``: ``tol`` (``tol_hessian`` for the
    Hessians), raised where the finite differences themselves are less accurate (marked
    ``*`` in the table). ``str(check)`` gives per block the error, tolerance, OK or FAIL,
    and the worst entry (``Lu[3]``, ``Fx[2, 5]``) with its analytic and finite-difference
    values; ``check.ok``, ``check.errors``, ``check.worst`` hold the same.

    x and u default to random points (``state.rand(rng)`` and a standard normal u);
    ``terminal=True`` checks a terminal node (u is None: Lx and Lxx, or Rx). Raises
    AssertionError with the table unless ``raise_error`` is False; ValueError on bad input.
    """
    from ddpkit.costs.residual import Residual
    from ddpkit.multibody.free_fwd import DifferentialActionModel

    kinds = (ActionModel, DifferentialActionModel, Residual, State)
    if not isinstance(obj, kinds):
        raise ValueError("obj: expected an ActionModel, a DifferentialActionModel, a Residual "
                         f"or a State, got {type(obj).__name__}")
    tol = as_number(tol, "tol")
    tol_hessian = as_number(tol_hessian, "tol_hessian")
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy Generator, got {type(rng).__name__}")
    rng = np.random.default_rng() if rng is None else rng
    state = obj if isinstance(obj, State) else obj.state
    x = state.rand(rng) if x is None else state.check(x, "x")
    name = type(obj).__name__
    if isinstance(obj, State):
        if u is not None:
            raise ValueError(f"u: a State has no control, got {u!r}")
        blocks = _state_blocks(obj, x, state.rand(rng), 0.5 * rng.standard_normal(state.ndx))
        subject = f"{name} at a random pair of points"
    else:
        if terminal:
            u = None
        else:
            u = rng.standard_normal(obj.nu) if u is None else as_vector(u, obj.nu, "u")
        where = "a terminal node" if u is None else "a running node"
        if isinstance(obj, Residual):
            blocks = _residual_blocks(obj, x, u)
        else:
            blocks = _model_blocks(obj, x, u, hessians, isinstance(obj, ActionModel))
        subject = f"{name} at {where}"
    largest = max((float(np.max(np.abs(b))) for _, b, _, _ in blocks.values() if b.size),
                  default=0.0)
    floor = SCALE_FLOOR * largest if largest > 0 else float(np.finfo(float).tiny)
    errors, tolerance, worst, raised = {}, {}, {}, set()
    for block, (a, b, err, hessian) in blocks.items():
        a = a.reshape(b.shape)
        errors[block] = block_error(a, b, floor)
        scale = max(float(np.max(np.abs(b))), floor) if b.size else 1.0
        base = tol_hessian if hessian else tol
        noise = float(np.max(err)) / scale if b.size else 0.0
        tolerance[block] = max(base, noise)
        if noise > base:
            raised.add(block)
        worst[block] = _worst(block, a, b)
    check = DerivativeCheck(errors, tolerance, worst, frozenset(raised), floor, subject,
                            {k: v[0] for k, v in blocks.items()},
                            {k: v[1] for k, v in blocks.items()})
    if raise_error and not check.ok:
        raise AssertionError(f"derivatives of {name} differ from finite differences:\n{check}")
    return check
