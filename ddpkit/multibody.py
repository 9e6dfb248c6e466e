"""Continuous-time multibody dynamics: ``a = f(x, u)`` with a cost ``l(x, u)``.

A :class:`DifferentialActionModel` gives the acceleration ``xout`` (nv) of ``x = [q, v]``,
its Jacobians ``Fx = da/dx`` (nv, ndx) and ``Fu = da/du`` (nv, nu), and a cost with its
derivatives. An integrator (:mod:`ddpkit.integrator`) turns it into a discrete-time
:class:`~ddpkit.action.ActionModel`.

the free forward dynamics of a Pinocchio model,
``(M(q) + diag(armature)) a = tau(x, u) - b(q, v)``. Its acceleration comes from
Pinocchio's CRBA (``M``) and non-linear effects (``b``, with the kinematics), solved by a
compiled Cholesky factorisation (:func:`affine_acceleration`); its derivatives from
Pinocchio's analytic ``computeABADerivatives`` (or, with armature, the RNEA derivatives).
Why not ``pin.aba``: Pinocchio's Python bindings of aba, computeABADerivatives, the
cholesky module and a few others copy the whole ``pinocchio.Model`` on every call (a
check for mimic joints, ``bindings/python/utils/model-checker.hpp``), 2 to 16 us for the
robots here, more than the algorithm itself; ``crba`` and ``nonLinearEffects`` do not, and
CRBA + NLE + Cholesky costs about half of ``pin.aba`` from Python (Panda 3.3 against
6.5 us). The two agree to rounding (1e-14 relative). One node's Pinocchio calls also give
everything its cost terms need (the kinematics contract below), and the cost terms read
the results from the node's shared ``pinocchio.Data``.

Kinematics contract with the cost terms (``costs.needs`` is a subset of
{"frames", "jacobians", "velocity_derivatives", "com"}). Before ``costs.calc`` the data
holds what ``pin.forwardKinematics(model, data, q, v)`` and ``pin.updateFramePlacements``
give (``oMi``, ``liMi``, local ``v``, ``oMf``) and, with "com", ``pin.centerOfMass(model,
data, q, v)``. Before ``costs.calc_diff`` it also holds, with "jacobians", ``data.J`` as
``pin.computeJointJacobians``; with "velocity_derivatives", what
``pin.getFrameVelocityDerivatives`` reads (as ``pin.computeForwardKinematicsDerivatives``
leaves it); with "com", ``data.Jcom`` as ``pin.jacobianCenterOfMass(model, data, q)``.
On a running node ``pin.computeABADerivatives`` (and, with armature,
``pin.computeRNEADerivatives``) already fill ``data.J`` and the velocity derivatives, so
nothing more is called for those needs (tests/test_multibody.py checks it).

A batch whose cost terms all read the kinematics through their hooks
(:attr:`ddpkit.costs.residual.Residual.shares_data`) computes them node after node in one
shared ``pinocchio.Data``, the batch's ``workspace``, and calls the hooks right after each
node's Pinocchio calls; the frame placements are then not all updated (each hook updates
its own frame). A horizon of Data (135 KB each for Panda) does not stay in the caches: with
a Data per node, calc_diff cost 12.8 us per node at N = 50 and 22.7 us at N = 800.

A run of running nodes sharing one model is evaluated by :meth:`FreeFwdDynamics.calc_batch`
and :meth:`FreeFwdDynamics.calc_diff_batch` on a :class:`FreeFwdDynamicsBatch`: the same
Pinocchio calls and one compiled acceleration solve node by node, the
actuation chain ``Fu = Minv S`` as one batched product (a copy for the identity) and the
costs by :meth:`ddpkit.costs.CostSum.calc_diff_batch`. The nodes' own data are views into
those stacks. For the forward pass, :meth:`FreeFwdDynamics.rollout_plan` gives an
integrator the control-affine form ``M a = S u - b`` node by node (:class:`AffineRollout`),
so that one compiled call per node computes the control, the acceleration and the step.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from ddpkit._dense import cho_solve_inplace, cholesky, inverse_from_factor
from ddpkit._slots import ScalarSlot
from ddpkit._checks import as_vector
from ddpkit.action import ControlledModel
from ddpkit.actuation import ActuationModel
from ddpkit.state import State, StateMultibody, bind_rows

#: The kinematic quantities a cost may ask its node for (``costs.needs``).
NEEDS = frozenset({"frames", "jacobians", "velocity_derivatives", "com"})


class DifferentialActionData:
    """Results of a continuous-time node: ``xout`` = a (nv), ``cost``, ``Fx`` = da/dx
    (nv, ndx), ``Fu`` = da/du (nv, nu) and the cost derivatives Lx Lu Lxx Lxu Luu."""

    def __init__(self, model: "DifferentialActionModel") -> None:
        nv, ndx, nu = model.nv, model.state.ndx, model.nu
        self.xout = np.zeros(nv)
        self._cost = np.zeros(1)  # ``cost``, in an array a batch may rebind to its stack
        self.Fx = np.zeros((nv, ndx))
        self.Fu = np.zeros((nv, nu))
        self.Lx = np.zeros(ndx)
        self.Lu = np.zeros(nu)
        self.Lxx = np.zeros((ndx, ndx))
        self.Lxu = np.zeros((ndx, nu))
        self.Luu = np.zeros((nu, nu))

    cost = ScalarSlot()


#: The arrays of a DifferentialActionData that a batch stacks, with their shapes.
_STACKED = ("xout", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")


class DifferentialBatch:
    """The stacked results of a run of n nodes sharing one differential model, made by
    :meth:`DifferentialActionModel.create_batch`: ``xout`` (n, nv), ``cost`` (n,),
    ``Fx`` (n, nv, ndx), ``Fu`` (n, nv, nu), ``Lx`` ... ``Luu`` (n, ...). The nodes' data
    ``datas`` hold views into them (``datas[i].xout is`` a view of ``xout[i]``...).
    """

    def __init__(self, model: "DifferentialActionModel", datas: list, stacks=None) -> None:
        self.datas = list(datas)
        n, nv, ndx, nu = len(self.datas), model.nv, model.state.ndx, model.nu
        self.n = n
        shapes = dict(xout=(nv,), Fx=(nv, ndx), Fu=(nv, nu), Lx=(ndx,), Lu=(nu,),
                      Lxx=(ndx, ndx), Lxu=(ndx, nu), Luu=(nu, nu))
        stacks = {} if stacks is None else stacks
        for name in _STACKED:
            stack = stacks.get(name)
            if stack is None:
                stack = np.zeros((n,) + shapes[name])
            setattr(self, name, stack)
        self.cost = stacks.get("cost", np.zeros(n))
        for name in _STACKED:
            bind_rows(self.datas, name, getattr(self, name))
        if all(hasattr(data, "_cost") for data in self.datas):
            bind_rows(self.datas, "_cost", self.cost.reshape(n, 1))


class DifferentialActionModel(ControlledModel):
    """Base class of continuous-time models ``a = f(x, u)`` on ``x = [q, v]`` with cost
    ``l(x, u)``.

    ``u`` is None on a terminal node (only the cost and Lx, Lxx). ``with_cost=False`` lets
    a caller that only needs the dynamics (RK4's inner stages) skip the cost terms and the
    kinematics they need. :meth:`calc_diff` follows :meth:`calc` at the same point and
    may reuse what it computed.
    """

    def __init__(self, state: State, nu: int, u_lb=None, u_ub=None) -> None:
        if isinstance(state, State) and state.ndx % 2:
            raise ValueError(f"state: expected x = [q, v] with ndx = 2 nv, got ndx={state.ndx}")
        super().__init__(state, nu, u_lb, u_ub)
        self.nv = state.ndx // 2

    def create_data(self) -> DifferentialActionData:
        """A fresh data object for one node."""
        return DifferentialActionData(self)

    def calc(self, data: DifferentialActionData, x: np.ndarray, u: np.ndarray | None = None,
             with_cost: bool = True) -> None:
        """Fill ``data.xout`` (running nodes) and ``data.cost``."""
        raise NotImplementedError

    def calc_diff(self, data: DifferentialActionData, x: np.ndarray,
                  u: np.ndarray | None = None, with_cost: bool = True) -> None:
        """Fill Fx Fu (running nodes) and the cost derivatives, after :meth:`calc`."""
        raise NotImplementedError

    # -- a run of running nodes at once ----------------------------------------------------

    def create_batch(self, datas: list) -> DifferentialBatch:
        """Stacks for the running nodes whose data are ``datas`` (rebound to views)."""
        return DifferentialBatch(self, datas)

    def calc_batch(self, batch: DifferentialBatch, xs: np.ndarray, us: np.ndarray) -> None:
        """:meth:`calc` on every node of ``batch``, at states ``xs`` (n, nx) and controls
        ``us`` (n, nu): fills ``batch.xout`` and ``batch.cost``. This default loops."""
        for i, data in enumerate(batch.datas):
            self.calc(data, xs[i], us[i])
            batch.xout[i] = data.xout  # no-op copies while the data write in place
            batch.cost[i] = data.cost

    def calc_diff_batch(self, batch: DifferentialBatch, xs: np.ndarray,
                        us: np.ndarray) -> None:
        """:meth:`calc_diff` on every node of ``batch`` (after :meth:`calc_batch`): fills
        Fx Fu Lx Lu Lxx Lxu Luu of the batch. This default loops."""
        for i, data in enumerate(batch.datas):
            self.calc_diff(data, xs[i], us[i])
            for name in _STACKED[1:]:
                getattr(batch, name)[i] = getattr(data, name)


class FreeFwdDynamicsData(DifferentialActionData):
    """Data of :class:`FreeFwdDynamics`: the node's ``pinocchio`` data (shared with the
    cost terms), ``actuation`` data, ``costs`` data (None without costs) and ``chol``, the
    Cholesky factor of M + diag(armature) at the last :meth:`FreeFwdDynamics.calc`."""

    def __init__(self, model: "FreeFwdDynamics") -> None:
        super().__init__(model)
        nv, ndx = model.nv, model.state.ndx
        self.pinocchio = model.pin_model.createData()
        self.actuation = model.actuation.create_data()
        self.costs = None if model.costs is None else model.costs.create_data(self.pinocchio)
        self.chol = np.zeros((nv, nv))
        self.dtau_dx = np.zeros((nv, ndx))     # d(tau - rnea)/dx, armature path
        self.zero_acceleration = np.zeros(nv)  # terminal nodes have no dynamics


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
    for r in range(n):
        a[r] = tau[r] - b[r]
    cho_solve_inplace(L, n, a.reshape((n, 1)), 1)
    return True


@njit(cache=True, error_model="numpy", nogil=True)
def _store_derivatives(i, da_dq, da_dv, Minv, Fx, Minvs):
    """Node i's ABA derivatives into the stacks: Fx[i] = [da_dq, da_dv], Minvs[i] = Minv."""
    nv = da_dq.shape[0]
    for r in range(nv):
        for c in range(nv):
            Fx[i, r, c] = da_dq[r, c]
            Fx[i, r, nv + c] = da_dv[r, c]
            Minvs[i, r, c] = Minv[r, c]


