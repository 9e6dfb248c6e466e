"""Multibody dynamics and integrators: actuations, FreeFwdDynamics, Euler / semi-implicit
Euler / RK4, checked against finite differences, the analytic cart-pole and Crocoddyl."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from conftest import robot_model
from ddpkit.action import check_derivatives, relative_error
from ddpkit.multibody.actuation import (ActuationFloatingBase, ActuationFull, ActuationSelect,
                              ActuationThrusters, Thruster)
from ddpkit.models import CARTPOLE_URDF
from ddpkit.multibody.integrators import IntegratedEuler, IntegratedRK4, IntegratedSemiImplicitEuler
from ddpkit.multibody import NEEDS, DifferentialActionModel, FreeFwdDynamics

ROBOTS = ("panda", "hector", "solo12")
INTEGRATORS = (IntegratedEuler, IntegratedSemiImplicitEuler, IntegratedRK4)
#: Random points per robot: NumDiff on solo12 (ndx = 36) is the expensive part.
POINTS = {"panda": 3, "hector": 3, "solo12": 2}
HECTOR_D, HECTOR_CTORQUE = 0.1525, 1e-6 / 6.6e-5


# -- builders ---------------------------------------------------------------------------

def hector_thrusters() -> list[Thruster]:
    """docs/problems.md, quadrotor: (d,0,0) CCW, (0,d,0) CW, (-d,0,0) CCW, (0,-d,0) CW."""
    d, eye = HECTOR_D, np.eye(3)
    layout = [((d, 0, 0), "ccw"), ((0, d, 0), "cw"), ((-d, 0, 0), "ccw"), ((0, -d, 0), "cw")]
    return [Thruster(pin.SE3(eye, np.array(p, dtype=float)), HECTOR_CTORQUE, s)
            for p, s in layout]


def make_state(name: str) -> dk.StateMultibody:
    return dk.StateMultibody(robot_model(name))


def make_actuation(name: str, state: dk.StateMultibody):
    """The benchmark actuation of each robot."""
    if name == "hector":
        return ActuationThrusters(state, hector_thrusters())
    if name == "solo12":
        return ActuationFloatingBase(state)
    return ActuationFull(state)


def make_dynamics(name: str, armature: bool = False, costs=None) -> FreeFwdDynamics:
    state = make_state(name)
    arm = None
    if armature:
        arm = np.random.default_rng(7).uniform(0.05, 0.5, state.nv)
    return FreeFwdDynamics(state, make_actuation(name, state), costs=costs, armature=arm)


def fd_jacobians(f, state, x, u, h=1e-6):
    """Central differences of a vector function f(x, u): x perturbed on its manifold."""
    Jx = np.column_stack([(f(state.integrate(x, h * e), u) - f(state.integrate(x, -h * e), u))
                          / (2 * h) for e in np.eye(state.ndx)])
    Ju = np.column_stack([(f(x, u + h * e) - f(x, u - h * e)) / (2 * h) for e in np.eye(u.size)])
    return Jx, Ju.reshape(Jx.shape[0], u.size)


class ProbeResidual(dk.Residual):
    """A user residual written per node, r = 0, that snapshots the node's pinocchio data
    when its calc and calc_diff run (to check the kinematics contract)."""

    def __init__(self, state, nu, needs):
        super().__init__(state, 1, nu)
        self.needs = frozenset(needs)
        model = state.pin_model
        # A frame on the last joint and one midway exercise the whole chain.
        self.frames = sorted({model.nframes - 1, model.nframes // 2})

    def _kinematics(self, d):
        snap = {"oMi": np.array([M.homogeneous for M in d.oMi[1:]]),
                "v": np.array([m.vector for m in d.v[1:]]),
                "oMf": np.array([M.homogeneous for M in d.oMf])}
        if "com" in self.needs:
            snap["com"], snap["vcom"] = d.com[0].copy(), d.vcom[0].copy()
        return snap

    def calc(self, rdata, x, u):
        rdata.at_calc = self._kinematics(rdata.pinocchio)

    def calc_diff(self, rdata, x, u):
        d, model = rdata.pinocchio, self.state.pin_model
        snap = self._kinematics(d)
        if "jacobians" in self.needs:
            snap["J"] = d.J.copy()
        if "velocity_derivatives" in self.needs:
            snap["dv"] = np.array([np.hstack(pin.getFrameVelocityDerivatives(model, d, f, rf))
                                   for f in self.frames
                                   for rf in (pin.LOCAL, pin.WORLD, pin.LOCAL_WORLD_ALIGNED)])
        if "com" in self.needs:
            snap["Jcom"] = d.Jcom.copy()
        rdata.at_diff = snap


def probe_costs(state, nu, needs):
    """A cost sum whose only term is a zero-weight :class:`ProbeResidual`."""
    costs = dk.CostSum(state, nu)
    costs.add("probe", ProbeResidual(state, nu, needs), 0.0)
    return costs


def reference_kinematics(probe: ProbeResidual, x):
    """What the contract promises, computed with the calls it names, on fresh data."""
    model, nq = probe.state.pin_model, probe.state.nq
    q, v = x[:nq], x[nq:]
    d = model.createData()
    pin.forwardKinematics(model, d, q, v)
    pin.updateFramePlacements(model, d)
    pin.centerOfMass(model, d, q, v)
    pin.computeJointJacobians(model, d, q)
    pin.jacobianCenterOfMass(model, d, q)
    fkd = model.createData()
    pin.computeForwardKinematicsDerivatives(model, fkd, q, v, np.zeros(model.nv))
    ref = {"oMi": np.array([M.homogeneous for M in d.oMi[1:]]),
           "v": np.array([m.vector for m in d.v[1:]]),
           "oMf": np.array([M.homogeneous for M in d.oMf]),
           "com": d.com[0].copy(), "vcom": d.vcom[0].copy(), "J": d.J.copy(),
           "Jcom": d.Jcom.copy(),
           "dv": np.array([np.hstack(pin.getFrameVelocityDerivatives(model, fkd, f, rf))
                           for f in probe.frames
                           for rf in (pin.LOCAL, pin.WORLD, pin.LOCAL_WORLD_ALIGNED)])}
    return ref


# -- actuation --------------------------------------------------------------------------

def actuation_cases():
    cases = [("panda", lambda s: ActuationFull(s)),
             ("solo12", lambda s: ActuationFloatingBase(s)),
             ("hector", lambda s: ActuationThrusters(s, hector_thrusters())),
             ("panda", lambda s: ActuationSelect(s, ["panda_joint5", "panda_joint2"])),
             ("solo12", lambda s: ActuationSelect(s, ["root_joint", "HR_KFE"]))]
    return [pytest.param(name, build, id=f"{name}-{i}") for i, (name, build) in enumerate(cases)]


@pytest.mark.parametrize("name, build", actuation_cases())
def test_actuation_jacobians_match_finite_differences(name, build, rng):
    state = make_state(name)
    actuation = build(state)
    data = actuation.create_data()

    def tau(x, u):
        actuation.calc(data, x, u)
        return data.tau.copy()

    for _ in range(2):
        x, u = state.rand(rng), rng.standard_normal(actuation.nu)
        Jx, Ju = fd_jacobians(tau, state, x, u)
        actuation.calc(data, x, u)
        actuation.calc_diff(data, x, u)
        assert data.tau.shape == (state.nv,)
        assert data.dtau_du.shape == (state.nv, actuation.nu)
        assert data.dtau_dx.shape == (state.nv, state.ndx)
        np.testing.assert_allclose(data.dtau_du, Ju, atol=1e-8)
        np.testing.assert_allclose(data.dtau_dx, Jx, atol=1e-8)


def test_actuation_sizes():
    assert ActuationFull(make_state("panda")).nu == 7
    assert ActuationFloatingBase(make_state("solo12")).nu == 12
    assert ActuationThrusters(make_state("hector"), hector_thrusters()).nu == 4
    select = ActuationSelect(make_state("solo12"), ["root_joint", "HR_KFE"])
    assert select.nu == 7 and select.S[:6, :6].tolist() == np.eye(6).tolist()


def test_thruster_allocation_by_hand():
    """Thrust f_i along base z at (±d, 0, 0), (0, ±d, 0); drag torque +c f (CW), -c f (CCW)."""
    actuation = ActuationThrusters(make_state("hector"), hector_thrusters())
    data = actuation.create_data()
    f = np.array([1.0, 2.0, 3.0, 4.0])
    actuation.calc(data, make_state("hector").zero(), f)
    d, c = HECTOR_D, HECTOR_CTORQUE
    expected = [0, 0, f.sum(), d * (f[1] - f[3]), d * (f[2] - f[0]),
                c * (-f[0] + f[1] - f[2] + f[3])]
    np.testing.assert_allclose(data.tau, expected, atol=1e-15)


def test_thruster_allocation_matches_crocoddyl():
    croc = pytest.importorskip("crocoddyl", reason="Crocoddyl is the reference for thrusters")
    state = make_state("hector")
    # A tilted, offset rotor too, so the allocation's rotation handling is compared.
    thrusters = hector_thrusters() + [Thruster(pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5),
                                                       np.array([0.1, -0.05, 0.02])), 0.02, "cw")]
    ours = ActuationThrusters(state, thrusters)
    kind = {"cw": croc.ThrusterType.CW, "ccw": croc.ThrusterType.CCW}
    theirs = croc.ActuationModelFloatingBaseThrusters(
        croc.StateMultibody(state.pin_model),
        [croc.Thruster(t.placement, t.ctorque, kind[t.spin]) for t in thrusters])
    cdata = theirs.createData()
    x, u = state.zero(), np.arange(1.0, ours.nu + 1)
    theirs.calc(cdata, x, u)
    theirs.calcDiff(cdata, x, u)
    np.testing.assert_allclose(ours.S, cdata.dtau_du, atol=1e-14)


# -- FreeFwdDynamics --------------------------------------------------------------------

def acceleration(model: DifferentialActionModel, data):
    def a(x, u):
        model.calc(data, x, u)
        return data.xout.copy()
    return a


@pytest.mark.parametrize("armature", [False, True], ids=["aba", "armature"])
@pytest.mark.parametrize("name", ROBOTS)
def test_free_fwd_dynamics_derivatives(name, armature, rng):
    dam = make_dynamics(name, armature)
    state, data, probe = dam.state, dam.create_data(), dam.create_data()
    pmodel, pdata = state.pin_model, state.pin_model.createData()
    for _ in range(POINTS[name]):
        x, u = state.rand(rng), rng.standard_normal(dam.nu)
        dam.calc(data, x, u)
        # The acceleration itself: M a = tau - b with M including the armature.
        q, v = x[:state.nq], x[state.nq:]
        M = pin.crba(pmodel, pdata, q) + np.diag(dam.armature)
        tau = dam.actuation.S @ u
        expected = np.linalg.solve(M, tau - pin.nonLinearEffects(pmodel, pdata, q, v))
        np.testing.assert_allclose(data.xout, expected, rtol=1e-10, atol=1e-10)
        dam.calc_diff(data, x, u)
        Jx, Ju = fd_jacobians(acceleration(dam, probe), state, x, u)
        assert relative_error(data.Fx, Jx) < 1e-6, relative_error(data.Fx, Jx)
        assert relative_error(data.Fu, Ju) < 1e-6, relative_error(data.Fu, Ju)


def test_armature_path_agrees_with_pinocchio_model_armature(rng):
    """Pinocchio >= 3 puts model.armature into ABA: our CRBA + Cholesky path must agree."""
    dam = make_dynamics("solo12", armature=True)
    arm_model = dam.pin_model.copy()
    arm_model.armature = arm_model.armature + dam.armature
    arm_data, data = arm_model.createData(), dam.create_data()
    x, u = dam.state.rand(rng), rng.standard_normal(dam.nu)
    q, v = x[:dam.state.nq], x[dam.state.nq:]
    dam.calc(data, x, u)
    dam.calc_diff(data, x, u)
    tau = dam.actuation.S @ u
    np.testing.assert_allclose(data.xout, pin.aba(arm_model, arm_data, q, v, tau), atol=1e-9)
    ddq_dq, ddq_dv, Minv = pin.computeABADerivatives(arm_model, arm_data, q, v, tau)
    np.testing.assert_allclose(data.Fx, np.hstack([ddq_dq, ddq_dv]), atol=1e-8)
    np.testing.assert_allclose(data.Fu, Minv @ dam.actuation.S, atol=1e-10)


CONTRACT_NEEDS = [frozenset(), frozenset({"jacobians"}), frozenset({"velocity_derivatives"}),
                  frozenset({"com"}), NEEDS]


@pytest.mark.parametrize("node", ["running", "armature", "terminal"])
@pytest.mark.parametrize("needs", CONTRACT_NEEDS, ids=lambda n: "+".join(sorted(n)) or "none")
@pytest.mark.parametrize("name", ["panda", "solo12"])
def test_kinematics_contract(name, needs, node, rng):
    """The cost terms see the kinematics the contract promises, at calc and at calc_diff."""
    state = make_state(name)
    costs = probe_costs(state, make_actuation(name, state).nu, needs)
    probe = costs.terms["probe"].residual
    dam = make_dynamics(name, armature=(node == "armature"), costs=costs)
    data = dam.create_data()
    x = state.rand(rng)
    u = None if node == "terminal" else rng.standard_normal(dam.nu)
    dam.calc(data, x, u)
    dam.calc_diff(data, x, u)
    ref = reference_kinematics(probe, x)
    rdata = data.costs.terms["probe"].residual
    at_calc, at_diff = rdata.at_calc, rdata.at_diff
    for key in at_calc:
        np.testing.assert_allclose(at_calc[key], ref[key], atol=1e-10, err_msg=f"calc {key}")
    extra = {"jacobians": {"J"}, "velocity_derivatives": {"dv"}, "com": {"com", "vcom", "Jcom"}}
    expected = {"oMi", "v", "oMf"}.union(*(extra[n] for n in needs if n in extra))
    assert set(at_diff) == expected
    for key in at_diff:
        np.testing.assert_allclose(at_diff[key], ref[key], atol=1e-10, err_msg=f"diff {key}")


@pytest.mark.parametrize("armature", [False, True], ids=["aba", "armature"])
def test_running_node_skips_redundant_kinematics(armature, rng, monkeypatch):
    """computeABADerivatives / computeRNEADerivatives already fill data.J and the velocity
    derivatives (test_kinematics_contract checks the values), so a running node never calls
    computeJointJacobians or computeForwardKinematicsDerivatives."""
    state = make_state("panda")
    needs = {"jacobians", "velocity_derivatives"}
    dam = make_dynamics("panda", armature, costs=probe_costs(state, 7, needs))
    data = dam.create_data()

    def forbidden(*args, **kwargs):
        raise AssertionError("redundant Pinocchio call on a running node")

    monkeypatch.setattr(pin, "computeJointJacobians", forbidden)
    monkeypatch.setattr(pin, "computeForwardKinematicsDerivatives", forbidden)
    x, u = state.rand(rng), rng.standard_normal(7)
    dam.calc(data, x, u)
    dam.calc_diff(data, x, u)


# -- integrators ------------------------------------------------------------------------

@pytest.mark.parametrize("integrator", INTEGRATORS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("name", ROBOTS)
def test_integrator_derivatives(name, integrator, rng):
    model = integrator(make_dynamics(name), 0.02)
    for _ in range(POINTS[name]):
        check_derivatives(model, rng=rng, hessians=False)


def benchmark_like_costs(state, nu, terminal=False):
    """A frame placement, a frame velocity, the CoM, the state and, on running nodes, the
    control (ddpkit.costs): every kind of kinematics a node provides."""
    costs_lib = pytest.importorskip("ddpkit.costs", reason="ddpkit.costs not available")
    model = state.pin_model
    frame = model.nframes - 1
    costs = costs_lib.CostSum(state, nu)
    target = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.4, 0.2, 0.4]))
    costs.add("placement", costs_lib.ResidualFramePlacement(state, frame, target, nu), 1.0)
    costs.add("velocity", costs_lib.ResidualFrameVelocity(state, frame, np.zeros(6), nu=nu), 0.1)
    costs.add("com", costs_lib.ResidualCoMPosition(state, np.array([0.1, 0.0, 0.3]), nu), 2.0)
    costs.add("state", costs_lib.ResidualState(state, nu=nu), 0.01)
    if not terminal:
        costs.add("control", costs_lib.ResidualControl(state, nu), 1e-3)
    return costs


def running_and_terminal(name, costs_factory):
    """(running, terminal) FreeFwdDynamics of one robot, with their cost sums."""
    state = make_state(name)
    nu = make_actuation(name, state).nu
    return tuple(FreeFwdDynamics(state, make_actuation(name, state),
                                 costs_factory(state, nu, terminal=t)) for t in (False, True))


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("name", ["panda", "hector"])
def test_integrator_derivatives_with_costs(name, integrator, rng):
    """Gradients through real cost terms (Gauss-Newton Hessians, so not checked here)."""
    running, terminal = running_and_terminal(name, benchmark_like_costs)
    x = running.state.rand(rng)
    check_derivatives(integrator(running, 0.02), x=x, rng=rng, hessians=False)
    check_derivatives(integrator(terminal, 0.02), x=x, terminal=True, hessians=False)


def quadratic_costs(state, nu, terminal=False):
    """½‖x ⊖ x_ref‖² (+ ½‖u‖²): on a vector space Gauss-Newton is exact, so Hessians check."""
    costs_lib = pytest.importorskip("ddpkit.costs", reason="ddpkit.costs not available")
    costs = costs_lib.CostSum(state, nu)
    costs.add("state", costs_lib.ResidualState(state, state.rand(np.random.default_rng(2)), nu))
    if not terminal:
        costs.add("control", costs_lib.ResidualControl(state, nu), 0.1)
    return costs


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=lambda c: c.__name__)
def test_integrator_hessians_with_exact_costs(integrator, rng):
    running, terminal = running_and_terminal("panda", quadratic_costs)
    x = running.state.rand(rng)
    check_derivatives(integrator(running, 0.02), x=x, rng=rng)
    check_derivatives(integrator(terminal, 0.02), x=x, terminal=True)


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=lambda c: c.__name__)
def test_running_cost_scaled_by_dt_terminal_not(integrator, rng):
    running, terminal = running_and_terminal("hector", benchmark_like_costs)
    x, u = running.state.rand(rng), rng.standard_normal(4)
    for dam, uu, dts in ((running, u, (0.01, 0.05)), (terminal, None, (0.05,))):
        reference = dam.create_data()
        dam.calc(reference, x, uu)
        dam.calc_diff(reference, x, uu)
        assert reference.cost > 0
        names = ("Lx", "Lxx") if uu is None else ("Lx", "Lu", "Lxx", "Lxu", "Luu")
        for dt in dts:  # one differential model, one integrator per step
            model = integrator(dam, dt)
            data = model.create_data()
            model.calc(data, x, uu)
            model.calc_diff(data, x, uu)
            scale = 1.0 if uu is None else dt
            assert data.cost == pytest.approx(scale * reference.cost, rel=1e-14)
            for n in names:
                np.testing.assert_allclose(getattr(data, n), scale * getattr(reference, n),
                                           rtol=1e-14, atol=0, err_msg=n)


def test_rk4_converges_at_fourth_order(rng):
    """Halving dt divides RK4's error over a fixed horizon by about 16 (Euler: 2)."""
    dam = make_dynamics("panda")
    x0, u = dam.state.zero(), 0.5 * rng.standard_normal(7)
    x0[7:] = 0.3

    def final(integrator, dt, T=0.2):
        model, x = integrator(dam, dt), x0
        data = model.create_data()
        for _ in range(round(T / dt)):
            model.calc(data, x, u)
            x = data.xnext.copy()
        return x

    exact = final(IntegratedRK4, 0.2 / 256)
    e1, e2 = (np.abs(final(IntegratedRK4, dt) - exact).max() for dt in (0.2 / 8, 0.2 / 16))
    assert 12 < e1 / e2 < 20
    e1, e2 = (np.abs(final(IntegratedEuler, dt) - exact).max() for dt in (0.2 / 64, 0.2 / 128))
    assert 1.7 < e1 / e2 < 2.3


