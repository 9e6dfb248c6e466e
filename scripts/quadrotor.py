"""Quadrotor flight (docs/problems.md, quadrotor): solve, print the iterations and the outcome.

    python scripts/quadrotor.py [--solver {boxddp,boxfddp,ddp,fddp,ilqr}] [--maxiter 500]
                                [--tol-grad 1e-8] [--init-us {default,quasi-static}] [--viz]
                                [--html FILE]

The same as ``ddpkit solve quadrotor`` with a tighter default tolerance (1e-8) and 500
iterations; the box solvers get the bounds 0.1 <= u <= 5. The default guess is hover
thrust, from which every solver reaches the benchmark's optimum.
"""

import sys

from _solve_demo import main

if __name__ == "__main__":
    sys.exit(main("quadrotor", sys.argv[1:]))
