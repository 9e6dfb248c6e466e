"""Many problems at once: every public model pickles to the same model, problems and
results travel to an identical solve, serial / local processes / a Dask cluster give
bit-identical results in input order, a failing task stays in its own result, and a sweep
killed half-way and resumed writes the same dataset as an uninterrupted one."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
import ddpkit.costs as dc
from conftest import robot_model
from ddpkit import sweep
from ddpkit.batch import FailedSolve, results_equal, solve_many


def _thrusters():
    from ddpkit.problems.quadrotor import quadrotor_thrusters
    return quadrotor_thrusters()


def public_models(rng):
    """One instance of every public model class (actions, differential models,
    actuations, residuals, activations, cost sums), with random references."""
    panda, hector = dk.StateMultibody(robot_model("panda")), \
        dk.StateMultibody(robot_model("hector"))
    solo = dk.StateMultibody(robot_model("solo12"))
    costs = dc.CostSum(panda, 7)
    costs.add("placement", dc.ResidualFramePlacement(
        panda, "panda_hand", pin.SE3(pin.exp3(rng.uniform(-1, 1, 3)), rng.standard_normal(3))))
    costs.add("translation", dc.ResidualFrameTranslation(panda, "panda_hand", np.ones(3)))
    costs.add("rotation", dc.ResidualFrameRotation(panda, "panda_hand", np.eye(3)))
    costs.add("velocity", dc.ResidualFrameVelocity(panda, "panda_hand", np.zeros(6)))
    costs.add("com", dc.ResidualCoMPosition(panda, np.zeros(3)), 0.5,
              dc.ActivationWeightedQuad(np.ones(3)))
    costs.add("state", dc.ResidualState(panda, panda.rand(rng)), 0.1,
              dc.ActivationWeightedQuadBarrier(-np.ones(14), np.ones(14), np.ones(14)))
    costs.add("control", dc.ResidualControl(panda, 7), 1e-2,
              dc.ActivationQuadBarrier(-np.ones(7), np.ones(7)))
    dynamics = dk.FreeFwdDynamics(panda, dk.ActuationFull(panda), costs,
                                  armature=0.1 * np.ones(7))
    return [
        dk.CartPoleModel(dt=0.01, R=0.1), dk.LQModel(np.eye(2), np.ones((2, 1)), Q=np.eye(2)),
        dk.NumDiff(dk.CartPoleModel()),
        dk.IntegratedEuler(dynamics, 0.01), dk.IntegratedSemiImplicitEuler(dynamics, 0.02),
        dk.IntegratedRK4(dynamics, 0.01),
        dk.IntegratedEuler(dk.FreeFwdDynamics(hector, dk.ActuationThrusters(hector,
                                                                            _thrusters())), 0.01),
        dk.IntegratedEuler(dk.FreeFwdDynamics(solo, dk.ActuationFloatingBase(solo)), 0.01),
        dk.IntegratedEuler(dk.FreeFwdDynamics(panda, dk.ActuationSelect(panda, ["panda_joint2"])),
                           0.01),
        dk.IntegratedEuler(dk.FreeFwdDynamics(panda, dk.LinearActuation(panda, np.ones((7, 2)))),
                           0.01),
    ]


def test_every_public_model_pickles_to_the_same_model(rng):
    for model in public_models(rng):
        copy = pickle.loads(pickle.dumps(model))
        assert type(copy) is type(model)
        x = model.state.rand(rng)
        u = 0.1 * rng.standard_normal(model.nu)
        for m in (model, copy):
            m.data = m.create_data()
            m.calc(m.data, x, u)
            m.calc_diff(m.data, x, u)
        for name in ("xnext", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
            np.testing.assert_array_equal(getattr(copy.data, name), getattr(model.data, name),
                                          err_msg=f"{type(model).__name__}.{name}")
        assert copy.data.cost == model.data.cost


@pytest.mark.parametrize("build", [dk.problems.cartpole_swingup, dk.problems.quadrotor,
                                   dk.problems.panda_reaching])
def test_problems_and_results_pickle_to_an_identical_solve(build):
    problem = build()
    data = pickle.dumps(problem)
    assert len(data) < 1_000_000
    ours, theirs = dk.FDDP(problem).solve(), dk.FDDP(pickle.loads(data)).solve()
    assert results_equal(ours, theirs)
    back = pickle.loads(pickle.dumps(ours))
    assert results_equal(back, ours) and back.history.cost == ours.history.cost


def _starts(count: int, rng) -> list[dict]:
    return [{"dx0": (0.2 * rng.uniform(-1, 1, 4)).tolist()} for _ in range(count)]


def test_serial_processes_and_dask_give_identical_results_in_order(rng):
    distributed = pytest.importorskip("distributed")
    params = _starts(6, rng)
    serial = solve_many(dk.problems.cartpole_swingup, "fddp", "serial", params=params,
                        maxiter=300)
    local = solve_many(dk.problems.cartpole_swingup, "FDDP", "processes", 2, params=params,
                       maxiter=300)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask = solve_many(dk.problems.cartpole_swingup, dk.FDDP, client, params=params,
                          maxiter=300)
    assert all(isinstance(r, dk.SolverResult) and r.converged for r in serial)
    assert len({r.cost for r in serial}) == len(params)  # different problems, in order
    for a, b, c in zip(serial, local, dask):
        assert results_equal(a, b) and results_equal(a, c)


def test_a_list_of_problems_with_solver_options():
    problems = [dk.problems.cartpole_swingup(N=n) for n in (40, 60)]
    results = solve_many(problems, "ilqr", "serial", maxiter=5, tol_grad=1e-3)
    assert [r.iterations for r in results] == [5, 5]
    assert [len(r.us) for r in results] == [40, 60]


def test_a_failing_task_keeps_its_error_and_the_others_go_on():
    params = [{"target": [1.0, 0.0, 1.0]}, {"target": [1.0, 0.0]}, {"target": [0.0, 1.0, 1.0]}]
    for executor in ("serial", "processes"):
        results = solve_many(dk.problems.quadrotor, "fddp", executor, 2, params=params,
                             maxiter=3)
        assert isinstance(results[1], FailedSolve) and not results[1].converged
        assert "target: expected a vector of size 3" in results[1].status
        assert all(isinstance(r, dk.SolverResult) for r in (results[0], results[2]))


def test_bad_arguments_are_refused_before_any_work():
    problem = dk.problems.cartpole_swingup(N=5)
    with pytest.raises(ValueError, match="solver: expected one of"):
        solve_many([problem], "newton")
    with pytest.raises(ValueError, match="executor: expected 'serial', 'processes'"):
        solve_many([problem], executor="threads")
    with pytest.raises(ValueError, match="workers: expected a positive integer"):
        solve_many([problem], workers=0)
    with pytest.raises(ValueError, match="params: a builder needs"):
        solve_many(dk.problems.cartpole_swingup)
    with pytest.raises(ValueError, match=r"problems\[1\]: expected a ShootingProblem"):
        solve_many([problem, "cartpole"])
    with pytest.raises(ValueError, match="params: only with a builder"):
        solve_many([problem], params=[{}])


SPEC = """
builder = "cartpole_swingup"
solver = "FDDP"
[options]
maxiter = 300
[grid]
dt = [0.02, 0.025]
[random]
seed = 3
count = 5
x0 = { tangent = 0.3 }
"""


def test_sweep_killed_and_resumed_writes_the_same_dataset(tmp_path):
    """A sweep killed after a few solves keeps them; run again it solves only the rest
    and the file holds what an uninterrupted run writes."""
    spec = tmp_path / "sweep.toml"
    spec.write_text(SPEC)
    whole, cut = tmp_path / "whole.h5", tmp_path / "cut.h5"
    sweep.run(spec, whole, "serial")
    script = textwrap.dedent(f"""
        import ddpkit.sweep as sweep
        write = sweep._write
        def noisy(f, row, result):
            write(f, row, result)
            print("written", row, flush=True)
        sweep._write = noisy
        sweep.run({str(spec)!r}, {str(cut)!r}, "serial")
    """)
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                             text=True, env={**os.environ, "PYTHONPATH": os.getcwd()})
    for _ in range(4):
        assert child.stdout.readline().startswith("written")
    child.send_signal(signal.SIGKILL)
    child.wait()
    done = sweep.load(cut)["done"]
    assert 4 <= done.sum() < len(done)
    sweep.run(spec, cut, "processes", 2)
    a, b = sweep.load(whole), sweep.load(cut)
    assert a["done"].all() and b["done"].all()
    for name in ("xs", "us", "k", "K", "cost", "iterations", "converged"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert a["status"] == b["status"] and a["params"] == b["params"] and a["spec"] == b["spec"]
    assert len(a["params"]) == 10 and {p["dt"] for p in a["params"]} == {0.02, 0.025}


def test_sweep_refuses_bad_specs_and_another_sweeps_file(tmp_path):
    with pytest.raises(ValueError, match="spec.builder: expected one of"):
        sweep.load_spec({"builder": "pendulum"})
    with pytest.raises(ValueError, match="spec: unknown key"):
        sweep.load_spec({"builder": "quadrotor", "grids": {}})
    with pytest.raises(ValueError, match="spec.random.count"):
        sweep.load_spec({"builder": "quadrotor", "random": {"seed": 1, "count": 0}})
    with pytest.raises(ValueError, match="spec.random.target"):
        sweep.load_spec({"builder": "quadrotor", "random": {"seed": 1, "count": 2,
                                                            "target": [1, 2]}})
    with pytest.raises(ValueError, match="N cannot vary"):
        sweep.load_spec({"builder": "quadrotor", "grid": {"N": [10, 20]}})
    with pytest.raises(ValueError, match="spec: no such file"):
        sweep.load_spec(tmp_path / "missing.toml")
    out = tmp_path / "one.h5"
    sweep.run({"builder": "cartpole_swingup", "grid": {"dt": [0.02]},
               "options": {"maxiter": 2}}, out, "serial")
    with pytest.raises(ValueError, match="holds another sweep"):
        sweep.run({"builder": "cartpole_swingup", "grid": {"dt": [0.03]}}, out, "serial")
    with pytest.raises(ValueError, match="out: the directory"):
        sweep.run({"builder": "cartpole_swingup"}, tmp_path / "no" / "x.h5", "serial")
