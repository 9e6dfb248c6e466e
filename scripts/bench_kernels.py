"""Time the numpy backward pass against the numba kernel on the three reference problems.

    python scripts/bench_kernels.py [--N 100] [--repeat 50] [--blas-threads 1]

For cart-pole (ndx 4, nu 1), Panda (14, 7) and the quadrotor (12, 4), with N nodes, the
derivatives are taken at the (box-clipped) initial guess; each backward pass, without and
with the box of the bounded problem, is timed as the median of ``repeat`` runs after a
warm-up, both starting from k = 0 (the box QP's warm start). The kernel's results are
checked against numpy's (max error relative to each array's scale, "vs numpy"), next to
the noise floor of the numpy result itself: how far numpy moves when its inputs are
perturbed by one part in 1e16 ("numpy noise"; the quadrotor's Quu are ill-conditioned).

OpenBLAS is limited to ``--blas-threads`` threads (default 1, set before numpy loads):
numpy's tiny-matrix calls gain nothing from threads and, on a loaded machine, OpenBLAS's
spinning workers can slow them down by two orders of magnitude. Pass 0 to keep the
environment's setting.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from types import SimpleNamespace

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--N", type=int, default=100)
parser.add_argument("--repeat", type=int, default=50)
parser.add_argument("--blas-threads", type=int, default=1)
args = parser.parse_args()
if args.blas_threads > 0:
    if "numpy" in sys.modules:
        print("warning: numpy already loaded, --blas-threads has no effect")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(args.blas_threads)

import numpy as np  # noqa: E402

from ddpkit.problems import cartpole_swingup, panda_reaching, quadrotor  # noqa: E402
from ddpkit.solvers import kernels  # noqa: E402
from ddpkit.solvers.backward import BackwardPass  # noqa: E402

STACKS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")


def derivatives(problem):
    us = np.clip(problem.initial_us(), problem.u_lb, problem.u_ub)
    xs = problem.rollout(us)
    problem.calc_diff(xs, us)
    return us, (problem.u_lb - us, problem.u_ub - us)


def median_time(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def max_rel_error(pairs):
    worst = 0.0
    for a, b in pairs:
        scale = max(np.abs(b).max(initial=0.0), 1e-300)
        worst = max(worst, float(np.abs(a - b).max(initial=0.0)) / scale)
    return worst


def bench(name, problem, repeat, mu=1e-6):
    _, bounds = derivatives(problem)
    p, N, ndx, nu = problem, problem.N, problem.ndx, problem.nu
    bp = BackwardPass(N, ndx, nu)
    k, K = np.zeros((N, nu)), np.zeros((N, nu, ndx))
    Vx, Vxx = np.zeros((N + 1, ndx)), np.zeros((N + 1, ndx, ndx))
    Qu, Quu = np.zeros((N, nu)), np.zeros((N, nu, nu))
    empty = np.empty((0, 0))
    rows = []
    for box in (False, True):
        lower, upper = bounds if box else (empty, empty)
        b = bounds if box else None

        def numpy_run():
            bp.k[:] = 0.0
            assert bp.run(p, mu, None, None, b)

        def numba_run():
            k[:] = 0.0
            return kernels.backward_sweep(p.Fx, p.Fu, p.Lx, p.Lu, p.Lxx, p.Lxu, p.Luu, mu,
                                          False, empty, False, lower, upper, box,
                                          k, K, Vx, Vxx, Qu, Quu)

        t_np = median_time(numpy_run, repeat)
        t_nb = median_time(numba_run, repeat)
        numpy_run()
        ok, _, d1, d2, active = numba_run()
        assert ok and active == bp.active
        err = max_rel_error([(k, bp.k), (K, bp.K), (Vx, bp.Vx), (Vxx, bp.Vxx), (Qu, bp.Qu),
                             (Quu, bp.Quu), (d1, bp.d1), (d2, bp.d2)])
        ref = [a.copy() for a in (bp.k, bp.K, bp.Vx, bp.Vxx, bp.Qu, bp.Quu)]
        rng = np.random.default_rng(0)
        perturbed = SimpleNamespace(**{a: getattr(p, a) * (1 + 1e-16 * rng.standard_normal(
            getattr(p, a).shape)) for a in STACKS})
        bp.k[:] = 0.0
        assert bp.run(perturbed, mu, None, None, b)
        noise = max_rel_error(zip((bp.k, bp.K, bp.Vx, bp.Vxx, bp.Qu, bp.Quu), ref))
        rows.append((name, ndx, nu, "box" if box else "free", t_np, t_nb, active, err,
                     noise))
    return rows


def main():
    N, repeat = args.N, args.repeat
    start = time.perf_counter()
    kernels.warm_up()
    warm = time.perf_counter() - start
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(f"N = {N}, median of {repeat}; kernels.warm_up() {warm:.2f} s; "
          f"OPENBLAS_NUM_THREADS={blas}")
    problems = [("cart-pole", lambda: cartpole_swingup(N=N, u_bound=5.0)),
                ("Panda", lambda: panda_reaching(N=N, bounded=True)),
                ("quadrotor", lambda: quadrotor(N=N, bounded=True))]
    header = (f"{'problem':<10} {'ndx':>3} {'nu':>3} {'controls':<8} {'numpy ms':>9} "
              f"{'numba ms':>9} {'speed-up':>8} {'active':>6} {'vs numpy':>9} {'numpy noise':>11}")
    print(header)
    print("-" * len(header))
    for name, build in problems:
        for row in bench(name, build(), repeat):
            name_, ndx, nu, kind, t_np, t_nb, active, err, noise = row
            print(f"{name_:<10} {ndx:>3} {nu:>3} {kind:<8} {1e3 * t_np:>9.3f} "
                  f"{1e3 * t_nb:>9.3f} {t_np / t_nb:>7.1f}x {active:>6} {err:>9.1e} {noise:>11.1e}")


if __name__ == "__main__":
    main()