def test_integrators_fill_problem_stacks(rng):
    """Through ShootingProblem the data arrays are views into its stacks: results land there."""
    dam = make_dynamics("hector")
    running = [IntegratedRK4(dam, 0.03), IntegratedSemiImplicitEuler(dam, 0.02),
               IntegratedEuler(dam, 0.01)]
    problem = dk.ShootingProblem(dam.state.zero(), running, IntegratedSemiImplicitEuler(dam, 0.1))
    us = rng.uniform(0.5, 2.0, (3, 4))
    xs = problem.rollout(us)
    problem.calc_diff(xs, us)
    for k, model in enumerate(running):
        data = model.create_data()
        model.calc(data, xs[k], us[k])
        model.calc_diff(data, xs[k], us[k])
        np.testing.assert_array_equal(problem.xnext[k], data.xnext)
        np.testing.assert_array_equal(problem.Fx[k], data.Fx)
        np.testing.assert_array_equal(problem.Fu[k], data.Fu)
        np.testing.assert_array_equal(xs[k + 1], data.xnext)


def test_bounds_come_from_the_differential_model():
    state = make_state("hector")
    dam = FreeFwdDynamics(state, ActuationThrusters(state, hector_thrusters()),
                          u_lb=[0.1] * 4, u_ub=[5.0] * 4)
    model = IntegratedRK4(dam, 0.03)
    assert model.has_bounds and model.differential is dam
    np.testing.assert_array_equal(model.u_lb, [0.1] * 4)
    np.testing.assert_array_equal(model.u_ub, [5.0] * 4)
    assert not FreeFwdDynamics(state, ActuationThrusters(state, hector_thrusters())).has_bounds


