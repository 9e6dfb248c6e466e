"""What scripts/panda_reaching.py and scripts/quadrotor.py share: the command line, the
solve from BENCHMARKS.md's initial guess, the report, and the meshcat display."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Callable

# The solvers make many products of small matrices: a multithreaded BLAS only adds
# overhead, and on a busy machine it can slow a solve down tenfold.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ddpkit as dk  # noqa: E402
from ddpkit.problems import distance_to_target  # noqa: E402

SOLVERS = {"ilqr": dk.ILQR, "ddp": dk.DDP, "fddp": dk.FDDP, "boxddp": dk.BoxDDP,
           "boxfddp": dk.BoxFDDP}


def main(build: Callable[..., dk.ShootingProblem], description: str,
         argv: list[str] | None = None) -> dk.SolverResult:
    """Parse the command line, build the problem with ``build(bounded=...)`` (bounded for
    the box solvers), solve it, print the iteration table and the outcome, with ``--viz``
    animate the solution in meshcat, and with ``--html FILE`` write that animation to a
    standalone HTML file."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--solver", choices=sorted(SOLVERS), default="fddp")
    parser.add_argument("--maxiter", type=int, default=500)
    parser.add_argument("--tol-grad", type=float, default=1e-8,
                        help="stop when ||Qu||_inf falls below it (default 1e-8: the "
                             "solver's 1e-6 stops the quadrotor 1e-4 above its optimum)")
    parser.add_argument("--init-us", choices=["default", "quasi-static"], default="default",
                        help="initial controls: BENCHMARKS.md's (default) or the "
                             "quasi-static ones at every node (better for single shooting "
                             "on the quadrotor)")
    parser.add_argument("--viz", action="store_true", help="animate the solution in meshcat")
    parser.add_argument("--html", metavar="FILE", type=Path,
                        help="write the animation to FILE, a standalone HTML page")
    args = parser.parse_args(argv)

    problem = build(bounded=args.solver.startswith("box"))
    init_xs = [problem.x0] * (problem.N + 1)
    init_us = (problem.initial_us() if args.init_us == "default"
               else [problem.quasi_static] * problem.N)
    solver = SOLVERS[args.solver](problem, tol_grad=args.tol_grad, verbose=True)
    result = solver.solve(init_xs, init_us, maxiter=args.maxiter)
    distance = distance_to_target(problem, result.xs[-1])
    per_iteration = result.solve_time / max(result.iterations, 1)
    print(f"\n{description} with {type(solver).__name__}: {result.status}")
    print(f"  cost {result.cost:.10g} after {result.iterations} iterations, "
          f"{1e3 * result.solve_time:.1f} ms ({1e3 * per_iteration:.2f} ms per iteration)")
    print(f"  {problem.frame} ends {1e3 * distance:.3f} mm from the target "
          f"{problem.target.tolist()}")
    if args.html or args.viz:
        from ddpkit import viz
    if args.html:
        print(f"  animation written to {viz.export_html(problem, result.xs, args.html)}")
    if args.viz:
        viz.show(problem, result.xs)
        try:
            input("The animation loops in the viewer; Enter quits: ")
        except (EOFError, KeyboardInterrupt):
            pass
    return result
