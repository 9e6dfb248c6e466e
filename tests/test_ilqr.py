"""ILQR: exact on LQ problems, the seed cart-pole optimum, the swing-up acceptance of
the seed (§3.9.16), and robustness to bad input."""

import numpy as np
import pytest
import scipy.linalg

import ddpkit as dk
from ddpkit.control.simulation import simulate_policy

SEED_OPTIMUM = 25.65760487  # Crocoddyl and trajax agree (docs/problems.md, cart-pole swing-up)


def lq_problem(rng, N=20, n=4, m=2):
    A = np.eye(n) + 0.2 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    W = rng.standard_normal((n, n))
    Q = W @ W.T + 0.1 * np.eye(n)
    R = np.eye(m) * 0.5
    S = 0.05 * rng.standard_normal((n, m))
    c, q, r = rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(m)
    running = dk.LQModel(A, B, Q=Q, R=R, c=c, S=S, q=q, r=r)
    terminal = dk.LQModel.terminal(10 * np.eye(n), q=rng.standard_normal(n))
    return dk.ShootingProblem(rng.standard_normal(n), [running] * N, terminal)


def dense_lq_solution(problem):
    """Condense x = Sx x0 + Su U + sc and solve the quadratic program in U directly."""
    run, term = problem.running_models[0], problem.terminal_model
    N, n, m = problem.N, problem.nx, problem.nu
    Sx = np.zeros(((N + 1) * n, n))
    Su = np.zeros(((N + 1) * n, N * m))
    sc = np.zeros((N + 1) * n)
    Sx[:n] = np.eye(n)
    for k in range(N):
        rows, nxt = slice(k * n, (k + 1) * n), slice((k + 1) * n, (k + 2) * n)
        Sx[nxt] = run.A @ Sx[rows]
        Su[nxt] = run.A @ Su[rows]
        Su[nxt, k * m:(k + 1) * m] = run.B
        sc[nxt] = run.A @ sc[rows] + run.c
    Qbig = scipy.linalg.block_diag(*([run.Q] * N + [term.Q]))
    Sbig = np.zeros(((N + 1) * n, N * m))
    Sbig[:N * n] = scipy.linalg.block_diag(*([run.S] * N))
    Rbig = scipy.linalg.block_diag(*([run.R] * N))
    qbig = np.concatenate([run.q] * N + [term.q])
    rbig = np.concatenate([run.r] * N)
    xa = Sx @ problem.x0 + sc  # the affine part of X
    H = Su.T @ Qbig @ Su + Su.T @ Sbig + Sbig.T @ Su + Rbig
    g = Su.T @ (Qbig @ xa + qbig) + Sbig.T @ xa + rbig
    U = scipy.linalg.solve(H, -g, assume_a="sym")
    return (Sx @ problem.x0 + Su @ U + sc).reshape(N + 1, n), U.reshape(N, m)


def test_lq_converges_in_one_iteration_to_the_dense_solution(rng):
    problem = lq_problem(rng)
    xs_ref, us_ref = dense_lq_solution(problem)
    result = dk.ILQR(problem, mu0=0.0).solve(maxiter=10)  # no regularisation: one Newton step
    assert result.converged
    assert result.iterations == 1
    assert result.history.alpha[0] == 1.0
    assert np.allclose(result.us, us_ref, atol=1e-9)
    assert np.allclose(result.xs, xs_ref, atol=1e-9)


def test_lq_with_control_regularisation(rng):
    problem = lq_problem(rng)
    xs_ref, us_ref = dense_lq_solution(problem)
    result = dk.ILQR(problem, regularisation="control").solve()
    assert result.converged and result.iterations == 1
    assert np.allclose(result.us, us_ref, atol=1e-9)


