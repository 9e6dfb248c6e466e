"""The ``ddpkit`` command: solve a built-in problem, run a sweep, the demo or the
benchmark, or compile the kernels up front.

Every argument is checked before anything is solved, and a bad one ends the command with
one line, ``ddpkit COMMAND: error: ...``, and exit status 2: a user should not wait for a
solve to learn that the output directory does not exist. The times printed are those of
compiled code: a solve is preceded by a 2-iteration warm-up solve of the same solver on a
tiny copy of the problem, whose time (compilation or cache loading) is printed apart.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import numpy as np

PROBLEMS = {
    "cartpole": "cart-pole swing-up from hanging (analytic model, the reference weights)",
    "panda": "Panda arm reaching a point with its hand (the reference reaching problem)",
    "quadrotor": "hector quadrotor flying to a goal placement (Crocoddyl's example)",
    "anymal": "ANYmal quadruped, a gait of Crocoddyl's examples (--gait, default walking)",
    "solo12": "Solo12 quadruped, the same gaits",
    "hyq": "HyQ quadruped, the same gaits",
    "talos_legs": "Talos legs biped, walking or jumping (--gait, default walking)",
}
#: The legged robots: their builder in ``ddpkit.problems`` and its gaits.
LEGGED = {"anymal": "quadruped_gait", "solo12": "quadruped_gait", "hyq": "quadruped_gait",
          "talos_legs": "biped_gait"}
GAITS = {"quadruped_gait": ("walking", "trotting", "pacing", "bounding", "jumping"),
         "biped_gait": ("walking", "jumping")}
#: The gait builders' knot counts the command sets, and the gaits that take each.
KNOTS = {"step_knots": "periodic", "support_knots": "periodic", "ground_knots": "jumping",
         "flying_knots": "jumping"}
SOLVERS = {
    "ilqr": "iLQR: Gauss-Newton DDP, single shooting",
    "ddp": "DDP with the exact Hessian (second-order dynamics terms), single shooting",
    "fddp": "feasibility-driven DDP: Gauss-Newton, multiple shooting",
    "boxddp": "Box-DDP: iLQR with control bounds (projected-Newton QP per node)",
    "boxfddp": "Box-FDDP: FDDP with control bounds",
}


#: The solver classes of ``ddpkit``, by command-line name.
SOLVER_CLASSES = {"ilqr": "ILQR", "ddp": "DDP", "fddp": "FDDP", "boxddp": "BoxDDP",
                  "boxfddp": "BoxFDDP"}
#: The cart-pole's named weight sets (those of ``dk.problems.cartpole_swingup``).
WEIGHTS = ("upright", "seed")
#: The horizon of the tiny copy of each problem that is solved before the timed solve.
WARM_UP_N = {"cartpole": 5, "panda": 3, "quadrotor": 3}


def _describe(table: dict) -> str:
    return "\n".join(f"  {name:10} {text}" for name, text in table.items())


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``ddpkit solve: error: ...``, exit status 2) instead
    of the usage block: the error is what the user needs, ``--help`` has the rest."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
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
               "|u| <= 10, Panda's effort limits, quadrotor 0.1 <= u <= 5).\n\n"
               "gaits (legged robots, dk.problems.quadruped_gait / biped_gait, Crocoddyl's "
               "parameters and\nguess: x0 at every node, the quasi-static controls):\n"
               "  quadrupeds  walking, trotting, pacing, bounding, jumping\n"
               "  talos_legs  walking, jumping\n"
               "A gait's horizon is set with --step-knots and --support-knots (walking ... "
               "bounding)\nor --ground-knots and --flying-knots (jumping).")
    solve.add_argument("problem", type=str.lower, choices=sorted(PROBLEMS),
                       help="the problem to solve")
    solve.add_argument("--solver", type=str.lower, choices=sorted(SOLVERS), default="fddp",
                       help="the solver, in any case (default fddp)")
    solve.add_argument("--weights", type=str.lower, choices=WEIGHTS, default=None,
                       help="cart-pole only: 'upright' (default, as 'ddpkit demo' and "
                            "cartpole_swingup()) reaches the top, 'seed' (terminal weights "
                            "100, 100, 10, 10) stops short of it")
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
    solve.add_argument("--gait", type=str.lower, default=None, metavar="GAIT",
                       help="legged robots only: the gait (default walking; see below)")
    for knots, text in (("step", "nodes per step"), ("support", "nodes on every foot between "
                                                                 "steps"),
                        ("ground", "nodes on the ground before the jump"),
                        ("flying", "nodes of flight up (as many down)")):
        solve.add_argument(f"--{knots}-knots", type=int, default=None, metavar="N",
                           help=f"gaits only: {text} (default the gait's)")
    demo = sub.add_parser("demo", help="solve the cart-pole swing-up and check it in "
                                       "closed loop (the README's demo)")
    demo.add_argument("--plot", metavar="FILE", help="write the convergence plot (PNG)")
    demo.add_argument("--maxiter", type=int, default=300, metavar="N",
                      help="iteration limit (default 300)")
    demo.add_argument("--weights", type=str.lower, choices=WEIGHTS, default="upright",
                      help="terminal weights: 'upright' (default) reaches the top, 'seed' "
                           "(100, 100, 10, 10) stops short of it")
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
    sub.add_parser("warmup", help="compile every kernel ddpkit uses into numba's on-disk "
                                  "cache (for CI and installs; later runs load them)",
                   description="Compile the solver kernels, then solve each reference "
                               "problem, tiny, with FDDP and BoxFDDP for 2 iterations, "
                               "which compiles the models' kernels; prints the time taken. "
                               "Exit status 1 if a kernel is still not cached after it.")
    return parser


def build_problem(name: str, bounded: bool, weights: str = "upright",
                  gait: str | None = None, **keywords):
    """The built-in problem ``name`` as its builder makes it by default (the cart-pole with
    the ``weights`` set, "upright" by default as ``cartpole_swingup()``; the bounded
    variant for the box solvers; a legged robot's ``gait``, walking by default), with
    ``keywords`` passed on to the builder (``N``, a gait's knots), and its initial guess
    (xs, us): x0 at every node and the builder's controls."""
    from ddpkit import problems

    if name in LEGGED:
        problem = getattr(problems, LEGGED[name])(robot=name, gait=gait or "walking",
                                                  **keywords)
        us = problem.initial_us()
        return problem, problem.initial_xs(us), us
    if name == "cartpole":
        problem = problems.cartpole_swingup(weights=weights, u_bound=10.0 if bounded else None,
                                            **keywords)
    elif name == "panda":
        problem = problems.panda_reaching(bounded=bounded, **keywords)
    else:
        problem = problems.quadrotor(bounded=bounded, **keywords)
    return problem, np.tile(problem.x0, (problem.N + 1, 1)), problem.initial_us()


def gait_keywords(args) -> dict:
    """The knot counts given to ``ddpkit solve`` (as the gait builders' keywords)."""
    return {knots: getattr(args, knots) for knots in KNOTS if getattr(args, knots) is not None}


def tiny_keywords(name: str, gait: str | None) -> dict:
    """The keywords of the tiny copy of problem ``name`` solved before the timed solve."""
    if name not in LEGGED:
        return {"N": WARM_UP_N[name]}
    if gait == "jumping":
        return {"ground_knots": 2, "flying_knots": 1}
    return {"step_knots": 2, "support_knots": 1}


def check_output(option: str, path: str) -> str | None:
    """Why ``path`` cannot be written as the output of ``option``, or None: checked before
    solving, so that a solve is never thrown away for a typo in a directory."""
    target = Path(path)
    parent = target.parent
    if target.is_dir():
        return f"{option}: {path} is a directory, expected a file name"
    if not parent.is_dir():
        return f"{option}: the directory {parent} does not exist"
    if not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        return f"{option}: cannot write {path} (permission denied)"
    if option == "--plot" and target.suffix:
        from matplotlib.backend_bases import FigureCanvasBase

        formats = FigureCanvasBase.get_supported_filetypes()
        if target.suffix[1:].lower() not in formats:
            return (f"{option}: matplotlib cannot write {target.suffix} files, expected one "
                    f"of {', '.join('.' + f for f in sorted(formats))}")
    return None


def _check_solve(args) -> str | None:
    """The first bad argument of ``ddpkit solve``, as the message to print, or None."""
    if args.maxiter < 1:
        return "--maxiter must be a positive integer"
    if args.tol_grad is not None and not (math.isfinite(args.tol_grad)
                                          and args.tol_grad >= 0):
        return f"--tol-grad: expected a non-negative finite number, got {args.tol_grad}"
    if args.weights is not None and args.problem != "cartpole":
        return (f"--weights: only the cart-pole has weight sets ({', '.join(WEIGHTS)}), "
                f"not {args.problem}")
    message = _check_gait(args)
    if message:
        return message
    outputs = [(option, getattr(args, option[2:])) for option in ("--json", "--plot", "--html")
               if getattr(args, option[2:])]
    for option, path in outputs:
        message = check_output(option, path)
        if message:
            return message
    for i, (option, path) in enumerate(outputs):
        for other, other_path in outputs[i + 1:]:
            if Path(path).resolve() == Path(other_path).resolve():
                return f"{option} and {other}: the same file {path}, expected two"
    return None


def _check_gait(args) -> str | None:
    """The first bad gait argument of ``ddpkit solve``, or None."""
    given = [f"--{k.replace('_', '-')}" for k in KNOTS if getattr(args, k) is not None]
    if args.problem not in LEGGED:
        if args.gait is not None or given:
            option = "--gait" if args.gait is not None else given[0]
            return (f"{option}: {args.problem} is not a legged robot; the gaits are those of "
                    f"{', '.join(LEGGED)}")
        return None
    gaits = GAITS[LEGGED[args.problem]]
    gait = args.gait or "walking"
    if gait not in gaits:
        return (f"--gait: {args.problem} has no gait {gait!r}; expected one of "
                f"{', '.join(gaits)}")
    if SOLVER_CLASSES[args.solver].startswith("Box"):
        return (f"--solver {args.solver}: the gait problems have no control bounds to box; "
                "use fddp (the default), ilqr or ddp")
    kind = "jumping" if gait == "jumping" else "periodic"
    for knots in KNOTS:
        value, option = getattr(args, knots), f"--{knots.replace('_', '-')}"
        if value is None:
            continue
        if KNOTS[knots] != kind:
            takes = [f"--{k.replace('_', '-')}" for k, v in KNOTS.items() if v == kind]
            return f"{option}: the {gait} gait does not take it (it takes {' and '.join(takes)})"
        if value < 1:
            return f"{option} must be a positive integer"
    return None


def _solve(args) -> int:
    import ddpkit as dk
    from ddpkit import warmup

    message = _check_solve(args)
    if message:
        return _error("solve", message)
    solver_class = getattr(dk, SOLVER_CLASSES[args.solver])
    weights = args.weights or "upright"
    legged = args.problem in LEGGED
    problem, xs0, us0 = build_problem(args.problem, solver_class.box, weights, args.gait,
                                      **gait_keywords(args))
    if args.init_us == "quasi-static" and not legged:  # a gait's guess is quasi-static
        from ddpkit.problems import problem_info

        quasi_static = problem_info(problem).quasi_static
        if quasi_static is None:
            return _error("solve", f"--init-us quasi-static: {args.problem} has none")
        us0 = np.tile(quasi_static, (problem.N, 1))
    options = {} if args.tol_grad is None else {"tol_grad": args.tol_grad}
    solver = solver_class(problem, **options)
    warmup.notice(on_compile=True)  # after every check: a refused command compiles nothing
    tiny = build_problem(args.problem, solver_class.box, weights, args.gait,
                         **tiny_keywords(args.problem, args.gait))[0]
    first_call = warmup.warm_up_solver(solver_class, lambda: tiny)
    result = solver.solve(xs0, us0, maxiter=args.maxiter, verbose=not args.quiet)
    _report(args, problem, result, first_call, tiny.N)
    if args.json:
        _write_json(args.json, result, args)
    if args.plot:
        from ddpkit.plot import plot_convergence

        plot_convergence(result, args.plot, title=f"{args.problem}, {args.solver}")
        print(f"  convergence plot written to {args.plot}")
    if args.html or args.viz:
        from ddpkit import viz

        us = result.us if legged else None  # the contact forces drawn
        if args.html:
            viz.export_html(problem, result.xs, args.html, us=us)
            print(f"  animation written to {args.html}")
        if args.viz:
            viz.show(problem, result.xs, us=us)
            try:  # the server ends with the process: keep it up while the user watches
                input("The animation loops in the viewer; Enter quits: ")
            except (EOFError, KeyboardInterrupt):
                pass
    return 0 if result.converged else 1


def first_call_line(seconds: float, solver: str, N: int) -> str:
    """The line that reports the warm-up solve apart from the timed one."""
    return (f"  first call in this process: {1e3 * seconds:.1f} ms, a 2-iteration {solver} "
            f"solve with N = {N} before it (compiling or loading the kernels), not counted")


def _report(args, problem, result, first_call: float, tiny: int) -> None:
    per_iteration = result.solve_time / max(result.iterations, 1)
    weights = f" ({args.weights or 'upright'} weights)" if args.problem == "cartpole" else ""
    if args.problem in LEGGED:
        weights = f" {args.gait or 'walking'} (N = {problem.N})"
    print(f"\n{args.problem}{weights} with {args.solver}: {result.status}")
    print(f"  cost {result.cost:.10g} after {result.iterations} iterations, solve in "
          f"{1e3 * result.solve_time:.1f} ms ({1e3 * per_iteration:.3f} ms per iteration)")
    print(first_call_line(first_call, args.solver, tiny))
    if args.problem == "cartpole":
        print(f"  final angle {result.xs[-1, 1]:+.5f} rad")
    elif args.problem in LEGGED:
        print(gait_line(problem, result.xs))
    else:
        from ddpkit.problems import distance_to_target, problem_info

        info = problem_info(problem)
        print(f"  {info.frame} ends {1e3 * distance_to_target(problem, result.xs[-1]):.3f}"
              f" mm from the target {info.target.tolist()}")


def gait_line(problem, xs) -> str:
    """How far the base went, and how close the feet landed to their footsteps."""
    import pinocchio as pin

    from ddpkit.viz import foot_targets

    model = problem.state.pin_model
    data = model.createData()
    misses = []
    for target in foot_targets(problem):
        if target.touchdown:
            pin.framesForwardKinematics(model, data, xs[target.node][:model.nq])
            landed = data.oMf[model.getFrameId(target.frame)].translation
            misses.append(np.linalg.norm(landed - target.position))
    base = xs[-1][:3] - xs[0][:3]
    landed = (f"; {len(misses)} footsteps, the feet land within {1e3 * max(misses):.2f} mm "
              "of them" if misses else "")
    return f"  base moved by {np.round(base, 4).tolist()} m{landed}"


def _write_json(path: str, result, args) -> None:
    """Every field of the SolverResult (xs, us, K, k, cost, iterations, converged, status,
    solve_time, gaps and each history column), and the problem and solver it came from."""
    extra = {"problem": args.problem, "solver": args.solver}
    if args.problem in LEGGED:
        extra["gait"] = args.gait or "walking"
    if args.problem == "cartpole":
        extra["weights"] = args.weights or "upright"
    result.save(path, **extra)
    print(f"  solution written to {path} (read it back with ddpkit.SolverResult.load)")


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
    try:  # run checks the spec and the output path before its first solve
        out = sweep.run(args.spec, args.out, args.executor, args.workers,
                        progress=False if args.no_progress else None)
    except ValueError as exc:
        return _error("sweep", str(exc))
    done = sweep.load(out)
    print(f"{out}: {int(done['done'].sum())} of {len(done['done'])} tasks done, "
          f"{int(done['converged'].sum())} converged")
    return 0


def _warmup() -> int:
    """``ddpkit warmup``: compile everything, print how long it took; exit status 1 if a
    kernel is still not in numba's cache afterwards (a cache directory not writable)."""
    from ddpkit import warmup

    warmup.notice()
    seconds = warmup.warm_up(stream=sys.stdout)
    cold = warmup.cold_kernels()
    total = len(warmup.kernels())
    print(f"ddpkit warmup: {total - len(cold)} of {total} kernels compiled or loaded from "
          f"numba's cache in {seconds:.1f} s")
    if cold:
        return _error("warmup", f"{len(cold)} kernels not cached after compiling (is numba's "
                                f"cache directory writable?): {', '.join(cold)}")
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
    if args.command == "warmup":
        return _warmup()
    if args.command == "demo":
        from ddpkit.demo import cartpole_demo

        if args.maxiter < 1:
            return _error("demo", "--maxiter must be a positive integer")
        message = check_output("--plot", args.plot) if args.plot else None
        if message:
            return _error("demo", message)
        outcome = cartpole_demo(plot=args.plot, maxiter=args.maxiter, weights=args.weights)
        return 0 if outcome["result"].converged else 1
    print("problems:\n" + _describe(PROBLEMS) + "\n\nsolvers:\n" + _describe(SOLVERS))
    print("\nBuild them in Python with ddpkit.problems.cartpole_swingup(), panda_reaching(),"
          "\nquadrotor(), quadruped_gait() and biped_gait().")
    return 0


if __name__ == "__main__":
    sys.exit(main())
