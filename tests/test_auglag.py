"""AugLagDDP against independent solutions: an equality-constrained LQ against a dense KKT
solve, inequality-constrained LQs against a QP solved by scipy (SLSQP), the cart-pole on a
rail against IPOPT (casadi), and the solver's honesty (never NaN, never converged when it
is not, multipliers of the right sign)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import minimize

import ddpkit as dk
from ddpkit.solvers.kkt import kkt_residual

DT = 0.1
A = np.array([[1.0, DT], [0.0, 1.0]])  # a double integrator: x = [position, velocity]
B = np.array([[0.5 * DT * DT], [DT]])
Q, R, QF = np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([100.0, 10.0])
X0 = np.array([1.0, 0.0])
N = 15
TIGHT = dict(tol_constraint=1e-10, tol_kkt=1e-9)


def state_rows(lb, ub, nu=1):
    """A ConstraintSet lb <= x <= ub on the double integrator."""
    state = dk.StateVector(2)
    cs = dk.ConstraintSet(state, nu)
    cs.add("x", dk.ResidualState(state, np.zeros(2), nu), lb=lb, ub=ub)
    return cs


def lq_problem(running_sets, terminal_set=None, u_box=None) -> dk.ShootingProblem:
    """N nodes of the double integrator, node k constrained by running_sets[k] (None:
    unconstrained), the terminal node by terminal_set; ``u_box`` a control box."""
    box = {} if u_box is None else dict(u_lb=[-u_box], u_ub=[u_box])
    models = {}
    nodes = []
    for cs in running_sets:  # nodes sharing a set share a model (a run)
        if id(cs) not in models:
            models[id(cs)] = dk.LQModel(A, B, Q=Q, R=R, constraints=cs, **box)
        nodes.append(models[id(cs)])
    terminal = dk.LQModel.terminal(QF, constraints=terminal_set)
    return dk.ShootingProblem(X0, nodes, terminal)


# -- the dense reference -------------------------------------------------------------------

def dense_qp(problem):
    """(H, h, E, e, rows, n_dyn) of the LQ problem over z = [x_1..x_N, u_0..u_{N-1}]:
    cost 1/2 z'Hz + h'z (+ const), dynamics E z = e (n_dyn rows); ``rows`` lists the
    constraint rows (node k, row i, linear map a, offset b: g = a'z + b, lb, ub)."""
    n, m = 2, 1
    nz = N * n + N * m
    xi = lambda k: slice((k - 1) * n, k * n)          # x_k, k >= 1
    ui = lambda k: slice(N * n + k * m, N * n + (k + 1) * m)
    H, h = np.zeros((nz, nz)), np.zeros(nz)
    for k in range(1, N):
        H[xi(k), xi(k)] += Q
    H[xi(N), xi(N)] += QF
    for k in range(N):
        H[ui(k), ui(k)] += R
    E, e = np.zeros((N * n, nz)), np.zeros(N * n)
    for k in range(N):  # x_{k+1} - A x_k - B u_k = 0
        r = slice(k * n, (k + 1) * n)
        E[r, xi(k + 1)] = np.eye(n)
        E[r, ui(k)] = -B
        if k == 0:
            e[r] = A @ X0
        else:
            E[r, xi(k)] = -A
    rows = []
    lb, ub = problem.constraint_bounds()
    for k in range(N + 1):
        for i in range(problem.ngs[k]):
            a, b = np.zeros(nz), 0.0
            model = problem.running_models[k] if k < N else problem.terminal_model
            residual_rows = _residual_map(model.constraints, i)
            kind, j = residual_rows
            if kind == "x":
                if k == 0:
                    b = X0[j]
                else:
                    a[xi(k).start + j] = 1.0
            else:
                a[ui(k).start + j] = 1.0
            rows.append((k, i, a, b, lb[k, i], ub[k, i]))
    return H, h, E, e, rows


def _residual_map(cs, i):
    """(kind, index) of row i of a set of ResidualState / ResidualControl constraints."""
    for item in cs.constraints.values():
        if item.rows.start <= i < item.rows.stop:
            kind = "u" if isinstance(item.residual, dk.ResidualControl) else "x"
            return kind, i - item.rows.start
    raise AssertionError(i)


def split(z):
    xs = np.vstack([X0, z[:N * 2].reshape(N, 2)])
    return xs, z[N * 2:].reshape(N, 1)


def dense_equality_solution(problem):
    """The KKT system [[H, E'], [E, 0]] [z; y] = [-h; e] with the equality rows."""
    H, h, E, e, rows = dense_qp(problem)
    eq = [(a, b, lb) for (_, _, a, b, lb, ub) in rows if lb == ub]
    Eall = np.vstack([E] + [a[None] for a, _, _ in eq])
    eall = np.concatenate([e, [lb - b for _, b, lb in eq]])
    nz, ne = H.shape[0], Eall.shape[0]
    K = np.block([[H, Eall.T], [Eall, np.zeros((ne, ne))]])
    sol = np.linalg.solve(K, np.concatenate([-h, eall]))
    z, y = sol[:nz], sol[nz:]
    return z, y[E.shape[0]:], rows


def scipy_qp_solution(problem):
    """The QP by SLSQP (an active-set SQP, exact on a QP): z and the multipliers of the
    constraint rows in ddpkit's sign (positive on an upper bound)."""
    H, h, E, e, rows = dense_qp(problem)
    eq = [{"type": "eq", "fun": lambda z: E @ z - e, "jac": lambda z: E}]
    ineq, where_eq, where_ineq = [], [], []
    for (k, i, a, b, lb, ub) in rows:
        if not a.any():  # a row on x_0 alone: a constant, no multiplier to compare
            assert lb <= b <= ub
            continue
        if lb == ub:
            eq.append({"type": "eq", "fun": lambda z, a=a, b=b, c=lb: a @ z + b - c,
                       "jac": lambda z, a=a: a[None]})
            where_eq.append((k, i, -1.0))
            continue
        if np.isfinite(lb):
            ineq.append({"type": "ineq", "fun": lambda z, a=a, b=b, c=lb: a @ z + b - c,
                         "jac": lambda z, a=a: a[None]})
            where_ineq.append((k, i, -1.0))
        if np.isfinite(ub):
            ineq.append({"type": "ineq", "fun": lambda z, a=a, b=b, c=ub: c - a @ z - b,
                         "jac": lambda z, a=a: -a[None]})
            where_ineq.append((k, i, 1.0))
    res = minimize(lambda z: 0.5 * z @ H @ z + h @ z, np.zeros(H.shape[0]),
                   jac=lambda z: H @ z + h, method="SLSQP", constraints=eq + ineq,
                   options=dict(ftol=1e-15, maxiter=1000))
    assert res.success, res.message
    nu = np.zeros((N + 1, problem.ng))
    # SLSQP's multipliers: the equalities' first (the dynamics' rows, then ours), then the
    # inequalities', each >= 0 with grad f = sum mult grad c.
    multipliers = np.concatenate([np.atleast_1d(m) for m in res.multipliers])[E.shape[0]:]
    for (k, i, sign), mult in zip(where_eq + where_ineq, multipliers):
        nu[k, i] += sign * mult
    return res.x, nu


def padded(problem, multipliers):
    nu = np.zeros((problem.N + 1, problem.ng))
    for k, m in enumerate(multipliers):
        nu[k, :m.size] = m
    return nu


# -- equality-constrained LQ -----------------------------------------------------------------

@pytest.mark.parametrize("multiple_shooting", [True, False])
def test_equality_constrained_lq_matches_the_dense_kkt_solve(multiple_shooting):
    """x_N = 0 exactly, the position 0.5 at node 7: the solution, the cost and the
    multipliers of the dense KKT system [[H, E'], [E, 0]]."""
    mid = state_rows([0.5, -np.inf], [0.5, np.inf])
    running = [None if k != 7 else mid for k in range(N)]
    problem = lq_problem(running, state_rows([0.0, 0.0], [0.0, 0.0], nu=0))
    z, y, rows = dense_equality_solution(problem)
    xs_ref, us_ref = split(z)
    result = dk.AugLagDDP(problem, multiple_shooting=multiple_shooting, **TIGHT).solve()
    assert result.converged, result.status
    np.testing.assert_allclose(result.xs, xs_ref, atol=1e-7)
    np.testing.assert_allclose(result.us, us_ref, atol=1e-6)
    nu = padded(problem, result.multipliers)
    eq_rows = [(k, i) for (k, i, _, _, lb, ub) in rows if lb == ub]
    np.testing.assert_allclose([nu[k, i] for k, i in eq_rows], y, rtol=1e-5, atol=1e-6)
    assert result.violation <= 1e-10 and result.kkt <= 1e-9


def test_an_unconstrained_row_set_is_refused():
    with pytest.raises(ValueError, match="^lb, ub:.*bounds nothing"):
        state_rows(-np.inf, np.inf)


# -- inequality-constrained LQs --------------------------------------------------------------

@pytest.mark.parametrize("case", ["state", "control", "control-box", "mixed"])
@pytest.mark.parametrize("multiple_shooting", [True, False])
def test_inequality_constrained_lqs_match_an_independent_qp(case, multiple_shooting):
    """Position kept above 0.2 (the unconstrained path overshoots below it), the force
    within 2 (as a constraint or the models' box), and both with a terminal equality."""
    state = dk.StateVector(2)
    u_box = None
    if case == "state":
        sets = [state_rows([0.2, -np.inf], np.inf)] * N
        terminal = None
    elif case in ("control", "control-box"):
        cs = dk.ConstraintSet(state, 1)
        cs.add("u", dk.ResidualControl(state, 1), lb=-2.0, ub=2.0)
        sets, terminal = [cs] * N, None
        if case == "control-box":
            sets, u_box = [None] * N, 2.0
    else:
        cs = state_rows([0.2, -1.5], [np.inf, 1.5])
        cs.add("u", dk.ResidualControl(state, 1), lb=-2.0, ub=2.0)
        sets, terminal = [cs] * N, state_rows([0.3, 0.0], [0.3, 0.0], nu=0)
    problem = lq_problem(sets, terminal, u_box)
    free = lq_problem([None] * N)
    unconstrained = dk.FDDP(free).solve()
    if case in ("state", "mixed"):
        assert unconstrained.xs[:, 0].min() < 0.1  # the bound binds
    else:
        assert np.abs(unconstrained.us).max() > 3.0
    solver = dk.AugLagDDP(problem, multiple_shooting=multiple_shooting, **TIGHT)
    result = solver.solve()
    assert result.converged, result.status
    if case == "control-box":  # no constraint rows: a box QP, against the QP with rows
        reference = lq_problem([_force_set()] * N)
        z, _ = scipy_qp_solution(reference)
    else:
        z, nu_ref = scipy_qp_solution(problem)
        nu = padded(problem, result.multipliers)
        nu[0, :2 if case == "mixed" else 0] = 0.0  # rows on x_0 alone: their own business
        if case == "state":
            nu[0] = 0.0
        np.testing.assert_allclose(nu, nu_ref, atol=1e-5)
    xs_ref, us_ref = split(z)
    np.testing.assert_allclose(result.xs, xs_ref, atol=1e-6)
    np.testing.assert_allclose(result.us, us_ref, atol=1e-5)
    H, h, *_ = dense_qp(problem)
    cost_ref = 0.5 * z @ H @ z + h @ z + 0.5 * X0 @ Q @ X0
    assert result.cost == pytest.approx(cost_ref, rel=1e-9)


def _force_set():
    state = dk.StateVector(2)
    cs = dk.ConstraintSet(state, 1)
    cs.add("u", dk.ResidualControl(state, 1), lb=-2.0, ub=2.0)
    return cs


def test_multipliers_point_outwards_and_vanish_on_slack_rows():
    cs = state_rows([0.2, -np.inf], np.inf)
    problem = lq_problem([cs] * N)
    result = dk.AugLagDDP(problem, **TIGHT).solve()
    nu = padded(problem, result.multipliers)[:, 0]
    g = result.xs[:, 0]
    assert (nu <= 1e-12).all()  # a lower bound: nu <= 0
    assert np.abs(nu[g > 0.2 + 1e-6]).max() < 1e-9  # complementarity
    assert (nu < -1e-3).any()  # and some row binds


# -- the cart-pole on a rail against IPOPT ---------------------------------------------------

@pytest.fixture(scope="module")
def ipopt_rail():
    casadi = pytest.importorskip("casadi")
    from benchmarks.ipopt_cartpole import cartpole_rail_ipopt

    return cartpole_rail_ipopt(casadi)


def test_cartpole_rail_matches_ipopt(ipopt_rail):
    cost_ref, xs_ref, us_ref = ipopt_rail
    assert cost_ref == pytest.approx(41.4838275, abs=1e-7)
    for force_as in ("box", "constraint"):
        problem = dk.problems.cartpole_rail(force_as=force_as)
        result = dk.AugLagDDP(problem).solve()
        assert result.converged, result.status
        assert result.violation <= 1e-6 and result.kkt <= 1e-4
        assert result.cost == pytest.approx(cost_ref, rel=1e-5)
        assert abs(result.xs[-1, 1]) < 0.01  # the pole up
        assert np.abs(result.xs[:, 0]).max() == pytest.approx(0.8, abs=1e-6)  # binds
        np.testing.assert_allclose(result.us, us_ref, atol=0.05)


# -- honesty ---------------------------------------------------------------------------------

def test_infeasible_constraints_are_not_converged_and_stay_finite():
    """x_N = [5, 0] in 15 steps with |u| <= 0.1: out of reach."""
    problem = lq_problem([None] * N, state_rows([5.0, 0.0], [5.0, 0.0], nu=0), u_box=0.1)
    result = dk.AugLagDDP(problem, rho_max=1e8).solve(maxiter=300)
    assert not result.converged
    assert result.violation > 1.0
    assert "rho_max" in result.status or "iterations" in result.status
    for a in (result.xs, result.us, result.k, result.K, *result.multipliers):
        assert np.isfinite(a).all()
    assert np.isfinite(result.cost) and np.isfinite(result.kkt)


def test_unconstrained_solvers_warn_that_they_ignore_constraints():
    problem = lq_problem([state_rows([0.2, -np.inf], np.inf)] * N)
    with pytest.warns(UserWarning, match="constraints ignored: use ddpkit.AugLagDDP"):
        solver = dk.FDDP(problem)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        solver.solve()  # once, when made
        dk.AugLagDDP(problem)
        dk.FDDP(lq_problem([None] * N))


def test_the_kkt_residual_is_that_of_the_lagrangian():
    """At an unconstrained optimum the KKT residual with zero multipliers is the gradient
    norm FDDP converged to; a wrong multiplier shows."""
    problem = lq_problem([None] * N)
    result = dk.FDDP(problem, tol_grad=1e-10).solve()
    assert kkt_residual(problem, result.xs, result.us, [np.zeros(0)] * (N + 1)).value < 1e-9
    constrained = lq_problem([state_rows([0.2, -np.inf], np.inf)] * N)
    solution = dk.AugLagDDP(constrained, **TIGHT).solve()
    good = kkt_residual(constrained, solution.xs, solution.us, solution.multipliers)
    assert good.value < 1e-8
    wrong = [m * 1.5 for m in solution.multipliers]
    assert kkt_residual(constrained, solution.xs, solution.us, wrong).stationarity > 1e-3
    flipped = [-m for m in solution.multipliers]
    assert kkt_residual(constrained, solution.xs, solution.us, flipped).sign > 1e-3
    with pytest.raises(ValueError, match=r"^multipliers\[3\]"):
        kkt_residual(constrained, solution.xs, solution.us,
                     [np.zeros(2)] * 3 + [np.zeros(5)] + [np.zeros(2)] * (N - 3))


def test_bad_solver_input_names_the_argument():
    problem = lq_problem([state_rows([0.2, -np.inf], np.inf)] * N)
    for kwargs, name in ((dict(tol_kkt=0.0), "tol_kkt"), (dict(rho0=-1.0), "rho0"),
                         (dict(tau=1.5), "tau"), (dict(rho_max=1.0), "rho_max"),
                         (dict(tol_constraint=np.nan), "tol_constraint")):
        with pytest.raises(ValueError, match=f"^{name}:"):
            dk.AugLagDDP(problem, **kwargs)
    solver = dk.AugLagDDP(problem)
    with pytest.raises(ValueError, match="^init_multipliers:"):
        solver.solve(init_multipliers=[np.zeros(2)] * 3)
    with pytest.raises(ValueError, match=r"^init_multipliers\[0\]"):
        solver.solve(init_multipliers=[np.zeros(3)] * (N + 1))
    with pytest.raises(ValueError, match="^init_multipliers:.*NaN"):
        solver.solve(init_multipliers=np.full((N + 1, 2), np.nan))


def test_warm_start_from_the_multipliers_and_the_solution(tmp_path):
    problem = lq_problem([state_rows([0.2, -np.inf], np.inf)] * N)
    solver = dk.AugLagDDP(problem, **TIGHT)
    first = solver.solve()
    again = solver.solve(init_xs=first.xs, init_us=first.us,
                         init_multipliers=first.multipliers)
    assert again.converged and again.iterations <= 2
    path = first.save(tmp_path / "result.json")
    loaded = dk.SolverResult.load(path)
    assert loaded.kkt == first.kkt and loaded.violation == first.violation
    for a, b in zip(loaded.multipliers, first.multipliers):
        np.testing.assert_array_equal(a, b)
    assert isinstance(loaded.history, dk.solvers.ConstrainedHistory)
    assert loaded.history.violation == first.history.violation
    columns = first.history.as_arrays()
    assert {len(c) for c in columns.values()} == {len(first.history)}  # one entry a row
    assert columns["kkt"][-1] == pytest.approx(first.kkt, rel=1e-6)


# -- robots and MPC ----------------------------------------------------------------------------

def test_quadrotor_flies_through_the_window():
    """A window 0.15 m to the side at the middle node: Box-FDDP inside (thrusts in
    [0.1, 5]), an equality (the window's plane) and two-sided bounds at one node."""
    from ddpkit.problems import frame_position

    problem = dk.problems.quadrotor_window()
    free = dk.BoxFDDP(dk.problems.quadrotor(bounded=True)).solve()
    assert frame_position(problem, free.xs[16])[1] < 0.01  # the straight flight misses it
    result = dk.AugLagDDP(problem).solve()
    assert result.converged, result.status
    assert result.violation <= 1e-6 and result.kkt <= 1e-4
    p = frame_position(problem, result.xs[16])
    assert p[0] == pytest.approx(0.25, abs=1e-6)
    assert 0.05 - 1e-6 <= p[1] <= 0.25 + 1e-6 and 0.3 - 1e-6 <= p[2] <= 0.5 + 1e-6
    us = np.asarray(result.us)
    assert us.min() >= 0.1 - 1e-12 and us.max() <= 5.0 + 1e-12
    assert result.multipliers[16][0] != 0.0  # the plane's equality binds
    assert [m.size for m in result.multipliers] == [0] * 16 + [3] + [0] * 17


def test_panda_stays_above_the_table_within_its_limits():
    from ddpkit.problems import frame_position

    problem = dk.problems.panda_limits(N=30, dt=0.02)
    result = dk.AugLagDDP(problem).solve()
    assert result.converged, result.status
    assert result.violation <= 1e-6 and result.kkt <= 1e-4
    heights = np.array([frame_position(problem, x)[2] for x in result.xs])
    assert heights.min() >= 0.45 - 1e-6 and heights[-1] == pytest.approx(0.45, abs=1e-5)
    model = problem.state.pin_model
    assert (result.xs[:, :7] <= model.upperPositionLimit + 1e-6).all()
    assert (np.abs(result.xs[:, 7:]) <= model.velocityLimit + 1e-6).all()


def test_real_time_iteration_keeps_the_cart_on_its_rail():
    """AugLagDDP in MPC's real-time iteration: the multipliers shift with the horizon, the
    controls stay finite and the cart within its rail."""
    from ddpkit.control.mpc import MPC

    problem = dk.problems.cartpole_rail(N=40, cart=0.3)
    mpc = MPC(problem, dk.AugLagDDP)
    first = mpc.solver.solve()
    assert first.converged
    mpc.reset(first.xs, first.us)
    before = mpc.solver.multipliers.copy()
    mpc.prepare(problem.x0)
    mpc.feedback(problem.x0)
    mpc.prepare(problem.x0)  # a policy step, then the shift of the plan and multipliers
    assert mpc.last_stats.status == "ok"
    np.testing.assert_array_equal(mpc.solver.multipliers[:-2], before[1:-1])
    np.testing.assert_array_equal(mpc.solver.multipliers[-2:], before[-2:])
    mpc.reset(first.xs, first.us)
    x, plant = problem.x0.copy(), problem.running_models[0]
    data = plant.create_data()
    positions = []
    for _ in range(40):
        mpc.prepare(x)
        u = mpc.feedback(x)
        assert np.isfinite(u).all() and abs(u[0]) <= 20.0 + 1e-12
        plant.calc(data, x, u)
        x = data.xnext.copy()
        positions.append(x[0])
    assert np.abs(positions).max() <= 0.3 + 5e-3
