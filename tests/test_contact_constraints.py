"""Hard constraints on contact and impulse nodes (issue 15, part 4): a ConstraintSet given
to ContactFwdDynamics or ImpulseFwdDynamics is evaluated in the node loop, so that a
residual of the contact forces (the friction cone) reads them from pin_data.contacts;
values against the cone's definition ``A f``, Jacobians against finite differences, the
forward pass's values against calc, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from ddpkit.problems._common import _kinematic_model

LWA = pin.LOCAL_WORLD_ALIGNED
FEET = {"anymal": ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"),
        "solo12": ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")}
MU = 0.7


class Robot:
    """A quadruped on its four feet (3D LOCAL_WORLD_ALIGNED contacts, Baumgarte gains
    (0, 50)) and the friction cones of its feet as a ConstraintSet."""

    def __init__(self, name: str) -> None:
        self.feet = FEET[name]
        self.state = dk.StateMultibody(_kinematic_model(name))
        self.actuation = dk.ActuationFloatingBase(self.state)
        self.contacts = dk.ContactSet(self.state)
        for foot in self.feet:
            self.contacts.add(foot, dk.Contact3D(self.state, foot, None, LWA, (0.0, 50.0)))
        self.cone = dk.FrictionCone(np.eye(3), MU, 4, False)
        self.q0 = self.state.pin_model.referenceConfigurations["standing"]

    def cones(self, nu: int) -> dk.ConstraintSet:
        """The friction cone of every foot, lb <= A f <= ub."""
        cs = dk.ConstraintSet(self.state, nu)
        for foot in self.feet:
            cs.add(foot, dk.ResidualContactFrictionCone(self.state, foot, self.cone, nu),
                   self.cone.lb, self.cone.ub)
        return cs

    def costs(self, nu: int) -> dk.CostSum:
        """A state regularisation and the foot cones as a barrier cost (a cost and a
        constraint reading the same forces in one node loop)."""
        costs = dk.CostSum(self.state, nu)
        x0 = np.concatenate([self.q0, np.zeros(self.state.nv)])
        costs.add("state", dk.ResidualState(self.state, x0, nu), 1.0)
        costs.add("cone", dk.ResidualContactFrictionCone(self.state, self.feet[0], self.cone,
                                                         nu),
                  1e-3, dk.ActivationQuadBarrier(self.cone.lb, self.cone.ub))
        return costs

    def point(self, rng) -> tuple[np.ndarray, np.ndarray]:
        """A state near standing and random controls."""
        x0 = np.concatenate([self.q0, np.zeros(self.state.nv)])
        x = self.state.integrate(x0, 0.1 * rng.standard_normal(self.state.ndx))
        return x, 2.0 * rng.standard_normal(self.actuation.nu)


def cone_values(robot: Robot, forces: np.ndarray) -> np.ndarray:
    """``[A f_1; A f_2; ...]`` from a node's stacked forces (3 per foot, in order)."""
    return np.concatenate([robot.cone.A @ f for f in forces.reshape(-1, 3)])


@pytest.fixture(scope="module", params=["anymal", "solo12"])
def robot(request) -> Robot:
    return Robot(request.param)


def test_contact_node_cones_match_the_forces_and_finite_differences(robot, rng):
    nu = robot.actuation.nu
    model = dk.ContactFwdDynamics(robot.state, robot.actuation, robot.contacts,
                                  robot.costs(nu), constraints=robot.cones(nu))
    x, u = robot.point(rng)
    data = model.create_data()
    model.calc(data, x, u)
    assert data.g.shape == (4 * 5,)
    np.testing.assert_allclose(data.g, cone_values(robot, data.f), rtol=1e-12, atol=1e-9)
    check = dk.check_derivatives(model, x, u, hessians=False, raise_error=False)
    assert check.ok, str(check)
    assert {"Gx", "Gu"} <= set(check.errors)


def test_integrated_contact_node_and_terminal_node(robot, rng):
    nu, state = robot.actuation.nu, robot.state
    dam = dk.ContactFwdDynamics(state, robot.actuation, robot.contacts,
                                constraints=robot.cones(nu))
    model = dk.IntegratedSemiImplicitEuler(dam, 0.02)
    x, u = robot.point(rng)
    data, ddata = model.create_data(), dam.create_data()
    model.calc(data, x, u)
    dam.calc(ddata, x, u)
    np.testing.assert_allclose(data.g, ddata.g, rtol=1e-12, atol=1e-12)
    check = dk.check_derivatives(model, x, u, hessians=False, raise_error=False)
    assert check.ok, str(check)
    # On a terminal node the forces are zero: a state constraint (a foot's height) is
    # evaluated from the terminal pass's kinematics.
    terminal_cs = dk.ConstraintSet(state, nu)
    foot = robot.feet[0]
    terminal_cs.add("height", dk.ResidualFrameTranslation(state, foot, np.zeros(3), nu),
                    lb=[-np.inf, -np.inf, 0.0], ub=np.inf)
    terminal = dk.ContactFwdDynamics(state, robot.actuation, robot.contacts,
                                     constraints=terminal_cs)
    tdata = terminal.create_data()
    terminal.calc(tdata, x)
    pdata = state.pin_model.createData()
    pin.framesForwardKinematics(state.pin_model, pdata, x[:state.nq])
    np.testing.assert_allclose(tdata.g, pdata.oMf[state.pin_model.getFrameId(foot)]
                               .translation, rtol=1e-12, atol=1e-12)
    check = dk.check_derivatives(terminal, x, terminal=True, hessians=False,
                                 raise_error=False)
    assert check.ok, str(check)


