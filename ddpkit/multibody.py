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
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_bounds, as_vector
from ddpkit.actuation import ActuationModel
from ddpkit.state import State, StateMultibody

#: The kinematic quantities a cost may ask its node for (``costs.needs``).
NEEDS = frozenset({"frames", "jacobians", "velocity_derivatives", "com"})


class DifferentialActionData:
    """Results of a continuous-time node: ``xout`` = a (nv), ``cost``, ``Fx`` = da/dx
    (nv, ndx), ``Fu`` = da/du (nv, nu) and the cost derivatives Lx Lu Lxx Lxu Luu."""

    def __init__(self, model: "DifferentialActionModel") -> None:
        nv, ndx, nu = model.nv, model.state.ndx, model.nu
        self.xout = np.zeros(nv)
        self.cost = 0.0
        self.Fx = np.zeros((nv, ndx))
        self.Fu = np.zeros((nv, nu))
        self.Lx = np.zeros(ndx)
        self.Lu = np.zeros(nu)
        self.Lxx = np.zeros((ndx, ndx))
        self.Lxu = np.zeros((ndx, nu))
        self.Luu = np.zeros((nu, nu))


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
                pin.nonLinearEffects(model, pdata, q, v)        # b, liMi, local v
                pin.crba(model, pdata, q, pin.Convention.WORLD)  # M (both triangles), oMi
                pdata.M[self._diagonal, self._diagonal] += self._armature
                pin.cholesky.decompose(model, pdata)             # calc_diff reuses the factor
                np.subtract(tau, pdata.nle, out=data.drift)
                data.xout[:] = pin.cholesky.solve(model, pdata, data.drift)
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

    def _dynamics_diff(self, data: FreeFwdDynamicsData, x, u, q, v) -> None:
        """Fx = da/dx and Fu = da/du of a running node, chained with the actuation."""
        model, pdata, nv = self.pin_model, data.pinocchio, self.nv
        actuation, adata = self.actuation, data.actuation
        actuation.calc_diff(adata, x, u)
        if not self._with_armature:
            pin.computeABADerivatives(model, pdata, q, v, adata.tau)
            data.Fx[:, :nv] = pdata.ddq_dq
            data.Fx[:, nv:] = pdata.ddq_dv
            Minv = pdata.Minv  # filled symmetric by computeABADerivatives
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
