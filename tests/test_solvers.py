"""The DDP family on the analytic models: exact second-order terms, convergence rates,
FDDP from an infeasible guess, box constraints (docs/problems.md, cart-pole swing-up)."""

import numpy as np
import pytest

import ddpkit as dk
from ddpkit.solvers import kernels

SEED_OPTIMUM = 25.65760487
BOX10_OPTIMUM = 26.47506618  # Crocoddyl's BoxFDDP with |u| <= 10


def hessian_by_values(model, x, u, lam, h=1e-4):
    """Second differences of phi(dx, du) = lam' (f(x ⊕ dx, u + du) ⊖ f(x, u)), from values
    of f only (independent of the analytic Jacobians)."""
    state, data = model.state, model.create_data()
    model.calc(data, x, u)
    f0 = data.xnext.copy()
    ndx, nz = state.ndx, state.ndx + model.nu

    def phi(dz):
        model.calc(data, state.integrate(x, dz[:ndx]), u + dz[ndx:])
        return lam @ state.diff(f0, data.xnext)

    H = np.zeros((nz, nz))
    for i in range(nz):
        for j in range(i, nz):
            total = 0.0
            for si, sj, sign in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
                dz = np.zeros(nz)
                dz[i] += si * h
                dz[j] += sj * h
                total += sign * phi(dz)
            H[i, j] = H[j, i] = total / (4 * h * h)
    return H[:ndx, :ndx], H[ndx:, :ndx], H[ndx:, ndx:]


def assert_contraction(model, x, u, lam, rtol=1e-6, default=False):
    data = model.create_data()
    method = dk.ActionModel.dynamics_hessian if default else type(model).dynamics_hessian
    exact = method(model, data, x, u, lam)
    reference = hessian_by_values(model, x, u, lam)
    for name, a, b in zip(("lam.fxx", "lam.fux", "lam.fuu"), exact, reference):
        scale = max(1.0, np.abs(b).max())
        assert np.abs(a - b).max() <= rtol * scale + 1e-7, name


@pytest.mark.parametrize("integrator", ["semi-implicit", "euler"])
def test_cartpole_dynamics_hessian_is_exact(integrator, rng):
    model = dk.CartPoleModel(dt=0.1, integrator=integrator)
    for _ in range(4):
        x, u, lam = rng.uniform(-3, 3, 4), rng.uniform(-10, 10, 1), rng.standard_normal(4)
        assert_contraction(model, x, u, lam)
        assert_contraction(model, x, u, lam, default=True)  # the generic central differences


def test_lq_dynamics_hessian_is_zero(rng):
    model = dk.LQModel(np.eye(3) + 0.1, rng.standard_normal((3, 2)), Q=np.eye(3), R=np.eye(2))
    terms = model.dynamics_hessian(model.create_data(), np.ones(3), np.ones(2), np.ones(3))
    assert all(np.all(t == 0) for t in terms)
    assert [t.shape for t in terms] == [(3, 3), (2, 3), (2, 2)]


def seed_guess(problem):
    return np.tile(problem.x0, (problem.N + 1, 1)), np.zeros((problem.N, problem.nu))


@pytest.mark.parametrize("solver", [dk.ILQR, dk.DDP, dk.FDDP, dk.BoxDDP, dk.BoxFDDP])
def test_every_solver_reaches_the_seed_optimum(solver):
    """|u| <= 30 is inactive at the optimum: the box solvers agree with the free ones."""
    problem = dk.problems.cartpole_swingup(weights="seed", u_bound=30.0)
    result = solver(problem).solve(*seed_guess(problem), maxiter=200)
    assert result.converged, result.status
    assert result.cost == pytest.approx(SEED_OPTIMUM, rel=1e-6)


