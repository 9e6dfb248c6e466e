"""The Panda reaching and quadrotor problems (docs/problems.md, Panda reaching and §2): derivatives,
node-by-node agreement with the same problems built in Crocoddyl, the benchmark optima,
and bad input."""

from __future__ import annotations

import numpy as np
import pytest

import ddpkit as dk
from ddpkit.problems import distance_to_target, panda_reaching, quadrotor

#: Crocoddyl FDDP's optima (docs/problems.md): the solutions must match them to 1e-6.
PANDA_COST = 0.9863604749
QUADROTOR_COST = 0.00520864133
#: The solvers' default ||Qu||_inf <= 1e-6 stops FDDP on the quadrotor 1.2e-4 (relative)
#: above its optimum: its costs are tiny (weights 1e-6), so its gradients are too.
TOL_GRAD = 1e-8
BUILDERS = {"panda": panda_reaching, "quadrotor": quadrotor}


def relative_error(a, b) -> float:
    """||a - b|| / ||b|| (Frobenius), 0 when both vanish."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(np.linalg.norm(b), np.linalg.norm(a))
    return 0.0 if scale == 0 else float(np.linalg.norm(a - b) / scale)


@pytest.fixture(scope="module")
def problems() -> dict[str, dk.ShootingProblem]:
    return {name: build() for name, build in BUILDERS.items()}


def benchmark_guess(problem: dk.ShootingProblem):
    """the reference initial guess: xs = [x0]*(N+1) and the problem's default controls."""
    return np.tile(problem.x0, (problem.N + 1, 1)), problem.initial_us()


def solve(solver_class, problem, init_us=None):
    xs, us = benchmark_guess(problem)
    return solver_class(problem, tol_grad=TOL_GRAD).solve(
        xs, us if init_us is None else init_us, maxiter=300)


@pytest.fixture(scope="module")
def ilqr_panda(problems):
    return solve(dk.ILQR, problems["panda"])


@pytest.fixture(scope="module")
def fddp_panda(problems):
    return solve(dk.FDDP, problems["panda"])


@pytest.fixture(scope="module")
def ilqr_quadrotor(problems):
    # The default guess is hover thrust: from zero thrust single shooting starts from a 5 m
    # free fall and ends in another local minimum (cost 0.00725, also Crocoddyl's DDP there:
    # 0.0133), where the last control snaps the pose into place with a huge pitch torque.
    return solve(dk.ILQR, problems["quadrotor"])


@pytest.fixture(scope="module")
def fddp_quadrotor(problems):
    return solve(dk.FDDP, problems["quadrotor"])


# -- the problems as docs/problems.md defines them -------------------------------------------

def test_panda_problem_is_benchmark_1(problems):
    problem = problems["panda"]
    info = problem.info
    model = info.robot_model
    assert (model.nq, model.nv, problem.nu, problem.N) == (7, 7, 7, 100)
    assert info.name == "panda_reaching" and info.robot.name == "panda"
    assert info.dt == 0.01 and info.frame == "panda_hand"
    assert model.frames[info.frame_id].name == "panda_hand"
    np.testing.assert_array_equal(info.target, [0.4, 0.2, 0.4])
    np.testing.assert_array_equal(problem.x0, np.r_[info.q0, np.zeros(7)])
    assert info.weights == {"hand": 1.0, "state": 1.0, "control": 0.01,
                            "terminal_hand": 1e4, "terminal_velocity": 1e2}
    np.testing.assert_array_equal(problem.initial_us(), np.tile(info.quasi_static, (100, 1)))
    assert not problem.has_bounds
    assert {g.parentJoint for g in info.visual_model.geometryObjects} <= set(range(8))


