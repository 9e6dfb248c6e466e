"""Solvers that never hand back NaN nor claim a convergence they did not reach: non-finite
derivatives stop the solve with finite results, a cost stall is not convergence, a state
guess a single-shooting solver cannot use is reported, and the quasi-static controls."""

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
def test_single_shooting_reports_an_unused_state_guess(solver):
    problem = dk.problems.cartpole_swingup(N=20)
    xs = np.tile(problem.x0, (21, 1))
    with pytest.warns(UserWarning, match="init_xs: .* single shooting"):
        solver(problem).solve(init_xs=xs, maxiter=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dk.FDDP(problem).solve(init_xs=xs, maxiter=2)  # multiple shooting uses it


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