def test_ddp_converges_quadratically_where_ilqr_is_linear():
    """Seed §3.9.14: with a residual left at the optimum, ILQR's error ratio tends to a
    constant while DDP's e_{k+1} / e_k^2 stays bounded."""
    problem = dk.problems.cartpole_swingup(weights="seed")
    runs = {}
    for solver in (dk.ILQR, dk.DDP):
        result = solver(problem, tol_grad=1e-10, tol_cost=0.0).solve(maxiter=200)
        assert result.converged and result.history.qu_inf[-1] < 1e-10
        runs[solver.__name__] = np.array(result.history.qu_inf)
    assert len(runs["DDP"]) < len(runs["ILQR"])
    e = runs["DDP"]
    tail = e[(e < 1e-2) & (e > 1e-13)]  # the asymptotic regime, above the rounding floor
    assert len(tail) >= 3
    assert (tail[1:] / tail[:-1] ** 2 < 1e3).all()       # quadratic: bounded ratio
    linear = tail[1:] / tail[:-1]
    assert (np.diff(linear) < 0).all() and linear[-1] < 1e-3  # the linear rate goes to 0
    ratios = runs["ILQR"][-10:][1:] / runs["ILQR"][-10:][:-1]
    assert np.ptp(ratios) < 0.05 and 0.5 < ratios.mean() < 0.8  # linear, constant rate


@pytest.mark.parametrize("weights", ["seed", "upright"])
def test_fddp_solves_from_an_infeasible_guess(weights):
    """States interpolated from hanging to upright, zero controls: gaps everywhere."""
    problem = dk.problems.cartpole_swingup(weights=weights)
    xs0 = np.linspace(problem.x0, np.zeros(4), problem.N + 1)
    result = dk.FDDP(problem).solve(init_xs=xs0, init_us=np.zeros((problem.N, 1)), maxiter=300)
    reference = dk.ILQR(problem).solve(maxiter=300)
    assert result.converged, result.status
    assert result.history.gaps[0] > 0.1 and result.gaps < 1e-12
    assert result.cost == pytest.approx(reference.cost, rel=1e-8)


@pytest.mark.parametrize("solver", [dk.BoxFDDP, dk.BoxDDP])
def test_box_solvers_reach_crocoddyls_optimum_within_bounds(solver):
    problem = dk.problems.cartpole_swingup(weights="seed", u_bound=10.0)
    iterates = []
    result = solver(problem).solve(*seed_guess(problem), maxiter=200,
                                   callback=lambda i, xs, us: iterates.append(us.copy()))
    assert result.converged, result.status
    assert result.cost == pytest.approx(BOX10_OPTIMUM, rel=1e-6)
    assert len(iterates) == result.iterations + 1 - result.history.alpha.count(0.0) + 1
    for us in iterates:
        assert (np.abs(us) <= 10.0).all()
    assert 15 <= result.history.active[-1] <= 30  # about 22 nodes at the bound
    saturated = np.isclose(np.abs(result.us[:, 0]), 10.0)
    assert (result.K[saturated] == 0).all()  # no feedback on a clamped control


def test_box_solver_clips_an_initial_guess_outside_the_box():
    problem = dk.problems.cartpole_swingup(weights="seed", u_bound=10.0, N=20)
    init_us = np.full((20, 1), 50.0)
    result = dk.BoxDDP(problem).solve(init_us=init_us, maxiter=3)
    assert (np.abs(result.us) <= 10).all() and (init_us == 50.0).all()


