"""The shooting problem: stacked storage, rollout, calc/calc_diff, grouping, bad input."""

import numpy as np
import pytest

import ddpkit as dk


def cartpole_problem(N=5):
    running = dk.CartPoleModel(R=0.1, Q=np.eye(4))
    terminal = dk.CartPoleModel(Q=10 * np.eye(4))
    return dk.ShootingProblem([0.0, np.pi, 0.0, 0.0], [running] * N, terminal)


def test_node_data_are_views_into_the_stacks():
    problem = cartpole_problem()
    for k, data in enumerate(problem.running_datas):
        for name in dk.action.DERIVATIVES:
            assert np.shares_memory(getattr(data, name), getattr(problem, name)[k]), name
        assert np.shares_memory(data.xnext, problem.xnext[k])
    assert np.shares_memory(problem.terminal_data.Lx, problem.Lx[-1])
    assert np.shares_memory(problem.terminal_data.Lxx, problem.Lxx[-1])
    assert problem.Fx.shape == (5, 4, 4) and problem.Lx.shape == (6, 4)
    assert problem.Fu.shape == (5, 4, 1) and problem.Luu.shape == (5, 1, 1)


def test_rollout_calc_and_calc_diff(rng):
    problem = cartpole_problem()
    us = rng.standard_normal((5, 1))
    xs = problem.rollout(us)
    assert np.allclose(xs[0], problem.x0)
    model, data = problem.running_models[0], problem.running_models[0].create_data()
    x = problem.x0.copy()
    total = 0.0
    for k in range(5):
        model.calc(data, x, us[k])
        total += data.cost
        x = data.xnext.copy()
        assert np.allclose(xs[k + 1], x)
    problem.terminal_model.calc(data, x)
    total += data.cost
    assert np.isclose(problem.calc(xs, us), total)
    problem.calc_diff(xs, us)
    model.calc_diff(data, xs[2], us[2])
    assert np.allclose(problem.Fx[2], data.Fx) and np.allclose(problem.Fu[2], data.Fu)
    assert np.allclose(problem.gaps(xs), 0.0)


def test_groups_of_shared_models():
    a, b = dk.CartPoleModel(R=0.1), dk.CartPoleModel(R=0.2)
    problem = dk.ShootingProblem(np.zeros(4), [a, a, b, b, b, a], a)
    runs = [(model, start, stop) for model, start, stop, _ in problem.runs]
    assert runs == [(a, 0, 2), (b, 2, 5), (a, 5, 6)]
    assert problem.runs[1][3].Fx.shape == (3, 4, 4)


def test_gaps_of_an_infeasible_guess():
    problem = cartpole_problem(N=3)
    xs = np.tile(problem.x0, (4, 1))
    us = np.ones((3, 1))
    problem.calc(xs, us)
    gaps = problem.gaps(xs)
    assert np.allclose(gaps[0], 0.0)
    assert np.allclose(gaps[1], problem.xnext[0] - xs[1])


def test_bad_problem_input():
    model = dk.CartPoleModel()
    with pytest.raises(ValueError, match="x0"):
        dk.ShootingProblem([0.0, np.nan, 0.0, 0.0], [model], model)
    with pytest.raises(ValueError, match="x0.*size 4"):
        dk.ShootingProblem([0.0, 1.0], [model], model)
    with pytest.raises(ValueError, match="running_models"):
        dk.ShootingProblem(np.zeros(4), [], model)
    with pytest.raises(ValueError, match="terminal_model"):
        dk.ShootingProblem(np.zeros(4), [model], [model])
    with pytest.raises(ValueError, match=r"running_models\[1\]"):
        dk.ShootingProblem(np.zeros(4), [model, "model"], model)
    lq = dk.LQModel(np.eye(2), np.eye(2))
    with pytest.raises(ValueError, match="running_models\\[1\\].*state"):
        dk.ShootingProblem(np.zeros(4), [model, lq], model)
    problem = dk.ShootingProblem(np.zeros(4), [model] * 3, model)
    with pytest.raises(ValueError, match="us.*3 vectors"):
        problem.rollout(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="us"):
        problem.rollout([[0.0], [np.nan], [0.0]])


def test_check_xs_tests_each_state_only_where_the_state_has_more_to_test():
    """A trajectory's check is its shape and finiteness, then each point's manifold test
    where there is one (quaternions), or a State subclass's own check."""
    quadrotor = dk.problems.quadrotor(N=4)
    xs = np.tile(quadrotor.x0, (5, 1))
    assert np.array_equal(quadrotor.check_xs(xs), xs)
    xs[3, 3:7] = [0.0, 0.0, 0.0, 2.0]  # a quaternion of norm 2
    with pytest.raises(ValueError, match=r"init_xs\[3\].*manifold"):
        quadrotor.check_xs(xs, "init_xs")

    class Positive(dk.StateVector):
        def check(self, x, name="x"):
            x = super().check(x, name)
            if (x < 0).any():
                raise ValueError(f"{name}: expected non-negative entries")
            return x

    lq = dk.LQModel(np.eye(2), np.eye(2))
    lq.state = Positive(2)
    problem = dk.ShootingProblem(np.ones(2), [lq] * 2, lq)
    with pytest.raises(ValueError, match=r"xs\[2\].*non-negative"):
        problem.check_xs([[1.0, 1.0], [1.0, 1.0], [1.0, -1.0]])
    with pytest.raises(ValueError, match=r"xs.*3 vectors of size 2"):
        problem.check_xs(np.ones((3, 3)))
