#!/usr/bin/env python
"""Many problems at once: throughput of ddpkit.solve_many on this machine's cores.

1. The quadrotor from random starts (``pin.randomConfiguration`` of hector after
   ``pin.seed(1)``, zero velocity; FDDP, 200 iterations at most): solves per second
   serially in one process, on 2 local processes, and on a Dask LocalCluster of 2 workers
   (one thread each; the cluster is started before the clock).
2. The executor's own cost per solve on the Panda reaching problem: the same list of
   problems solved serially and on one local process; the difference per solve (sending
   the problem, getting the result back) as a fraction of a solve.

    python scripts/bench_batch.py [--starts 200] [--rounds 3]
"""

import argparse
import os
import statistics
import sys
import time

for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import ddpkit as dk  # noqa: E402
from ddpkit.batch import FailedSolve, results_equal, solve_many  # noqa: E402


def random_starts(count: int) -> list[dict]:
    """x0 = [randomConfiguration(hector), 0] after pin.seed(1)."""
    model = dk.problems.quadrotor().state.pin_model
    pin.seed(1)
    return [{"x0": np.r_[pin.randomConfiguration(model), np.zeros(model.nv)]}
            for _ in range(count)]


def timed(fn) -> tuple[float, list]:
    start = time.perf_counter()
    results = fn()
    return time.perf_counter() - start, results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=200, help="quadrotor starts (200)")
    parser.add_argument("--panda", type=int, default=20, help="Panda problems (20)")
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds, medians (3)")
    args = parser.parse_args(argv)
    if min(args.starts, args.panda, args.rounds) < 1:
        parser.error("--starts, --panda and --rounds must be positive integers")
    from distributed import Client, LocalCluster

    params = random_starts(args.starts)
    run = dict(params=params, maxiter=200, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        sides = {"serial, 1 process": lambda: solve_many(dk.problems.quadrotor, "FDDP",
                                                         "serial", **run),
                 "2 local processes": lambda: solve_many(dk.problems.quadrotor, "FDDP",
                                                         "processes", 2, **run),
                 "Dask, 2 workers": lambda: solve_many(dk.problems.quadrotor, "FDDP",
                                                       client, **run)}
        times, results = {name: [] for name in sides}, {}
        sides["Dask, 2 workers"]()  # the workers import ddpkit once
        for _ in range(args.rounds):
            for name, fn in sides.items():
                elapsed, results[name] = timed(fn)
                times[name].append(elapsed)
    reference = results["serial, 1 process"]
    same = all(all(results_equal(a, b) for a, b in zip(reference, other))
               for other in results.values())
    failed = sum(isinstance(r, FailedSolve) for r in reference)
    converged = sum(getattr(r, "converged", False) for r in reference)
    print(f"quadrotor, {args.starts} random starts (FDDP, maxiter 200): {converged} "
          f"converged, {failed} failed; results identical across executors: "
          f"{'yes' if same else 'NO'}")
    print(f"{'executor':>20} {'wall [s]':>9} {'solves/s':>9} {'vs serial':>9}")
    serial = statistics.median(times["serial, 1 process"])
    rate = {}
    for name in sides:
        wall = statistics.median(times[name])
        rate[name] = args.starts / wall
        print(f"{name:>20} {wall:>9.2f} {rate[name]:>9.1f} {serial / wall:>8.2f}x")
    local, dask = rate["2 local processes"], rate["Dask, 2 workers"]
    print(f"2 local processes / serial: {local * serial / args.starts:.2f}x (target >= 1.8x)")
    print(f"Dask / local processes: {dask / local:.2f} (target >= 0.85)")

    targets = [[0.4, 0.2 + 0.01 * i, 0.4] for i in range(args.panda)]
    problems = [dk.problems.panda_reaching(target=t) for t in targets]
    serial_t, one_t = [], []
    for _ in range(args.rounds):
        serial_t.append(timed(lambda: solve_many(problems, "FDDP", "serial"))[0])
        one_t.append(timed(lambda: solve_many(problems, "FDDP", "processes", 1))[0])
    per_solve = statistics.median(serial_t) / args.panda
    overhead = (statistics.median(one_t) - statistics.median(serial_t)) / args.panda
    print(f"Panda: {1e3 * per_solve:.1f} ms per solve serially; one local process adds "
          f"{1e3 * overhead:.2f} ms per solve ({100 * overhead / per_solve:.1f}% of a "
          "solve, target < 5%; its start-up included)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
