"""Plots: each function writes a valid PNG of a reasonable size and rejects bad input."""

from __future__ import annotations

import numpy as np
import pytest

import ddpkit as dk
from ddpkit.plot import plot_closed_loop, plot_convergence, plot_trajectory
from ddpkit.control.simulation import ClosedLoopResult

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DT = 0.05


@pytest.fixture(scope="module")
def swingup():
    """A bounded cart-pole swing-up solved by BoxFDDP from states interpolated to the
    goal: bounds active, gaps closing to 0."""
    problem = dk.problems.cartpole_swingup(N=40, dt=DT, u_bound=10.0)
    init_xs = np.linspace(problem.x0, np.zeros(4), problem.N + 1)
    return problem, dk.BoxFDDP(problem).solve(init_xs, maxiter=100)


@pytest.fixture(scope="module")
def closed_loop(swingup):
    problem = dk.problems.cartpole_swingup(N=20, dt=DT)
    plant = dk.CartPoleModel(dt=DT)
    return dk.simulate_closed_loop(dk.MPC(problem, maxiter=3), plant, problem.x0, 30)


def _assert_png(path, min_size=(600, 400)) -> None:
    from PIL import Image

    assert path.read_bytes()[:8] == PNG_SIGNATURE
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        assert image.size[0] >= min_size[0] and image.size[1] >= min_size[1], image.size
        assert image.size[0] <= 2000 and image.size[1] <= 2000, image.size
    assert 10_000 < path.stat().st_size < 1_000_000


def test_convergence_png(swingup, tmp_path):
    result = swingup[1]
    assert 0 in result.history.gaps and max(result.history.gaps) > 0  # zeros on log scale
    plot_convergence(result, tmp_path / "convergence.png")
    _assert_png(tmp_path / "convergence.png")
    ddp = dk.DDP(dk.problems.cartpole_swingup(N=40, dt=DT), mu0=0.0).solve(maxiter=100)
    assert 0 in ddp.history.mu and max(ddp.history.mu) > 0
    plot_convergence(ddp.history, tmp_path / "history.png", title="DDP")
    _assert_png(tmp_path / "history.png")


def test_trajectory_png(swingup, tmp_path):
    problem, result = swingup
    plot_trajectory(problem, result, tmp_path / "trajectory.png")
    _assert_png(tmp_path / "trajectory.png")
    plot_trajectory(problem, (result.xs.tolist(), result.us), tmp_path / "pair.png")
    _assert_png(tmp_path / "pair.png")


def test_trajectory_of_a_multibody_problem_splits_q_and_v():
    problem = dk.problems.panda_reaching(N=5)
    xs = problem.rollout(problem.default_us)
    fig = plot_trajectory(problem, (xs, problem.default_us))
    assert [ax.get_ylabel() for ax in fig.axes] == ["q", "v", "u"]


def test_closed_loop_png(closed_loop, tmp_path):
    plot_closed_loop(closed_loop, DT, tmp_path / "closed_loop.png")
    _assert_png(tmp_path / "closed_loop.png")


def test_bad_input_raises(swingup, closed_loop):
    problem, result = swingup
    with pytest.raises(ValueError, match="history"):
        plot_convergence(dk.History())
    with pytest.raises(ValueError, match="history"):
        plot_convergence(result.xs)
    with pytest.raises(ValueError, match="xs"):
        plot_trajectory(problem, (result.xs[:-1], result.us))
    with pytest.raises(ValueError, match="us"):
        plot_trajectory(problem, (result.xs, np.full_like(result.us, np.nan)))
    with pytest.raises(ValueError, match="result_or_xs_us"):
        plot_trajectory(problem, result.xs)
    with pytest.raises(ValueError, match="problem"):
        plot_trajectory(result, result)
    with pytest.raises(ValueError, match="run"):
        plot_closed_loop(result, DT)
    with pytest.raises(ValueError, match="dt"):
        plot_closed_loop(closed_loop, 0.0)
    with pytest.raises(ValueError, match="run"):
        plot_closed_loop(ClosedLoopResult(closed_loop.xs, closed_loop.us[:-1], 0.0), DT)
