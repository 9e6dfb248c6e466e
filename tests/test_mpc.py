"""MPC: receding horizon under a push and a model error, real-time iteration, budgets,
moving references, flat memory."""

import gc
import re
import tracemalloc

import numpy as np
import pytest

import ddpkit as dk
from ddpkit.control.mpc import MPC
from ddpkit.control.simulation import simulate_closed_loop

X0 = [0.0, 0.05, 0.0, 0.0]  # near upright: a balance task


def push(t, x):
    """A push on the pole at step 20: +1 rad/s of angular velocity."""
    return np.array([0.0, 0.0, 0.0, 1.0]) if t == 20 else np.zeros(4)


@pytest.fixture(scope="module")
def plant():
    return dk.CartPoleModel(dt=0.02, m=0.12)  # the pole is 20% heavier than modelled


@pytest.mark.parametrize("solver", [dk.FDDP, dk.ILQR])
@pytest.mark.parametrize("rti", [False, True])
def test_mpc_keeps_the_pole_up_after_a_push_where_the_plan_falls(solver, rti, plant):
    problem = dk.problems.cartpole_swingup(N=40, x0=X0)
    mpc = MPC(problem, solver, maxiter=3)
    run = simulate_closed_loop(mpc, plant, X0, 150, disturbance=push, rti=rti)
    assert np.abs(run.xs[:, 1]).max() < 0.5
    assert np.abs(run.xs[100:, 1]).max() < 0.05 and abs(run.xs[-1, 1]) < 0.01
    assert np.isfinite(run.cost) and len(run.stats) == 150
    if rti:
        assert (run.latencies > 0).all()
    # The open-loop plan of one 3 s solve, on the same plant with the same push, falls.
    plan = dk.FDDP(dk.problems.cartpole_swingup(N=150, x0=X0)).solve()
    data, x, thetas = plant.create_data(), np.array(X0), []
    for t in range(150):
        plant.calc(data, x, plan.us[t])
        x = data.xnext + push(t, x)
        thetas.append(x[1])
    assert np.abs(thetas).max() > np.pi / 2  # past horizontal: it fell


def test_rti_on_a_static_problem_converges_to_the_full_solution():
    problem = dk.problems.cartpole_swingup()
    full = dk.FDDP(problem, tol_grad=1e-10, tol_cost=0.0).solve(maxiter=200)
    start = dk.FDDP(problem).solve(maxiter=20)  # a rough start, far from converged
    mpc = MPC(problem, dk.FDDP, shift=False)
    mpc.reset(start.xs, start.us)
    errors = []
    for _ in range(45):
        mpc.prepare()
        u0 = mpc.feedback(problem.x0)
        errors.append(abs(u0[0] - full.us[0, 0]))
    assert errors[0] > 0.1
    assert errors[-1] < 1e-7  # Gauss-Newton steps: linear, with a ratio of about 0.55
    assert (np.array(errors[1:30]) < np.array(errors[:29])).all()  # a contraction


def test_warm_start_needs_fewer_iterations_than_cold_start(plant):
    """The first 30 steps of a swing-up (0.6 s), 50 iterations allowed per step: the
    shifted previous solution against the problem's default guess at every step."""
    runs = {}
    for warm in (True, False):
        problem = dk.problems.cartpole_swingup()
        mpc = MPC(problem, dk.FDDP, maxiter=50, warm_start=warm)
        runs[warm] = simulate_closed_loop(mpc, plant, problem.x0, 30)
    assert runs[True].iterations[0] == runs[False].iterations[0]  # the same first solve
    assert runs[True].iterations.mean() < 0.5 * runs[False].iterations.mean()


def test_budgets_and_moving_reference():
    problem = dk.problems.cartpole_swingup(N=40, x0=X0)
    plant = dk.CartPoleModel(dt=0.02)
    mpc = MPC(problem, dk.FDDP, maxiter=2)
    x = np.array(X0)
    data = plant.create_data()
    target = 0.5
    problem.terminal_model.x_ref = np.array([target, 0.0, 0.0, 0.0])  # move the cart
    for _ in range(150):
        u = mpc.step(x)
        assert mpc.last_stats.iterations <= 2
        plant.calc(data, x, u)
        x = data.xnext.copy()
    assert abs(x[0] - target) < 0.05 and abs(x[1]) < 0.02
    tight = MPC(problem, dk.FDDP, maxiter=50, time_budget=1e-9)
    tight.step(x)
    assert tight.last_stats.iterations == 0  # the wall-time budget stops before a step


