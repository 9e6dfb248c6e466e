"""The gait problems (docs/problems.md, gait problems) against Crocoddyl's own:
Crocoddyl's solution evaluated by ddpkit's problem gives Crocoddyl's costs node by node,
and ddpkit's FDDP from Crocoddyl's guess reaches Crocoddyl's optimum."""

from __future__ import annotations

import time

import numpy as np
import pytest

crocoddyl = pytest.importorskip("crocoddyl")
pytest.importorskip("example_robot_data")

import ddpkit as dk  # noqa: E402
from conftest import robot_model  # noqa: E402
from ddpkit.problems import biped_gait, quadruped_gait  # noqa: E402
from ddpkit.problems.legged import (BIPED_GAITS, BIPEDS, QUADRUPED_GAITS,  # noqa: E402
                                    QUADRUPEDS, STANDING, GaitInfo)

#: Crocoddyl 3.2.1's FDDP (one thread) from [x0]*(N+1) and quasi-static controls, with the
#: issue's parameters (the builders' defaults): iterations and optimal cost.
REFERENCE = {
    "anymal-walking": (("quadruped", "anymal", "walking", {}), 11, 588.636807),
    "anymal-trotting": (("quadruped", "anymal", "trotting", {}), 7, 231.792478),
    "talos_legs-walking": (("biped", "talos_legs", "walking", {}), 14, 4655.356201),
}
#: Every other gait and robot once, on a short horizon.
SHORT = {
    "anymal-pacing": ("quadruped", "anymal", "pacing", dict(step_knots=8, support_knots=2)),
    "anymal-bounding": ("quadruped", "anymal", "bounding", dict(step_knots=8, support_knots=2)),
    "anymal-jumping": ("quadruped", "anymal", "jumping", dict(
        jump_height=0.05, jump_length=(0.1, 0.0, 0.0), ground_knots=5, flying_knots=10)),
    "solo12-trotting": ("quadruped", "solo12", "trotting", dict(step_knots=8)),
    "hyq-walking": ("quadruped", "hyq", "walking", dict(step_knots=6)),
    "talos_legs-jumping": ("biped", "talos_legs", "jumping", dict(ground_knots=4,
                                                                   flying_knots=3)),
    # from elsewhere: the plan starts at x0, the state cost still pulls to the standing pose
    "anymal-trotting-x0": ("quadruped", "anymal", "trotting", dict(step_knots=8, x0=(
        0.3, -0.1, 0.0, 0.0, 0.0, np.sin(0.1), np.cos(0.1)))),
}
#: One touch-down node of each reference case (no controls there).
REFERENCE_IMPULSE = {"anymal-walking": 27, "anymal-trotting": 27, "talos_legs-walking": 30}
CASES = {**{name: case for name, (case, _, _) in REFERENCE.items()}, **SHORT}
BUILDERS = {"quadruped": quadruped_gait, "biped": biped_gait}


def initial_state(case) -> np.ndarray:
    """The case's x0: the standing state, its base shifted by params["x0"][:3] and turned to
    the orientation params["x0"][3:] (quaternion x, y, z, w) when given."""
    kind, robot, _, params = case
    model = robot_model(robot)
    x0 = np.concatenate([model.referenceConfigurations[STANDING[kind]], np.zeros(model.nv)])
    if "x0" in params:
        x0[:3] += params["x0"][:3]
        x0[3:7] = params["x0"][3:]
    return x0


def build(case) -> dk.ShootingProblem:
    kind, robot, gait, params = case
    params = {**params, "x0": initial_state(case)} if "x0" in params else params
    return BUILDERS[kind](robot, gait, **params)


def crocoddyl_problem(case):
    """Crocoddyl's own gait problem (crocoddyl.utils) with the same parameters."""
    from crocoddyl.utils.biped import SimpleBipedGaitProblem
    from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem

    kind, robot, gait, params = case
    model, x0 = robot_model(robot), initial_state(case)
    params = {key: value for key, value in params.items() if key != "x0"}
    if kind == "quadruped":
        builder = SimpleQuadrupedalGaitProblem(model, *QUADRUPEDS[robot])
        p = {**QUADRUPED_GAITS[gait], **params}
    else:
        builder = SimpleBipedGaitProblem(model, *BIPEDS[robot])
        p = {**BIPED_GAITS[gait], **params}
    if gait == "jumping":  # Crocoddyl writes into jump_length: a fresh list
        problem = builder.createJumpingProblem(x0, p["jump_height"], list(p["jump_length"]),
                                               p["time_step"], p["ground_knots"],
                                               p["flying_knots"])
    else:
        problem = getattr(builder, f"create{gait.capitalize()}Problem")(
            x0, p["step_length"], p["step_height"], p["time_step"], p["step_knots"],
            p["support_knots"])
    problem.nthreads = 1
    return problem


