"""Bad input gets a clear error naming the argument, before any work: the gaps found by
trying the library as a new user would."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ddpkit as dk


@pytest.fixture
def problem():
    return dk.problems.cartpole_swingup(N=10)


@pytest.mark.parametrize("maxiter", [None, np.inf, np.nan, 2.5, "10", True, -1])
def test_maxiter(problem, maxiter):
    with pytest.raises(ValueError, match="maxiter: expected a non-negative integer"):
        dk.FDDP(problem).solve(maxiter=maxiter)


def test_step_lengths_and_regularisation(problem):
    with pytest.raises(ValueError, match="alphas: expected at least one step length"):
        dk.FDDP(problem, alphas=[])
    with pytest.raises(ValueError, match="mu_max: expected at least mu_min"):
        dk.FDDP(problem, mu_min=1.0, mu_max=0.5)


@pytest.mark.parametrize("kwargs, name", [
    ({"dt": np.inf}, "dt"), ({"dt": 0.0}, "dt"), ({"R": np.nan}, "R"), ({"R": -1.0}, "R"),
    ({"g": np.nan}, "g"), ({"M": 0.0}, "M"), ({"integrator": "rk4"}, "integrator")])
def test_cartpole_model(kwargs, name):
    with pytest.raises(ValueError, match=f"^{name}: expected"):
        dk.CartPoleModel(**kwargs)


def test_complex_guesses_are_refused(problem):
    us = np.zeros((10, 1), dtype=complex)
    us[0, 0] = 1 + 1j
    with pytest.raises(ValueError, match="init_us: expected real numbers"):
        dk.FDDP(problem).solve(init_us=us)
    with pytest.raises(ValueError, match="x0: expected real numbers"):
        problem.x0 = np.zeros(4, dtype=complex)


def test_a_diverging_guess_is_an_error_without_warnings():
    problem = dk.problems.quadrotor(N=5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="the initial guess has a non-finite cost"):
            dk.ILQR(problem).solve(init_us=np.full((5, 4), 1e300))


def test_closed_loop_noise():
    problem = dk.problems.cartpole_swingup(N=10)
    mpc = dk.MPC(problem)
    with pytest.raises(ValueError, match="noise_std: expected a non-negative finite number"):
        dk.simulate_closed_loop(mpc, problem.running_models[0], problem.x0, 3,
                                noise_std=np.nan)


def test_feedback_before_prepare_is_an_error():
    mpc = dk.MPC(dk.problems.cartpole_swingup(N=10))
    with pytest.raises(RuntimeError, match="prepare"):
        mpc.feedback(np.zeros(4))


def test_results_save_and_load(tmp_path, problem):
    result = dk.FDDP(problem).solve(maxiter=50)
    path = result.save(tmp_path / "r.json", problem="cartpole")
    back = dk.SolverResult.load(path)
    for name in ("xs", "us", "K", "k"):
        np.testing.assert_array_equal(getattr(back, name), getattr(result, name))
    assert (back.cost, back.iterations, back.converged, back.status) == \
        (result.cost, result.iterations, result.converged, result.status)
    assert back.history.cost == result.history.cost and back.gaps == result.gaps
    with pytest.raises(ValueError, match="path: no such file"):
        dk.SolverResult.load(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="is not a saved SolverResult"):
        dk.SolverResult.load(tmp_path / "bad.json")


@pytest.mark.parametrize("eps", [0.0, -1e-6, np.nan, np.inf])
def test_numdiff_steps(eps):
    with pytest.raises(ValueError, match="^eps: expected a positive finite number"):
        dk.NumDiff(dk.CartPoleModel(), eps=eps)
    with pytest.raises(ValueError, match="^eps_hessian: expected a positive"):
        dk.NumDiff(dk.CartPoleModel(), eps_hessian=eps)


def test_display_modules_are_reachable_from_the_package():
    import sys

    assert dk.viz.export_html and dk.plot.plot_convergence and dk.sweep.run
    assert "ddpkit.viz" in sys.modules
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        dk.nothing