# -- cart-pole URDF against the analytic model -------------------------------------------

@pytest.mark.parametrize("integrator, scheme", [(IntegratedSemiImplicitEuler, "semi-implicit"),
                                                (IntegratedEuler, "euler")])
def test_cartpole_urdf_matches_analytic(integrator, scheme, rng):
    state = dk.StateMultibody(pin.buildModelFromUrdf(str(CARTPOLE_URDF)))
    model = integrator(FreeFwdDynamics(state, ActuationSelect(state, ["cart_joint"])), 0.02)
    analytic = dk.CartPoleModel(dt=0.02, integrator=scheme, R=0.0)
    data, adata = model.create_data(), analytic.create_data()
    for _ in range(20):
        x, u = state.rand(rng), rng.uniform(-30.0, 30.0, 1)
        for m, d in ((model, data), (analytic, adata)):
            m.calc(d, x, u)
            m.calc_diff(d, x, u)
        for name in ("xnext", "Fx", "Fu"):
            np.testing.assert_allclose(getattr(data, name), getattr(adata, name),
                                       rtol=0, atol=1e-10, err_msg=name)
        assert data.cost == 0.0


# -- Crocoddyl, node by node ------------------------------------------------------------

def crocoddyl_dynamics(croc, name, dam, costs=None):
    """Crocoddyl's DifferentialActionModelFreeFwdDynamics of the same robot and actuation."""
    state = croc.StateMultibody(dam.pin_model)
    if name == "hector":
        kind = {"cw": croc.ThrusterType.CW, "ccw": croc.ThrusterType.CCW}
        actuation = croc.ActuationModelFloatingBaseThrusters(
            state, [croc.Thruster(t.placement, t.ctorque, kind[t.spin])
                    for t in dam.actuation.thrusters])
    else:
        actuation = croc.ActuationModelFull(state)
    costs = croc.CostModelSum(state, actuation.nu) if costs is None else costs(state)
    cdam = croc.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
    cdam.armature = dam.armature.copy()
    return cdam


