"""The DDP family on the multibody reference problems of docs/problems.md (Panda,
quadrotor): every solver reaches the same optimum, and the box solvers keep their bounds
and beat Crocoddyl's box solvers where those are weak."""

import numpy as np
import pytest

import ddpkit as dk
from ddpkit.problems import distance_to_target

PANDA_OPTIMUM = 0.9863604749
QUADROTOR_OPTIMUM = 0.00520864133
QUADROTOR_BOX_CROCODDYL = 0.006482  # Crocoddyl's BoxFDDP after 229 iterations (th_stop 1e-9)


def benchmark_guess(problem, us=None):
    """the reference initial guess: xs = [x0] * (N + 1) and the problem's default controls."""
    return (np.tile(problem.x0, (problem.N + 1, 1)),
            problem.initial_us() if us is None else us)


@pytest.mark.parametrize("solver", [dk.ILQR, dk.DDP, dk.FDDP, dk.BoxDDP, dk.BoxFDDP])
def test_panda_every_solver_reaches_the_optimum(solver):
    """No effort limit is active at the optimum: the box solvers agree with the free ones,
    and (unlike Crocoddyl's BoxFDDP, 19 iterations against FDDP's 14) take no more
    iterations than FDDP."""
    problem = dk.problems.panda_reaching(bounded=solver.box)
    result = solver(problem).solve(*benchmark_guess(problem), maxiter=100)
    assert result.converged, result.status
    assert result.cost == pytest.approx(PANDA_OPTIMUM, rel=1e-6)
    assert distance_to_target(problem, result.xs[-1]) < 1e-3
    if solver.box:
        fddp = dk.FDDP(dk.problems.panda_reaching()).solve(*benchmark_guess(problem))
        assert result.iterations <= fddp.iterations
        assert (np.abs(result.us) <= problem.u_ub).all()


@pytest.mark.parametrize("solver", [dk.ILQR, dk.DDP, dk.FDDP])
def test_quadrotor_every_unconstrained_solver_reaches_the_optimum(solver):
    """From zero thrust and the state guess x0 at every node, single shooting too: without
    the state guess the rollout of zero thrust falls 5 m and ILQR settles in another local
    minimum (cost 0.00725, the quadrotor tutorial)."""
    problem = dk.problems.quadrotor()
    zero_thrust = np.zeros((problem.N, problem.nu))
    result = solver(problem).solve(*benchmark_guess(problem, zero_thrust), maxiter=200)
    assert result.converged, result.status
    assert result.cost == pytest.approx(QUADROTOR_OPTIMUM, rel=1e-6)
    assert distance_to_target(problem, result.xs[-1]) < 1e-3


@pytest.mark.parametrize("solver", [dk.BoxFDDP, dk.BoxDDP])
def test_quadrotor_box_solvers(solver):
    """0.1 <= u <= 5: Crocoddyl's BoxFDDP needs 229 iterations to th_stop 1e-9 and its
    BoxDDP ends 68 mm from the target. Ours converge to the same tolerance (stop <= 1e-9),
    at a cost no higher, within 1 mm, and never leave the box."""
    problem = dk.problems.quadrotor(bounded=True)
    iterates = []
    xs, _ = benchmark_guess(problem)
    zero_thrust = np.zeros((problem.N, problem.nu))  # Crocoddyl's figures: clipped to 0.1
    result = solver(problem).solve(xs, zero_thrust, maxiter=200,
                                   callback=lambda i, xs, us: iterates.append(us.copy()))
    assert result.converged, result.status
    assert result.history.stop[-1] <= 1e-9
    assert result.cost <= QUADROTOR_BOX_CROCODDYL
    assert distance_to_target(problem, result.xs[-1]) < 1e-3
    assert result.history.active[-1] > 0  # the bounds are active at the optimum
    for us in iterates:
        assert (us >= 0.1).all() and (us <= 5.0).all()
    if solver is dk.BoxFDDP:
        assert result.iterations < 50
