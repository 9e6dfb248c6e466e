#!/usr/bin/env python
"""Exact DDP against ILQR per iteration on the Panda and the quadrotor (docs/problems.md).

    python scripts/bench_ddp.py [--problems panda quadrotor] [--repeat 5] [--split]

Each problem is solved from its reference guess by ILQR and by DDP, one warm-up solve of
each, then ``--repeat`` interleaved rounds (one solve of each per round); printed are the
iterations, final costs, and the medians of the CPU time per iteration (solve time /
iterations) with the ratio DDP / ILQR. ``--split`` adds the time of the second-order
terms of one backward pass (the runs' ``second_order_batch``) at the guess.
"""

from __future__ import annotations

import argparse
import statistics
import time

from _tables import markdown_table, median_times

import ddpkit as dk

BUILDERS = {"panda": dk.problems.panda_reaching, "quadrotor": dk.problems.quadrotor}


def per_iteration(problem, solver):
    """A function solving ``problem`` with ``solver`` from its guess; returns the result."""
    return lambda: solver(problem).solve(maxiter=200)


def terms_time(problem, repeat: int) -> float:
    """Median CPU time (s) of the second-order terms of every run at the guess."""
    xs, us = problem.initial_xs(problem.initial_us()), problem.initial_us()
    problem.calc_diff(xs, us)
    times = []
    for _ in range(repeat):
        start = time.process_time()
        for model, a, b, stack in problem.runs:
            model.second_order_batch(stack, xs[a:b], us[a:b, :model.nu])
        times.append(time.process_time() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=list(BUILDERS), choices=BUILDERS)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--split", action="store_true")
    args = parser.parse_args()
    rows = []
    for name in args.problems:
        problem = BUILDERS[name]()
        runs = [per_iteration(problem, dk.ILQR), per_iteration(problem, dk.DDP)]
        for run in runs:  # warm-up: compiled kernels, caches
            run()
        (ilqr, ddp), (t_ilqr, t_ddp) = median_times(runs, args.repeat)
        ms_ilqr, ms_ddp = 1e3 * t_ilqr / ilqr.iterations, 1e3 * t_ddp / ddp.iterations
        row = [name, ilqr.iterations, ddp.iterations, f"{ilqr.cost:.10g}", f"{ddp.cost:.10g}",
               f"{ms_ilqr:.2f}", f"{ms_ddp:.2f}", f"{ms_ddp / ms_ilqr:.2f}"]
        if args.split:
            row.append(f"{1e3 * terms_time(problem, args.repeat):.2f}")
        rows.append(row)
    header = ["problem", "ILQR its", "DDP its", "ILQR cost", "DDP cost", "ILQR ms/it",
              "DDP ms/it", "DDP / ILQR"] + (["terms ms"] if args.split else [])
    print(markdown_table(header, rows))


if __name__ == "__main__":
    main()