@pytest.fixture(scope="module")
def crocoddyl_solutions() -> dict:
    """Crocoddyl's FDDP on each case: (problem, solver, seconds per iteration)."""
    out = {}
    for name, case in CASES.items():
        problem = crocoddyl_problem(case)
        solver = crocoddyl.SolverFDDP(problem)
        x0 = problem.x0
        start = time.perf_counter()
        solver.solve([x0] * (problem.T + 1), problem.quasiStatic([x0] * problem.T), 100, False)
        out[name] = (problem, solver, (time.perf_counter() - start) / max(solver.iter, 1))
    return out


@pytest.fixture(scope="module")
def problems() -> dict:
    return {name: build(case) for name, case in CASES.items()}


@pytest.fixture(scope="module")
def ddpkit_solutions(problems, crocoddyl_solutions) -> dict:
    """ddpkit's FDDP on every case from Crocoddyl's guess."""
    out = {}
    for name, problem in problems.items():
        cproblem, x0 = crocoddyl_solutions[name][0], crocoddyl_solutions[name][0].x0
        guess = ([np.array(x0)] * (problem.N + 1), cproblem.quasiStatic([x0] * cproblem.T))
        out[name] = dk.FDDP(problem).solve(*guess, maxiter=100)
    return out


def relative(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# -- the problems ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", CASES)
def test_structure_is_crocoddyls(name, problems, crocoddyl_solutions):
    problem, cproblem = problems[name], crocoddyl_solutions[name][0]
    assert problem.N == cproblem.T
    nus = [m.nu for m in cproblem.runningModels]
    assert problem.nus.tolist() == nus
    info = problem.info
    assert isinstance(info, GaitInfo) and info.gait == CASES[name][2]
    assert len(info.plan) == len(info.contacts) == problem.N + 1
    models = list(cproblem.runningModels) + [cproblem.terminalModel]
    assert [k for k, m in enumerate(models) if not hasattr(m, "differential")] == list(
        info.impulses)
    for k, model in enumerate(models):
        names = (model.differential.contacts.contacts.todict() if hasattr(model, "differential")
                 else model.impulses.impulses.todict())
        assert sorted(n.rsplit("_", 1)[0] for n in names) == sorted(info.contacts[k]), k
    np.testing.assert_array_equal(problem.x0, cproblem.x0)


@pytest.mark.parametrize("name", CASES)
def test_default_guess_is_crocoddyls(name, problems, crocoddyl_solutions):
    problem, cproblem = problems[name], crocoddyl_solutions[name][0]
    us = cproblem.quasiStatic([cproblem.x0] * cproblem.T)
    assert problem.default_xs == "x0"
    ours = problem.initial_us()
    for k, u in enumerate(us):
        np.testing.assert_allclose(ours[k, :len(u)], u, rtol=1e-9, atol=1e-9, err_msg=str(k))


@pytest.mark.parametrize("robot", QUADRUPEDS)
def test_state_bounds_are_crocoddyls(robot):
    """Crocoddyl's StateMultibody lb/ub sliced as its gait problem does, [1:nv+1] and the
    last nv, made ActivationBounds: its NaN (the free flyer) and ±1.8e308 read unbounded,
    its beta = 1 rounding (m ± d) within an ulp."""
    problem = quadruped_gait(robot, step_knots=2)
    term = problem.running_models[0].differential.costs.terms["state_bounds"]
    state = crocoddyl.StateMultibody(robot_model(robot))
    nv = state.nv
    bounds = crocoddyl.ActivationBounds(np.r_[state.lb[1:nv + 1], state.lb[-nv:]],
                                        np.r_[state.ub[1:nv + 1], state.ub[-nv:]])
    for ours, theirs in ((term.activation.lb, bounds.lb), (term.activation.ub, bounds.ub)):
        theirs = np.where(np.abs(theirs) > 1e300, np.sign(theirs) * np.inf, theirs)
        np.testing.assert_allclose(ours, theirs, rtol=1e-15, atol=0)
    free = np.r_[0:6, nv:nv + 6]
    assert np.isinf(term.activation.lb[free]).all() and np.isinf(term.activation.ub[free]).all()


# -- Crocoddyl's solution, evaluated by ddpkit ---------------------------------------------------

@pytest.mark.parametrize("name", CASES)
def test_costs_at_crocoddyls_solution(name, problems, crocoddyl_solutions):
    problem, (cproblem, solver) = problems[name], crocoddyl_solutions[name][:2]
    xs, us = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]
    total = problem.calc(xs, us)
    theirs = np.array([d.cost for d in cproblem.runningDatas] + [cproblem.terminalData.cost])
    errors = np.abs(problem.costs - theirs)
    bad = np.flatnonzero(errors > 1e-9 * abs(solver.cost))
    assert bad.size == 0, "nodes " + ", ".join(
        f"{k} ({problem.costs[k]:.12g} vs {theirs[k]:.12g})" for k in bad[:8])
    assert relative(total, solver.cost) < 1e-9
    state = problem.state
    for k, data in enumerate(cproblem.runningDatas):  # and the same dynamics
        gap = state.diff(np.array(data.xnext), problem.xnext[k])
        assert np.abs(gap).max() < 1e-9, (k, np.abs(gap).max())