def test_memory_stays_flat_over_1000_steps():
    """No per-step accumulation: the count of live Python objects and the traced heap do
    not grow from step 100 to step 1000 (tracemalloc only around short windows: it slows
    Python down several times)."""
    problem = dk.problems.cartpole_swingup(N=10, x0=X0)
    plant = dk.CartPoleModel(dt=0.02)
    mpc = MPC(problem, dk.FDDP, maxiter=1)
    data, x = plant.create_data(), np.array(X0)

    def run(steps):
        nonlocal x
        for _ in range(steps):
            plant.calc(data, x, mpc.step(x))
            x = data.xnext.copy()

    def traced_growth(steps):
        gc.collect()
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        run(steps)
        gc.collect()
        grown = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
        return grown

    run(100)
    gc.collect()
    objects = len(gc.get_objects())
    first = traced_growth(50)
    run(800)
    last = traced_growth(50)
    gc.collect()
    print(len(gc.get_objects()) - objects, first, last)
    assert len(gc.get_objects()) - objects < 50
    assert max(first, last) < 5_000  # bytes over 50 steps


def test_mpc_input_errors():
    problem = dk.problems.cartpole_swingup(N=10)
    with pytest.raises(ValueError, match="solver"):
        MPC(problem, "fddp")
    with pytest.raises(ValueError, match="solver"):
        MPC(problem, dk.FDDP(dk.problems.cartpole_swingup(N=10)))
    with pytest.raises(ValueError, match="maxiter"):
        MPC(problem, maxiter=0)
    with pytest.raises(ValueError, match="time_budget"):
        MPC(problem, time_budget=-1.0)
    with pytest.raises(ValueError, match="tail"):
        MPC(problem, tail="last")
    with pytest.raises(ValueError, match="states"):
        MPC(problem, states="teleport")
    with pytest.raises(ValueError, match="x0"):
        MPC(problem).step([0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="plant"):
        simulate_closed_loop(MPC(problem), "plant", X0, 10)
    with pytest.raises(ValueError, match="trust_radius"):
        MPC(problem, trust_radius=-1.0)
    with pytest.raises(ValueError, match="control_limit"):
        MPC(problem, control_limit=np.inf)
    with pytest.raises(ValueError, match="state_scale"):
        MPC(problem, state_scale=[1.0, 1.0])


def test_feedback_needs_a_preparation():
    """Without prepare() the feedback phase has no policy for the stored plan: it says so
    instead of returning the zero control."""
    problem = dk.problems.cartpole_swingup(N=30)
    mpc = MPC(problem, dk.FDDP, initial_maxiter=20)
    with pytest.raises(RuntimeError, match=r"prepare\(\)"):
        mpc.feedback(problem.x0)
    mpc.prepare()
    u = mpc.feedback(problem.x0)
    assert np.isfinite(u).all() and np.abs(u).max() > 0
    mpc.feedback(problem.x0)  # the same preparation serves again (a repeated measurement)
    mpc.reset()
    with pytest.raises(RuntimeError, match=r"prepare\(\)"):
        mpc.feedback(problem.x0)
    mpc.step(problem.x0)  # step() moves the plan on: the prepared policy no longer fits
    with pytest.raises(RuntimeError, match=r"prepare\(\)"):
        mpc.feedback(problem.x0)


def big_push(speed):
    """A push of ``speed`` rad/s on the pole at step 20."""
    return lambda t, x: np.array([0.0, 0.0, 0.0, speed]) if t == 20 else np.zeros(4)


@pytest.mark.parametrize("solver", [dk.FDDP, dk.ILQR])
def test_rti_without_a_push_flags_nothing(solver, plant):
    run = simulate_closed_loop(MPC(dk.problems.cartpole_swingup(N=40, x0=X0), solver),
                               plant, X0, 100, rti=True)
    assert [s.status for s in run.stats] == ["ok"] * 100
    assert all(s.converged and not s.flagged for s in run.stats)
    assert abs(run.xs[-1, 1]) < 0.01


@pytest.mark.parametrize("solver", [dk.FDDP, dk.ILQR])
@pytest.mark.parametrize("speed", [6.0, 8.0])
def test_rti_recovers_from_a_push_its_plan_cannot_follow(solver, speed, plant):
    """Before the recovery the plan was kept where the push left it, the feedback
    extrapolated K_0 (x ⊖ x̄_0) further every step, controls reached 1e275 N and every
    step said converged. Now the step after the push re-solves from the measurement."""
    mpc = MPC(dk.problems.cartpole_swingup(N=40, x0=X0), solver)
    run = simulate_closed_loop(mpc, plant, X0, 150, rti=True, disturbance=big_push(speed))
    assert np.isfinite(run.us).all() and np.abs(run.us).max() < 500.0
    assert np.isfinite(run.xs).all()
    flagged = [t for t, s in enumerate(run.stats) if s.flagged]
    assert flagged and all(20 < t <= 30 for t in flagged)
    assert all(run.stats[t].status == "recovered" and not run.stats[t].converged
               for t in flagged)
    assert np.abs(run.xs[:, 1]).max() < 1.1  # never past horizontal: it is caught
    assert np.abs(run.xs[120:, 1]).max() < 0.05 and abs(run.xs[-1, 1]) < 0.01


@pytest.mark.parametrize("option", [{"trust_radius": 2.0}, {"control_limit": 100.0}])
def test_feedback_distrusts_the_policy_far_from_its_plan(option, plant):
    """With a trust radius or a control limit the feedback at the pushed measurement itself
    re-solves instead of applying the linear policy's 237 N."""
    mpc = MPC(dk.problems.cartpole_swingup(N=40, x0=X0), dk.FDDP, **option)
    run = simulate_closed_loop(mpc, plant, X0, 150, rti=True, disturbance=big_push(6.0))
    assert run.stats[21].status == "recovered" and not run.stats[21].converged
    assert not any(s.flagged for s in run.stats[:21])
    assert np.isfinite(run.us).all() and np.abs(run.us).max() < 200.0
    assert abs(run.xs[-1, 1]) < 0.01


def test_the_last_finite_control_when_everything_fails():
    """A measurement no solve survives (1e308 rad/s): the last finite control, clamped into
    the bounds of a box solver, flagged "fallback", never converged."""
    wild = np.array([0.0, 0.0, 0.0, 1e308])
    problem = dk.problems.cartpole_swingup(N=20, x0=X0, u_bound=2.0)
    mpc = MPC(problem, dk.BoxDDP, maxiter=3)  # single shooting: the rollout must survive
    u = mpc.step(X0)
    assert mpc.last_stats.status == "ok" and 0 < abs(u[0]) <= 2.0
    with np.errstate(all="ignore"):
        fallback = mpc.step(wild)
    assert mpc.last_stats.status == "fallback" and not mpc.last_stats.converged
    assert np.array_equal(fallback, u)
    mpc = MPC(dk.problems.cartpole_swingup(N=20, x0=X0), dk.FDDP, initial_maxiter=50)
    mpc.prepare()
    u = mpc.feedback(X0)
    with np.errstate(all="ignore"):
        fallback = mpc.feedback(wild)
    assert mpc.last_stats.status == "fallback" and not mpc.last_stats.converged
    assert np.array_equal(fallback, u) and np.isfinite(fallback).all()
    mpc.prepare()  # the next preparation starts over from the last good measurement
    assert np.isfinite(mpc.feedback(X0)).all()


def test_a_step_linearises_maxiter_times_and_applies_the_same_controls():
    """A multiple-shooting step in "shift" mode skips the linearisation of its last
    iterate (no policy of it is needed): the closed loop is the one of full solves."""
    plant, runs, counts = dk.CartPoleModel(dt=0.02, m=0.12), {}, {}
    for check_last in (True, False):
        problem = dk.problems.cartpole_swingup(N=30, x0=X0)
        mpc = MPC(problem, dk.FDDP, maxiter=2)
        solve, calc_diff = mpc.solver.solve, problem.calc_diff
        if check_last:  # the solve as it was: every iterate tested
            mpc.solver.solve = lambda **kw: solve(**{**kw, "check_last": True})
        calls = []
        problem.calc_diff = lambda *a, **kw: calls.append(1) or calc_diff(*a, **kw)
        runs[check_last] = simulate_closed_loop(mpc, plant, X0, 60, disturbance=push)
        counts[check_last] = len(calls)
    assert np.array_equal(runs[True].us, runs[False].us)
    assert np.array_equal(runs[True].xs, runs[False].xs)
    spent = runs[False].iterations == 2  # the others converged within the budget
    assert 0 < spent.sum() < 60 and counts[False] == 2 * 60  # never more than maxiter
    assert counts[True] - counts[False] == spent.sum()


def _script(name):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_500_hz_panda_scripts_run_and_agree(capsys):
    """scripts/mpc_panda.py with nodes of 50 ms and a control step of 2 ms keeps the
    horizon in place; scripts/bench_mpc.py times the same loop, and its controllers with
    and without the last linearisation of each step fly the same closed loop."""
    _script("mpc_panda").main(["--horizon", "10", "--dt", "0.05", "--control-dt", "0.002",
                               "--steps", "20", "--period", "0"])
    out = capsys.readouterr().out
    assert "horizon 10 x 50 ms, control every 2 ms (horizon kept); a fixed target" in out
    start, end = (float(v) for v in re.search(r"0.00 +([\d.]+)\n.*at the end ([\d.]+) mm",
                                               out, re.S).groups())
    assert end < start - 3.0  # 40 ms in, the hand is on its way
    _script("bench_mpc").main(["--steps", "20"])
    out = capsys.readouterr().out
    assert "| ddpkit |" in out and "| ddpkit (maxiter + 1) |" in out
    assert "closed loops identical: True" in out
