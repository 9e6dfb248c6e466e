"""The ``ddpkit`` command: solve a built-in problem, run a sweep, the demo or the
benchmark."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

PROBLEMS = {
    "cartpole": "cart-pole swing-up from hanging (analytic model, the reference weights)",
    "panda": "Panda arm reaching a point with its hand (the reference reaching problem)",
    "quadrotor": "hector quadrotor flying to a goal placement (Crocoddyl's example)",
}
SOLVERS = {
    "ilqr": "iLQR: Gauss-Newton DDP, single shooting",
    "ddp": "DDP with the exact Hessian (second-order dynamics terms), single shooting",
    "fddp": "feasibility-driven DDP: Gauss-Newton, multiple shooting",
    "boxddp": "Box-DDP: iLQR with control bounds (projected-Newton QP per node)",
    "boxfddp": "Box-FDDP: FDDP with control bounds",
}


def _describe(table: dict) -> str:
    return "\n".join(f"  {name:10} {text}" for name, text in table.items())


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ddpkit", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Trajectory optimisation with the DDP family on Pinocchio.",
        epilog="Run 'ddpkit COMMAND --help' for the options of a command.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    solve = sub.add_parser(
        "solve", formatter_class=argparse.RawDescriptionHelpFormatter,
        help="solve a built-in problem and print the iteration table and the outcome",
        description="Solve a built-in problem from its default initial guess (x0 at every "
                    "node; the builder's controls).",
        epilog=f"problems:\n{_describe(PROBLEMS)}\n\nsolvers:\n{_describe(SOLVERS)}\n\n"
               "The box solvers solve the bounded variant of the problem (cart-pole "
               "|u| <= 10, Panda's effort limits, quadrotor 0.1 <= u <= 5).")
    solve.add_argument("problem", choices=sorted(PROBLEMS), help="the problem to solve")
    solve.add_argument("--solver", choices=sorted(SOLVERS), default="fddp",
                       help="the solver (default fddp)")
    solve.add_argument("--maxiter", type=int, default=200, metavar="N",
                       help="iteration limit (default 200)")
    solve.add_argument("--viz", action="store_true",
                       help="animate the solution in meshcat (a local server, 127.0.0.1)")
    solve.add_argument("--html", metavar="FILE",
                       help="write the animation as a standalone HTML file")
    solve.add_argument("--plot", metavar="FILE", help="write the convergence plot (PNG)")
    solve.add_argument("--json", metavar="FILE",
                       help="write xs, us, K, k, cost, status and the history as JSON")
    solve.add_argument("--tol-grad", type=float, default=None, metavar="TOL",
                       help="stop when ||Qu||_inf <= TOL (default: the solver's, 1e-6)")
    solve.add_argument("--init-us", choices=["default", "quasi-static"], default="default",
                       help="initial controls: the problem's (default) or the quasi-static "
                            "ones at every node (Panda, quadrotor: hover thrust, better for "
                            "single shooting)")
    solve.add_argument("--quiet", action="store_true", help="no iteration table")
    demo = sub.add_parser("demo", help="solve the cart-pole swing-up and check it in "
                                       "closed loop (the README's demo)")
    demo.add_argument("--plot", metavar="FILE", help="write the convergence plot (PNG)")
    demo.add_argument("--maxiter", type=int, default=300, metavar="N",
                      help="iteration limit (default 300)")
    demo.add_argument("--weights", choices=["upright", "seed"], default="upright",
                      help="terminal weights: 'upright' reaches the top, 'seed' (the "
                           "reference problem's) stops short of it")
    sub.add_parser("bench", add_help=False,
                   help="benchmark against Crocoddyl, from a source checkout (see "
                        "'ddpkit bench --help')")
    sweep = sub.add_parser(
        "sweep", help="solve a sweep of problems (a TOML spec) into one HDF5 dataset",
        description="Solve every task of a sweep (a builder, a solver and its options, a "
                    "grid and seeded random draws of the builder's keywords) on every "
                    "core, writing one HDF5 dataset. Run again after an interruption, it "
                    "solves only the tasks not done. See docs/batch.md for the spec.")
    sweep.add_argument("spec", help="the sweep's TOML file")
    sweep.add_argument("--out", required=True, metavar="FILE", help="the HDF5 dataset")
    sweep.add_argument("--executor", choices=["processes", "serial"], default="processes",
                       help="local processes (default) or this process")
    sweep.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local processes (default: every core)")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.add_parser("list", help="list the built-in problems and solvers")
    return parser


def build_problem(name: str, bounded: bool):
    """The built-in problem ``name`` with its reference weights (bounded variant for the box
    solvers) and its initial guess (xs, us)."""
    from ddpkit import problems

    if name == "cartpole":
        problem = problems.cartpole_swingup(weights="seed", u_bound=10.0 if bounded else None)
    elif name == "panda":
        problem = problems.panda_reaching(bounded=bounded)
    else:
        problem = problems.quadrotor(bounded=bounded)
    return problem, np.tile(problem.x0, (problem.N + 1, 1)), problem.initial_us()


def _solve(args) -> int:
    import ddpkit as dk

    if args.maxiter < 1:
        return _error("solve", "--maxiter must be a positive integer")
    solver_class = getattr(dk, {"ilqr": "ILQR", "ddp": "DDP", "fddp": "FDDP",
                                "boxddp": "BoxDDP", "boxfddp": "BoxFDDP"}[args.solver])
    problem, xs0, us0 = build_problem(args.problem, bounded=solver_class.box)
    if args.init_us == "quasi-static":
        from ddpkit.problems import problem_info

        quasi_static = problem_info(problem).quasi_static
        if quasi_static is None:
            return _error("solve", f"--init-us quasi-static: {args.problem} has none")
        us0 = np.tile(quasi_static, (problem.N, 1))
    options = {} if args.tol_grad is None else {"tol_grad": args.tol_grad}
    result = solver_class(problem, **options).solve(xs0, us0, maxiter=args.maxiter,
                                                    verbose=not args.quiet)
    _report(args, problem, result)
    if args.json:
        _write_json(args.json, result)
    if args.plot:
        from ddpkit.plot import plot_convergence

        plot_convergence(result, args.plot, title=f"{args.problem}, {args.solver}")
        print(f"  convergence plot written to {args.plot}")
    if args.html or args.viz:
        from ddpkit import viz

        if args.html:
            viz.export_html(problem, result.xs, args.html)
            print(f"  animation written to {args.html}")
        if args.viz:
            viz.show(problem, result.xs)
            try:  # the server ends with the process: keep it up while the user watches
                input("The animation loops in the viewer; Enter quits: ")
            except (EOFError, KeyboardInterrupt):
                pass
    return 0 if result.converged else 1


def _report(args, problem, result) -> None:
    per_iteration = result.solve_time / max(result.iterations, 1)
    print(f"\n{args.problem} with {args.solver}: {result.status}")
    print(f"  cost {result.cost:.10g} after {result.iterations} iterations, "
          f"{1e3 * result.solve_time:.1f} ms ({1e3 * per_iteration:.3f} ms per iteration)")
    if args.problem == "cartpole":
        print(f"  final angle {result.xs[-1, 1]:+.5f} rad")
    else:
        from ddpkit.problems import distance_to_target, problem_info

        info = problem_info(problem)
        print(f"  {info.frame} ends {1e3 * distance_to_target(problem, result.xs[-1]):.3f}"
              f" mm from the target {info.target.tolist()}")


def _write_json(path: str, result) -> None:
    data = {"cost": result.cost, "iterations": result.iterations,
            "converged": result.converged, "status": result.status,
            **{key: getattr(result, key).tolist() for key in ("xs", "us", "K", "k")},
            "history": {name: np.asarray(values).tolist()
                        for name, values in result.history.as_arrays().items()}}
    Path(path).write_text(json.dumps(data))
    print(f"  solution written to {path}")


def _bench(argv: list[str]) -> int:
    """Run benchmarks/bench.py of the source checkout this ddpkit is imported from: the
    benchmark is not installed, so an installed (non-editable) ddpkit has none."""
    root = Path(__file__).resolve().parents[1]
    if not (root / "benchmarks" / "bench.py").is_file():
        return _error("bench", "the benchmark is not installed with ddpkit; run it from a "
                               "source checkout: python scripts/bench.py")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from benchmarks import bench

    return bench.main(argv)


def _sweep(args) -> int:
    """``ddpkit sweep``: every argument checked before any solve, one line per error."""
    from ddpkit import sweep

    if args.workers is not None and args.workers < 1:
        return _error("sweep", "--workers must be a positive integer")
    try:
        spec = sweep.load_spec(args.spec)
        out = sweep.run(spec, args.out, args.executor, args.workers,
                        progress=False if args.no_progress else None)
    except ValueError as exc:
        return _error("sweep", str(exc))
    done = sweep.load(out)
    print(f"{out}: {int(done['done'].sum())} of {len(done['done'])} tasks done, "
          f"{int(done['converged'].sum())} converged")
    return 0


def _error(command: str, message: str) -> int:
    print(f"ddpkit {command}: error: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ddpkit`` command; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bench"]:  # the benchmark parses its own options
        return _bench(argv[1:])
    args = _parser().parse_args(argv)
    if args.command == "solve":
        return _solve(args)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "demo":
        from ddpkit.demo import cartpole_demo

        if args.maxiter < 1:
            return _error("demo", "--maxiter must be a positive integer")
        outcome = cartpole_demo(plot=args.plot, maxiter=args.maxiter, weights=args.weights)
        return 0 if outcome["result"].converged else 1
    print("problems:\n" + _describe(PROBLEMS) + "\n\nsolvers:\n" + _describe(SOLVERS))
    print("\nBuild them in Python with ddpkit.problems.cartpole_swingup(), panda_reaching() and"
          "\nquadrotor().")
    return 0


if __name__ == "__main__":
    sys.exit(main())