class AffineRollout:
    """The control-affine form ``(M(q) + diag(armature)) a = S u - b(q, v)`` of a run of
    nodes, for an integrator's forward pass (:meth:`FreeFwdDynamics.rollout_plan`).

    ``kinematics(i, q, v)`` makes node i's Pinocchio calls at (q, v): it fills ``M[i]``
    (nv, nv) and ``b[i]`` (nv), views into the node's pinocchio data, and the kinematics
    that its costs read. The integrator then computes, compiled, ``tau[i] = S u_i`` and
    ``a_i`` by :func:`affine_acceleration` (its factor into ``chol[i]``), and finally calls
    :meth:`finish` for the costs of all nodes.
    """

    def __init__(self, model: "FreeFwdDynamics", batch: "FreeFwdDynamicsBatch") -> None:
        self.model, self.batch = model, batch
        self.S = np.ascontiguousarray(batch.S)
        self.tau, self.chol, self.acceleration = batch.tau, batch.chol, batch.xout
        self.chol_rows = list(self.chol)  # each node's factor, a view

    @property
    def kinematics(self):
        """The batch's ``kinematics(i, q, v)`` for this pass (see FreeFwdDynamicsBatch.sync)."""
        return self.batch.kinematics

    @property
    def M(self) -> list:
        """Views of the M that kinematics(i, q, v) fills, one per node."""
        return self.batch.M

    @property
    def b(self) -> list:
        """Views of the b that kinematics(i, q, v) fills, one per node."""
        return self.batch.b

    @property
    def armature(self) -> np.ndarray:
        """The model's armature now (it may be reassigned after the plan was made)."""
        return self.model.armature

    def finish(self, xs: np.ndarray, us: np.ndarray) -> None:
        """After the rollout through states ``xs`` (n, nx) under controls ``us`` (n, nu):
        the costs of every node."""
        self.model._costs_batch(self.batch, xs, us)


