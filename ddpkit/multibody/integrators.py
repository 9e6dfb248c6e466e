"""Integrators: discrete-time action models from a continuous-time model and a step dt.

Each integrator writes the next state as one step on the manifold, ``x+ = x ⊕ dx(x, u)``,
so its Jacobians come from one chain rule shared by all of them::

    Fx = Jx + Jdx ddx/dx,    Fu = Jdx ddx/du,    (Jx, Jdx) = state.Jintegrate(x, dx)

Costs: a running node costs ``dt * l(x, u)`` (the left rectangle rule, for every
integrator, RK4 included) and the terminal node ``l(x)`` unscaled. Each node may have its
own dt: build one integrator per distinct step, sharing the differential model.

Everything runs on stacks: the differential model evaluates the stack's nodes (its
Pinocchio calls node by node, the rest on stacks), then one compiled kernel applies the
chain rule above and the dt scaling to all nodes (on a Euclidean state Jintegrate is the
identity and is skipped; on a configuration Lie group only ``pin.dIntegrate``'s q block is
computed). RK4 evaluates its four stages as four stacks. The Euler forward pass
(:meth:`IntegratedEuler.rollout`) keeps in its sequential loop only each node's Pinocchio
calls and one compiled call for its control, acceleration and step (on a free body the
whole loop is one compiled call), and evaluates the costs of the whole run after the loop.
"""

from __future__ import annotations

import numpy as np

from ddpkit import se3
from ddpkit._checks import as_dt
from ddpkit._jit import njit
from ddpkit.policy import control_law
from ddpkit.action import ActionModel
from ddpkit.multibody.actuation import linear_torque
from ddpkit.multibody.free_fwd import (DifferentialActionModel, affine_acceleration,
                                       factored_acceleration)
from ddpkit.multibody.freeflyer import body_nle
from ddpkit.multibody.second_order import euler_terms
from ddpkit.stack import Stack

#: RK4 stage times as fractions of dt, and the weights of the stage slopes.
RK4_C = (0.0, 0.5, 0.5, 1.0)
RK4_W = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