def test_seed_cartpole_reaches_the_reference_optimum():
    problem = dk.problems.cartpole_swingup(weights="seed")
    result = dk.ILQR(problem).solve(maxiter=200)
    assert result.converged, result.status
    assert result.cost == pytest.approx(SEED_OPTIMUM, rel=1e-6)
    assert result.xs[-1, 1] == pytest.approx(0.199, abs=1e-3)  # the seed weights stop short


@pytest.fixture(scope="module")
def swingup():
    problem = dk.problems.cartpole_swingup()
    return problem, dk.ILQR(problem).solve(maxiter=300)


def test_swingup_ends_upright(swingup):
    problem, result = swingup
    assert result.converged, result.status
    theta_N, omega_N = result.xs[-1, 1], result.xs[-1, 3]
    assert abs(theta_N) < 0.01 and abs(omega_N) < 0.05
    assert result.history.qu_inf[-1] < 1e-6  # first-order optimality at convergence
    assert np.isfinite(result.xs).all() and np.isfinite(result.us).all()
    costs = np.array(result.history.cost)
    assert (np.diff(costs) <= 1e-12 * costs[0]).all()  # single shooting never raises it


def test_closed_loop_recovers_a_perturbed_start_where_open_loop_fails(swingup):
    problem, result = swingup
    x0 = problem.x0 + np.array([0.0, 0.05, 0.0, 0.0])
    closed, _ = simulate_policy(problem, result, x0, feedback=True)
    opened, _ = simulate_policy(problem, result, x0, feedback=False)
    assert abs(closed[-1, 1]) < 0.01 and abs(closed[-1, 3]) < 0.05
    assert abs(opened[-1, 1]) > 0.1


def test_convergence_plot(swingup, tmp_path):
    from ddpkit.plot import plot_convergence

    path = tmp_path / "convergence.png"
    plot_convergence(swingup[1], path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_history_and_verbose_output(capsys):
    problem = dk.problems.cartpole_swingup(weights="seed")
    result = dk.ILQR(problem, verbose=True).solve(maxiter=3)
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:3] == ["iter", "cost", "stop"]
    assert len(out) == 1 + 4 + 1  # header, 3 iterations and the final iterate, status
    assert not result.converged and "maximum" in result.status
    assert result.iterations == 3 and len(result.history) == 4
    h = result.history.as_arrays()
    assert set(h) >= {"cost", "stop", "qu_inf", "alpha", "mu"}
    assert h["cost"][0] == pytest.approx(problem.calc(np.tile(problem.x0, (101, 1)),
                                                      np.zeros((100, 1))))


def test_cost_change_stop_is_configurable():
    # tol_grad = 0 cannot be met: the run ends as a stall once neither the cost nor the
    # KKT residual moves (at rounding level), not at maxiter; tol_cost = 0 disables that.
    problem = dk.problems.cartpole_swingup(weights="seed")
    stall = dk.ILQR(problem, tol_grad=0.0, tol_cost=1e-4).solve(maxiter=200)
    assert not stall.converged and "stalled" in stall.status and "tol_cost" in stall.status
    assert stall.iterations < 100 and stall.history.kkt[-1] < 1e-12
    never = dk.ILQR(problem, tol_grad=0.0, tol_cost=0.0).solve(maxiter=100)
    assert never.status == "maximum number of iterations reached"


def test_small_qu_is_not_convergence_while_the_kkt_residual_is_large():
    # Panda: at Crocoddyl's stop (|d1 + d2/2| < 1e-9, after 13 iterations) ||Qu|| is 3e-7
    # but the Lagrangian's gradient 3.6e-4, above tol_kkt s = 1e-4 * 2.2: one more step.
    problem = dk.problems.panda_reaching()
    solver = dk.FDDP(problem)
    result = solver.solve(maxiter=100)
    h, s = result.history, solver.multiplier_scale
    assert result.converged and h.qu_inf[-1] <= 1e-6 and h.kkt[-1] <= 1e-4 * s
    early = next(i for i, q in enumerate(h.qu_inf) if q <= 1e-6 and h.stop[i] <= 1e-9)
    assert h.kkt[early] > 1e-4 * s and early < len(h) - 1


