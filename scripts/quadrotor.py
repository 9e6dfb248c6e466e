"""Quadrotor to a hover pose (BENCHMARKS.md §2): solve, print the iterations and the outcome.

    python scripts/quadrotor.py [--solver {boxddp,boxfddp,ddp,fddp,ilqr}] [--maxiter 500]
                                [--tol-grad 1e-8] [--init-us {default,quasi-static}] [--viz]
                                [--html FILE]

The box solvers get the bounds 0.1 <= u <= 5. From BENCHMARKS.md's zero thrust, single
shooting (ilqr) starts from a free fall and ends in another local minimum; give it
``--init-us quasi-static`` (hover thrust) to reach the benchmark's optimum.
"""

from _solve_demo import main

from ddpkit.problems import quadrotor

if __name__ == "__main__":
    main(quadrotor, "Quadrotor")