class IntegratedActionModel(ActionModel):
    """Base of the integrators: ``x+ = x ⊕ dx(x, u)`` from a DifferentialActionModel,
    running cost ``dt * l(x, u)``, terminal cost ``l(x)``.

    The wrapped model is ``.differential``; the control bounds are its bounds. The node's
    constraints (``g``, ``Gx``, ``Gu`` at the node's (x, u), not scaled by dt) are the
    differential model's, or ``constraints`` given here (a node-specific set on a shared
    differential model, which must then have none): either way the differential model
    evaluates them, in its node loop.
    """

    evaluates_constraints = constraints_wrapped = True  # by the differential model

    def __init__(self, diff_model: DifferentialActionModel, dt: float,
                 constraints=None) -> None:
        if not isinstance(diff_model, DifferentialActionModel):
            raise ValueError("diff_model: expected a DifferentialActionModel, "
                             f"got {type(diff_model).__name__}")
        self.differential = diff_model  # first: the u_lb / u_ub setters write to it
        super().__init__(diff_model.state, diff_model.nu, diff_model.u_lb, diff_model.u_ub,
                         constraints)
        if self._constraints is not None and diff_model.constraints is not None:
            raise ValueError("constraints: the differential model has constraints of its "
                             "own; give the node's constraints to one of the two")
        self.nv = diff_model.nv
        self.dt = dt

    @property
    def constraints(self):
        """The node's constraints: those given to the integrator, else the differential
        model's (None: none)."""
        own = self._constraints
        return self.differential.constraints if own is None else own

    def _exact_costs(self) -> bool:
        """The differential model's claim: its cost sum's (dt scales it, exactly)."""
        return self.differential.exact_cost_hessian

    # The bounds live on the differential model, so both always agree.
    u_lb = property(lambda self: self.differential.u_lb,
                    lambda self, value: setattr(self.differential, "u_lb", value))
    u_ub = property(lambda self: self.differential.u_ub,
                    lambda self, value: setattr(self.differential, "u_ub", value))

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        """The differential model's quasi-static controls at ``x``."""
        return self.differential.quasi_static(x)

    @property
    def dt(self) -> float:
        """The time step of this node (positive)."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        self._dt = as_dt(value)

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """The action fields, the step ``dx`` (n, ndx), its Jacobians ``Dx`` (n, ndx, ndx)
        and ``Du`` (n, ndx, nu), and the differential model's stack ``differential``
        (whose constraints write this stack's ``g``, ``Gx``, ``Gu``)."""
        stack = super().create_stack(n, **views)
        ndx, nv = self.state.ndx, self.nv
        stack.add("dx", (ndx,))
        stack.add("Dx", (ndx, ndx))
        stack.add("Du", (ndx, self.nu))
        stack.add("differential", self.differential.create_stack(
            n, constraint_set=self.constraints, g=stack.g, Gx=stack.Gx, Gu=stack.Gu))
        if self.state.pinocchio_ops:  # Jintegrate = diag(dIntegrate, I)
            stack.add("Jq", (nv, nv))
            stack.add("Jdq", (nv, nv))
        elif not self.state.euclidean:
            stack.add("Jx", (ndx, ndx))
            stack.add("Jdx", (ndx, ndx))
        return stack

    def _terminal(self, stack: Stack, xs: np.ndarray) -> None:
        """A terminal node: x+ = x, cost l(x) unscaled."""
        self.differential.calc_batch(stack.differential, xs, None)
        stack.xnext[:] = xs
        stack.cost[:] = stack.differential.cost

    def _step_diff(self, stack: Stack, xs: np.ndarray) -> None:
        """Fx, Fu of xnext = x ⊕ dx from Dx = ddx/dx and Du = ddx/du (on a Euclidean state
        the chain kernels have written them already)."""
        state, Dx, Du, Fx, Fu = self.state, stack.Dx, stack.Du, stack.Fx, stack.Fu
        if state.euclidean:
            return
        if state.pinocchio_ops:  # Jintegrate = diag(dIntegrate, I)
            state.dintegrate_batch(xs, stack.dx, stack.Jq, stack.Jdq)
            _configuration_chain(stack.Jq, stack.Jdq, Dx, Du, Fx, Fu)
            return
        state.Jintegrate_batch(xs, stack.dx, stack.Jx, stack.Jdx)
        np.matmul(stack.Jdx, Dx, out=Fx)
        Fx += stack.Jx
        np.matmul(stack.Jdx, Du, out=Fu)


class _Euler(IntegratedActionModel):
    """Shared Euler step ``dx = dt [w; a]``, with w = v (explicit) or v + dt a (semi-implicit)."""

    semi_implicit = False

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None) -> None:
        if us is None:
            return self._terminal(stack, xs)
        diff = stack.differential
        self.differential.calc_batch(diff, xs, us)
        nv, dt, dx = self.nv, self._dt, stack.dx
        vs = xs[:, xs.shape[1] - nv:]
        np.multiply(diff.xout, dt, out=dx[:, nv:])  # dt a
        if self.semi_implicit:
            np.add(vs, dx[:, nv:], out=dx[:, :nv])  # v+ = v + dt a
            dx[:, :nv] *= dt
        else:
            np.multiply(vs, dt, out=dx[:, :nv])
        self.state.integrate_batch(xs, dx, stack.xnext)
        np.multiply(diff.cost, dt, out=stack.cost)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray,
                        us: np.ndarray | None = None) -> None:
        diff = stack.differential
        self.differential.calc_diff_batch(diff, xs, us)
        if us is None:
            stack.Lx[:] = diff.Lx
            stack.Lxx[:] = diff.Lxx
            return
        # Dx = d(dx)/dx and Du = d(dx)/du of the step dx = dt [w; a]: velocity rows dt da,
        # position rows dt da dt (semi-implicit: d(dt v+) = dt (dv + dt da)) or 0, plus
        # d(dt v)/dv = dt I; then Fx, Fu by the chain rule of x ⊕ dx (on a Euclidean state
        # Fx = I + Dx, Fu = Du, written by the kernel) and dt times the cost derivatives.
        _euler_chain(diff.Fx, diff.Fu, self._dt, self.semi_implicit, self.state.euclidean,
                     stack.Dx, stack.Du, stack.Fx, stack.Fu, diff.Lx, diff.Lu, diff.Lxx,
                     diff.Lxu, diff.Luu, stack.Lx, stack.Lu, stack.Lxx, stack.Lxu, stack.Luu)
        self._step_diff(stack, xs)

    def second_order_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None):
        """Exact DDP's terms without differences of whole nodes on free dynamics
        (:func:`ddpkit.multibody.second_order.euler_terms`), else the generic ones."""
        terms = euler_terms(self, stack, xs, us)
        return super().second_order_batch(stack, xs, us) if terms is None else terms

    def rollout(self, stack: Stack, xs: np.ndarray, us: np.ndarray, k: np.ndarray,
                K: np.ndarray, alpha: float, xs_out: np.ndarray, us_out: np.ndarray,
                gaps: np.ndarray | None = None,
                bounds: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """The forward pass over this run of nodes (see ActionModel.rollout).

        When the differential model offers the control-affine form M a = S u - b of its
        nodes (``affine_plan``), the sequential loop makes per node the Pinocchio calls of
        its dynamics and kinematics and one compiled call for the control
        ``u = us + alpha k + K (x ⊖ xs)``, the acceleration and the Euler step; on a
        configuration Lie group the state's difference and integrate (Pinocchio's, or the
        SE(3) kernels on a free flyer) do the configuration's part; on a free body the
        whole loop is compiled (:func:`_free_body_rollout`). A plan with ``dynamics`` (contact dynamics: tau = S u, the
        acceleration solved by the model) gets the loop of :meth:`_stepwise` instead. The
        costs of all nodes follow at once.
        """
        state = self.state
        plan = self.differential.affine_plan(stack.differential) if state.pinocchio_ops \
            else None
        if plan is None:
            return super().rollout(stack, xs, us, k, K, alpha, xs_out, us_out, gaps, bounds)
        n, nq, nv = us.shape[0], state.nq, self.nv
        if n == 0:
            return True
        closing = gaps is not None
        shift = (alpha - 1.0) * gaps if closing else _EMPTY2
        box = _EMPTY3 if bounds is None else np.stack(bounds)
        flags = np.array([self._dt, self.semi_implicit, bounds is not None, closing, alpha])
        d = np.zeros(state.ndx)
        if getattr(plan, "dynamics", None) is not None:
            if not self._stepwise(plan, stack, xs, us, k, K, xs_out, us_out, shift, box,
                                  flags, d):
                return False
            plan.finish(xs_out[:n], us_out)
            np.multiply(stack.differential.cost, self._dt, out=stack.cost)
            return True
        node, kinematics, readers, pdata = (_affine_node, plan.kinematics, plan.readers,
                                            plan.pinocchio)
        M, b, S, arm, taus, Ls, A = (plan.M, plan.b, plan.S, plan.armature, plan.tau,
                                     plan.chol, plan.acceleration)
        dxs, xnext = stack.dx, stack.xnext
        if getattr(plan, "free_body", None) is not None:  # compiled: no Pinocchio call
            body, body_readers, body_kinematics = plan.free_body
            if not _free_body_rollout(body.params, body.M, body.L, S, arm, Ls, taus, xs_out,
                                      xs, d, K, us, k, us_out, box, A, dxs, xnext, shift, flags,
                                      np.shares_memory(xs, xs_out), body_kinematics.R,
                                      body_kinematics.p):
                return False
            for read, rstack in body_readers:
                read(rstack, "calc", body_kinematics)
        elif state.configuration_euclidean:
            qs_out, vs_out = list(xs_out[:n, :nq]), list(xs_out[:n, nq:])
            for i in range(n):
                kinematics(pdata, qs_out[i], vs_out[i])
                if not node(i, M, b, _EMPTY1, _EMPTY1, _EMPTY1, S, arm, Ls[i], taus, xs_out,
                            xs, d, K, us, k, us_out, box, A, dxs, xnext, shift, flags):
                    return False
                for fn, rows in readers:
                    fn(rows[i], i, xs_out, us_out, pdata)
        else:  # the state's difference and integrate on q
            difference, integrate = state.difference_q, state.integrate_q
            # xs may be xs_out itself (a rollout without feedback): then q ⊖ qs = 0
            aliased = np.shares_memory(xs, xs_out)
            xs_q, vs_out, dx_q = list(xs[:n, :nq]), list(xs_out[:n, nq:]), list(dxs[:, :nv])
            shift_q = list(shift[:, :nv]) if closing else None
            zero = np.zeros(nv)
            q = xs_out[0, :nq].copy()
            q_next = _EMPTY1
            for i in range(n):
                dq = zero if aliased else difference(xs_q[i], q)
                kinematics(pdata, q, vs_out[i])
                # stores q into xs_out[i] and node i - 1's f(x, u) configuration
                if not node(i, M, b, q, q_next, dq, S, arm, Ls[i], taus, xs_out, xs, d, K,
                            us, k, us_out, box, A, dxs, xnext, shift, flags):
                    return False
                for fn, rows in readers:
                    fn(rows[i], i, xs_out, us_out, pdata)
                q_next = integrate(q, dx_q[i])
                q = integrate(q_next, shift_q[i]) if closing else q_next
            xnext[n - 1, :nq] = q_next
            xs_out[n, :nq] = q
        if not np.isfinite(xs_out[n]).all():
            return False
        plan.finish(xs_out[:n], us_out)
        np.multiply(stack.differential.cost, self._dt, out=stack.cost)
        return True

    def _stepwise(self, plan, stack: Stack, xs, us, k, K, xs_out, us_out, shift, box, flags,
                  d) -> bool:
        """The forward pass's loop when the differential model solves each node's
        acceleration itself (``plan.dynamics(i, q, v)``, from tau = S u into
        ``plan.acceleration[i]``, with the kinematics its costs' readers need): per node a
        compiled call for the control and tau, the model's call, a compiled Euler step,
        the readers; on a Lie group the state's difference and integrate on q."""
        state, n, nq, nv = self.state, us.shape[0], self.state.nq, self.nv
        closing = flags[3] != 0
        first, dynamics, step = _stepwise_node, plan.dynamics, _stepwise_euler
        readers, pdata, S, taus, A = (plan.readers, plan.pinocchio, plan.S, plan.tau,
                                      plan.acceleration)
        dxs, xnext = stack.dx, stack.xnext
        if state.configuration_euclidean:
            qs_out, vs_out = list(xs_out[:n, :nq]), list(xs_out[:n, nq:])
            for i in range(n):
                if not first(i, _EMPTY1, _EMPTY1, _EMPTY1, S, taus, xs_out, xs, d, K, us, k,
                             us_out, box, xnext, flags) or not dynamics(i, qs_out[i],
                                                                        vs_out[i]):
                    return False
                step(i, xs_out, A, dxs, xnext, shift, flags, True)
                for fn, rows in readers:
                    fn(rows[i], i, xs_out, us_out, pdata)
            return bool(np.isfinite(xs_out[n]).all())
        difference, integrate = state.difference_q, state.integrate_q
        aliased = np.shares_memory(xs, xs_out)
        xs_q, vs_out, dx_q = list(xs[:n, :nq]), list(xs_out[:n, nq:]), list(dxs[:, :nv])
        shift_q = list(shift[:, :nv]) if closing else None
        zero = np.zeros(nv)
        q = xs_out[0, :nq].copy()
        q_next = _EMPTY1
        for i in range(n):
            dq = zero if aliased else difference(xs_q[i], q)
            if not first(i, q, q_next, dq, S, taus, xs_out, xs, d, K, us, k, us_out, box,
                         xnext, flags) or not dynamics(i, q, vs_out[i]):
                return False
            step(i, xs_out, A, dxs, xnext, shift, flags, False)
            for fn, rows in readers:
                fn(rows[i], i, xs_out, us_out, pdata)
            q_next = integrate(q, dx_q[i])
            q = integrate(q_next, shift_q[i]) if closing else q_next
        xnext[n - 1, :nq] = q_next
        xs_out[n, :nq] = q
        return bool(np.isfinite(xs_out[n]).all())


_EMPTY1, _EMPTY2, _EMPTY3 = np.zeros(0), np.zeros((0, 0)), np.zeros((2, 0, 0))


@njit(cache=True, error_model="numpy")
def _euler_step(i, a, xs_out, A, dxs, xnext, dt, semi_implicit, euclidean, shift, closing):
    """The Euler step of node i from its state xs_out[i] and acceleration a (stored into
    A[i]): dxs[i] = dt [w; a] (w = v + dt a or v), the velocity part of xnext[i] = x ⊕ dx
    and, when the configuration is Euclidean, all of xnext[i]; xs_out[i + 1] = xnext[i]
    (⊕ shift[i] when closing gaps), again only its velocity part on a Lie group (Pinocchio
    does the rest). The same operations as the per-node calc and state.integrate."""
    nv = A.shape[1]
    nx = xs_out.shape[1]
    vq = nx - nv  # where v starts in x (nq)
    for j in range(nv):
        A[i, j] = a[j]
        da = a[j] * dt
        dxs[i, nv + j] = da
        v = xs_out[i, vq + j]
        dxs[i, j] = (v + da) * dt if semi_implicit else v * dt
        xnext[i, vq + j] = v + da
    if euclidean:
        for j in range(nv):
            xnext[i, j] = xs_out[i, j] + dxs[i, j]
    first = 0 if euclidean else vq
    ds = 0 if euclidean else nv - vq  # shift (ndx) index of x index j: j + ds
    for j in range(first, nx):
        xs_out[i + 1, j] = xnext[i, j] + shift[i, j + ds] if closing else xnext[i, j]


@njit(cache=True, error_model="numpy")
def _control_node(i, q, dq, S, taus, xs_out, xs, d, K, us, k, us_out, box, flags):
    """Node i's control u_i (the control law, with d = x_i ⊖ xs_i) and tau_i = S u_i into
    taus[i]. flags = (dt, semi_implicit, clamp, closing, alpha); box = (lower, upper)
    bounds when clamping. On a configuration Lie group (dq not empty) q is x_i's
    configuration, stored here into xs_out[i] (Pinocchio's integrate made it), and d
    starts with dq = q ⊖ qs_i. Returns False when x_i is not finite."""
    nv = taus.shape[1]
    clamp = flags[2] != 0
    euclidean = dq.shape[0] == 0
    if not euclidean:
        for j in range(q.shape[0]):
            xs_out[i, j] = q[j]
        for j in range(nv):
            d[j] = dq[j]
    nx, ndx = xs.shape[1], d.shape[0]
    for j in range(nx):
        if not np.isfinite(xs_out[i, j]):
            return False
    offset = nx - ndx  # nq - nv: d's velocity part (all of d when Euclidean) from x - xs
    for j in range(0 if euclidean else nv, ndx):
        d[j] = xs_out[i, j + offset] - xs[i, j + offset]
    control_law(us[i], k[i], K[i], d, flags[4], box[0, i] if clamp else d[:0],
                box[1, i] if clamp else d[:0], clamp, us_out[i])
    linear_torque(S, us_out[i], taus[i])
    return True


@njit(cache=True, error_model="numpy")
def _previous_configuration(i, q_prev, xnext):
    """xnext[i - 1]'s configuration, q_prev (Pinocchio's integrate made it)."""
    if i > 0:
        for j in range(q_prev.shape[0]):
            xnext[i - 1, j] = q_prev[j]


@njit(cache=True, error_model="numpy")
def _affine_node(i, M, b, q, q_prev, dq, S, armature, L, taus, xs_out, xs, d, K, us, k, us_out,
                 box, A, dxs, xnext, shift, flags, factored=False):
    """Node i of the forward pass on control-affine dynamics M a = S u - b (M, b at x_i):
    on a configuration Lie group node i - 1's f(x, u) configuration q_prev into
    xnext[i - 1], the control u_i and tau_i (_control_node), a_i = (M + diag(armature))^-1
    (tau_i - b) into A[i] (its factor into L) and the Euler step (_euler_step). Returns
    False when x_i is not finite or M + diag(armature) not positive definite. ``factored``:
    L holds the factor of M + diag(armature) already (a free body's constant M)."""
    dt, semi_implicit, closing = flags[0], flags[1] != 0, flags[3] != 0
    euclidean = dq.shape[0] == 0
    if not euclidean:
        _previous_configuration(i, q_prev, xnext)
    if not _control_node(i, q, dq, S, taus, xs_out, xs, d, K, us, k, us_out, box, flags):
        return False
    if factored:
        factored_acceleration(L, b, taus[i], A[i])
    elif not affine_acceleration(M, b, taus[i], armature, L, A[i]):
        return False
    _euler_step(i, A[i], xs_out, A, dxs, xnext, dt, semi_implicit, euclidean, shift, closing)
    return True


@njit(cache=True, error_model="numpy")
def _free_body_rollout(params, M, L0, S, armature, L, taus, xs_out, xs, d, K, us, k, us_out,
                       box, A, dxs, xnext, shift, flags, aliased, R, p):
    """The forward pass's loop of :meth:`_Euler.rollout` on a free body, compiled: per
    node q ⊖ qs_i, b(q, v) and the body's placement into R[i], p[i]
    (:func:`~ddpkit.multibody.freeflyer.body_nle`), _affine_node with M's one factor L0
    (M is constant), then q ⊕ dq (and the gap's shift) by the SE(3) kernels, as the
    state's difference and integrate in the Python loop. False when a state is not
    finite."""
    n, nv = us.shape[0], A.shape[1]
    nq = xs_out.shape[1] - nv
    closing = flags[3] != 0
    q, q_next, dq = xs_out[0, :nq].copy(), np.zeros(nq), np.zeros(nv)
    b, a_g, h, work = np.empty(nv), np.empty(nv), np.empty(nv), np.empty(7)
    for i in range(n):
        if not aliased:
            se3.difference_one(xs[i, :nq], q, dq, work)
        body_nle(params, q, xs_out[i, nq:], b, R[i], p[i], a_g, h)
        L[i, :, :] = L0
        if not _affine_node(i, M, b, q, q_next, dq, S, armature, L[i], taus, xs_out, xs, d,
                            K, us, k, us_out, box, A, dxs, xnext, shift, flags, True):
            return False
        se3.integrate_one(q, dxs[i, :nv], q_next, work)
        if closing:
            se3.integrate_one(q_next, shift[i, :nv], q, work)
        else:
            q[:] = q_next
    xnext[n - 1, :nq] = q_next
    xs_out[n, :nq] = q
    return True


@njit(cache=True, error_model="numpy")
def _stepwise_node(i, q, q_prev, dq, S, taus, xs_out, xs, d, K, us, k, us_out, box, xnext,
                   flags):
    """The first half of node i on dynamics that the model solves itself: on a Lie group
    node i - 1's configuration into xnext, then u_i and tau_i (_control_node)."""
    if dq.shape[0] != 0:
        _previous_configuration(i, q_prev, xnext)
    return _control_node(i, q, dq, S, taus, xs_out, xs, d, K, us, k, us_out, box, flags)


@njit(cache=True, error_model="numpy")
def _stepwise_euler(i, xs_out, A, dxs, xnext, shift, flags, euclidean):
    """The second half: the Euler step of node i from its acceleration A[i]."""
    _euler_step(i, A[i], xs_out, A, dxs, xnext, flags[0], flags[1] != 0, euclidean, shift,
                flags[3] != 0)


@njit(cache=True, error_model="numpy")
def _euler_chain(ax, au, dt, semi_implicit, euclidean, Dx, Du, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu,
                 Lx_out, Lu_out, Lxx_out, Lxu_out, Luu_out):
    """_Euler.calc_diff's chain on n nodes, from the accelerations' Jacobians ax (n, nv, ndx)
    and au (n, nv, nu): Dx = d(dx)/dx, Du = d(dx)/du, with the step dx = dt [w; a]
    (w = v + dt a or v); on a Euclidean state Fx = I + Dx and Fu = Du. L*_out = dt L*.
    The same floating-point operations as the per-node numpy code, in the same order."""
    n, nv, ndx = ax.shape
    nu = au.shape[2]
    for i in range(n):
        for r in range(nv):
            for c in range(ndx):
                a = ax[i, r, c] * dt
                Dx[i, nv + r, c] = a
                Dx[i, r, c] = a * dt if semi_implicit else 0.0
            for c in range(nu):
                a = au[i, r, c] * dt
                Du[i, nv + r, c] = a
                Du[i, r, c] = a * dt if semi_implicit else 0.0
            Dx[i, r, nv + r] += dt
        if euclidean:
            for r in range(ndx):
                for c in range(ndx):
                    Fx[i, r, c] = Dx[i, r, c] + 1.0 if r == c else Dx[i, r, c]
                for c in range(nu):
                    Fu[i, r, c] = Du[i, r, c]
        for r in range(ndx):
            Lx_out[i, r] = Lx[i, r] * dt
            for c in range(ndx):
                Lxx_out[i, r, c] = Lxx[i, r, c] * dt
            for c in range(nu):
                Lxu_out[i, r, c] = Lxu[i, r, c] * dt
        for r in range(nu):
            Lu_out[i, r] = Lu[i, r] * dt
            for c in range(nu):
                Luu_out[i, r, c] = Luu[i, r, c] * dt


@njit(cache=True, error_model="numpy")
def _configuration_chain(Jq, Jdq, Dx, Du, Fx, Fu):
    """Fx, Fu of xnext = x ⊕ dx on n nodes when Jintegrate = (diag(Jq, I), diag(Jdq, I)),
    (Jq, Jdq) = pin.dIntegrate(q, dq) (n, nv, nv): Fx = diag(Jq, I) + diag(Jdq, I) Dx and
    Fu = diag(Jdq, I) Du, from Dx = d(dx)/dx (n, ndx, ndx) and Du = d(dx)/du (n, ndx, nu)."""
    n, nv = Jq.shape[0], Jq.shape[1]
    ndx, nu = Dx.shape[2], Du.shape[2]
    for i in range(n):
        for r in range(nv):
            # Row r of Jdq Dx and Jdq Du, summed over k in order; Jdq is mostly zeros
            # (a free-flyer's is diag(6x6, I)), whose terms are skipped.
            for c in range(ndx):
                Fx[i, r, c] = 0.0
            for c in range(nu):
                Fu[i, r, c] = 0.0
            for k in range(nv):
                a = Jdq[i, r, k]
                if a != 0.0:
                    for c in range(ndx):
                        Fx[i, r, c] += a * Dx[i, k, c]
                    for c in range(nu):
                        Fu[i, r, c] += a * Du[i, k, c]
            for c in range(nv):
                Fx[i, r, c] += Jq[i, r, c]
        for r in range(nv, ndx):
            for c in range(ndx):
                Fx[i, r, c] = Dx[i, r, c] + 1.0 if c == r else Dx[i, r, c]
            for c in range(nu):
                Fu[i, r, c] = Du[i, r, c]


class IntegratedEuler(_Euler):
    """Explicit Euler: ``q+ = q ⊕ dt v``, ``v+ = v + dt a``."""

    semi_implicit = False


class IntegratedSemiImplicitEuler(_Euler):
    """Semi-implicit (symplectic) Euler, Crocoddyl's IntegratedActionModelEuler:
    ``v+ = v + dt a``, ``q+ = q ⊕ dt v+``."""

    semi_implicit = True


class IntegratedRK4(IntegratedActionModel):
    """Classical RK4 on the manifold, as Crocoddyl's IntegratedActionModelRK (four):
    ``k_i = [v(y_i); a(y_i, u)]``, ``y_i = x ⊕ c_i dt k_(i-1)``,
    ``x+ = x ⊕ dt (k_1 + 2 k_2 + 2 k_3 + k_4) / 6``.

    The running cost is ``dt * l(x, u)`` (not Crocoddyl's RK4 quadrature of l over the
    stages): the objective does not change with the integrator, one cost evaluation per
    node suffices, and its Hessians stay exact. The stages' data are
    ``data.differential[0..3]``; only stage 0 evaluates the cost.
    """

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """With the stage states ``y`` (n, 4, nx), slopes ``k`` (n, 4, ndx) and their
        Jacobians ``dk_dx``, ``dk_du``; stage 0 is ``differential``, stages 1-3 ``stage1``
        ... ``stage3``; ``Jx``, ``Jdx`` the Jacobians of x ⊕ h k."""
        stack = super().create_stack(n, **views)
        nx, ndx, nu = self.state.nx, self.state.ndx, self.nu
        for i in (1, 2, 3):
            stack.add(f"stage{i}", self.differential.create_stack(n))
        stack.add("y", (4, nx))
        stack.add("k", (4, ndx))
        stack.add("dk_dx", (4, ndx, ndx))
        stack.add("dk_du", (4, ndx, nu))
        if "Jx" not in stack.fields:
            stack.add("Jx", (ndx, ndx))
            stack.add("Jdx", (ndx, ndx))
        return stack

    def _stages(self, stack: Stack) -> tuple:
        return stack.differential, stack.stage1, stack.stage2, stack.stage3

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None) -> None:
        if us is None:
            return self._terminal(stack, xs)
        diff, state, nv, dt, y, k = (self.differential, self.state, self.nv, self._dt,
                                     stack.y, stack.k)
        nx = xs.shape[1]
        for i, stage in enumerate(self._stages(stack)):
            if i == 0:
                y[:, 0] = xs
            else:
                state.integrate_batch(xs, (RK4_C[i] * dt) * k[:, i - 1], y[:, i])
            diff.calc_batch(stage, y[:, i], us, with_cost=(i == 0))
            k[:, i, :nv] = y[:, i, nx - nv:]
            k[:, i, nv:] = stage.xout
        np.matmul(RK4_W, k, out=stack.dx)
        stack.dx *= dt
        state.integrate_batch(xs, stack.dx, stack.xnext)
        np.multiply(stack.differential.cost, dt, out=stack.cost)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray,
                        us: np.ndarray | None = None) -> None:
        diff = self.differential
        if us is None:
            diff.calc_diff_batch(stack.differential, xs, None)
            stack.Lx[:] = stack.differential.Lx
            stack.Lxx[:] = stack.differential.Lxx
            return
        nv, dt, n, ndx = self.nv, self._dt, len(xs), self.state.ndx
        dk_dx, dk_du, Jx, Jdx = stack.dk_dx, stack.dk_du, stack.Jx, stack.Jdx
        dy_dx = np.broadcast_to(np.eye(ndx), (n, ndx, ndx))
        dy_du = np.zeros((n, ndx, self.nu))
        for i, stage in enumerate(self._stages(stack)):
            diff.calc_diff_batch(stage, stack.y[:, i], us, with_cost=(i == 0))
            if i > 0:  # y_i = x ⊕ h k_(i-1), h = c_i dt
                h = RK4_C[i] * dt
                self.state.Jintegrate_batch(xs, h * stack.k[:, i - 1], Jx, Jdx)
                dy_dx = np.matmul(Jdx, dk_dx[:, i - 1])
                dy_dx *= h
                dy_dx += Jx
                dy_du = np.matmul(Jdx, dk_du[:, i - 1])
                dy_du *= h
            # k_i = [v(y_i); a(y_i, u)]: the velocity rows of dy, then a's chain rule.
            dk_dx[:, i, :nv] = dy_dx[:, nv:]
            np.matmul(stage.Fx, dy_dx, out=dk_dx[:, i, nv:])
            dk_du[:, i, :nv] = dy_du[:, nv:]
            np.matmul(stage.Fx, dy_du, out=dk_du[:, i, nv:])
            dk_du[:, i, nv:] += stage.Fu
        np.einsum("i,nijk->njk", RK4_W, dk_dx, out=stack.Dx)
        stack.Dx *= dt
        np.einsum("i,nijk->njk", RK4_W, dk_du, out=stack.Du)
        stack.Du *= dt
        if self.state.euclidean:  # _step_diff leaves Fx = I + Dx, Fu = Du to the kernels
            np.add(np.eye(ndx), stack.Dx, out=stack.Fx)
            stack.Fu[:] = stack.Du
        else:
            self._step_diff(stack, xs)
        d = stack.differential
        for name in ("Lx", "Lu", "Lxx", "Lxu", "Luu"):
            np.multiply(getattr(d, name), dt, out=getattr(stack, name))
