"""Continuous-time multibody dynamics ``a = f(x, u)`` with a cost ``l(x, u)``, evaluated on
stacks of nodes.

A :class:`DifferentialActionModel` gives the acceleration ``xout`` (nv) of ``x = [q, v]``,
its Jacobians ``Fx = da/dx`` (nv, ndx) and ``Fu = da/du`` (nv, nu), and a cost with its
derivatives; an integrator (:mod:`ddpkit.multibody.integrators`) makes it a discrete-time
action model.

:class:`FreeFwdDynamics` is the free forward dynamics of a Pinocchio model,
``(M(q) + diag(armature)) a = tau(x, u) - b(q, v)``: M from ``pin.crba``, b (and the
forward kinematics) from ``pin.nonLinearEffects``, a compiled Cholesky solve
(:func:`affine_acceleration`); derivatives from ``pin.computeABADerivatives`` or, with
armature, the RNEA derivatives, as Crocoddyl does. Not ``pin.aba``: Pinocchio's Python
bindings of aba, computeABADerivatives' siblings and the cholesky module copy the whole
``pinocchio.Model`` on every call (a mimic-joint check), 2 to 16 us for the robots here;
CRBA + NLE + Cholesky costs about half of ``pin.aba`` from Python and agrees with it to
rounding.

The node loop (:mod:`ddpkit.multibody.kinematics`): a stack computes its nodes' Pinocchio
quantities one node after the other in ONE workspace ``pinocchio.Data`` (a horizon of Data,
135 KB each for the Panda, does not stay in the caches), and right after node i's calls
hands them to every cost term (the cost sum's readers, a per-node user residual included).
What is left, the costs' batch phase and the actuation chain ``Fu = Minv S``, works on the
stacks. A node's ``data.pinocchio`` is that workspace: after a pass it holds the last
node's kinematics; call ``model.calc(data, x, u)`` to see one node's.

A free rigid body (a model whose only joint is a free flyer, without armature: the
quadrotor) needs no Pinocchio call at all: on a stack of more than one node whose costs all
read their kinematics in batch (:meth:`ddpkit.costs.CostSum.body_readers`), the dynamics,
their derivatives and the body's placements are compiled kernels over the whole stack
(:mod:`ddpkit.multibody.freeflyer`), selected automatically; a node's own data (a stack
of one) keeps Pinocchio's workspace.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_vector, unwritten
from ddpkit._dense import cho_solve_inplace, cholesky, inverse_from_factor
from ddpkit._jit import njit
from ddpkit.action import ControlledModel, constraints_after
from ddpkit.multibody import freeflyer
from ddpkit.multibody.actuation import ActuationModel
from ddpkit.multibody.kinematics import NEEDS, calc_calls, diff_calls
from ddpkit.stack import OnePath, Row, Stack, inherited_unless
from ddpkit.state import State, StateMultibody


_NO_READERS: list = []


class DifferentialActionModel(ControlledModel, OnePath):
    """Base class of continuous-time models ``a = f(x, u)`` on ``x = [q, v]`` with cost
    ``l(x, u)``, written per node (``calc(data, x, u, with_cost=True)``, ``calc_diff``) or
    for a stack (``calc_batch(stack, xs, us, with_cost=True)``, ``calc_diff_batch``).

    ``u`` is None on a terminal node (only the cost and Lx, Lxx). ``with_cost=False`` lets
    a caller that only needs the dynamics (RK4's inner stages) skip the cost terms, the
    constraints and the kinematics they need. calc_diff follows calc at the same point
    and may reuse it. ``constraints`` (a :class:`~ddpkit.ConstraintSet`) are evaluated
    with the costs: ``data.g``, ``data.Gx``, ``data.Gu``; an integrator passes them
    through to its discrete-time node.
    """

    PAIRS = (("calc", "calc_batch"), ("calc_diff", "calc_diff_batch"))
    #: True when calc_diff's cost Hessian is exact (an integrator's exact DDP then
    #: differentiates only the dynamics twice); False: Gauss-Newton.
    exact_cost_hessian = False

    def __init__(self, state: State, nu: int, u_lb=None, u_ub=None,
                 constraints=None) -> None:
        if isinstance(state, State) and state.ndx % 2:
            raise ValueError(f"state: expected x = [q, v] with ndx = 2 nv, got ndx={state.ndx}")
        super().__init__(state, nu, u_lb, u_ub, constraints)
        self.nv = state.ndx // 2

    @classmethod
    def defined(cls, written: frozenset) -> None:
        # The control-affine form describes the parent's equations, not a subclass's.
        inherited_unless(cls, written, {"calc", "calc_batch"}, "affine_plan",
                         DifferentialActionModel.affine_plan)
        constraints_after(cls, written)

    def create_stack(self, n: int, **views) -> Stack:
        """``xout`` (n, nv), ``cost`` (n,), ``Fx`` (n, nv, ndx), ``Fu`` (n, nv, nu), the
        cost derivatives ``Lx`` ... ``Luu`` and the constraints' ``g``, ``Gx``, ``Gu``;
        ``views`` replaces some by a caller's arrays, and may give ``constraint_set`` (a
        ConstraintSet in place of the model's: an integrator's) and ``pin_data`` (the
        workspace its residuals read)."""
        nv, ndx, nu = self.nv, self.state.ndx, self.nu
        shapes = dict(xout=(nv,), cost=(), Fx=(nv, ndx), Fu=(nv, nu), Lx=(ndx,), Lu=(nu,),
                      Lxx=(ndx, ndx), Lxu=(ndx, nu), Luu=(nu, nu))
        stack = Stack(n, **{name: views.get(name, shape) for name, shape in shapes.items()})
        self.add_constraint_fields(stack, views, views.get("constraint_set"),
                                   views.get("pin_data"))
        return stack

    def create_data(self) -> Row:
        """A fresh data object for one node (a stack of one)."""
        return self.create_stack(1).row(0)

    def calc(self, data: Row, x: np.ndarray, u: np.ndarray | None = None,
             with_cost: bool = True) -> None:
        """Fill ``data.xout`` (running nodes) and ``data.cost``."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff(self, data: Row, x: np.ndarray, u: np.ndarray | None = None,
                  with_cost: bool = True) -> None:
        """Fill Fx Fu (running nodes) and the cost derivatives, after :meth:`calc`."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                   with_cost: bool = True) -> None:
        """:meth:`calc` on every node of ``stack``: ``stack.xout`` and ``stack.cost``."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                        with_cost: bool = True) -> None:
        """:meth:`calc_diff` on every node of ``stack`` (after :meth:`calc_batch`)."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        """The controls that hold the system still at ``x`` (zero velocity and
        acceleration); models without such controls raise NotImplementedError."""
        raise NotImplementedError(f"{type(self).__name__} has no quasi-static controls")

    def affine_plan(self, stack: Stack) -> "AffinePlan | None":
        """The control-affine form ``M a = S u - b`` of the nodes of ``stack`` for an
        integrator's compiled forward pass, or None (this default: no such form)."""
        return None


