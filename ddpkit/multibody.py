"""Continuous-time multibody dynamics: ``a = f(x, u)`` with a cost ``l(x, u)``.

A :class:`DifferentialActionModel` gives the acceleration ``xout`` (nv) of ``x = [q, v]``,
its Jacobians ``Fx = da/dx`` (nv, ndx) and ``Fu = da/du`` (nv, nu), and a cost with its
derivatives. An integrator (:mod:`ddpkit.integrator`) turns it into a discrete-time
:class:`~ddpkit.action.ActionModel`.

:class:`FreeFwdDynamics` is the free forward dynamics of a Pinocchio model,
``M(q) a + b(q, v) = tau(x, u)``, with Pinocchio's analytic derivatives. One node calls
Pinocchio once for everything it and its cost terms need (the kinematics contract below),
and the cost terms read the results from the node's shared ``pinocchio.Data``.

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

A run of running nodes sharing one model is evaluated by :meth:`FreeFwdDynamics.calc_batch`
and :meth:`FreeFwdDynamics.calc_diff_batch` on a :class:`FreeFwdDynamicsBatch`: the same
Pinocchio calls node by node (``aba`` and the frame placements, ``computeABADerivatives``),
collected into stacks (n, ...), the actuation chain ``Fu = Minv S`` as one batched product
(a copy for the identity) and the costs by :meth:`ddpkit.costs.CostSum.calc_diff_batch`.
The nodes' own data are views into those stacks.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._slots import ScalarSlot
from ddpkit._checks import as_bounds, as_vector
from ddpkit.actuation import ActuationFull, ActuationModel, LinearActuation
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


class DifferentialActionModel:
    """Base class of continuous-time models ``a = f(x, u)`` on ``x = [q, v]`` with cost
    ``l(x, u)``.

    ``u`` is None on a terminal node (only the cost and Lx, Lxx). ``with_cost=False`` lets
    a caller that only needs the dynamics (RK4's inner stages) skip the cost terms and the
    kinematics they need. :meth:`calc_diff` follows :meth:`calc` at the same point and
    may reuse what it computed.
    """

    def __init__(self, state: State, nu: int, u_lb=None, u_ub=None) -> None:
        if not isinstance(state, State):
            raise ValueError(f"state: expected a ddpkit State, got {type(state).__name__}")
        if state.ndx % 2:
            raise ValueError(f"state: expected x = [q, v] with ndx = 2 nv, got ndx={state.ndx}")
        if int(nu) != nu or nu < 0:
            raise ValueError(f"nu: expected a non-negative integer, got {nu!r}")
        self.state = state
        self.nv = state.ndx // 2
        self.nu = int(nu)
        self.u_lb, self.u_ub = as_bounds(u_lb, u_ub, self.nu)

    @property
    def has_bounds(self) -> bool:
        """True when some control has a finite bound."""
        return bool(np.isfinite(self.u_lb).any() or np.isfinite(self.u_ub).any())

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
    cost terms), ``actuation`` data and ``costs`` data (None without costs)."""

    def __init__(self, model: "FreeFwdDynamics") -> None:
        super().__init__(model)
        nv, ndx = model.nv, model.state.ndx
        self.pinocchio = model.pin_model.createData()
        self.actuation = model.actuation.create_data()
        self.costs = None if model.costs is None else model.costs.create_data(self.pinocchio)
        self.drift = np.zeros(nv)              # tau - b(q, v), armature path
        self.dtau_dx = np.zeros((nv, ndx))     # d(tau - rnea)/dx, armature path
        self.zero_acceleration = np.zeros(nv)  # terminal nodes have no dynamics


class FreeFwdDynamics(DifferentialActionModel):
    """Free forward dynamics ``a = (M(q) + diag(armature))^-1 (tau(x, u) - b(q, v))``.

    Parameters
    ----------
    state: a :class:`~ddpkit.state.StateMultibody`.
    actuation: an :class:`~ddpkit.actuation.ActuationModel` on the same model (sets nu).
    costs: a ``ddpkit.costs.CostSum`` (None: zero cost).
    armature: nv non-negative rotor inertias added to the diagonal of M (None: zero).
    u_lb, u_ub: optional control bounds (default unbounded).

    Without armature the acceleration is Pinocchio's ABA and its derivatives
    ``pin.computeABADerivatives``. With armature M is built by CRBA, factorised by
    Pinocchio's sparse Cholesky and differentiated through ``pin.computeRNEADerivatives``
    (``da/dx = Minv (dtau/dx - d rnea/dx)``), as Crocoddyl does.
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
        # Zero armature takes the O(n) ABA path; it gives the same result.
        self._with_armature = bool(arm.any())
        self._diagonal = np.arange(self.nv)

    def create_data(self) -> FreeFwdDynamicsData:
        return FreeFwdDynamicsData(self)

    def calc(self, data: FreeFwdDynamicsData, x: np.ndarray, u: np.ndarray | None = None,
             with_cost: bool = True) -> None:
        model, pdata = self.pin_model, data.pinocchio
        q, v = x[:self.state.nq], x[self.state.nq:]
        costs = self.costs if with_cost else None
        if u is not None:
            self.actuation.calc(data.actuation, x, u)
            tau = data.actuation.tau
            if not self._with_armature:
                # ABA in the local convention leaves liMi and the local v of forwardKinematics
                data.xout[:] = pin.aba(model, pdata, q, v, tau)
                if costs is not None:
                    pin.updateGlobalPlacements(model, pdata)
            else:
                self._armature_dynamics(data, pdata, q, v, tau)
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
        """:meth:`calc` on every node: one Pinocchio call per node for the dynamics and the
        kinematics of the costs, then the costs of all nodes together."""
        if type(self).calc is not FreeFwdDynamics.calc:  # a subclass's own calc
            return super().calc_batch(batch, xs, us)
        model, nq, costs = self.pin_model, self.state.nq, self.costs
        qs, vs = xs[:, :nq], xs[:, nq:]
        self.actuation.calc_batch(batch.adatas, batch.tau, xs, us)
        frames = costs is not None
        com = frames and "com" in costs.needs
        if not self._with_armature:
            aba = pin.aba
            batch.xout[:] = [aba(model, pdata, q, v, tau)
                             for pdata, q, v, tau in zip(batch.pdatas, qs, vs, batch.tau)]
            if frames:
                global_placements, frame_placements = (pin.updateGlobalPlacements,
                                                       pin.updateFramePlacements)
                for pdata in batch.pdatas:
                    global_placements(model, pdata)
                    frame_placements(model, pdata)
            if com:
                for pdata, q, v in zip(batch.pdatas, qs, vs):
                    pin.centerOfMass(model, pdata, q, v)
        else:
            for data, pdata, q, v, tau in zip(batch.datas, batch.pdatas, qs, vs, batch.tau):
                self._armature_dynamics(data, pdata, q, v, tau)
                if frames:
                    pin.updateFramePlacements(model, pdata)
                if com:
                    pin.centerOfMass(model, pdata, q, v)
        self._costs_batch(batch, xs, us)

    def _costs_batch(self, batch: FreeFwdDynamicsBatch, xs: np.ndarray, us: np.ndarray) -> None:
        """The costs of every node of ``batch`` (their kinematics computed): batch.cost."""
        costs = self.costs
        if costs is None:
            batch.cost[:] = 0.0
        elif batch.costs is not None:
            costs.calc_batch(batch.costs, xs, us)
        else:
            for i, data in enumerate(batch.datas):
                costs.calc(data.costs, xs[i], us[i])
                batch.cost[i] = data.costs.cost

    def rollout_step(self, batch: FreeFwdDynamicsBatch):
        """For a sequential rollout over the nodes of ``batch`` (a forward pass): a function
        ``step(i, x, u)`` that returns node i's acceleration (the caller stores it in
        ``batch.xout[i]``) and leaves in node i's pinocchio data the kinematics its costs
        read; :meth:`rollout_finish` then evaluates the costs of all nodes at once. None
        when this model (armature, a subclass's own calc) takes the per-node path."""
        if self._with_armature or type(self).calc is not FreeFwdDynamics.calc:
            return None
        model, nq, costs = self.pin_model, self.state.nq, self.costs
        frames = costs is not None
        com = frames and "com" in costs.needs
        aba, global_placements, frame_placements = (pin.aba, pin.updateGlobalPlacements,
                                                    pin.updateFramePlacements)
        pdatas, taus, S = batch.pdatas, batch.tau, batch.S
        actuation, adatas = self.actuation, batch.adatas
        identity = batch.identity and type(actuation).calc is ActuationFull.calc
        linear = S is not None and type(actuation).calc is LinearActuation.calc

        def step(i: int, x: np.ndarray, u: np.ndarray) -> np.ndarray:
            pdata = pdatas[i]
            if identity:
                tau = u  # batch.tau is filled by rollout_finish
            elif linear:
                tau = taus[i]
                np.dot(S, u, out=tau)
            else:
                actuation.calc(adatas[i], x, u)
                tau = taus[i]
            a = aba(model, pdata, x[:nq], x[nq:], tau)  # a new array: the caller stores it
            if frames:
                global_placements(model, pdata)
                frame_placements(model, pdata)
            if com:
                pin.centerOfMass(model, pdata, x[:nq], x[nq:])
            return a

        step.identity = identity
        return step

    def rollout_finish(self, batch: FreeFwdDynamicsBatch, step, xs: np.ndarray,
                       us: np.ndarray) -> None:
        """After a rollout by ``step = rollout_step(batch)`` through states ``xs`` (n, nx)
        under controls ``us`` (n, nu): the actuation's tau and the costs of every node."""
        if step.identity:
            batch.tau[:] = us
        self._costs_batch(batch, xs, us)

    def calc_diff_batch(self, batch: FreeFwdDynamicsBatch, xs: np.ndarray,
                        us: np.ndarray) -> None:
        """:meth:`calc_diff` on every node: ABA derivatives node by node, the actuation
        chain and the costs' Gauss-Newton products on the stacks."""
        if type(self).calc_diff is not FreeFwdDynamics.calc_diff:
            return super().calc_diff_batch(batch, xs, us)
        model, nq, nv, costs = self.pin_model, self.state.nq, self.nv, self.costs
        actuation = self.actuation
        qs, vs = xs[:, :nq], xs[:, nq:]
        actuation.calc_diff_batch(batch.adatas, xs, us)
        com = costs is not None and "com" in costs.needs
        S = batch.S
        if not self._with_armature:
            derivatives, Fx, Minv = pin.computeABADerivatives, batch.Fx, batch.Minv
            # It returns copies of data.ddq_dq, data.ddq_dv and data.Minv (symmetric),
            # stacked here in one call: (n, 3, nv, nv).
            result = np.array([derivatives(model, pdata, q, v, tau)
                               for pdata, q, v, tau in zip(batch.pdatas, qs, vs, batch.tau)])
            Fx[:, :, :nv] = result[:, 0]
            Fx[:, :, nv:] = result[:, 1]
            Minv[:] = result[:, 2]
            if com:
                for pdata, q in zip(batch.pdatas, qs):
                    pin.jacobianCenterOfMass(model, pdata, q)
            if S is None:
                for i, data in enumerate(batch.datas):
                    adata = data.actuation
                    if actuation.depends_on_x:
                        Fx[i] += Minv[i] @ adata.dtau_dx
                    np.matmul(Minv[i], adata.dtau_du, out=batch.Fu[i])
            elif not batch.identity:  # Fu = Minv S; with S = I it is Minv, written above
                np.matmul(Minv, S, out=batch.Fu)
        else:
            for i, data in enumerate(batch.datas):
                self._dynamics_diff(data, xs[i], us[i], qs[i], vs[i])
                if com:
                    pin.jacobianCenterOfMass(model, batch.pdatas[i], qs[i])
        if costs is None:
            return
        if batch.costs is not None:
            costs.calc_diff_batch(batch.costs, xs, us)
            return
        for i, data in enumerate(batch.datas):
            cdata = data.costs
            costs.calc_diff(cdata, xs[i], us[i])
            data.Lx[:], data.Lu[:] = cdata.Lx, cdata.Lu
            data.Lxx[:], data.Lxu[:], data.Luu[:] = cdata.Lxx, cdata.Lxu, cdata.Luu

    def _armature_dynamics(self, data: FreeFwdDynamicsData, pdata, q, v, tau) -> None:
        """a of ``(M + diag(armature)) a = tau - b``, M factorised for calc_diff."""
        model = self.pin_model
        pin.nonLinearEffects(model, pdata, q, v)        # b, liMi, local v
        pin.crba(model, pdata, q, pin.Convention.WORLD)  # M (both triangles), oMi
        pdata.M[self._diagonal, self._diagonal] += self._armature
        pin.cholesky.decompose(model, pdata)             # calc_diff reuses the factor
        np.subtract(tau, pdata.nle, out=data.drift)
        data.xout[:] = pin.cholesky.solve(model, pdata, data.drift)

    def _dynamics_diff(self, data: FreeFwdDynamicsData, x, u, q, v) -> None:
        """Fx = da/dx and Fu = da/du of a running node, chained with the actuation."""
        model, pdata, nv = self.pin_model, data.pinocchio, self.nv
        actuation, adata = self.actuation, data.actuation
        actuation.calc_diff(adata, x, u)
        if not self._with_armature:
            # It returns copies of pdata.ddq_dq, pdata.ddq_dv and pdata.Minv (symmetric).
            data.Fx[:, :nv], data.Fx[:, nv:], Minv = pin.computeABADerivatives(
                model, pdata, q, v, adata.tau)
            if actuation.depends_on_x:
                data.Fx += Minv @ adata.dtau_dx
        else:
            Minv = pin.cholesky.computeMinv(model, pdata)  # from calc's factor of M + armature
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
    """:class:`DifferentialBatch` of :class:`FreeFwdDynamics`, with the nodes' ``pdatas``
    (pinocchio data), ``tau`` (n, nv) (each node's ``actuation.tau`` is a view), ``Minv``
    (n, nv, nv) (the very stack ``Fu`` when the actuation is the identity) and ``costs``,
    the CostSumBatch of the nodes' cost data (None without costs or for costs that do not
    offer ``create_batch``; those run node by node)."""

    def __init__(self, model: "FreeFwdDynamics", datas: list) -> None:
        datas = list(datas)
        n, nv = len(datas), model.nv
        costs, stacks = model.costs, {}
        self.costs = None
        if costs is not None and hasattr(costs, "create_batch"):
            self.costs = cb = costs.create_batch([d.costs for d in datas])
            stacks = dict(cost=cb.cost, Lx=cb.Lx, Lu=cb.Lu, Lxx=cb.Lxx, Lxu=cb.Lxu, Luu=cb.Luu)
        super().__init__(model, datas, stacks)
        self.pdatas = [d.pinocchio for d in datas]
        self.adatas = [d.actuation for d in datas]
        self.tau = np.zeros((n, nv))
        bind_rows(self.adatas, "tau", self.tau)
        S = model.actuation.constant_dtau_du
        self.S = S
        self.identity = S is not None and S.shape == (nv, nv) and np.array_equal(S, np.eye(nv))
        self.Minv = self.Fu if self.identity else np.zeros((n, nv, nv))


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