def test_box_qp_matches_a_general_solver(rng):
    from scipy.optimize import Bounds, minimize

    for _ in range(50):
        n = int(rng.integers(1, 6))
        A = rng.standard_normal((n, n))
        H, g = A @ A.T + 0.1 * np.eye(n), 3 * rng.standard_normal(n)
        lb, ub = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        x, free = np.zeros(n), np.zeros(n, dtype=bool)
        ok, _ = kernels.box_qp(H, g, lb, ub, x, free, np.zeros(n, dtype=np.int64),
                               np.zeros((n, n)), np.zeros((n, n)), np.zeros((4, n)))
        assert ok
        ref = minimize(lambda x: 0.5 * x @ H @ x + g @ x, np.zeros(n), jac=lambda x: H @ x + g,
                       bounds=Bounds(lb, ub), method="L-BFGS-B",
                       options={"ftol": 1e-15, "gtol": 1e-12})
        value = 0.5 * x @ H @ x + g @ x
        assert value <= ref.fun + 1e-9
        assert (x >= lb).all() and (x <= ub).all()
        grad = H @ x + g
        assert np.abs(grad[free]).max(initial=0.0) < 1e-8


def hand_written_loop(solver, iterations, init_xs=None):
    """solve()'s iteration from the public steps alone: linearize, compute_direction,
    line_search and the mu schedule. Returns the accepted iterates, the costs and the mu
    of each iteration."""
    problem = solver.problem
    xs, us = solver.initial_guess(init_xs, None)
    cost = problem.calc(xs, us)
    solver.reset_mu()
    iterates, costs, mus, fresh = [(xs.copy(), us.copy())], [], [], True
    for _ in range(iterations):
        solver.linearize(xs, us, recalc=not fresh)
        assert solver.compute_direction()
        costs.append(cost)
        mus.append(solver.mu)
        alpha, new_cost = solver.line_search(cost)
        fresh = alpha > 0
        if fresh:
            xs, us, cost = solver.xs_try.copy(), solver.us_try.copy(), new_cost
            iterates.append((xs.copy(), us.copy()))
            solver.decrease_mu()
        else:
            assert solver.increase_mu() <= solver.mu_max
    solver.linearize(xs, us, recalc=not fresh)  # where solve() stopped: its last policy
    assert solver.compute_direction()
    return iterates, costs, mus


@pytest.mark.parametrize("solver", [dk.ILQR, dk.DDP, dk.FDDP, dk.BoxDDP, dk.BoxFDDP])
def test_the_public_steps_reproduce_solve_exactly(solver):
    problem = dk.problems.cartpole_swingup(weights="seed", u_bound=10.0)
    init_xs = None
    if solver.multiple_shooting:  # an infeasible guess: the gaps are in play
        init_xs = np.linspace(problem.x0, np.zeros(4), problem.N + 1)
    seen = []
    result = solver(problem).solve(init_xs=init_xs, maxiter=300,
                                   callback=lambda i, xs, us: seen.append((xs.copy(), us.copy())))
    assert result.converged and result.iterations > 5
    stepper = solver(problem)
    iterates, costs, mus = hand_written_loop(stepper, result.iterations, init_xs)
    assert len(iterates) == len(seen)
    for (xs, us), (xs_ref, us_ref) in zip(iterates, seen):
        assert np.array_equal(xs, xs_ref) and np.array_equal(us, us_ref)
    n = result.iterations
    assert np.array_equal(costs, np.array(result.history.cost)[:n])
    assert np.array_equal(mus, np.array(result.history.mu)[:n])
    assert np.array_equal(stepper.k, result.k) and np.array_equal(stepper.K, result.K)


@pytest.mark.parametrize("solver", [dk.ILQR, dk.FDDP, dk.BoxFDDP])
def test_check_last_false_spares_only_the_last_linearisation(solver, monkeypatch):
    problem = dk.problems.cartpole_swingup(weights="seed", u_bound=10.0)
    calls = []
    calc_diff = problem.calc_diff
    monkeypatch.setattr(problem, "calc_diff", lambda *a, **kw: calls.append(1) or
                        calc_diff(*a, **kw))
    full, calls_full = solver(problem).solve(maxiter=3), len(calls)
    calls.clear()
    budget = solver(problem).solve(maxiter=3, check_last=False)
    assert (calls_full, len(calls)) == (4, 3)  # maxiter linearisations, as Crocoddyl
    assert np.array_equal(budget.xs, full.xs) and np.array_equal(budget.us, full.us)
    assert budget.cost == full.cost and budget.iterations == full.iterations == 3
    assert not budget.converged and budget.status == full.status
    assert budget.history.cost == full.history.cost[:3] and len(budget.history) == 3
    before = solver(problem).solve(maxiter=2)  # the policy at the iterate before the last
    assert np.array_equal(budget.k, before.k) and np.array_equal(budget.K, before.K)
    # A solve that converges within the budget is the same either way.
    converged = solver(problem).solve(maxiter=300, check_last=False)
    reference = solver(problem).solve(maxiter=300)
    assert converged.converged and converged.iterations == reference.iterations
    assert np.array_equal(converged.K, reference.K) and converged.cost == reference.cost


