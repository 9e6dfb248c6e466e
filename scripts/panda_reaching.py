"""Panda reaching (docs/problems.md, Panda reaching): solve, print the iterations and the outcome.

    python scripts/panda_reaching.py [--solver {boxddp,boxfddp,ddp,fddp,ilqr}]
                                     [--maxiter 500] [--tol-grad 1e-8] [--viz] [--html FILE]

The same as ``ddpkit solve panda`` with a tighter default tolerance (1e-8) and 500
iterations; the box solvers get the bounds |u| <= effortLimit.
"""

import sys

from _solve_demo import main

if __name__ == "__main__":
    sys.exit(main("panda", sys.argv[1:]))