def crocoddyl_integrator(croc, integrator, cdam, dt):
    if integrator is IntegratedRK4:
        return croc.IntegratedActionModelRK(cdam, croc.RKType.four, dt)
    return croc.IntegratedActionModelEuler(cdam, dt)


def compare_nodes(ours, theirs, x, u, names, atol):
    data, cdata = ours.create_data(), theirs.createData()
    ours.calc(data, x, u)
    ours.calc_diff(data, x, u)
    if u is None:
        theirs.calc(cdata, x)
        theirs.calcDiff(cdata, x)
    else:
        theirs.calc(cdata, x, u)
        theirs.calcDiff(cdata, x, u)
    for n in names:
        np.testing.assert_allclose(getattr(data, n), getattr(cdata, n), rtol=0, atol=atol,
                                   err_msg=n)
    return data, cdata


@pytest.mark.parametrize("armature", [False, True], ids=["aba", "armature"])
@pytest.mark.parametrize("integrator", [IntegratedSemiImplicitEuler, IntegratedRK4],
                         ids=lambda c: c.__name__)
@pytest.mark.parametrize("name", ["panda", "hector"])
def test_matches_crocoddyl(name, integrator, armature, rng):
    """Same dynamics and integrator as Crocoddyl: same xout, Fx, Fu and xnext, Fx, Fu."""
    croc = pytest.importorskip("crocoddyl", reason="the node-by-node reference is Crocoddyl")
    dam, dt = make_dynamics(name, armature), 0.02
    cdam = crocoddyl_dynamics(croc, name, dam)
    ours, theirs = integrator(dam, dt), crocoddyl_integrator(croc, integrator, cdam, dt)
    for _ in range(3):
        x, u = dam.state.rand(rng), rng.standard_normal(dam.nu)
        if name == "hector" and integrator is IntegratedRK4:
            # Crocoddyl's RK4 takes d q_1 / d v = dt/2 I at the first stage, exact only on
            # vector spaces or at zero base velocity (see test_crocoddyl_rk4_...).
            x[dam.state.nq:dam.state.nq + 6] = 0.0
        compare_nodes(dam, cdam, x, u, ("xout", "Fx", "Fu"), 1e-9)
        compare_nodes(ours, theirs, x, u, ("xnext", "Fx", "Fu"), 1e-9)