# -- ddpkit's optimum ------------------------------------------------------------------------

@pytest.mark.parametrize("name", REFERENCE)
def test_crocoddyls_reference_figures(name, crocoddyl_solutions):
    _, iterations, cost = REFERENCE[name]
    solver = crocoddyl_solutions[name][1]
    assert (solver.iter, round(solver.cost, 6)) == (iterations, cost)


@pytest.mark.parametrize("name", CASES)
def test_fddp_reaches_crocoddyls_optimum(name, ddpkit_solutions, crocoddyl_solutions):
    result, solver = ddpkit_solutions[name], crocoddyl_solutions[name][1]
    assert relative(result.cost, solver.cost) < 1e-6, (result.cost, solver.cost)
    # Converged, or stalled there: on ANYmal and Talos walking the KKT residual stays at
    # 2e-4 and 1 (at Crocoddyl's own optimum: 1.3e-4 and 7, from Crocoddyl's derivatives),
    # weights up to 1e8 on badly conditioned controls.
    assert result.converged or result.status.startswith("stalled"), result.status
    assert isinstance(result.us, list)
    if name in REFERENCE_IMPULSE:
        assert result.us[REFERENCE_IMPULSE[name]].shape == (0,)


@pytest.mark.parametrize("name", CASES)
def test_fddp_follows_crocoddyls_iterates(name, ddpkit_solutions, crocoddyl_solutions):
    """After as many iterations as Crocoddyl's, ddpkit's cost is Crocoddyl's optimum."""
    costs, solver = ddpkit_solutions[name].history.cost, crocoddyl_solutions[name][1]
    assert relative(costs[min(solver.iter, len(costs) - 1)], solver.cost) < 1e-9


# -- bad input -------------------------------------------------------------------------------

@pytest.mark.parametrize("call, match", [
    (lambda: quadruped_gait("spot"), "robot: expected one of"),
    (lambda: quadruped_gait("anymal", "galloping"), "gait: expected one of"),
    (lambda: biped_gait("talos_legs", "trotting"), "gait: expected one of"),
    (lambda: quadruped_gait(gait="jumping", step_length=0.2), "step_length: not a parameter"),
    (lambda: quadruped_gait(jump_height=0.2), "jump_height: not a parameter"),
    (lambda: quadruped_gait(time_step=0.0), "time_step: expected a positive"),
    (lambda: quadruped_gait(step_knots=0), "step_knots: expected a positive integer"),
    (lambda: quadruped_gait(step_length=np.nan), "step_length: expected a finite"),
    (lambda: biped_gait(gait="jumping", jump_length=(0.1, 0.2)), "jump_length: expected"),
    (lambda: quadruped_gait(x0=np.zeros(3)), "x0: expected a vector of size 37"),
    (lambda: quadruped_gait(weights={"foot_track": 1.0}), "weights: unknown key"),
    (lambda: quadruped_gait(integrator="rk3"), "integrator: expected one of"),
])
def test_bad_input_is_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()
