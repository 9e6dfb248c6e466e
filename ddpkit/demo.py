"""The main demo: the cart-pole swing-up, solved, checked in closed loop, and plotted."""

from __future__ import annotations

import numpy as np

from ddpkit.plot import plot_convergence
from ddpkit.control.simulation import simulate_policy
from ddpkit.problems import cartpole_swingup
from ddpkit.solvers import ILQR


def cartpole_demo(plot: str | None = None, maxiter: int = 300, weights: str = "upright") -> dict:
    """Solve the swing-up with ILQR (printing one row per iteration), then run the policy
    from a start perturbed by 0.05 rad with and without feedback. Returns the outcome."""
    problem = cartpole_swingup(weights=weights)
    result = ILQR(problem).solve(maxiter=maxiter, verbose=True)
    theta, omega = result.xs[-1, 1], result.xs[-1, 3]
    print(f"\ncart-pole swing-up ({weights} weights, N = {problem.N}): {result.status}")
    print(f"  final angle {theta:+.5f} rad, angular velocity {omega:+.5f} rad/s")
    print(f"  cost {result.cost:.10g} after {result.iterations} iterations "
          f"in {1e3 * result.solve_time:.1f} ms")
    x0 = problem.x0 + np.array([0.0, 0.05, 0.0, 0.0])
    closed, _ = simulate_policy(problem, result, x0, feedback=True)
    opened, _ = simulate_policy(problem, result, x0, feedback=False)
    print("  from theta_0 = pi + 0.05: final angle "
          f"{closed[-1, 1]:+.4f} rad with feedback K, {opened[-1, 1]:+.4f} rad open loop")
    if plot:
        plot_convergence(result, plot, title="cart-pole swing-up, ILQR")
        print(f"  convergence plot written to {plot}")
    return {"result": result, "closed_loop": closed, "open_loop": opened}