def test_the_steps_check_their_order_and_guard_their_results():
    problem = dk.problems.cartpole_swingup(N=20)
    solver = dk.FDDP(problem)
    with pytest.raises(RuntimeError, match="linearize"):
        solver.compute_direction()
    xs, us = solver.initial_guess(None, None)
    solver.linearize(xs, us)
    with pytest.raises(RuntimeError, match="compute_direction"):
        solver.try_step(1.0)
    assert solver.compute_direction(0.0)
    for view in (solver.k, solver.K, solver.xs_try, solver.us_try):
        with pytest.raises(ValueError):
            view[...] = 1.0
    cost = solver.try_step(1.0)
    d1, d2 = solver.expected_terms
    assert d1 < 0 and np.isfinite(cost)
    assert np.array_equal(solver.xs_try[0], problem.x0)
    solver.linearize(xs, us)  # a new point: the old direction no longer applies
    with pytest.raises(RuntimeError, match="compute_direction"):
        solver.line_search(cost)


def test_the_mu_schedule_is_tassas_with_a_floor():
    solver = dk.ILQR(dk.problems.cartpole_swingup(N=10), mu_min=1e-6, Delta0=2.0)
    assert solver.mu0 == 1e-6 and dk.ILQR(dk.problems.cartpole_swingup(N=10)).mu0 == 1e-9
    solver.reset_mu(0.0)
    assert solver.increase_mu() == 1e-6 and solver.Delta == 2.0  # from 0: mu_min
    assert solver.increase_mu() == 4e-6 and solver.Delta == 4.0  # Delta grows too
    assert solver.decrease_mu() == 2e-6 and solver.Delta == 0.5  # Delta restarts below 1
    assert solver.decrease_mu() == 1e-6 and solver.Delta == 0.25  # never below the floor
    solver.reset_mu(1.0)
    assert (solver.mu, solver.Delta) == (1.0, 1.0)
    with pytest.raises(ValueError, match="mu"):
        solver.reset_mu(-1.0)


def test_small_accepted_steps_raise_mu():
    """An accepted step of alpha <= alpha_small raises mu (Crocoddyl's th_stepinc): with
    every alpha tiny, mu grows at each iteration instead of staying at its floor."""
    problem = dk.problems.cartpole_swingup()
    result = dk.FDDP(problem, alphas=[0.005], z_min=0.0).solve(maxiter=5)
    mu = result.history.mu
    assert all(a == 0.005 for a in result.history.alpha[:-1])
    assert all(later > earlier for earlier, later in zip(mu[:-1], mu[1:]))
    baseline = dk.FDDP(problem, alphas=[0.005], z_min=0.0, alpha_small=0.0).solve(maxiter=5)
    assert set(baseline.history.mu) == {1e-9}


def test_bad_regularisation_options():
    problem = dk.problems.cartpole_swingup(N=10)
    with pytest.raises(ValueError, match="mu_max: expected at least mu_min"):
        dk.FDDP(problem, mu_min=1e-3, mu_max=1e-4)
    with pytest.raises(ValueError, match="alpha_small"):
        dk.FDDP(problem, alpha_small=-1.0)
