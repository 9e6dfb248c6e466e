"""SQP (interior-point Riccati QPs) against independent solutions: the equality- and
inequality-constrained LQs of test_auglag against a dense KKT solve and scipy's QP, the
cart-pole on a rail against IPOPT, solo12's friction cones at mu = 0.1, and its honesty."""

from __future__ import annotations

import numpy as np
import pytest
from test_auglag import (N, TIGHT, X0, Q, _force_set, dense_equality_solution, dense_qp,
                         lq_problem, padded, scipy_qp_solution, split, state_rows)

import ddpkit as dk
from ddpkit.solvers.qp import linear_rollout


def test_equality_constrained_lq_matches_the_dense_kkt_solve():
    """x_N = 0 exactly, the position 0.5 at node 7: one QP is the whole solve."""
    mid = state_rows([0.5, -np.inf], [0.5, np.inf])
    running = [None if k != 7 else mid for k in range(N)]
    problem = lq_problem(running, state_rows([0.0, 0.0], [0.0, 0.0], nu=0))
    z, y, rows = dense_equality_solution(problem)
    xs_ref, us_ref = split(z)
    result = dk.SQP(problem, **TIGHT).solve()
    assert result.converged, result.status
    assert result.iterations == 1
    np.testing.assert_allclose(result.xs, xs_ref, atol=1e-8)
    np.testing.assert_allclose(result.us, us_ref, atol=1e-7)
    nu = padded(problem, result.multipliers)
    eq_rows = [(k, i) for (k, i, _, _, lb, ub) in rows if lb == ub]
    np.testing.assert_allclose([nu[k, i] for k, i in eq_rows], y, rtol=1e-6, atol=1e-7)
    assert result.violation <= 1e-10 and result.kkt <= 1e-9


@pytest.mark.parametrize("case", ["state", "control", "control-box", "mixed"])
def test_inequality_constrained_lqs_match_an_independent_qp(case):
    """test_auglag's four QPs: position above 0.2, force within 2 (rows or the box), both
    with a terminal equality; solution, multipliers and cost against SLSQP's."""
    state = dk.StateVector(2)
    u_box = None
    if case == "state":
        sets, terminal = [state_rows([0.2, -np.inf], np.inf)] * N, None
    elif case in ("control", "control-box"):
        sets, terminal = [_force_set()] * N, None
        if case == "control-box":
            sets, u_box = [None] * N, 2.0
    else:
        cs = state_rows([0.2, -1.5], [np.inf, 1.5])
        cs.add("u", dk.ResidualControl(state, 1), lb=-2.0, ub=2.0)
        sets, terminal = [cs] * N, state_rows([0.3, 0.0], [0.3, 0.0], nu=0)
    problem = lq_problem(sets, terminal, u_box)
    result = dk.SQP(problem, **TIGHT).solve()
    assert result.converged, result.status
    assert result.iterations <= 2  # a QP: one step, and at most one to polish
    if case == "control-box":
        z, _ = scipy_qp_solution(lq_problem([_force_set()] * N))
    else:
        z, nu_ref = scipy_qp_solution(problem)
        nu = padded(problem, result.multipliers)
        nu[0, :2 if case == "mixed" else 0] = 0.0  # rows on x_0 alone: no multiplier
        if case == "state":
            nu[0] = 0.0
        np.testing.assert_allclose(nu, nu_ref, atol=1e-5)
    xs_ref, us_ref = split(z)
    np.testing.assert_allclose(result.xs, xs_ref, atol=1e-6)
    np.testing.assert_allclose(result.us, us_ref, atol=1e-5)
    H, h, *_ = dense_qp(problem)
    cost_ref = 0.5 * z @ H @ z + h @ z + 0.5 * X0 @ Q @ X0
    assert result.cost == pytest.approx(cost_ref, rel=1e-9)


def test_linear_rollout_follows_the_linearised_dynamics():
    rng = np.random.default_rng(0)
    n, m, T = 3, 2, 4
    Fx, Fu = rng.normal(size=(T, n, n)), rng.normal(size=(T, n, m))
    k, K, gaps = rng.normal(size=(T, m)), rng.normal(size=(T, m, n)), rng.normal(size=(T + 1, n))
    dxs, dus = linear_rollout(Fx, Fu, k, K, gaps)
    dx = gaps[0]
    for t in range(T):
        np.testing.assert_allclose(dxs[t], dx, atol=1e-12)
        du = k[t] + K[t] @ dx
        np.testing.assert_allclose(dus[t], du, atol=1e-12)
        dx = Fx[t] @ dx + Fu[t] @ du + gaps[t + 1]
    np.testing.assert_allclose(dxs[T], dx, atol=1e-12)
    assert not linear_rollout(Fx, Fu, 0 * k, K, None)[0].any()


def test_cartpole_rail_matches_ipopt():
    casadi = pytest.importorskip("casadi")
    from benchmarks.ipopt_cartpole import cartpole_rail_ipopt

    cost_ref, xs_ref, us_ref = cartpole_rail_ipopt(casadi)
    for force_as in ("box", "constraint"):
        result = dk.SQP(dk.problems.cartpole_rail(force_as=force_as)).solve()
        assert result.converged, result.status
        assert result.violation <= 1e-6 and result.kkt <= 1e-4
        assert result.cost == pytest.approx(cost_ref, rel=1e-5)
        assert np.abs(result.xs[:, 0]).max() == pytest.approx(0.8, abs=1e-6)  # binds
        np.testing.assert_allclose(result.us, us_ref, atol=0.05)