def test_quadrotor_problem_is_benchmark_2(problems):
    problem = problems["quadrotor"]
    assert (problem.nx, problem.ndx, problem.nu, problem.N) == (13, 12, 4, 33)
    info = problem.info
    assert info.name == "quadrotor" and info.robot.name == "hector"
    assert info.dt == 3e-2 and info.frame == "base_link"
    np.testing.assert_array_equal(problem.x0, problem.state.zero())
    np.testing.assert_allclose(info.quasi_static, 1.477 * 9.81 / 4, rtol=1e-3)
    np.testing.assert_array_equal(problem.initial_us(), np.tile(info.quasi_static, (33, 1)))


@pytest.mark.parametrize("name", BUILDERS)
def test_quasi_static_controls_hold_x0(problems, name):
    problem = problems[name]
    xs = problem.rollout(np.tile(problem.info.quasi_static, (problem.N, 1)))
    np.testing.assert_allclose(xs, np.tile(problem.x0, (problem.N + 1, 1)), atol=1e-10)


def test_bounds():
    lb, ub = -np.r_[87.0, 87, 87, 87, 12, 12, 12], np.r_[87.0, 87, 87, 87, 12, 12, 12]
    panda = panda_reaching(N=3, bounded=True)
    np.testing.assert_array_equal(panda.u_lb, np.tile(lb, (3, 1)))
    np.testing.assert_array_equal(panda.u_ub, np.tile(ub, (3, 1)))
    quad = quadrotor(N=3, bounded=True)
    np.testing.assert_array_equal(quad.u_lb, np.full((3, 4), 0.1))
    np.testing.assert_array_equal(quad.u_ub, np.full((3, 4), 5.0))


def test_weights_override_and_own_objects():
    a = panda_reaching(N=2, weights={"control": 0.5})
    b = panda_reaching(N=2)
    costs = a.running_models[0].differential.costs
    assert costs.terms["control"].weight == 0.5 and costs.terms["hand"].weight == 1.0
    assert b.running_models[0].differential.costs.terms["control"].weight == 0.01
    a, b = a.info, b.info
    assert a.robot_model is not b.robot_model and a.visual_model is not b.visual_model
    a.robot_model.gravity.linear[:] = 0.0  # a user's change stays in its own problem
    assert b.robot_model.gravity.linear[2] == pytest.approx(-9.81)


# -- (a) derivatives against finite differences ------------------------------------------

@pytest.mark.parametrize("integrator", ["semi-implicit", "euler", "rk4"])
@pytest.mark.parametrize("name", BUILDERS)
def test_derivatives(name, integrator, rng):
    problem = BUILDERS[name](N=2, integrator=integrator)
    for _ in range(3):
        u = rng.uniform(0.0, 5.0, problem.nu) if name == "quadrotor" else None
        dk.check_derivatives(problem.running_models[0], u=u, hessians=False, rng=rng)
        dk.check_derivatives(problem.terminal_model, terminal=True, hessians=False, rng=rng)


# -- (b) node by node against Crocoddyl --------------------------------------------------

@pytest.fixture(scope="module")
def crocoddyl_problems():
    pytest.importorskip("crocoddyl", reason="the comparison needs crocoddyl==3.2.1")
    from benchmarks import crocoddyl_problems as cp

    return {"panda": cp.panda_reaching()[0], "quadrotor": cp.quadrotor()[0]}


def random_trajectory(problem, rng):
    xs = np.array([problem.state.rand(rng) for _ in range(problem.N + 1)])
    if problem.nu == 4:  # thrusts
        us = rng.uniform(0.0, 5.0, (problem.N, problem.nu))
    else:
        us = problem.initial_us() + rng.uniform(-10.0, 10.0, (problem.N, problem.nu))
    return xs, us


