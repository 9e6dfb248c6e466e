"""Integrators: discrete-time action models from a continuous-time model and a step dt.

Each integrator writes the next state as one step on the manifold, ``x+ = x ⊕ dx(x, u)``,
so its Jacobians come from one chain rule shared by all of them::

    Fx = Jx + Jdx ddx/dx,    Fu = Jdx ddx/du,    (Jx, Jdx) = state.Jintegrate(x, dx)

Costs: a running node costs ``dt * l(x, u)`` (the left rectangle rule, for every
integrator, RK4 included) and the terminal node ``l(x)`` unscaled. Each node may have its
own dt: build one integrator per distinct step, sharing the differential model.

Runs of nodes (DESIGN.md's batched path): the Euler integrators evaluate a run of nodes
that share one model at once. ``calc_batch`` / ``calc_diff_batch`` let the differential
model make its Pinocchio calls node by node and do the rest on stacks, then apply the
chain rule above and the dt scaling to all nodes in one compiled kernel (on a Euclidean
state Jintegrate is the identity and is skipped; on a configuration Lie group only
``pin.dIntegrate``'s q block is computed, once per node). ``rollout_batch`` (the forward
pass) keeps in its sequential loop only the Pinocchio calls of each node's dynamics and
kinematics and one compiled call for its control, acceleration and Euler step, and
evaluates the costs of the whole run after the loop. Every node's data hold views into the stacks, so the per-node methods and the
batched ones can follow each other in any order. RK4 keeps the per-node loop.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from ddpkit.action import ActionBatch, ActionData, ActionModel
from ddpkit.actuation import linear_torque
from ddpkit.multibody import (DifferentialActionData, DifferentialActionModel,
                              affine_acceleration)
from ddpkit.state import StateMultibody, bind_rows

#: RK4 stage times as fractions of dt, and the weights of the stage slopes.
RK4_C = (0.0, 0.5, 0.5, 1.0)
RK4_W = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


class IntegratedActionModel(ActionModel):
    """Base of the integrators: ``x+ = x ⊕ dx(x, u)`` from a DifferentialActionModel,
    running cost ``dt * l(x, u)``, terminal cost ``l(x)``.

    The wrapped model is ``.differential``; the control bounds are its bounds.
    """

    def __init__(self, diff_model: DifferentialActionModel, dt: float) -> None:
        if not isinstance(diff_model, DifferentialActionModel):
            raise ValueError("diff_model: expected a DifferentialActionModel, "
                             f"got {type(diff_model).__name__}")
        self.differential = diff_model  # first: the u_lb / u_ub setters write to it
        super().__init__(diff_model.state, diff_model.nu, diff_model.u_lb, diff_model.u_ub)
        self.nv = diff_model.nv
        self.dt = dt
        self._euclidean = self.state.euclidean  # x ⊕ dx = x + dx: Jintegrate = (I, I)

    # The bounds live on the differential model, so both always agree.
    @property
    def u_lb(self) -> np.ndarray:
        return self.differential.u_lb

    @u_lb.setter
    def u_lb(self, value: np.ndarray) -> None:
        self.differential.u_lb = value

    @property
    def u_ub(self) -> np.ndarray:
        return self.differential.u_ub

    @u_ub.setter
    def u_ub(self, value: np.ndarray) -> None:
        self.differential.u_ub = value

    @property
    def dt(self) -> float:
        """The time step of this node (positive)."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        try:
            dt = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"dt: expected a positive time step, got {value!r}") from None
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: expected a positive time step, got {value!r}")
        self._dt = dt

    def create_data(self) -> ActionData:
        data = ActionData(self)
        ndx = self.state.ndx
        data.dx = np.zeros(ndx)             # the step x+ = x ⊕ dx
        data.Dx = np.zeros((ndx, ndx))      # ddx/dx
        data.Du = np.zeros((ndx, self.nu))  # ddx/du
        return data

    def _step(self, data: ActionData, x: np.ndarray) -> None:
        """xnext = x ⊕ data.dx."""
        self.state.integrate_into(x, data.dx, data.xnext)

    def _step_diff(self, data: ActionData, x: np.ndarray) -> None:
        """Fx, Fu of xnext = x ⊕ dx from ddx/dx (data.Dx) and ddx/du (data.Du)."""
        state = self.state
        if isinstance(state, StateMultibody) and state._own("Jintegrate"):
            # Jintegrate = (diag(Jq, I), diag(Jdq, I)) with (Jq, Jdq) = pin.dIntegrate(q, dq)
            nq, nv = state.nq, self.nv
            Jq, Jdq = pin.dIntegrate(state.pin_model, x[:nq], data.dx[:nv])
            _configuration_chain(Jq[None], Jdq[None], data.Dx[None], data.Du[None],
                                 data.Fx[None], data.Fu[None])
            return
        Jx, Jdx = state.Jintegrate(x, data.dx)
        np.matmul(Jdx, data.Dx, out=data.Fx)
        data.Fx += Jx
        np.matmul(Jdx, data.Du, out=data.Fu)

    def _cost(self, data: ActionData, ddata: DifferentialActionData, terminal: bool) -> None:
        data.cost = ddata.cost if terminal else self._dt * ddata.cost

    def _cost_diff(self, data: ActionData, ddata: DifferentialActionData,
                   terminal: bool) -> None:
        if terminal:
            data.Lx[:] = ddata.Lx
            data.Lxx[:] = ddata.Lxx
            return
        dt = self._dt
        np.multiply(ddata.Lx, dt, out=data.Lx)
        np.multiply(ddata.Lu, dt, out=data.Lu)
        np.multiply(ddata.Lxx, dt, out=data.Lxx)
        np.multiply(ddata.Lxu, dt, out=data.Lxu)
        np.multiply(ddata.Luu, dt, out=data.Luu)