def test_solo12_friction_cones_of_mu_0_1_are_met():
    """A shorter solo12_com_circle (10 nodes, a fifth of a turn at the full problem's
    speed) at mu = 0.1, where the cones bind: the targets of issue 15."""
    problem = dk.problems.solo12_com_circle(mu=0.1, N=10, turns=0.2)
    result = dk.SQP(problem).solve(maxiter=50)
    assert result.converged, result.status
    assert result.violation <= 1e-6 and result.kkt <= 1e-4
    problem.calc(result.xs, result.us)
    lb, ub = problem.constraint_bounds()
    g = problem.g[:-1]
    binding = (np.abs(g - ub[:-1]) < 1e-6) | (np.abs(g - lb[:-1]) < 1e-6)
    nu = np.array(result.multipliers[:-1])
    assert (binding & (np.abs(nu) > 1e-6)).sum() >= 4  # the cones bind


def test_infeasible_constraints_are_not_converged_and_stay_finite():
    """x_N = [5, 0] in 15 steps with |u| <= 0.1: out of reach."""
    problem = lq_problem([None] * N, state_rows([5.0, 0.0], [5.0, 0.0], nu=0), u_box=0.1)
    result = dk.SQP(problem).solve(maxiter=30)
    assert not result.converged
    assert result.violation > 1.0
    for a in (result.xs, result.us, result.k, result.K, *result.multipliers):
        assert np.isfinite(a).all()
    assert np.isfinite(result.cost) and np.isfinite(result.kkt)


def test_bad_solver_input_names_the_argument():
    problem = lq_problem([state_rows([0.2, -np.inf], np.inf)] * N)
    for kwargs, name in (({"line_search": "wolfe"}, "line_search"),
                         ({"qp_maxiter": 0}, "qp_maxiter"), ({"tol_kkt": 0.0}, "tol_kkt"),
                         ({"tol_constraint": -1.0}, "tol_constraint")):
        with pytest.raises(ValueError, match=f"^{name}"):
            dk.SQP(problem, **kwargs)
    with pytest.raises(ValueError, match="^maxiter"):
        dk.SQP(problem).solve(maxiter=-1)


def test_mpc_keeps_the_cart_on_its_rail():
    """SQP in MPC, budgeted solves and the real-time iteration: the multipliers shift with
    the horizon, the controls stay finite and within the box, the cart within its rail."""
    from ddpkit.control.mpc import MPC

    problem = dk.problems.cartpole_rail(N=40, cart=0.3)
    for real_time in (False, True):
        mpc = MPC(problem, dk.SQP, maxiter=3)
        first = mpc.solver.solve()
        assert first.converged, first.status
        mpc.reset(first.xs, first.us)
        before = mpc.solver.multipliers.copy()
        mpc.solver.shift_multipliers()
        np.testing.assert_array_equal(mpc.solver.multipliers[:-2], before[1:-1])
        x, plant = problem.x0.copy(), problem.running_models[0]
        data = plant.create_data()
        positions = []
        for _ in range(40):
            if real_time:
                mpc.prepare(x)
                u = mpc.feedback(x)
            else:
                u = mpc.step(x)
            assert np.isfinite(u).all() and abs(u[0]) <= 20.0 + 1e-12
            plant.calc(data, x, u)
            x = data.xnext.copy()
            positions.append(x[0])
        assert np.abs(positions).max() <= 0.3 + 5e-3, real_time


@pytest.mark.parametrize("guess", ["zero thrust", "hover"])
def test_quadrotor_flies_through_the_window(guess):
    """The window's plane (an equality) and its sides at the middle node, the thrusts'
    box as the QP's rows; from both guesses to AugLagDDP's optimum (0.0066610329, KKT
    <= 1e-6 there) within the tolerance's reach."""
    from ddpkit.problems import frame_position

    problem = dk.problems.quadrotor_window()
    init_us = np.zeros((problem.N, problem.nu)) if guess == "zero thrust" else None
    result = dk.SQP(problem).solve(init_us=init_us)
    assert result.converged, result.status
    assert result.violation <= 1e-6 and result.kkt <= 1e-4
    assert result.cost == pytest.approx(0.0066610329, rel=1e-5)
    p = frame_position(problem, result.xs[16])
    assert p[0] == pytest.approx(0.25, abs=1e-6)
    assert 0.05 - 1e-6 <= p[1] <= 0.25 + 1e-6 and 0.3 - 1e-6 <= p[2] <= 0.5 + 1e-6
    us = np.asarray(result.us)
    assert us.min() >= 0.1 - 1e-12 and us.max() <= 5.0 + 1e-12
    assert result.multipliers[16][0] != 0.0  # the plane's equality binds


def test_panda_stays_above_the_table_within_its_limits():
    from ddpkit.problems import frame_position

    problem = dk.problems.panda_limits(N=30, dt=0.02)
    result = dk.SQP(problem).solve()
    assert result.converged, result.status
    assert result.violation <= 1e-6 and result.kkt <= 1e-4
    heights = np.array([frame_position(problem, x)[2] for x in result.xs])
    assert heights.min() >= 0.45 - 1e-6 and heights[-1] == pytest.approx(0.45, abs=1e-5)
    model = problem.state.pin_model
    assert (result.xs[:, :7] <= model.upperPositionLimit + 1e-6).all()
    assert (np.abs(result.xs[:, 7:]) <= model.velocityLimit + 1e-6).all()