@pytest.mark.parametrize("point", ["guess", "random"])
@pytest.mark.parametrize("name", BUILDERS)
def test_nodes_match_crocoddyl(problems, crocoddyl_problems, name, point, rng):
    problem, croc = problems[name], crocoddyl_problems[name]
    xs, us = benchmark_guess(problem) if point == "guess" else random_trajectory(problem, rng)
    problem.calc_diff(xs, us)
    croc.calc(list(xs), list(us))
    croc.calcDiff(list(xs), list(us))
    errors = {}
    for k, data in enumerate(croc.runningDatas):
        ours = {"cost": problem.costs[k], "xnext": problem.xnext[k], "Fx": problem.Fx[k],
                "Fu": problem.Fu[k], "Lx": problem.Lx[k], "Lu": problem.Lu[k],
                "Lxx": problem.Lxx[k], "Lxu": problem.Lxu[k], "Luu": problem.Luu[k]}
        for key, value in ours.items():
            errors[f"{key}[{k}]"] = relative_error(value, getattr(data, key))
    data = croc.terminalData
    terminal = {"cost": problem.costs[-1], "Lx": problem.Lx[-1], "Lxx": problem.Lxx[-1]}
    for key, value in terminal.items():
        errors[f"{key}[N]"] = relative_error(value, getattr(data, key))
    worst = max(errors, key=errors.get)
    assert errors[worst] < 1e-9, f"worst: {worst} relative error {errors[worst]:.2e}"


# -- (c, d, e) the benchmark optima ------------------------------------------------------

def check_optimum(result, problem, cost):
    assert result.converged, result.status
    assert result.cost == pytest.approx(cost, rel=1e-6)
    assert distance_to_target(problem, result.xs[-1]) < 1e-3


def test_ilqr_panda(problems, ilqr_panda):
    check_optimum(ilqr_panda, problems["panda"], PANDA_COST)


def test_ilqr_quadrotor(problems, ilqr_quadrotor):
    check_optimum(ilqr_quadrotor, problems["quadrotor"], QUADROTOR_COST)


def test_fddp_panda(problems, fddp_panda):
    check_optimum(fddp_panda, problems["panda"], PANDA_COST)


def test_fddp_quadrotor(problems, fddp_quadrotor):
    check_optimum(fddp_quadrotor, problems["quadrotor"], QUADROTOR_COST)
    assert fddp_quadrotor.gaps < 1e-9


# -- (f) bad input -----------------------------------------------------------------------

def test_unknown_frame():
    with pytest.raises(ValueError, match="frame: no frame named 'panda_paw'"):
        panda_reaching(frame="panda_paw")


@pytest.mark.parametrize("name", BUILDERS)
def test_bad_input(name):
    build = BUILDERS[name]
    with pytest.raises(ValueError, match="^target: expected a vector of size 3"):
        build(target=(1.0, 2.0))
    with pytest.raises(ValueError, match=r"^weights: unknown key\(s\) \['goal_weight'\]"):
        build(weights={"goal_weight": 1.0})
    with pytest.raises(ValueError, match=r"^weights\['control'\]: expected a finite number"):
        build(weights={"control": -1.0})
    with pytest.raises(ValueError, match="^integrator: expected one of"):
        build(integrator="leapfrog")
    with pytest.raises(ValueError, match="^N: expected a positive integer"):
        build(N=0)
    with pytest.raises(ValueError, match="^dt: expected a positive time step"):
        build(dt=-0.1)


@pytest.mark.parametrize("name, reference", [("panda", "default"), ("hector", None),
                                             ("solo12", "standing"),
                                             ("talos_legs", "half_sitting")])
def test_robots_load_without_meshes_as_example_robot_data_builds_them(name, reference):
    """The builders read the kinematic model from the URDF and SRDF alone (the meshes only
    when displayed): the very model and reference configuration of
    example_robot_data.load."""
    import example_robot_data as erd

    from ddpkit.problems._common import load_robot

    robot, full = load_robot(name, (), reference), erd.load(name)
    assert robot.model == full.model
    if reference is not None:
        np.testing.assert_array_equal(robot.q_ref, full.model.referenceConfigurations[reference])
    assert robot.visual_model.ngeoms == full.visual_model.ngeoms