@njit(cache=True, error_model="numpy", nogil=True)
def affine_acceleration(M, b, tau, armature, L, a):
    """a = (M + diag(armature))^-1 (tau - b), M symmetric positive definite (its lower
    triangle is read), by the Cholesky factor L (nv, nv) that it leaves behind. False
    (a unset) when M + diag(armature) is not positive definite (a non-finite state)."""
    n = a.shape[0]
    for r in range(n):
        for c in range(r + 1):
            L[r, c] = M[r, c]
        L[r, r] += armature[r]
    if not cholesky(L, n, L):
        return False
    factored_acceleration(L, b, tau, a)
    return True


@njit(cache=True, error_model="numpy", nogil=True)
def factored_acceleration(L, b, tau, a):
    """a = (L L')^-1 (tau - b), L the Cholesky factor of M + diag(armature) (the solve of
    :func:`affine_acceleration`, for a factor that is already known: a free body's)."""
    n = a.shape[0]
    for r in range(n):
        a[r] = tau[r] - b[r]
    cho_solve_inplace(L, n, a.reshape((n, 1)), 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _accelerations(L0, b, taus, L, a):
    """a[i] = M⁻¹ (taus[i] - b[i]) at every node from the one factor L0 of a free body's
    constant M (the factor affine_acceleration would make at each node), copied to L[i]."""
    n = L0.shape[0]
    for i in range(a.shape[0]):
        for r in range(n):
            for c in range(n):
                L[i, r, c] = L0[r, c]
        factored_acceleration(L0, b[i], taus[i], a[i])


@njit(cache=True, error_model="numpy", nogil=True)
def _store_derivatives(i, da_dq, da_dv, Minv, Fx, Minvs):
    """Node i's ABA derivatives into the stacks: Fx[i] = [da_dq, da_dv], Minvs[i] = Minv."""
    nv = da_dq.shape[0]
    for r in range(nv):
        for c in range(nv):
            Fx[i, r, c] = da_dq[r, c]
            Fx[i, r, nv + c] = da_dv[r, c]
            Minvs[i, r, c] = Minv[r, c]


class AffinePlan:
    """The control-affine form ``(M(q) + diag(armature)) a = S u - b(q, v)`` of a stack's
    nodes, for an integrator's compiled forward pass: ``kinematics(pinocchio, q, v)`` makes
    node i's Pinocchio calls (M into ``M``, b into ``b``, the workspace's arrays); the
    integrator then computes, compiled, ``tau = S u`` into ``tau[i]`` and the acceleration
    into ``acceleration[i]`` (its factor into ``chol[i]``) and calls each of the costs'
    ``readers`` ``fn(rows[i], i, xs, us, pinocchio)``; :meth:`finish` runs the costs' batch
    phase. A stack keeps its plan while the costs' readers stay the same."""

    def __init__(self, model: "FreeFwdDynamics", stack: Stack) -> None:
        self.model, self.stack = model, stack
        self.S = np.ascontiguousarray(model.actuation.constant_dtau_du)
        self.armature = model.armature
        self.tau, self.chol, self.acceleration = stack.actuation.tau, stack.chol, stack.xout
        pdata = stack.pinocchio
        self.M, self.b = pdata.M, pdata.nle
        self.kinematics, self.readers = model._loop(stack, "calc", running=True)
        self.pinocchio = pdata
        #: (FreeBody, batch readers, BodyKinematics) when the compiled free body applies.
        self.free_body = model.free_body(stack)

    def finish(self, xs: np.ndarray, us: np.ndarray) -> None:
        """After the rollout through ``xs`` (n, nx) under ``us`` (n, nu): the costs."""
        self.model._costs(self.stack, xs, us, "calc_batch")


class FreeFwdDynamics(DifferentialActionModel):
    """Free forward dynamics ``a = (M(q) + diag(armature))^-1 (tau(x, u) - b(q, v))``.

    Parameters
    ----------
    state: a :class:`~ddpkit.state.StateMultibody`.
    actuation: an :class:`~ddpkit.multibody.actuation.ActuationModel` on the same model
        (sets nu).
    costs: a ``ddpkit.costs.CostSum`` (None: zero cost).
    armature: nv non-negative rotor inertias added to the diagonal of M (None: zero).
    u_lb, u_ub: optional control bounds (default unbounded).
    constraints: a :class:`~ddpkit.ConstraintSet` on the same state and nu (None: none),
        evaluated in the node loop with the costs.
    """

    evaluates_constraints = True  # in the node loop, with the costs

    def __init__(self, state: StateMultibody, actuation: ActuationModel, costs=None,
                 armature=None, u_lb=None, u_ub=None, constraints=None) -> None:
        check_actuation(state, actuation)
        super().__init__(state, actuation.nu, u_lb, u_ub, constraints)
        self.pin_model = state.pin_model
        self.actuation = actuation
        self.costs = _check_costs(costs, state, actuation.nu)
        self.armature = armature
        self._body = freeflyer.FreeBody.of(self.pin_model)

    @property
    def armature(self) -> np.ndarray:
        """Rotor inertias (nv) added to the diagonal of the mass matrix."""
        return self._armature

    @armature.setter
    def armature(self, value) -> None:
        arm = np.zeros(self.nv) if value is None else as_vector(value, self.nv, "armature")
        if (arm < 0).any():
            raise ValueError(f"armature: expected non-negative values, got {arm.tolist()}")
        self._armature = arm
        self._armature.setflags(write=False)
        # Without armature the derivatives are Pinocchio's ABA derivatives.
        self._with_armature = bool(arm.any())

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """The base fields, with the cost derivatives those of the cost sum's stack
        ``costs``; the constraints' stack ``constraints`` (when there are constraints);
        the actuation's stack ``actuation``; ``chol`` (n, nv, nv), the Cholesky
        factors of M + diag(armature) of the last calc; ``Minv`` (n, nv, nv) (the stack
        ``Fu`` itself when the actuation is the identity); the workspace ``pinocchio``;
        on a free body, its placements ``body_R`` (n, 3, 3) and ``body_p`` (n, 3) of the
        compiled path's last pass (:meth:`free_body`)."""
        nv = self.nv
        pdata = self.pin_model.createData()
        stack = with_costs(self.costs, n, pdata, views, super().create_stack, pin_data=pdata)
        stack.add("actuation", self.actuation.create_stack(n))
        stack.add("chol", (nv, nv))
        S = self.actuation.constant_dtau_du
        identity = S is not None and S.shape == (nv, nv) and np.array_equal(S, np.eye(nv))
        stack.identity = identity
        stack.add("Minv", stack.Fu if identity else (nv, nv))
        if self._body is not None:  # the body's placements, left by the compiled kernels
            stack.add("body_R", (3, 3))
            stack.add("body_p", (3,))
        return stack

    def free_body(self, stack: Stack, phase: str = "calc", with_cost: bool = True
                  ) -> tuple | None:
        """(FreeBody, the batch readers of ``phase``, the stack's BodyKinematics) when
        the stack's running nodes take the compiled free-body path: the model is one free
        body without armature, the stack has more than one node, and every cost and
        constraint reads in batch; None otherwise (Pinocchio's node loop)."""
        body = self._body
        if body is None or self._with_armature or stack.n < 2:
            return None
        parts = self._parts(stack, with_cost)
        # Kept per stack while the parts' readers are the same lists (a new layout of the
        # costs makes new ones) and the placements the stack's own (not a view's).
        signature = [part.readers(pstack, phase) for part, pstack in parts]
        cache = stack.__dict__.setdefault("free_bodies", {})
        entry = cache.get((phase, with_cost))
        if (entry is not None and len(entry[0]) == len(signature)
                and all(a is b for a, b in zip(entry[0], signature))
                and (entry[1] is None or entry[1][2].R is stack.body_R)):
            return entry[1]
        readers, result = [], None
        for part, pstack in parts:
            more = (part.body_readers(pstack, phase)
                    if part.needs <= {"frames", "jacobians"} else None)
            if more is None:
                break
            readers += more
        else:
            result = body, readers, freeflyer.BodyKinematics(body, stack.body_R, stack.body_p)
        cache[(phase, with_cost)] = (signature, result)
        return result

    def _loop(self, stack: Stack, phase: str, running: bool, with_cost: bool = True):
        """(calls, readers) of a pass: ``calls(data, q, v)`` node i's Pinocchio calls for
        ``phase`` ("calc" or "calc_diff", see :mod:`ddpkit.multibody.kinematics`), then
        each reader ``fn(rows[i], i, xs, us, data)`` of the costs' and the constraints'
        ``readers``."""
        make = calc_calls if phase == "calc" else diff_calls
        return node_loop(stack, phase, self._parts(stack, with_cost), (phase, running),
                         lambda needs, frames: make(self.pin_model, needs, frames, running))

    def _parts(self, stack: Stack, with_cost: bool) -> list:
        """(model, its stack) of what the node loop evaluates besides the dynamics: the
        cost sum and the constraint set, those that exist (none without ``with_cost``)."""
        if not with_cost:
            return []
        parts = [] if self.costs is None else [(self.costs, stack.costs)]
        if "constraints" in stack.fields:
            parts.append((stack.constraint_set, stack.constraints))
        return parts

    def _costs(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None, method: str,
               with_cost: bool = True) -> None:
        """The batch phase (``method`` "calc_batch" or "calc_diff_batch") of the costs and
        of the constraints."""
        if with_cost and self.costs is not None:
            getattr(self.costs, method)(stack.costs, xs, us, read=False)
        elif method == "calc_batch":
            stack.cost[:] = 0.0
        if with_cost and "constraints" in stack.fields:
            getattr(stack.constraint_set, method)(stack.constraints, xs, us, read=False)

    def _terminal(self, stack: Stack, xs: np.ndarray, phase: str, with_cost: bool) -> None:
        """A terminal pass (no dynamics): the kinematics the costs and constraints need
        node by node, if any, then their batch phase."""
        calls, readers = self._loop(stack, phase, False, with_cost)
        if readers or any(part.needs for part, _ in self._parts(stack, with_cost)):
            nq, pdata = self.state.nq, stack.pinocchio
            for i, x in enumerate(xs):
                calls(pdata, x[:nq], x[nq:])
                for fn, rows in readers:
                    fn(rows[i], i, xs, None, pdata)
        self._costs(stack, xs, None, phase + "_batch", with_cost)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                   with_cost: bool = True) -> None:
        """Node by node the Pinocchio calls, the costs' readers and the compiled
        acceleration; then the costs' batch phase."""
        if us is None:
            return self._terminal(stack, xs, "calc", with_cost)
        self.actuation.calc_batch(stack.actuation, xs, us)
        arm, taus, Ls, accelerations = (self._armature, stack.actuation.tau, stack.chol,
                                        stack.xout)
        compiled = self.free_body(stack, "calc", with_cost)
        if compiled is not None:
            body, readers, kinematics = compiled
            b = np.empty((stack.n, self.nv))
            freeflyer.stack_nle(body.params, xs, b, kinematics.R, kinematics.p)
            _accelerations(body.L, b, taus, Ls, accelerations)
            for read, rstack in readers:
                read(rstack, "calc", kinematics)
            self._costs(stack, xs, us, "calc_batch", with_cost)
            return
        nq, pdata = self.state.nq, stack.pinocchio
        calls, readers = self._loop(stack, "calc", True, with_cost)
        M, b = pdata.M, pdata.nle
        for i, x in enumerate(xs):
            calls(pdata, x[:nq], x[nq:])
            if not affine_acceleration(M, b, taus[i], arm, Ls[i], accelerations[i]):
                accelerations[i] = np.nan
            for fn, rows in readers:
                fn(rows[i], i, xs, us, pdata)
        self._costs(stack, xs, us, "calc_batch", with_cost)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                        with_cost: bool = True) -> None:
        """Node by node the dynamics derivatives (ABA's, or RNEA's with armature), the
        costs' kinematics and readers; then the actuation chain and the costs' batch
        phase (Gauss-Newton sums) on the stacks."""
        if us is None:
            return self._terminal(stack, xs, "calc_diff", with_cost)
        actuation, armature, astack = self.actuation, self._with_armature, stack.actuation
        actuation.calc_diff_batch(astack, xs, us)
        S, Fx, Fu, Minv = actuation.constant_dtau_du, stack.Fx, stack.Fu, stack.Minv
        compiled = self.free_body(stack, "calc_diff", with_cost)
        if compiled is not None:
            body, readers, kinematics = compiled
            freeflyer.stack_derivatives(body.params, body.M, body.Minv, xs, Fx, Minv)
            for read, rstack in readers:
                read(rstack, "calc_diff", kinematics)
        else:
            self._pinocchio_diff(stack, xs, us, with_cost)
        if armature:  # da/dx = Minv (dtau/dx - d rnea/dx), Fu = Minv dtau/du
            if actuation.depends_on_x:
                Fx += np.matmul(Minv, astack.dtau_dx)
            np.matmul(Minv, astack.dtau_du, out=Fu)
        elif S is None:
            if actuation.depends_on_x:
                Fx += np.matmul(Minv, astack.dtau_dx)
            np.matmul(Minv, astack.dtau_du, out=Fu)
        elif not stack.identity:  # Fu = Minv S; with S = I it is Minv, written above
            np.matmul(Minv, S, out=Fu)
        self._costs(stack, xs, us, "calc_diff_batch", with_cost)

    def _pinocchio_diff(self, stack: Stack, xs: np.ndarray, us: np.ndarray,
                        with_cost: bool) -> None:
        """Node by node the dynamics derivatives (ABA's, or RNEA's with armature) into
        Fx and Minv, the costs' kinematics and their readers."""
        nq, pdata, model = self.state.nq, stack.pinocchio, self.pin_model
        calls, readers = self._loop(stack, "calc_diff", True, with_cost)
        Fx, Minv, taus = stack.Fx, stack.Minv, stack.actuation.tau
        derivatives, armature = pin.computeABADerivatives, self._with_armature
        for i, x in enumerate(xs):
            q, v = x[:nq], x[nq:]
            if armature:
                self._armature_diff(stack, i, q, v)
            else:  # views of pdata.ddq_dq, ddq_dv and Minv (symmetric), copied at once
                _store_derivatives(i, *derivatives(model, pdata, q, v, taus[i]), Fx, Minv)
            if calls is not None:
                calls(pdata, q, v)
            for fn, rows in readers:
                fn(rows[i], i, xs, us, pdata)

    def _armature_diff(self, stack: Stack, i: int, q: np.ndarray, v: np.ndarray) -> None:
        """Node i's ``Fx[i] = -Minv d rnea(q, v, a)/d(q, v)`` and ``Minv[i]`` with
        ``Minv = (M + diag(armature))^-1`` from calc's factor: a solves
        (M + diag(armature)) a = tau - b, so differentiating at fixed a,
        (M + diag(armature)) da/dx = dtau/dx - d rnea/dx (dtau/dx added by the caller)."""
        nv, pdata = self.nv, stack.pinocchio
        Minv = stack.Minv[i]
        inverse_from_factor(stack.chol[i], Minv)
        pin.computeRNEADerivatives(self.pin_model, pdata, q, v, stack.xout[i])
        dtau_dx = np.empty((nv, 2 * nv))
        np.negative(pdata.dtau_dq, out=dtau_dx[:, :nv])
        np.negative(pdata.dtau_dv, out=dtau_dx[:, nv:])
        np.matmul(Minv, dtau_dx, out=stack.Fx[i])

    @property
    def exact_cost_hessian(self) -> bool:
        """True when the cost's Hessian is exact: no costs, or a cost sum with
        ``exact_hessian`` (exact DDP then differentiates only the dynamics twice)."""
        return self.costs is None or self.costs.exact_hessian

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        """The controls that hold the robot still at x's configuration
        (:func:`quasi_static_controls`)."""
        return quasi_static_controls(self.actuation, self.state.check(x, "x")[:self.state.nq])

    def affine_plan(self, stack: Stack) -> AffinePlan | None:
        """The control-affine form of the stack's nodes (see :class:`AffinePlan`), or None
        when the actuation is not a constant ``tau = S u``."""
        actuation = self.actuation
        if not actuation.computes_S_u or actuation.constant_dtau_du is None:
            return None
        plan = stack.__dict__.get("plan")  # a view of the stack has its own plan
        free_body = self.free_body(stack)  # its readers are checked there
        if plan is None or plan.stack is not stack or (free_body is None and (
                plan.readers is not self._loop(stack, "calc", running=True)[1])):
            plan = stack.plan = AffinePlan(self, stack)
        plan.armature = self.armature  # it may have been reassigned since
        plan.free_body = free_body  # so may the costs and the armature
        return plan