def test_crocoddyl_rk4_jacobian_is_approximate_on_a_free_flyer(rng):
    """At a moving free-flyer base Crocoddyl 3.2.1's RK4 Fx drops the Lie-group Jacobian of
    its first stage (``dkvi_dv = dt/2 * dki_dqi`` in rk.hxx); ours matches finite differences.
    Both agree on xnext and Fu; Fx differs by O(dt^2 |v_base|)."""
    croc = pytest.importorskip("crocoddyl", reason="the node-by-node reference is Crocoddyl")
    dam, dt = make_dynamics("hector"), 0.02
    ours = IntegratedRK4(dam, dt)
    theirs = crocoddyl_integrator(croc, IntegratedRK4, crocoddyl_dynamics(croc, "hector", dam), dt)
    x, u = dam.state.rand(rng), rng.standard_normal(dam.nu)
    data, cdata = compare_nodes(ours, theirs, x, u, ("xnext", "Fu"), 1e-9)
    numeric = dk.NumDiff(ours)
    ndata = numeric.create_data()
    numeric.calc_diff(ndata, x, u)
    assert relative_error(data.Fx, ndata.Fx) < 1e-8
    assert relative_error(cdata.Fx, ndata.Fx) < 1e-4  # O(dt^2 |v|): close, not exact


