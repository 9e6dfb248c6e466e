"""The main demo: the cart-pole swing-up, solved, checked in closed loop, and plotted."""

from __future__ import annotations

import numpy as np

from ddpkit.plot import plot_convergence
from ddpkit.control.simulation import simulate_policy
from ddpkit.problems import cartpole_swingup
from ddpkit.solvers import ILQR
from ddpkit.warmup import notice, warm_up_solver

#: The horizon of the tiny swing-up solved first, so that the timed solve runs compiled code.
WARM_UP_N = 5


def cartpole_demo(plot: str | None = None, maxiter: int = 300, weights: str = "upright") -> dict:
    """Solve the swing-up with ILQR (printing one row per iteration), then run the policy
    from a start perturbed by 0.05 rad with and without feedback. Returns the outcome.

    The solve time printed is that of compiled code: a 2-iteration ILQR solve of a tiny
    swing-up (N = 5) runs first, its time (numba compiling the kernels, or loading them from
    its cache) printed apart, after a notice on stderr if the cache is cold."""
    problem = cartpole_swingup(weights=weights)
    notice(on_compile=True)
    first_call = warm_up_solver(ILQR, cartpole_swingup, N=WARM_UP_N, weights=weights)
    result = ILQR(problem).solve(maxiter=maxiter, verbose=True)
    theta, omega = result.xs[-1, 1], result.xs[-1, 3]
    print(f"\ncart-pole swing-up ({weights} weights, N = {problem.N}): {result.status}")
    print(f"  final angle {theta:+.5f} rad, angular velocity {omega:+.5f} rad/s")
    print(f"  cost {result.cost:.10g} after {result.iterations} iterations, "
          f"solve in {1e3 * result.solve_time:.1f} ms")
    print(f"  first call in this process: {1e3 * first_call:.1f} ms, a 2-iteration ILQR "
          f"solve with N = {WARM_UP_N} before it (compiling or loading the kernels), "
          "not counted")
    x0 = problem.x0 + np.array([0.0, 0.05, 0.0, 0.0])
    closed, _ = simulate_policy(problem, result, x0, feedback=True)
    opened, _ = simulate_policy(problem, result, x0, feedback=False)
    print("  from theta_0 = pi + 0.05: final angle "
          f"{closed[-1, 1]:+.4f} rad with feedback K, {opened[-1, 1]:+.4f} rad open loop")
    if plot:
        plot_convergence(result, plot, title="cart-pole swing-up, ILQR")
        print(f"  convergence plot written to {plot}")
    return {"result": result, "closed_loop": closed, "open_loop": opened,
            "first_call": first_call}