class _EulerBatch:
    """Scratch of an Euler integrator over a run of nodes (kept in ``ActionBatch.extra``):
    the differential model's batch ``diff`` and the stacks ``dx`` (n, ndx), ``Dx``
    (n, ndx, ndx), ``Du`` (n, ndx, nu) of which the nodes' data hold views."""

    def __init__(self, model: "_Euler", batch: ActionBatch) -> None:
        self.model = model
        self.datas = batch.datas
        n, ndx, nu, nv = len(batch.datas), model.state.ndx, model.nu, model.nv
        self.diff = model.differential.create_batch([d.differential for d in batch.datas])
        self.dx, self.Dx, self.Du = np.zeros((n, ndx)), np.zeros((n, ndx, ndx)), \
            np.zeros((n, ndx, nu))
        for name in ("dx", "Dx", "Du"):
            bind_rows(batch.datas, name, getattr(self, name))
        state = model.state
        self.euclidean = state.euclidean
        self.configuration_chain = (not self.euclidean and isinstance(state, StateMultibody)
                                    and state._own("Jintegrate"))
        if self.configuration_chain:
            self.Jq, self.Jdq = np.zeros((n, nv, nv)), np.zeros((n, nv, nv))
        elif not self.euclidean:
            self.Jx, self.Jdx = np.zeros((n, ndx, ndx)), np.zeros((n, ndx, ndx))


