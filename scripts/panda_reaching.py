"""Panda reaching (BENCHMARKS.md §1): solve, print the iterations and the outcome.

    python scripts/panda_reaching.py [--solver {boxddp,boxfddp,ddp,fddp,ilqr}]
                                     [--maxiter 500] [--tol-grad 1e-8] [--viz] [--html FILE]

The box solvers get the bounds |u| <= effortLimit.
"""

from _solve_demo import main

from ddpkit.problems import panda_reaching

if __name__ == "__main__":
    main(panda_reaching, "Panda reaching")
