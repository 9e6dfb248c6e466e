#!/usr/bin/env python
"""Reproduce Crocoddyl's reference numbers of the reference problems (docs/problems.md).

Builds the three benchmark problems in Crocoddyl 3.2.1 (benchmarks/crocoddyl_problems.py),
solves them from the reference initial guess and prints, for every run, the
iterations, the final cost, the task error and the reference value it should
match.  Needs `pip install crocoddyl==3.2.1 pin==4.0.0 example-robot-data`.

    python scripts/crocoddyl_reference.py [--repeat 5] [--check]

"cartpole urdf" uses a Python actuation tau = [u, 0] (exact); "C++ penalty" is the
all-C++ variant (ActuationModelFull + 1e10 penalty on the pole torque, not exact).
"iterations" counts the backward-pass/line-search passes Crocoddyl ran
(= solver.iter + 1 when it stopped inside its loop; solver.iter is 0-based).
Times are the median over --repeat solves (wall clock around solver.solve).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import crocoddyl_problems as cp  # noqa: E402


def _hand_error(res):
    return float(np.linalg.norm(cp.panda_hand_position(res["xs"][-1]) - cp.PANDA_TARGET))


def _base_error(res):
    return float(np.linalg.norm(cp.quadrotor_base_position(res["xs"][-1]) - cp.QUAD_TARGET))


def _theta_n(res):
    return float(res["xs"][-1][1])


# (label, builder, builder kwargs, solver, th_stop, expected iterations, expected cost,
#  cost rel. tolerance, task-metric name, metric fn, expected metric, metric abs tolerance)
RUNS = [
    ("panda", cp.panda_reaching, {}, "fddp", None, 14, 0.9863604749, 1e-9,
     "|p_hand-p*| [m]", _hand_error, None, None),
    ("panda |u|<=effort", cp.panda_reaching, {"bounded": True}, "boxfddp", None, None, None, None,
     "|p_hand-p*| [m]", _hand_error, None, None),
    ("quadrotor", cp.quadrotor, {}, "fddp", None, 25, 0.00520864133, 1e-8,
     "|base-[1,0,1]| [m]", _base_error, None, None),
    ("quadrotor 0.1<=u<=5", cp.quadrotor, {"bounded": True}, "boxfddp", None, 21, 0.006513, 1e-4,
     "|base-[1,0,1]| [m]", _base_error, None, None),
    ("quadrotor 0.1<=u<=5", cp.quadrotor, {"bounded": True}, "boxfddp", 1e-9, 229, 0.006482, 1e-4,
     "|base-[1,0,1]| [m]", _base_error, None, None),
    ("quadrotor 0.1<=u<=5", cp.quadrotor, {"bounded": True}, "boxddp", None, 60, None, None,
     "|base-[1,0,1]| [m]", _base_error, 0.068, 0.0005),
    ("cartpole python", cp.cartpole, {"model": "python"}, "fddp", None, 31, 25.65760487, 1e-9,
     "theta_N [rad]", _theta_n, 0.199, 0.0005),
    ("cartpole urdf", cp.cartpole, {"model": "urdf"}, "fddp", None, 31, 25.65760487, 1e-9,
     "theta_N [rad]", _theta_n, 0.199, 0.0005),
    ("cartpole C++ penalty", cp.cartpole, {"model": "urdf", "actuation": "penalty"}, "fddp",
     None, 31, 25.65760487, 1e-9, "theta_N [rad]", _theta_n, 0.199, 0.0005),
    ("cartpole urdf |u|<=30", cp.cartpole, {"model": "urdf", "u_bound": 30.0}, "boxfddp", 1e-9,
     None, 25.65760487, 1e-9, "theta_N [rad]", _theta_n, 0.199, 0.0005),
    ("cartpole urdf |u|<=10", cp.cartpole, {"model": "urdf", "u_bound": 10.0}, "boxfddp", 1e-9,
     None, 26.47506618, 1e-9, "theta_N [rad]", _theta_n, None, None),
    ("cartpole urdf |u|<=10", cp.cartpole, {"model": "urdf", "u_bound": 10.0}, "boxfddp", None,
     None, None, None, "theta_N [rad]", _theta_n, None, None),
]


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--repeat", type=int, default=5, help="solves per run for the timing median")
    ap.add_argument("--maxiter", type=int, default=1000)
    ap.add_argument("--check", action="store_true", help="exit 1 if a reference value differs")
    args = ap.parse_args(argv)

    try:
        import crocoddyl
        import pinocchio
    except ImportError as exc:
        sys.exit(f"{exc}: `pip install crocoddyl==3.2.1 pin==4.0.0 example-robot-data`")
    print(f"crocoddyl {crocoddyl.__version__}, pinocchio {pinocchio.__version__}")

    header = (
        f"{'problem':<24} {'solver':<8} {'th_stop':>8} {'iters':>5} {'(ref)':>5} "
        f"{'cost':>15} {'(ref)':>13} {'task metric':<20} {'value':>9} {'(ref)':>6} "
        f"{'ms/solve':>9} {'ms/iter':>8}  ok"
    )
    print(header)
    print("-" * len(header))
    failures = 0
    for (label, build, kwargs, solver, th_stop, ref_it, ref_cost, cost_rtol,
         metric_name, metric, ref_metric, metric_atol) in RUNS:
        times = []
        res = None
        for _ in range(max(1, args.repeat)):
            problem, xs, us = build(**kwargs)
            res = cp.solve(problem, xs, us, solver, maxiter=args.maxiter, th_stop=th_stop)
            times.append(res["solve_time"])
        t = statistics.median(times)
        value = metric(res)
        ok = True
        if ref_it is not None and res["iterations"] != ref_it:
            ok = False
        if ref_cost is not None and not math.isclose(res["cost"], ref_cost, rel_tol=cost_rtol):
            ok = False
        if ref_metric is not None and abs(value - ref_metric) > metric_atol:
            ok = False
        failures += not ok
        print(
            f"{label:<24} {solver:<8} {res['th_stop']:>8.0e} {res['iterations']:>5d} "
            f"{_fmt(ref_it, 'd'):>5} {res['cost']:>15.10f} {_fmt(ref_cost, '.10g'):>13} "
            f"{metric_name:<20} {value:>9.6f} {_fmt(ref_metric, 'g'):>6} "
            f"{1e3 * t:>9.2f} {1e3 * t / max(res['iterations'], 1):>8.3f}  "
            f"{'yes' if ok else 'NO'}{'' if res['converged'] else ' (not converged)'}"
        )
    print(f"\n{len(RUNS) - failures}/{len(RUNS)} runs match the reference values where one is quoted")
    if args.check and failures:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
