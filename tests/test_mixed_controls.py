"""Problems whose nodes have different control sizes (a gait's impulse nodes have none):
the padded stacks, Crocoddyl-style lists in and out, and every solver on them."""

import numpy as np
import pytest

import ddpkit as dk
from ddpkit.batch import results_equal

SOLVERS = [dk.ILQR, dk.DDP, dk.FDDP, dk.BoxDDP, dk.BoxFDDP]
N, NX = 12, 4
NO_CONTROL = {3, 4, 9}  # nodes without controls


def _lq_problem(padded: bool) -> dk.ShootingProblem:
    """A double integrator pair; nodes in NO_CONTROL drift without controls. ``padded``
    gives the same problem written with two controls everywhere that do nothing there."""
    dt = 0.1
    A = np.eye(NX) + dt * np.eye(NX, k=2)
    B = np.vstack([np.zeros((2, 2)), dt * np.eye(2)])
    Q, R = 0.1 * np.eye(NX), 0.01 * np.eye(2)
    bounds = dict(u_lb=[-3.0, -3.0], u_ub=[3.0, 3.0])
    active = dk.LQModel(A, B, Q=Q, R=R, **bounds)
    drift = (dk.LQModel(A, np.zeros((NX, 2)), Q=Q, R=np.eye(2)) if padded
             else dk.LQModel(A, np.zeros((NX, 0)), Q=Q))
    models = [drift if k in NO_CONTROL else active for k in range(N)]
    terminal = dk.LQModel.terminal(100.0 * np.eye(NX), q=-100.0 * np.array([1.0, -1, 0, 0]))
    return dk.ShootingProblem(np.array([0.0, 0.0, 1.0, 0.5]), models, terminal)


def test_problem_lays_out_padded_stacks():
    problem = _lq_problem(padded=False)
    assert problem.nu == 2 and not problem.uniform_nu
    assert problem.nus.tolist() == [0 if k in NO_CONTROL else 2 for k in range(N)]
    assert np.array_equal(problem.Luu[3], np.eye(2))  # the padding's unit curvature
    assert np.isinf(problem.u_lb[3]).all() and problem.u_lb[0].tolist() == [-3.0, -3.0]


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.__name__)
def test_solvers_match_the_padded_problem(solver):
    mixed = solver(_lq_problem(padded=False)).solve(maxiter=50)
    padded = solver(_lq_problem(padded=True)).solve(maxiter=50)
    assert mixed.converged and padded.converged, (mixed.status, padded.status)
    assert mixed.cost == pytest.approx(padded.cost, rel=1e-10)
    np.testing.assert_allclose(mixed.xs, padded.xs, atol=1e-9)
    assert isinstance(mixed.us, list) and len(mixed.us) == N
    for k, (u, K) in enumerate(zip(mixed.us, mixed.K)):
        size = 0 if k in NO_CONTROL else 2
        assert u.shape == (size,) and K.shape == (size, NX)
        np.testing.assert_allclose(u, padded.us[k][:size], atol=1e-9)
    for k in NO_CONTROL:  # the padded problem's extra controls stay at zero
        assert np.abs(padded.us[k]).max() < 1e-9


def test_lists_in_and_out():
    problem = _lq_problem(padded=False)
    us = [np.zeros(0) if k in NO_CONTROL else np.full(2, 0.1) for k in range(N)]
    xs = problem.rollout(us)
    cost = problem.calc(list(xs), us)
    assert cost == pytest.approx(problem.calc(xs, problem.check_us(us)), rel=0, abs=0)
    result = dk.FDDP(problem).solve(init_xs=xs, init_us=us)
    assert result.converged
    assert problem.calc(result.xs, result.us) == pytest.approx(result.cost, rel=1e-12)
    # the guess was not modified
    assert all(u.size == 0 or np.array_equal(u, [0.1, 0.1]) for u in us)


def test_results_save_load_and_compare(tmp_path):
    problem = _lq_problem(padded=False)
    result = dk.FDDP(problem).solve()
    loaded = dk.SolverResult.load(result.save(tmp_path / "r.json"))
    assert isinstance(loaded.us, list)
    for a, b in zip(result.K, loaded.K):
        assert a.shape == b.shape and np.array_equal(a, b)
    assert results_equal(result, dk.FDDP(problem).solve())


def test_bad_controls_name_the_node():
    problem = _lq_problem(padded=False)
    us = [np.zeros(0) if k in NO_CONTROL else np.zeros(2) for k in range(N)]
    us[3] = np.zeros(2)
    with pytest.raises(ValueError, match=r"init_us\[3\]: expected a vector of size 0"):
        dk.FDDP(problem).solve(init_us=us)
    with pytest.raises(ValueError, match=r"init_us: expected 12 control vectors, got 11"):
        dk.FDDP(problem).solve(init_us=us[:11])
    padded = np.zeros((N, 2))
    padded[4, 1] = 1.0
    with pytest.raises(ValueError, match=r"init_us\[4\]: node 4 has 0 controls"):
        dk.FDDP(problem).solve(init_us=padded)


def test_mpc_refuses_mixed_control_sizes():
    with pytest.raises(ValueError, match="problem: the MPC shifts controls"):
        dk.MPC(_lq_problem(padded=False))