def node_loop(stack: Stack, phase: str, parts: list, key: tuple, make) -> tuple:
    """(calls, readers) of a node loop's pass ``phase``: the readers of ``parts`` ((model,
    its stack) pairs: the costs, the constraints) merged, and the Pinocchio calls
    ``make(needs, frames)`` for the union of their needs, made once per stack under
    ``key + (needs, frames)`` (all the calls depend on, so a stack's views may share the
    cache)."""
    needs = frozenset().union(*(part.needs for part, _ in parts))
    frames = any(part.frames_in_loop for part, _ in parts)
    readers = _merged_readers(stack, phase, [part.readers(pstack, phase)
                                             for part, pstack in parts])
    loops = stack.__dict__.setdefault("loops", {})
    full_key = key + (needs, frames)
    calls = loops.get(full_key)
    if calls is None:
        calls = loops[full_key] = make(needs, frames)
    return calls, readers


def _merged_readers(stack: Stack, phase: str, lists: list) -> list:
    """The concatenation of the readers ``lists`` (the costs', the constraints'), one list
    object while its parts are the same objects (the plans compare readers by identity)."""
    lists = [part for part in lists if part]
    if len(lists) <= 1:
        return lists[0] if lists else _NO_READERS
    cache = stack.__dict__.setdefault("merged_readers", {})
    entry = cache.get(phase)
    if entry is None or len(entry[0]) != len(lists) or any(
            a is not b for a, b in zip(entry[0], lists)):
        entry = cache[phase] = (lists, [reader for part in lists for reader in part])
    return entry[1]