class _Euler(IntegratedActionModel):
    """Shared Euler step ``dx = dt [w; a]``, with w = v (explicit) or v + dt a (semi-implicit)."""

    semi_implicit = False

    def create_data(self) -> ActionData:
        data = super().create_data()
        data.differential = self.differential.create_data()
        return data

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        ddata = data.differential
        self.differential.calc(ddata, x, u)
        if u is None:
            data.xnext[:] = x
            self._cost(data, ddata, terminal=True)
            return
        nv, dt, dx = self.nv, self._dt, data.dx
        v = x[x.shape[0] - nv:]
        np.multiply(ddata.xout, dt, out=dx[nv:])  # dt a
        if self.semi_implicit:
            np.add(v, dx[nv:], out=dx[:nv])       # v+ = v + dt a
            dx[:nv] *= dt
        else:
            np.multiply(v, dt, out=dx[:nv])
        self._step(data, x)
        self._cost(data, ddata, terminal=False)

    def calc_diff(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        ddata = data.differential
        self.differential.calc_diff(ddata, x, u)
        if u is None:
            self._cost_diff(data, ddata, terminal=True)
            return
        # Dx = d(dx)/dx and Du = d(dx)/du of the step dx = dt [w; a]: velocity rows dt da,
        # position rows dt da dt (semi-implicit: d(dt v+) = dt (dv + dt da)) or 0, plus
        # d(dt v)/dv = dt I; then Fx, Fu by the chain rule of x ⊕ dx (on a Euclidean state
        # Fx = I + Dx, Fu = Du, written by the kernel) and dt times the cost derivatives.
        euclidean = self._euclidean
        _euler_chain(ddata.Fx[None], ddata.Fu[None], self._dt, self.semi_implicit, euclidean,
                     data.Dx[None], data.Du[None], data.Fx[None], data.Fu[None],
                     ddata.Lx[None], ddata.Lu[None], ddata.Lxx[None], ddata.Lxu[None],
                     ddata.Luu[None], data.Lx[None], data.Lu[None], data.Lxx[None],
                     data.Lxu[None], data.Luu[None])
        if not euclidean:
            self._step_diff(data, x)

    # -- a run of nodes at once: the same equations on stacks ------------------------------

    def rollout_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray,
                      k: np.ndarray, K: np.ndarray, alpha: float, xs_out: np.ndarray,
                      us_out: np.ndarray, gaps: np.ndarray | None = None,
                      bounds: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """The forward pass over this run of nodes (see ActionModel.rollout_batch).

        When the differential model offers the control-affine form M a = S u - b of its
        nodes (``rollout_plan``), the sequential loop makes per node the Pinocchio calls of
        its dynamics and kinematics (``plan.kinematics``) and one compiled call for the
        control ``u = us + alpha k + K (x ⊖ xs)``, the acceleration and the Euler step;
        on a configuration Lie group Pinocchio's difference and integrate do the
        configuration's part. The costs of all nodes follow at once. The policy's
        product K (x ⊖ xs) is summed in order, so u may differ from the per-node path's
        BLAS product in the last bit.
        """
        diff, state = self.differential, self.state
        plan = None
        if (type(self).calc is _Euler.calc and hasattr(diff, "rollout_plan")
                and isinstance(state, StateMultibody) and state._own("diff", "integrate")):
            scratch = self._batch_scratch(batch)
            plan = diff.rollout_plan(scratch.diff)
        if plan is None:
            return super().rollout_batch(batch, xs, us, k, K, alpha, xs_out, us_out, gaps,
                                         bounds)
        n, nq, nv = us.shape[0], state.nq, self.nv
        if n == 0:
            return True
        base = us + alpha * k  # u_i = (us_i + alpha k_i) + K_i (x_i ⊖ xs_i)
        closing = gaps is not None
        shift = (alpha - 1.0) * gaps if closing else _EMPTY2
        box = _EMPTY3 if bounds is None else np.stack(bounds)
        flags = np.array([self._dt, self.semi_implicit, bounds is not None, closing])
        d = np.zeros(state.ndx)
        node, kinematics, Ms, bs = _affine_node, plan.kinematics, plan.M, plan.b
        S, arm, taus, Ls, A = plan.S, plan.armature, plan.tau, plan.chol_rows, plan.acceleration
        dxs, xnext = scratch.dx, batch.xnext
        if state.configuration_euclidean:
            qs_out, vs_out = list(xs_out[:n, :nq]), list(xs_out[:n, nq:])
            for i in range(n):
                kinematics(i, qs_out[i], vs_out[i])
                if not node(i, Ms[i], bs[i], _EMPTY1, _EMPTY1, _EMPTY1, S, arm, Ls[i], taus,
                            xs_out, xs, d, K, base, us_out, box, A, dxs, xnext, shift, flags):
                    return False
        else:  # Pinocchio's difference and integrate on q
            model, difference, integrate = state.pin_model, pin.difference, pin.integrate
            # xs may be xs_out itself (a rollout without feedback): then q ⊖ qs = 0
            aliased = np.shares_memory(xs, xs_out)
            xs_q, vs_out, dx_q = list(xs[:n, :nq]), list(xs_out[:n, nq:]), list(dxs[:, :nv])
            shift_q = list(shift[:, :nv]) if closing else None
            zero = np.zeros(nv)
            q = xs_out[0, :nq].copy()
            q_next = _EMPTY1
            for i in range(n):
                dq = zero if aliased else difference(model, xs_q[i], q)
                kinematics(i, q, vs_out[i])
                # stores q into xs_out[i] and node i - 1's f(x, u) configuration
                if not node(i, Ms[i], bs[i], q, q_next, dq, S, arm, Ls[i], taus, xs_out, xs,
                            d, K, base, us_out, box, A, dxs, xnext, shift, flags):
                    return False
                q_next = integrate(model, q, dx_q[i])
                q = integrate(model, q_next, shift_q[i]) if closing else q_next
            xnext[n - 1, :nq] = q_next
            xs_out[n, :nq] = q
        if not np.isfinite(xs_out[n]).all():
            return False
        plan.finish(xs_out[:n], us_out)
        np.multiply(scratch.diff.cost, self._dt, out=batch.cost)
        if not batch.bound_costs:
            for data, cost in zip(batch.datas, batch.cost.tolist()):
                data.cost = cost
        return True

    def _batch_scratch(self, batch: ActionBatch) -> _EulerBatch:
        scratch = batch.extra.get("euler")
        if scratch is None or scratch.model is not self or scratch.datas is not batch.datas:
            scratch = batch.extra["euler"] = _EulerBatch(self, batch)
        return scratch

    def calc_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray) -> None:
        if type(self).calc is not _Euler.calc:  # a subclass's own calc: node by node
            return super().calc_batch(batch, xs, us)
        scratch = self._batch_scratch(batch)
        diff = scratch.diff
        self.differential.calc_batch(diff, xs, us)
        nv, dt, dx = self.nv, self._dt, scratch.dx
        vs = xs[:, xs.shape[1] - nv:]
        np.multiply(diff.xout, dt, out=dx[:, nv:])  # dt a
        if self.semi_implicit:
            np.add(vs, dx[:, nv:], out=dx[:, :nv])  # v+ = v + dt a
            dx[:, :nv] *= dt
        else:
            np.multiply(vs, dt, out=dx[:, :nv])
        self.state.integrate_batch(xs, dx, batch.xnext)
        np.multiply(diff.cost, dt, out=batch.cost)
        if not batch.bound_costs:
            for data, cost in zip(batch.datas, batch.cost.tolist()):
                data.cost = cost

    def calc_diff_batch(self, batch: ActionBatch, xs: np.ndarray, us: np.ndarray) -> None:
        if type(self).calc_diff is not _Euler.calc_diff:
            return super().calc_diff_batch(batch, xs, us)
        scratch = self._batch_scratch(batch)
        diff = scratch.diff
        self.differential.calc_diff_batch(diff, xs, us)
        dt, Dx, Du, Fx, Fu = self._dt, scratch.Dx, scratch.Du, batch.Fx, batch.Fu
        # Dx, Du (and Fx = I + Dx, Fu = Du on a Euclidean state), dt times the costs'
        # derivatives: the per-node equations of calc_diff, element by element.
        _euler_chain(diff.Fx, diff.Fu, dt, self.semi_implicit, scratch.euclidean, Dx, Du, Fx,
                     Fu, diff.Lx, diff.Lu, diff.Lxx, diff.Lxu, diff.Luu, batch.Lx, batch.Lu,
                     batch.Lxx, batch.Lxu, batch.Luu)
        if scratch.euclidean:
            return
        if scratch.configuration_chain:             # Jintegrate = diag(dIntegrate, I)
            Jq, Jdq = scratch.Jq, scratch.Jdq
            self.state.dintegrate_batch(xs, scratch.dx, Jq, Jdq)
            _configuration_chain(Jq, Jdq, Dx, Du, Fx, Fu)
        else:
            Jx, Jdx = scratch.Jx, scratch.Jdx
            self.state.Jintegrate_batch(xs, scratch.dx, Jx, Jdx)
            np.matmul(Jdx, Dx, out=Fx)
            Fx += Jx
            np.matmul(Jdx, Du, out=Fu)