def test_costs_match_crocoddyl_on_panda(rng):
    """docs/problems.md, Panda reaching costs through our node and Crocoddyl's: same cost and (Gauss-Newton)
    derivatives on running and terminal nodes, so the shared kinematics are right."""
    croc = pytest.importorskip("crocoddyl", reason="the node-by-node reference is Crocoddyl")
    costs_lib = pytest.importorskip("ddpkit.costs", reason="ddpkit.costs not available")
    state = make_state("panda")
    frame, target = state.pin_model.getFrameId("panda_hand"), np.array([0.4, 0.2, 0.4])
    x0 = state.rand(np.random.default_rng(1))
    x0[7:] = 0.0

    def ours_costs(state, nu, terminal):
        costs = costs_lib.CostSum(state, nu)
        costs.add("hand", costs_lib.ResidualFrameTranslation(state, frame, target, nu),
                  1e4 if terminal else 1.0)
        costs.add("state", costs_lib.ResidualState(state, x0, nu))
        if not terminal:
            costs.add("control", costs_lib.ResidualControl(state, nu), 0.01)
        return costs

    def theirs_costs(terminal):
        def build(cstate):
            costs = croc.CostModelSum(cstate, 7)
            residual = croc.ResidualModelFrameTranslation(cstate, frame, target, 7)
            costs.addCost("hand", croc.CostModelResidual(cstate, residual),
                          1e4 if terminal else 1.0)
            costs.addCost("state", croc.CostModelResidual(
                cstate, croc.ResidualModelState(cstate, x0, 7)), 1.0)
            if not terminal:
                costs.addCost("control", croc.CostModelResidual(
                    cstate, croc.ResidualModelControl(cstate, 7)), 0.01)
            return costs
        return build

    names = {False: ("xnext", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"), True: ("Lx", "Lxx")}
    for dam, terminal in zip(running_and_terminal("panda", ours_costs), (False, True)):
        ours = IntegratedSemiImplicitEuler(dam, 0.01)
        cdam = crocoddyl_dynamics(croc, "panda", dam, theirs_costs(terminal))
        theirs = croc.IntegratedActionModelEuler(cdam, 0.01)
        for _ in range(2):
            x = state.rand(rng)
            u = None if terminal else rng.standard_normal(7)
            data, cdata = compare_nodes(ours, theirs, x, u, names[terminal], 1e-9)
            assert data.cost == pytest.approx(cdata.cost, rel=1e-12)


# -- bad input --------------------------------------------------------------------------

def test_bad_input_raises_value_error_naming_the_argument():
    panda, hector = make_state("panda"), make_state("hector")
    with pytest.raises(ValueError, match=r"state: .*free-flyer.*'panda'"):
        ActuationFloatingBase(panda)
    with pytest.raises(ValueError, match=r"state: .*free-flyer.*'panda'"):
        ActuationThrusters(panda, hector_thrusters())
    with pytest.raises(ValueError, match=r"joints: unknown joint\(s\) \['nope'\]"):
        ActuationSelect(panda, ["panda_joint1", "nope"])
    with pytest.raises(ValueError, match="joints: duplicate"):
        ActuationSelect(panda, ["panda_joint1", "panda_joint1"])
    with pytest.raises(ValueError, match="spin"):
        Thruster(pin.SE3.Identity(), 0.1, "up")
    with pytest.raises(ValueError, match="thrusters"):
        ActuationThrusters(hector, [])
    with pytest.raises(ValueError, match="state"):
        FreeFwdDynamics(dk.StateVector(4), ActuationFull(panda))
    with pytest.raises(ValueError, match="actuation"):
        FreeFwdDynamics(panda, ActuationThrusters(hector, hector_thrusters()))
    with pytest.raises(ValueError, match="armature: expected a vector of size 7"):
        FreeFwdDynamics(panda, ActuationFull(panda), armature=np.ones(6))
    with pytest.raises(ValueError, match="armature: expected non-negative"):
        FreeFwdDynamics(panda, ActuationFull(panda), armature=-np.ones(7))
    with pytest.raises(ValueError, match="costs"):
        FreeFwdDynamics(panda, ActuationFull(panda), costs=object())
    with pytest.raises(ValueError, match="costs: built for nu=4"):
        FreeFwdDynamics(panda, ActuationFull(panda), costs=dk.CostSum(panda, 4))
    with pytest.raises(ValueError, match="costs: built on a state"):
        FreeFwdDynamics(panda, ActuationFull(panda), costs=dk.CostSum(hector, 7))
    dam = FreeFwdDynamics(panda, ActuationFull(panda))
    for dt in (0.0, -0.01, np.nan, np.inf, "fast"):
        with pytest.raises(ValueError, match="dt: expected a positive time step"):
            IntegratedRK4(dam, dt)
    with pytest.raises(ValueError, match="diff_model"):
        IntegratedEuler(dk.CartPoleModel(), 0.01)


def test_forward_pass_sees_armature_assigned_after_a_solve():
    """The compiled forward pass reads the model's armature at each rollout, not the value
    it had when the nodes were first rolled out: a solve after the assignment equals a
    solve of a problem built with that armature."""
    def with_armature(problem):
        for model in problem.running_models + [problem.terminal_model]:
            model.differential.armature = np.full(7, 0.1)
        return problem

    problem = dk.problems.panda_reaching(N=10)
    solver = dk.FDDP(problem)
    solver.solve(maxiter=3)
    result = dk.FDDP(with_armature(problem)).solve(maxiter=20)
    fresh = dk.FDDP(with_armature(dk.problems.panda_reaching(N=10))).solve(maxiter=20)
    assert result.iterations == fresh.iterations
    np.testing.assert_allclose(result.cost, fresh.cost, rtol=1e-12)
    np.testing.assert_allclose(result.xs, fresh.xs, rtol=0, atol=1e-10)
