"""Solvers that never hand back NaN nor claim a convergence they did not reach: non-finite
derivatives stop the solve with finite results, a cost stall is not convergence, a state
guess is used by single-shooting solvers too, and the quasi-static controls."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ddpkit as dk

SOLVERS = [dk.ILQR, dk.DDP, dk.FDDP, dk.BoxDDP, dk.BoxFDDP]


class BrokenJacobian(dk.CartPoleModel):
    """A user model whose calc_diff writes a NaN into Fx once the pole passes 1 rad."""

    def calc_diff(self, data, x, u=None):
        super().calc_diff(data, x, u)
        if u is not None and abs(x[1] - np.pi) > 1.0:
            data.Fx[0, 0] = np.nan


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.__name__)
def test_non_finite_derivatives_stop_with_finite_results(solver):
    running = BrokenJacobian(dt=0.02, R=0.01, u_lb=[-10.0], u_ub=[10.0])
    terminal = BrokenJacobian(Q=[1e3, 1e4, 1e2, 1e3], R=0.0)
    problem = dk.ShootingProblem([0.0, np.pi, 0.0, 0.0], [running] * 60, terminal)
    result = solver(problem).solve(maxiter=100)
    assert not result.converged
    assert "non-finite derivatives" in result.status
    for name in ("xs", "us", "k", "K"):
        assert np.isfinite(getattr(result, name)).all(), name
    assert np.isfinite(result.cost)


def test_a_cost_stall_is_not_convergence():
    problem = dk.problems.cartpole_swingup()
    result = dk.FDDP(problem, tol_grad=0.0, tol_cost=1e-3).solve(maxiter=300)
    assert not result.converged
    assert result.status.startswith("stalled, not converged")
    assert result.history.qu_inf[-1] > 0.0


@pytest.mark.parametrize("solver", [dk.ILQR, dk.DDP, dk.BoxDDP], ids=lambda s: s.__name__)
def test_single_shooting_starts_from_the_state_guess(solver):
    """An infeasible init_xs (a straight line to the goal) is the first linearised point,
    with its gaps; the solve ends at a rollout, converged (DDP through its Gauss-Newton
    steps where the exact terms leave no positive-definite pass)."""
    problem = dk.problems.cartpole_swingup()
    xs = np.linspace(problem.x0, np.zeros(4), problem.N + 1)
    us = np.zeros((problem.N, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = solver(problem).solve(init_xs=xs, init_us=us, maxiter=200)
    assert result.history.cost[0] == problem.calc(xs, us)
    assert result.history.gaps[0] == pytest.approx(np.abs(problem.gaps(xs)).max())
    assert result.history.gaps[0] > 0.1
    assert result.converged and result.gaps == 0.0
    assert result.cost == pytest.approx(34.40766215, rel=1e-8)  # the rollout's optimum


def _linear_quadratic(N=15, n=4, m=2, seed=0) -> dk.ShootingProblem:
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    running = dk.LQModel(A, rng.standard_normal((n, m)), Q=np.eye(n), R=0.1 * np.eye(m),
                         c=0.1 * rng.standard_normal(n), q=rng.standard_normal(n))
    terminal = dk.LQModel.terminal(10.0 * np.eye(n), q=rng.standard_normal(n))
    return dk.ShootingProblem(rng.standard_normal(n), [running] * N, terminal)


@pytest.mark.parametrize("solver", [dk.ILQR, dk.FDDP], ids=lambda s: s.__name__)
def test_expected_change_from_an_infeasible_point_is_exact_on_an_lq_problem(solver):
    """Linear dynamics, quadratic costs: the model of a step is the step. Single shooting
    rolls out from x0 (every gap closed at any alpha), multiple shooting closes a
    fraction alpha of the gaps; the policy is regularised, which the model must not
    assume away."""
    problem = _linear_quadratic()
    rng = np.random.default_rng(1)
    xs, us = rng.standard_normal((problem.N + 1, 4)), rng.standard_normal((problem.N, 2))
    s = solver(problem)
    cost = problem.calc(xs, us)
    s.linearize(xs, us, recalc=False)
    assert s.gap_norm > 0.1
    assert s.compute_direction(1e-2)
    for alpha in (1.0, 0.5, 0.125):
        change = s.try_step(alpha) - cost
        assert change == pytest.approx(s.expected_change(alpha), rel=1e-9, abs=1e-9)
        problem.calc(s.xs_try, s.us_try)
        closed = np.abs(problem.gaps(s.xs_try)).max()
        if solver is dk.ILQR:
            assert closed <= 1e-12  # LQModel's rollout kernel rounds unlike its calc
        else:
            assert closed == pytest.approx((1.0 - alpha) * s.gap_norm, rel=1e-9, abs=1e-12)


def test_ilqr_from_a_state_guess_whose_control_rollout_diverges():
    """The double pendulum from x0 = [-2.22, 0, 0, 0] (the benchmark's third random start):
    the rollout of the quasi-static controls leaves the finite numbers, so the guess of
    controls alone is no start; from the state guess ILQR converges, the rollouts of its
    first steps diverging too, through the steps that close a fraction of the gaps."""
    problem = dk.problems.double_pendulum(x0=[-2.219498196665657, 0.0, 0.0, 0.0])
    us = problem.quasi_static()
    assert not np.isfinite(problem.rollout(us)).all()
    with pytest.raises(ValueError, match="non-finite cost"):
        dk.ILQR(problem).solve(init_us=us, maxiter=1)
    xs = np.tile(problem.x0, (problem.N + 1, 1))
    result = dk.ILQR(problem).solve(init_xs=xs, init_us=us, maxiter=500)
    assert result.converged and result.gaps == 0.0
    assert result.history.gaps[1] > 0.0  # the first step kept gaps: no rollout was finite


def test_quasi_static_controls():
    panda = dk.problems.panda_reaching()
    np.testing.assert_allclose(panda.quasi_static(), np.tile(panda.info.quasi_static,
                                                             (panda.N, 1)), atol=1e-12)
    quad = dk.problems.quadrotor()
    hover = quad.quasi_static()
    np.testing.assert_allclose(hover, 1.477 * 9.81 / 4, rtol=1e-3)
    xs = quad.rollout(hover)  # hover thrust holds the level quadrotor still
    np.testing.assert_allclose(xs[-1], quad.x0, atol=1e-9)
    xs_tilted = np.tile(quad.x0, (quad.N + 1, 1))
    assert quad.quasi_static(xs_tilted).shape == (quad.N, quad.nu)
    with pytest.raises(ValueError, match=r"running_models\[0\]: CartPoleModel has no"):
        dk.problems.cartpole_swingup().quasi_static()
    with pytest.raises(ValueError, match="xs: expected 33 or 34 states"):
        quad.quasi_static(xs[:5])


class BrokenFirstGradient(dk.CartPoleModel):
    """A NaN in Lx of node 0 only, where no gain of the backward pass reads it."""

    def calc_diff_batch(self, stack, xs, us=None):
        super().calc_diff_batch(stack, xs, us)
        if us is not None and stack.n > 1:
            stack.Lx[0, 0] = np.nan


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.__name__)
def test_a_non_finite_gradient_at_the_first_node_stops_too(solver):
    problem = dk.ShootingProblem([0.0, np.pi, 0.0, 0.0], [BrokenFirstGradient(R=0.01)] * 30,
                                 dk.CartPoleModel(Q=[1e3, 1e4, 1e2, 1e3], R=0.0))
    result = solver(problem).solve(maxiter=20)
    assert not result.converged and "non-finite derivatives" in result.status
    assert all(np.isfinite(getattr(result, n)).all() for n in ("xs", "us", "k", "K"))