class FreeFwdDynamics(DifferentialActionModel):
    """Free forward dynamics ``a = (M(q) + diag(armature))^-1 (tau(x, u) - b(q, v))``.

    Parameters
    ----------
    state: a :class:`~ddpkit.state.StateMultibody`.
    actuation: an :class:`~ddpkit.actuation.ActuationModel` on the same model (sets nu).
    costs: a ``ddpkit.costs.CostSum`` (None: zero cost).
    armature: nv non-negative rotor inertias added to the diagonal of M (None: zero).
    u_lb, u_ub: optional control bounds (default unbounded).

    The acceleration solves ``(M + diag(armature)) a = tau - b`` with M from ``pin.crba``,
    b from ``pin.nonLinearEffects`` and a compiled Cholesky factorisation (see the module
    docstring for why not ``pin.aba``; they agree to rounding). Its derivatives are
    ``pin.computeABADerivatives`` without armature and, with armature,
    ``da/dx = Minv (dtau/dx - d rnea/dx)`` through ``pin.computeRNEADerivatives``, as
    Crocoddyl does.
    """

    def __init__(self, state: StateMultibody, actuation: ActuationModel, costs=None,
                 armature=None, u_lb=None, u_ub=None) -> None:
        if not isinstance(state, StateMultibody):
            raise ValueError(f"state: expected a StateMultibody, got {type(state).__name__}")
        if not isinstance(actuation, ActuationModel):
            raise ValueError("actuation: expected an ActuationModel, "
                             f"got {type(actuation).__name__}")
        if (actuation.state.nx, actuation.nv) != (state.nx, state.nv):
            raise ValueError(f"actuation: built on a state with nx={actuation.state.nx}, "
                             f"nv={actuation.nv}, expected nx={state.nx}, nv={state.nv}")
        super().__init__(state, actuation.nu, u_lb, u_ub)
        self.pin_model = state.pin_model
        self.actuation = actuation
        self.costs = _check_costs(costs, state, actuation.nu)
        self.armature = armature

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

    def create_data(self) -> FreeFwdDynamicsData:
        return FreeFwdDynamicsData(self)

    def _kinematics_function(self, pdatas: list, readers: list, frames: bool):
        """``kinematics(i, q, v)``: node i's Pinocchio calls at (q, v) in ``pdatas[i]`` for
        its dynamics and costs: M (crba), b and the kinematics (nonLinearEffects), all frame
        placements when ``frames`` (the costs read them from the node's own data), the centre
        of mass when the costs need it; then the costs' ``readers`` (see
        :meth:`ddpkit.costs.CostSum.node_readers`)."""
        model, costs = self.pin_model, self.costs
        com = costs is not None and "com" in costs.needs
        crba, nle, frame_placements = pin.crba, pin.nonLinearEffects, pin.updateFramePlacements
        world = pin.Convention.WORLD  # M with both triangles

        def kinematics(i: int, q: np.ndarray, v: np.ndarray) -> None:
            pdata = pdatas[i]
            crba(model, pdata, q, world)
            nle(model, pdata, q, v)  # b, and liMi, oMi, local v as forwardKinematics
            if frames:
                frame_placements(model, pdata)
            if com:
                pin.centerOfMass(model, pdata, q, v)
            for read, rdatas in readers:
                read(rdatas[i], pdata)

        return kinematics

    def calc(self, data: FreeFwdDynamicsData, x: np.ndarray, u: np.ndarray | None = None,
             with_cost: bool = True) -> None:
        model, pdata = self.pin_model, data.pinocchio
        q, v = x[:self.state.nq], x[self.state.nq:]
        costs = self.costs if with_cost else None
        if u is not None:
            self.actuation.calc(data.actuation, x, u)
            pin.crba(model, pdata, q, pin.Convention.WORLD)
            pin.nonLinearEffects(model, pdata, q, v)  # also the kinematics of the costs
            if not affine_acceleration(pdata.M, pdata.nle, data.actuation.tau, self._armature,
                                       data.chol, data.xout):
                data.xout[:] = np.nan
        elif costs is not None:
            pin.forwardKinematics(model, pdata, q, v)
        if costs is None:
            data.cost = 0.0
            return
        pin.updateFramePlacements(model, pdata)
        if "com" in costs.needs:
            pin.centerOfMass(model, pdata, q, v)
        costs.calc(data.costs, x, u)
        data.cost = data.costs.cost

    def calc_diff(self, data: FreeFwdDynamicsData, x: np.ndarray,
                  u: np.ndarray | None = None, with_cost: bool = True) -> None:
        model, pdata = self.pin_model, data.pinocchio
        q, v = x[:self.state.nq], x[self.state.nq:]
        if u is not None:
            self._dynamics_diff(data, x, u, q, v)
        costs = self.costs if with_cost else None
        if costs is None:
            return
        needs = costs.needs
        if u is None:
            # A terminal node's calc ran forwardKinematics only; the running nodes' dynamics
            # derivatives above already filled data.J and the velocity derivatives.
            if "velocity_derivatives" in needs:  # also fills data.J
                pin.computeForwardKinematicsDerivatives(model, pdata, q, v,
                                                        data.zero_acceleration)
            elif "jacobians" in needs:
                pin.computeJointJacobians(model, pdata, q)
        if "com" in needs:
            pin.jacobianCenterOfMass(model, pdata, q)
        cdata = data.costs
        costs.calc_diff(cdata, x, u)
        data.Lx[:] = cdata.Lx
        data.Lxx[:] = cdata.Lxx
        if u is not None:
            data.Lu[:] = cdata.Lu
            data.Lxu[:] = cdata.Lxu
            data.Luu[:] = cdata.Luu

    # -- a run of running nodes at once ----------------------------------------------------

    def create_batch(self, datas: list) -> FreeFwdDynamicsBatch:
        return FreeFwdDynamicsBatch(self, datas)

    def calc_batch(self, batch: FreeFwdDynamicsBatch, xs: np.ndarray, us: np.ndarray) -> None:
        """:meth:`calc` on every node: node by node the Pinocchio calls, the costs' reading
        hooks and the compiled acceleration, then the costs of all nodes together."""
        if type(self).calc is not FreeFwdDynamics.calc:  # a subclass's own calc
            return super().calc_batch(batch, xs, us)
        nq, arm = self.state.nq, self._armature
        batch.sync()
        self.actuation.calc_batch(batch.adatas, batch.tau, xs, us)
        kinematics, Ms, bs, taus, Ls, accelerations = (batch.kinematics, batch.M, batch.b,
                                                       batch.tau, batch.chol, batch.xout)
        for i, x in enumerate(xs):
            kinematics(i, x[:nq], x[nq:])
            if not affine_acceleration(Ms[i], bs[i], taus[i], arm, Ls[i], accelerations[i]):
                accelerations[i] = np.nan
        self._costs_batch(batch, xs, us)

    def _costs_batch(self, batch: FreeFwdDynamicsBatch, xs: np.ndarray, us: np.ndarray) -> None:
        """The costs of every node of ``batch`` (their kinematics computed): batch.cost."""
        costs = self.costs
        if costs is None:
            batch.cost[:] = 0.0
        elif batch.costs is not None:
            costs.calc_batch(batch.costs, xs, us, read=not batch.shared)
        else:
            for i, data in enumerate(batch.datas):
                costs.calc(data.costs, xs[i], us[i])
                batch.cost[i] = data.costs.cost

    def rollout_plan(self, batch: FreeFwdDynamicsBatch) -> AffineRollout | None:
        """The control-affine form of the nodes of ``batch`` for a forward pass (an
        :class:`AffineRollout`, made once per batch), or None when the actuation is not a
        constant ``tau = S u`` or a subclass has its own calc (the per-node path)."""
        if type(self).calc is not FreeFwdDynamics.calc or batch.S is None:
            return None
        if not getattr(self.actuation, "computes_S_u", False):
            return None
        if batch.plan is None:
            batch.plan = AffineRollout(self, batch)
        batch.sync()
        return batch.plan

    def calc_diff_batch(self, batch: FreeFwdDynamicsBatch, xs: np.ndarray,
                        us: np.ndarray) -> None:
        """:meth:`calc_diff` on every node: node by node the ABA derivatives (copied into the
        stacks) and the costs' reading hooks, then the actuation chain and the costs'
        Gauss-Newton products on the stacks."""
        if type(self).calc_diff is not FreeFwdDynamics.calc_diff:
            return super().calc_diff_batch(batch, xs, us)
        model, nq, costs = self.pin_model, self.state.nq, self.costs
        actuation = self.actuation
        qs, vs = xs[:, :nq], xs[:, nq:]
        batch.sync()
        readers, armature = batch.readers[1], self._with_armature
        if not armature:  # with armature, _dynamics_diff chains each node's actuation
            actuation.calc_diff_batch(batch.adatas, xs, us)
        com = costs is not None and "com" in costs.needs
        S, Fx, Minv, taus, pdatas = batch.S, batch.Fx, batch.Minv, batch.tau, batch.pdatas
        derivatives, jacobian_com = pin.computeABADerivatives, pin.jacobianCenterOfMass
        for i, pdata in enumerate(pdatas):
            if armature:
                self._dynamics_diff(batch.datas[i], xs[i], us[i], qs[i], vs[i], pdata)
            else:  # views of pdata.ddq_dq, ddq_dv and Minv (symmetric), copied at once
                _store_derivatives(i, *derivatives(model, pdata, qs[i], vs[i], taus[i]), Fx,
                                   Minv)
            if com:
                jacobian_com(model, pdata, qs[i])
            for read, rdatas in readers:
                read(rdatas[i], pdata)
        if not armature:
            if S is None:
                for i, data in enumerate(batch.datas):
                    adata = data.actuation
                    if actuation.depends_on_x:
                        Fx[i] += Minv[i] @ adata.dtau_dx
                    np.matmul(Minv[i], adata.dtau_du, out=batch.Fu[i])
            elif not batch.identity:  # Fu = Minv S; with S = I it is Minv, written above
                np.matmul(Minv, S, out=batch.Fu)
        if costs is None:
            return
        if batch.costs is not None:
            costs.calc_diff_batch(batch.costs, xs, us, read=not batch.shared)
            return
        for i, data in enumerate(batch.datas):
            cdata = data.costs
            costs.calc_diff(cdata, xs[i], us[i])
            data.Lx[:], data.Lu[:] = cdata.Lx, cdata.Lu
            data.Lxx[:], data.Lxu[:], data.Luu[:] = cdata.Lxx, cdata.Lxu, cdata.Luu

    def _dynamics_diff(self, data: FreeFwdDynamicsData, x, u, q, v, pdata=None) -> None:
        """Fx = da/dx and Fu = da/du of a running node, chained with the actuation, with
        its kinematics in ``pdata`` (default: its own pinocchio data)."""
        model, nv = self.pin_model, self.nv
        pdata = data.pinocchio if pdata is None else pdata
        actuation, adata = self.actuation, data.actuation
        actuation.calc_diff(adata, x, u)
        if not self._with_armature:
            # It returns views of pdata.ddq_dq, pdata.ddq_dv and pdata.Minv (symmetric).
            data.Fx[:, :nv], data.Fx[:, nv:], Minv = pin.computeABADerivatives(
                model, pdata, q, v, adata.tau)
            if actuation.depends_on_x:
                data.Fx += Minv @ adata.dtau_dx
        else:
            Minv = np.empty((nv, nv))
            inverse_from_factor(data.chol, Minv)  # calc's factor of M + diag(armature)
            # a solves (M + diag(armature)) a = tau - b: differentiating at fixed a,
            # (M + diag(armature)) da/dx = dtau/dx - d rnea(q, v, a)/d(q, v).
            pin.computeRNEADerivatives(model, pdata, q, v, data.xout)
            dtau_dx = data.dtau_dx
            np.negative(pdata.dtau_dq, out=dtau_dx[:, :nv])
            np.negative(pdata.dtau_dv, out=dtau_dx[:, nv:])
            if actuation.depends_on_x:
                dtau_dx += adata.dtau_dx
            np.matmul(Minv, dtau_dx, out=data.Fx)
        np.matmul(Minv, adata.dtau_du, out=data.Fu)