def quasi_static_controls(actuation: ActuationModel, q: np.ndarray) -> np.ndarray:
    """u with tau(x, u) = g(q) at x = [q, 0] (a = 0): the least-squares solution of
    ``dtau_du u = g(q) - tau(x, 0)``, exact when the actuation can balance gravity (the
    Panda's g(q); the quadrotor's hover thrusts when level)."""
    model = actuation.state.pin_model
    g = pin.computeGeneralizedGravity(model, model.createData(), q)
    x_still = np.concatenate([q, np.zeros(actuation.nv)])[None]
    stack, zero = actuation.create_stack(1), np.zeros((1, actuation.nu))
    actuation.calc_batch(stack, x_still, zero)
    actuation.calc_diff_batch(stack, x_still, zero)
    return np.linalg.lstsq(stack.dtau_du[0], g - stack.tau[0], rcond=None)[0]


def check_actuation(state, actuation) -> None:
    """Raise ValueError unless ``state`` is a StateMultibody and ``actuation`` an
    ActuationModel on the same model."""
    if not isinstance(state, StateMultibody):
        raise ValueError(f"state: expected a StateMultibody, got {type(state).__name__}")
    if not isinstance(actuation, ActuationModel):
        raise ValueError("actuation: expected an ActuationModel, "
                         f"got {type(actuation).__name__}")
    if (actuation.state.nx, actuation.nv) != (state.nx, state.nv):
        raise ValueError(f"actuation: built on a state with nx={actuation.state.nx}, "
                         f"nv={actuation.nv}, expected nx={state.nx}, nv={state.nv}")