_EMPTY1, _EMPTY2, _EMPTY3 = np.zeros(0), np.zeros((0, 0)), np.zeros((2, 0, 0))


@njit(cache=True, error_model="numpy")
def _policy(i, xs_out, xs, d, d_start, K, base, us_out, lb, ub, clamp):
    """us_out[i] = base[i] + K[i] (xs_out[i] ⊖ xs[i]), clipped into [lb[i], ub[i]] when
    clamp. d holds x ⊖ xs: its entries from d_start on (the velocity part, or all of it on
    a Euclidean state) are computed here as differences of the states' last entries.
    Returns False (computing nothing) when xs_out[i] is not finite."""
    ndx = d.shape[0]
    nx = xs.shape[1]
    for j in range(nx):
        if not np.isfinite(xs_out[i, j]):
            return False
    offset = nx - ndx  # nq - nv
    for j in range(d_start, ndx):
        d[j] = xs_out[i, j + offset] - xs[i, j + offset]
    for r in range(us_out.shape[1]):
        s = 0.0
        for c in range(ndx):
            s += K[i, r, c] * d[c]
        u = base[i, r] + s
        if clamp:
            u = min(max(u, lb[i, r]), ub[i, r])
        us_out[i, r] = u
    return True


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
def _affine_node(i, M, b, q, q_prev, dq, S, armature, L, taus, xs_out, xs, d, K, base, us_out,
                 box, A, dxs, xnext, shift, flags):
    """Node i of the forward pass on control-affine dynamics M a = S u - b (M, b at x_i):
    the control u_i (_policy), tau_i = S u_i into taus[i], a_i = (M + diag(armature))^-1
    (tau_i - b) into A[i] (its factor into L) and the Euler step (_euler_step).
    flags = (dt, semi_implicit, clamp, closing); box = (lower, upper) bounds when clamping.
    On a configuration Lie group (dq not empty) q is x_i's configuration, stored here
    into xs_out[i] (Pinocchio's integrate made it), q_prev node i - 1's f(x, u)
    configuration, stored into xnext[i - 1], and d starts with dq = q ⊖ qs_i. Returns
    False when x_i is not finite or M + diag(armature) not positive definite."""
    nv = A.shape[1]
    dt, semi_implicit, clamp, closing = flags[0], flags[1] != 0, flags[2] != 0, flags[3] != 0
    euclidean = dq.shape[0] == 0
    if not euclidean:
        for j in range(q.shape[0]):
            xs_out[i, j] = q[j]
            if i > 0:
                xnext[i - 1, j] = q_prev[j]
        for j in range(nv):
            d[j] = dq[j]
    if not _policy(i, xs_out, xs, d, 0 if euclidean else nv, K, base, us_out, box[0], box[1],
                   clamp):
        return False
    linear_torque(S, us_out[i], taus[i])
    if not affine_acceleration(M, b, taus[i], armature, L, A[i]):
        return False
    _euler_step(i, A[i], xs_out, A, dxs, xnext, dt, semi_implicit, euclidean, shift, closing)
    return True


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
            for c in range(ndx):
                s = 0.0
                for k in range(nv):
                    s += Jdq[i, r, k] * Dx[i, k, c]
                Fx[i, r, c] = s + Jq[i, r, c] if c < nv else s
            for c in range(nu):
                s = 0.0
                for k in range(nv):
                    s += Jdq[i, r, k] * Du[i, k, c]
                Fu[i, r, c] = s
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

    def create_data(self) -> ActionData:
        data = super().create_data()
        nx, ndx, nu = self.state.nx, self.state.ndx, self.nu
        data.differential = [self.differential.create_data() for _ in RK4_C]
        data.y = np.zeros((4, nx))            # stage states
        data.k = np.zeros((4, ndx))           # stage slopes [v; a]
        data.dk_dx = np.zeros((4, ndx, ndx))
        data.dk_du = np.zeros((4, ndx, nu))
        data.dy_dx = np.zeros((ndx, ndx))     # scratch: d y_i / dx, d y_i / du
        data.dy_du = np.zeros((ndx, nu))
        return data

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        diff, ddatas = self.differential, data.differential
        if u is None:
            diff.calc(ddatas[0], x, None)
            data.xnext[:] = x
            self._cost(data, ddatas[0], terminal=True)
            return
        nv, dt, y, k = self.nv, self._dt, data.y, data.k
        y[0] = x
        for i in range(4):
            if i > 0:
                y[i] = self.state.integrate(x, (RK4_C[i] * dt) * k[i - 1])
            diff.calc(ddatas[i], y[i], u, with_cost=(i == 0))
            k[i, :nv] = y[i, y.shape[1] - nv:]
            k[i, nv:] = ddatas[i].xout
        np.dot(RK4_W, k, out=data.dx)
        data.dx *= dt
        self._step(data, x)
        self._cost(data, ddatas[0], terminal=False)

    def calc_diff(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        diff, ddatas = self.differential, data.differential
        if u is None:
            diff.calc_diff(ddatas[0], x, None)
            self._cost_diff(data, ddatas[0], terminal=True)
            return
        nv, dt = self.nv, self._dt
        dy_dx, dy_du, dk_dx, dk_du = data.dy_dx, data.dy_du, data.dk_dx, data.dk_du
        dy_dx[:] = np.eye(self.state.ndx)
        dy_du[:] = 0.0
        for i in range(4):
            ddata = ddatas[i]
            diff.calc_diff(ddata, data.y[i], u, with_cost=(i == 0))
            if i > 0:  # y_i = x ⊕ h k_(i-1), h = c_i dt
                h = RK4_C[i] * dt
                Jx, Jdx = self.state.Jintegrate(x, h * data.k[i - 1])
                np.matmul(Jdx, dk_dx[i - 1], out=dy_dx)
                dy_dx *= h
                dy_dx += Jx
                np.matmul(Jdx, dk_du[i - 1], out=dy_du)
                dy_du *= h
            # k_i = [v(y_i); a(y_i, u)]: the velocity rows of dy, then a's chain rule.
            dk_dx[i, :nv] = dy_dx[nv:]
            np.matmul(ddata.Fx, dy_dx, out=dk_dx[i, nv:])
            dk_du[i, :nv] = dy_du[nv:]
            np.matmul(ddata.Fx, dy_du, out=dk_du[i, nv:])
            dk_du[i, nv:] += ddata.Fu
        np.einsum("i,ijk->jk", RK4_W, dk_dx, out=data.Dx)
        data.Dx *= dt
        np.einsum("i,ijk->jk", RK4_W, dk_du, out=data.Du)
        data.Du *= dt
        self._step_diff(data, x)
        self._cost_diff(data, ddatas[0], terminal=False)