class FreeFwdDynamicsBatch(DifferentialBatch):
    """:class:`DifferentialBatch` of :class:`FreeFwdDynamics`, with the nodes' own
    pinocchio data ``own``, the shared ``workspace`` and, for the pass at hand, ``pdatas``
    (see :meth:`sync`), ``tau`` (n, nv) (each node's ``actuation.tau`` is a view), ``chol``
    (n, nv, nv) (each node's ``chol``), ``Minv`` (n, nv, nv) (the very stack ``Fu`` when
    the actuation is the identity), ``kinematics`` (see
    :meth:`FreeFwdDynamics._kinematics_function`) with the views ``M`` and ``b`` it fills,
    and ``costs``, the CostSumBatch of the
    nodes' cost data (None without costs or for costs that do not offer ``create_batch``;
    those run node by node)."""

    def __init__(self, model: "FreeFwdDynamics", datas: list) -> None:
        datas = list(datas)
        n, nv = len(datas), model.nv
        costs, stacks = model.costs, {}
        self.costs = None
        if costs is not None and hasattr(costs, "create_batch"):
            self.costs = cb = costs.create_batch([d.costs for d in datas])
            stacks = dict(cost=cb.cost, Lx=cb.Lx, Lu=cb.Lu, Lxx=cb.Lxx, Lxu=cb.Lxu, Luu=cb.Luu)
        super().__init__(model, datas, stacks)
        self.model = model
        self.own = [d.pinocchio for d in datas]
        self.adatas = [d.actuation for d in datas]
        self.tau = np.zeros((n, nv))
        bind_rows(self.adatas, "tau", self.tau)
        self.chol = np.zeros((n, nv, nv))
        bind_rows(self.datas, "chol", self.chol)
        S = model.actuation.constant_dtau_du
        self.S = S
        self.identity = S is not None and S.shape == (nv, nv) and np.array_equal(S, np.eye(nv))
        self.Minv = self.Fu if self.identity else np.zeros((n, nv, nv))
        self.plan: AffineRollout | None = None
        self.workspace = model.pin_model.createData()
        self._layout, self.shared, self.kinematics = None, False, None
        self.sync()

    def sync(self) -> None:
        """Where the coming pass computes the nodes' kinematics: in the one ``workspace``
        when the costs read them only through their hooks (``shared``; a horizon of
        pinocchio.Data, 135 KB each for Panda, would not stay in the caches), else in each
        node's own data. Sets ``pdatas`` (the pinocchio data of each node), ``readers``
        (the costs' hooks for calc and calc_diff, empty when not shared), ``kinematics``
        (see :meth:`FreeFwdDynamics._kinematics_function`) and ``M``, ``b``, views of the
        M (symmetric) and b that it fills. After a shared pass a node's own pinocchio data
        does not hold its kinematics."""
        model, costs = self.model, self.model.costs
        if costs is None:
            readers, layout = ([], []), None
        elif self.costs is None:  # costs without batch methods: node by node
            readers, layout = None, None
        else:
            readers = costs.node_readers(self.costs)
            layout = self.costs.plan  # a new list whenever the active terms change
        if self.kinematics is not None and layout is self._layout:
            return
        self._layout = layout
        self.shared = readers is not None
        self.readers = readers if self.shared else ([], [])
        self.pdatas = [self.workspace] * self.n if self.shared else self.own
        self.kinematics = model._kinematics_function(self.pdatas, self.readers[0],
                                                     frames=not self.shared)
        self.M = [pdata.M for pdata in self.pdatas]
        self.b = [pdata.nle for pdata in self.pdatas]


def _check_costs(costs, state: State, nu: int):
    """``costs`` if it offers the CostSum interface on ``state`` for ``nu`` controls, else
    ValueError."""
    if costs is None:
        return None
    missing = [m for m in ("create_data", "calc", "calc_diff", "needs") if not hasattr(costs, m)]
    if missing:
        raise ValueError(f"costs: expected a ddpkit.costs.CostSum or None, "
                         f"got {type(costs).__name__} without {missing}")
    cstate = getattr(costs, "state", state)
    if (cstate.nx, cstate.ndx) != (state.nx, state.ndx):
        raise ValueError(f"costs: built on a state with (nx, ndx) = {(cstate.nx, cstate.ndx)}, "
                         f"expected {(state.nx, state.ndx)}")
    if getattr(costs, "nu", nu) != nu:
        raise ValueError(f"costs: built for nu={costs.nu}, the actuation has nu={nu}")
    unknown = set(costs.needs) - NEEDS
    if unknown:
        raise ValueError(f"costs: needs {sorted(unknown)}, expected a subset of {sorted(NEEDS)}")
    return costs