def with_costs(costs, n: int, pdata: pin.Data, views: dict, create, **extra) -> Stack:
    """A node model's stack, ``create(n, **views, **extra)``, whose cost fields are those
    of the cost sum's stack (added as ``costs``, reading the workspace ``pdata``) unless
    ``views`` gives them (a problem's arrays: the model then copies into them), and
    whose workspace ``pinocchio`` is ``pdata``."""
    cstack = None
    if costs is not None:
        cstack = costs.create_stack(n, pdata)
        views = dict(dict(cost=cstack.cost, Lx=cstack.Lx, Lu=cstack.Lu, Lxx=cstack.Lxx,
                          Lxu=cstack.Lxu, Luu=cstack.Luu), **views)
    stack = create(n, **views, **extra)
    if cstack is not None:
        stack.add("costs", cstack)
    stack.pinocchio = pdata
    return stack


def _check_costs(costs, state: State, nu: int):
    """``costs`` if it is a CostSum on ``state`` for ``nu`` controls, else ValueError."""
    if costs is None:
        return None
    from ddpkit.costs import CostSum  # the costs layer sits below; imported late for cycles
    if not isinstance(costs, CostSum):
        raise ValueError(f"costs: expected a ddpkit.costs.CostSum or None, "
                         f"got {type(costs).__name__}")
    cstate = costs.state
    if (cstate.nx, cstate.ndx) != (state.nx, state.ndx):
        raise ValueError(f"costs: built on a state with (nx, ndx) = {(cstate.nx, cstate.ndx)}, "
                         f"expected {(state.nx, state.ndx)}")
    if costs.nu != nu:
        raise ValueError(f"costs: built for nu={costs.nu}, the actuation has nu={nu}")
    unknown = set(costs.needs) - NEEDS
    if unknown:
        raise ValueError(f"costs: needs {sorted(unknown)}, expected a subset of {sorted(NEEDS)}")
    return costs