def test_impulse_node_cones(robot, rng):
    model = dk.ImpulseFwdDynamics(robot.state, robot.contacts, constraints=robot.cones(0))
    x, _ = robot.point(rng)
    x[robot.state.nq:] += rng.standard_normal(robot.state.nv)  # feet moving: impulses
    data = model.create_data()
    model.calc(data, x, np.zeros(0))
    assert np.abs(data.f).max() > 1e-3
    np.testing.assert_allclose(data.g, cone_values(robot, data.f), rtol=1e-12, atol=1e-9)
    check = dk.check_derivatives(model, x, np.zeros(0), hessians=False, raise_error=False)
    assert check.ok, str(check)
    assert "Gx" in set(check.errors)


def test_forward_pass_evaluates_the_cones(rng):
    """The Euler forward pass's step-wise plan (the acceleration node by node, the costs
    and constraints after it) leaves the same g as calc at the rolled-out states."""
    from ddpkit.solvers.forward import forward_pass

    robot = Robot("solo12")
    nu, N = robot.actuation.nu, 5
    dam = dk.ContactFwdDynamics(robot.state, robot.actuation, robot.contacts,
                                robot.costs(nu), constraints=robot.cones(nu))
    model = dk.IntegratedSemiImplicitEuler(dam, 0.02)
    terminal = dk.IntegratedSemiImplicitEuler(
        dk.ContactFwdDynamics(robot.state, robot.actuation, robot.contacts,
                              robot.costs(nu)), 0.02)
    x0 = robot.point(rng)[0]
    problem = dk.ShootingProblem(x0, [model] * N, terminal)
    us = problem.quasi_static() + rng.standard_normal((N, nu))
    xs = problem.rollout(us)
    (run_model, _, _, stack), = problem.runs
    assert run_model.differential.affine_plan(stack.differential) is not None
    k = 0.3 * rng.standard_normal((N, nu))
    K = np.zeros((N, nu, robot.state.ndx))
    xs_out, us_out = np.zeros_like(xs), np.zeros_like(us)
    forward_pass(problem, xs, us, k, K, 1.0, xs_out, us_out, None, False)
    g_pass = problem.g[:N].copy()
    problem.calc(xs_out, us_out)
    np.testing.assert_allclose(g_pass, problem.g[:N], rtol=1e-12, atol=1e-9)
    assert not np.allclose(g_pass, 0.0)


def test_bad_constraints_are_refused_by_name(robot):
    state, nu = robot.state, robot.actuation.nu
    cases = [
        (lambda: dk.ContactFwdDynamics(state, robot.actuation, robot.contacts,
                                       constraints="cones"), "constraints"),
        (lambda: dk.ContactFwdDynamics(state, robot.actuation, robot.contacts,
                                       constraints=robot.cones(0)), "constraints"),
        (lambda: dk.ImpulseFwdDynamics(state, robot.contacts, constraints=robot.cones(nu)),
         "constraints"),
        (lambda: dk.ImpulseFwdDynamics(state, robot.contacts,
                                       constraints=dk.ConstraintSet(dk.StateVector(4), 0)),
         "constraints"),
    ]
    residual = dk.ResidualContactFrictionCone(state, robot.feet[0], robot.cone, nu)
    for lb, ub, name in ((np.zeros(5), -np.ones(5), "lb, ub"),
                         (np.r_[np.nan, robot.cone.lb[1:]], robot.cone.ub, "lb"),
                         (robot.cone.lb, np.zeros(3), "ub")):
        cases.append((lambda lb=lb, ub=ub: dk.ConstraintSet(state, nu).add(
            "cone", residual, lb, ub), name))
    for make, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            make()


# -- the target problem -----------------------------------------------------------------------

def test_solo12_com_circle_meets_its_friction_cones():
    """A shorter solo12_com_circle (10 nodes, a fifth of a turn at the speed of the full
    problem): AugLagDDP meets the cones that FDDP's unconstrained optimum
    violates, to the targets of issue 15 (violation <= 1e-6, KKT <= 1e-4)."""
    import warnings

    problem = dk.problems.solo12_com_circle(mu=0.8, N=10, turns=0.2)
    assert problem.N == 10 and problem.running_models[0].ng == 20
    assert problem.terminal_model.ng == 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # FDDP's "constraints ignored"
        free = dk.FDDP(problem).solve(maxiter=50)
    problem.calc(free.xs, free.us)
    assert problem.constraint_violation() > 1e-2
    result = dk.AugLagDDP(problem).solve(maxiter=100)
    assert result.converged, result.status
    assert result.violation <= 1e-6 and result.kkt <= 1e-4
    problem.calc(result.xs, result.us)
    assert problem.constraint_violation() <= 1e-6


def test_solo12_com_circle_shares_one_model_with_per_node_references():
    """One running model and one stack for every node; node k's CoM reference is the
    circle's point c_k (info.target), the terminal node's c_N."""
    problem = dk.problems.solo12_com_circle(mu=0.8, N=12, turns=0.5)
    assert len(problem.runs) == 1 and len(set(map(id, problem.running_models))) == 1
    target = problem.info.target
    assert np.ptp(target[:, 0]) > 0.04  # the references differ from node to node
    for k in range(problem.N + 1):
        np.testing.assert_array_equal(problem.reference(k, "com"), target[k])


def test_solo12_com_circle_refuses_bad_input():
    build = dk.problems.solo12_com_circle
    for kwargs, name in (({"mu": 0.0}, "mu"), ({"mu": np.nan}, "mu"), ({"N": 0}, "N"),
                         ({"radius": -1.0}, "radius"), ({"weights": {"foot": 1.0}}, "weights"),
                         ({"integrator": "rk2"}, "integrator"), ({"dt": 0.0}, "dt")):
        with pytest.raises(ValueError, match=f"^{name}"):
            build(**kwargs)