class DoubleWell(dk.ActionModel):
    """x+ = x + u with l = u^4/4 - u^2/2 + x^2/2: Luu = 3u^2 - 1 is negative near u = 0."""

    def __init__(self):
        super().__init__(dk.StateVector(1), 1)

    def calc(self, data, x, u=None):
        data.cost = 0.5 * x[0] ** 2
        if u is not None:
            data.xnext[:] = x + u
            data.cost += 0.25 * u[0] ** 4 - 0.5 * u[0] ** 2

    def calc_diff(self, data, x, u=None):
        data.Lx[:] = x
        data.Lxx[:] = 1.0
        if u is not None:
            data.Fx[:] = 1.0
            data.Fu[:] = 1.0
            data.Lu[:] = u ** 3 - u
            data.Luu[:] = 3 * u ** 2 - 1
            data.Lxu[:] = 0.0


def test_cholesky_failure_is_retried_with_larger_mu():
    """At u = 0 every Quu = Luu + Fu' Vxx' Fu may be indefinite: the sweep must retry."""
    model = DoubleWell()
    dk.check_derivatives(model, u=np.array([0.3]))
    problem = dk.ShootingProblem([0.0], [model] * 5, model)
    result = dk.ILQR(problem).solve(init_us=np.full((5, 1), 0.1), maxiter=100)
    assert result.history.mu[0] > 0  # the first sweep needed regularisation
    assert result.converged, result.status
    assert np.isfinite(result.us).all() and result.cost < 0


class Exploding(dk.CartPoleModel):
    """Dynamics that overflow for large controls: a trial step must be rejected, not kept."""

    def calc(self, data, x, u=None):
        super().calc(data, x, u)
        if u is not None and abs(u[0]) > 5:
            data.xnext[:] = np.nan


def test_solver_never_returns_nan():
    running = Exploding(R=0.01)
    problem = dk.ShootingProblem([0.0, np.pi, 0.0, 0.0], [running] * 50,
                                 dk.CartPoleModel(Q=[10, 100, 1, 1]))
    result = dk.ILQR(problem).solve(maxiter=30)
    assert np.isfinite(result.xs).all() and np.isfinite(result.us).all()
    assert np.isfinite(result.cost) and (np.abs(result.us) <= 5).all()


def test_bad_solver_input():
    problem = dk.problems.cartpole_swingup(N=10)
    solver = dk.ILQR(problem)
    with pytest.raises(ValueError, match="init_us"):
        solver.solve(init_us=np.zeros((9, 1)))
    with pytest.raises(ValueError, match="init_us"):
        solver.solve(init_us=np.full((10, 1), np.nan))
    with pytest.raises(ValueError, match="init_xs"):
        solver.solve(init_xs=np.zeros((10, 4)))
    with pytest.raises(ValueError, match="maxiter"):
        solver.solve(maxiter=-1)
    with pytest.raises(ValueError, match="problem"):
        dk.ILQR("cartpole")
    with pytest.raises(ValueError, match="regularisation"):
        dk.ILQR(problem, regularisation="both")
    with pytest.raises(ValueError, match="mu_min"):
        dk.ILQR(problem, mu_min=-1.0)
    with pytest.raises(ValueError, match="Delta0"):
        dk.ILQR(problem, Delta0=1.0)


def test_solve_does_not_modify_the_users_arrays():
    problem = dk.problems.cartpole_swingup(N=20)
    init_us = np.ones((20, 1))
    init_xs = np.tile(problem.x0, (21, 1))
    keep_us, keep_xs, keep_x0 = init_us.copy(), init_xs.copy(), problem.x0.copy()
    dk.ILQR(problem).solve(init_xs=init_xs, init_us=init_us, maxiter=5)
    assert (init_us == keep_us).all() and (init_xs == keep_xs).all()
    assert (problem.x0 == keep_x0).all()
