"""The ``ddpkit`` command."""

from __future__ import annotations

import argparse
import sys

from ddpkit import problems

PROBLEMS = {"cartpole": "cart-pole swing-up from hanging (analytic model, BENCHMARKS §3)"}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ddpkit", description=(
        "Trajectory optimisation with the DDP family on Pinocchio."))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    demo = sub.add_parser("demo", help="solve the cart-pole swing-up and print the outcome")
    demo.add_argument("--plot", metavar="FILE", help="write the convergence plot (PNG)")
    demo.add_argument("--maxiter", type=int, default=300, help="iteration limit (300)")
    demo.add_argument("--weights", choices=["upright", "seed"], default="upright",
                      help="terminal weights: 'upright' reaches the top, 'seed' is §3's")
    sub.add_parser("list", help="list the built-in problems")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ddpkit`` command; returns the exit code."""
    args = _parser().parse_args(argv)
    if args.command == "demo":
        from ddpkit.demo import cartpole_demo

        if args.maxiter < 1:
            print("ddpkit demo: --maxiter must be a positive integer", file=sys.stderr)
            return 2
        outcome = cartpole_demo(plot=args.plot, maxiter=args.maxiter, weights=args.weights)
        return 0 if outcome["result"].converged else 1
    for name, text in PROBLEMS.items():
        builder = getattr(problems, f"{name}_swingup", None) or getattr(problems, name)
        print(f"{name:10} {text}  [ddpkit.problems.{builder.__name__}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
