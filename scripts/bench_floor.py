#!/usr/bin/env python
"""The floor of an FDDP iteration made of Pinocchio calls from Python, against Crocoddyl.

Each node of an iteration must call Pinocchio a fixed number of times from Python (the
dynamics, their derivatives, the Lie-group operations of the state, the frame queries of
the costs); this script times exactly those calls at the states of a solve, sums them over
the horizon and prints the sum beside Crocoddyl's whole FDDP iteration (medians of solves).
Nothing of ddpkit's own work (numpy, the compiled kernels) is in the floor: it is what any
library calling Pinocchio's Python bindings node by node pays.

    python scripts/bench_floor.py [--repeat 7]

Crocoddyl is optional (`pip install crocoddyl==3.2.1 pin==4.0.0`).
"""

import argparse
import os
import sys
import timeit
from pathlib import Path

for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import ddpkit as dk  # noqa: E402
from benchmarks import bench  # noqa: E402
from ddpkit import problems  # noqa: E402


def _per_call(fn, number: int = 300, repeat: int = 9) -> float:
    """Seconds per call of fn(), the minimum over repeats."""
    fn()
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def _calls(problem, xs, us) -> list:
    """(pass, call, seconds per iteration) for the Pinocchio calls one FDDP iteration
    makes on ``problem``'s running nodes, timed at the states ``xs``."""
    model = problem.state.pin_model
    data = model.createData()
    nq, nv, N = model.nq, model.nv, problem.N
    info = problem.info
    fid = info.frame_id
    lie = model.nq != model.nv
    qs, vs = xs[:N, :nq], xs[:N, nq:]
    tau = np.zeros(nv)
    M_ref = pin.SE3(np.eye(3), np.asarray(info.target, dtype=float))
    rows = []

    def add(stage, name, fn):  # N times the mean over three nodes of a call's time
        per_node = [_per_call(lambda: fn(i)) for i in (0, N // 2, N - 1)]
        rows.append((stage, name, N * float(np.mean(per_node))))

    def placement(i):
        pin.forwardKinematics(model, data, qs[i], vs[i])
        return pin.updateFramePlacement(model, data, fid)

    oMf = [placement(i) for i in range(N)]
    add("forward", "crba", lambda i: pin.crba(model, data, qs[i], pin.Convention.WORLD))
    add("forward", "nonLinearEffects", lambda i: pin.nonLinearEffects(model, data, qs[i], vs[i]))
    add("forward", "updateFramePlacement", lambda i: pin.updateFramePlacement(model, data, fid))
    if lie:
        add("forward", "difference (feedback)", lambda i: pin.difference(model, qs[i], qs[i]))
        add("forward", "integrate (step)", lambda i: pin.integrate(model, qs[i], vs[i]))
        add("forward", "difference (state cost)", lambda i: pin.difference(model, qs[0], qs[i]))
    if info.frame == "base_link":  # the quadrotor's placement cost: log6(M_ref^-1 oMf)
        add("forward", "SE3.actInv", lambda i: M_ref.actInv(oMf[i]))
        add("forward", "log6", lambda i: pin.log6(oMf[i]))
    add("calc_diff", "computeABADerivatives",
        lambda i: pin.computeABADerivatives(model, data, qs[i], vs[i], tau))
    frame = pin.LOCAL if info.frame == "base_link" else pin.LOCAL_WORLD_ALIGNED
    add("calc_diff", "getFrameJacobian", lambda i: pin.getFrameJacobian(model, data, fid, frame))
    if info.frame == "base_link":
        add("calc_diff", "Jlog6", lambda i: pin.Jlog6(oMf[i]))
    if lie:
        add("calc_diff", "dIntegrate", lambda i: pin.dIntegrate(model, qs[i], vs[i]))
        add("calc_diff", "dDifference", lambda i: pin.dDifference(model, qs[0], qs[i], pin.ARG1))
        add("gaps", "difference", lambda i: pin.difference(model, qs[i], qs[i]))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7,
                        help="solves of each library timed after a warm-up (default 7)")
    args = parser.parse_args(argv)
    croc, _ = bench._crocoddyl()
    for name in ("quadrotor", "panda_reaching"):
        problem = getattr(problems, name)()
        result = dk.FDDP(problem).solve(maxiter=3)
        rows = _calls(problem, result.xs, result.us)
        floor = sum(t for _, _, t in rows)
        # Both libraries' FDDP from the reference guess, interleaved as in ddpkit bench.
        xs, us = np.tile(problem.x0, (problem.N + 1, 1)), problem.initial_us()
        cproblem = None
        if croc is not None:
            from benchmarks import crocoddyl_problems

            cproblem = getattr(crocoddyl_problems, name)()[0]
        sides = bench._scaling_sides(problem, cproblem, xs, us, croc, bench.MAXITER)
        bench._interleaved({name: sides}, args.repeat)
        medians = [side.median("per_iteration") for side in sides]
        ours, croc_t = medians[0], medians[1] if len(medians) > 1 else float("nan")
        print(f"\n=== {name}: the Pinocchio calls of one FDDP iteration (N = {problem.N}), "
              f"from Python ===")
        for stage, call, t in rows:
            print(f"  {stage:<10}{call:<26}{1e3 * t:8.3f} ms")
        print(f"  {'total':<36}{1e3 * floor:8.3f} ms")
        print(f"  ddpkit's whole FDDP iteration (median of {args.repeat}, interleaved with "
              f"Crocoddyl's): {1e3 * ours:.3f} ms")
        if np.isfinite(croc_t):
            print(f"  Crocoddyl's whole FDDP iteration (median of {args.repeat}): "
                  f"{1e3 * croc_t:.3f} ms; the calls alone are {floor / croc_t:.2f}x of it, "
                  f"ddpkit's iteration {ours / croc_t:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
