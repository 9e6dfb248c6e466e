#!/usr/bin/env python
"""The time of one MPC step on the Panda, ddpkit against Crocoddyl, in one closed loop each.

The hand tracks a target moving on a circle (scripts/mpc_panda.py) under a horizon of
``--horizon`` nodes of ``--dt`` s, ``--maxiter`` FDDP iterations per control step and a
control period of ``--control-dt`` s (default: mim-solvers' iiwa MPC, 10 x 50 ms, 500 Hz).
Each controller runs its own closed loop on the same plant (the ddpkit model at the
control period); the steps alternate between them, so that both see the same machine
load. Timed: the solve after the measurement (ddpkit's ``MPC.step``; Crocoddyl's
``solver.solve`` from the previous plan with the measured state first, as ddpkit warm
starts), wall and thread CPU time. A control period shorter than a node keeps the horizon
in place between steps (``MPC(shift=False)``; Crocoddyl's guess is not shifted either).

``ddpkit (maxiter + 1)`` is ddpkit with the last iterate of every step linearised and
tested as well (``solve(check_last=True)``, what a step did before): the same controls,
one more linearisation and backward pass per step.

    python scripts/bench_mpc.py [--steps 1000] [--horizon 10] [--dt 0.05]
                                [--control-dt 0.002] [--maxiter 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "OMP_THREAD_LIMIT"):
    os.environ.setdefault(var, "1")  # small matrices: threads only cost
ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "scripts")]

import numpy as np  # noqa: E402

import ddpkit as dk  # noqa: E402
from ddpkit.control.mpc import MPC  # noqa: E402
from ddpkit.problems import frame_position  # noqa: E402
from mpc_panda import circle, set_target  # noqa: E402


class Ddpkit:
    """ddpkit's MPC on the Panda problem; ``check_last`` forces the full stop test."""

    def __init__(self, args, check_last: bool = False) -> None:
        self.problem = dk.problems.panda_reaching(target=circle(0.0, args.period),
                                                  N=args.horizon, dt=args.dt)
        self.mpc = MPC(self.problem, dk.FDDP, maxiter=args.maxiter,
                       shift=args.control_dt >= args.dt)
        first = self.mpc.solver.solve(maxiter=100)
        self.mpc.reset(first.xs, first.us)
        if check_last:
            solve = self.mpc.solver.solve
            self.mpc.solver.solve = lambda **kw: solve(**{**kw, "check_last": True})

    def step(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        set_target(self.problem, target)
        return self.mpc.step(x)


class Crocoddyl:
    """Crocoddyl's FDDP on the same problem (benchmarks/crocoddyl_problems.py), warm
    started as ddpkit's MPC: the previous plan, shifted by a node when a control step
    lasts one, with the measured state first."""

    def __init__(self, args) -> None:
        import crocoddyl

        from benchmarks.crocoddyl_problems import panda_reaching

        self.problem, xs, us = panda_reaching(N=args.horizon, dt=args.dt)
        self.problem.nthreads = 1
        self.goal = self.problem.runningModels[0].differential.costs.costs["goal"].cost
        self.goal.residual.reference = circle(0.0, args.period)
        self.solver = crocoddyl.SolverFDDP(self.problem)
        self.solver.solve(xs, us, 100, False)
        self.maxiter, self.shift = args.maxiter, args.control_dt >= args.dt

    def step(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        self.goal.residual.reference = target  # the running and terminal goal: one cost
        xs, us = list(self.solver.xs), list(self.solver.us)
        if self.shift:
            xs, us = xs[1:] + xs[-1:], us[1:] + us[-1:]
        xs[0] = x
        self.problem.x0 = x
        self.solver.solve(xs, us, self.maxiter, False)
        return np.array(self.solver.us[0])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="control steps")
    parser.add_argument("--horizon", type=int, default=10, help="nodes N of the horizon")
    parser.add_argument("--dt", type=float, default=0.05, help="time step of a node (s)")
    parser.add_argument("--control-dt", type=float, default=0.002,
                        help="control period, the plant's time step (s)")
    parser.add_argument("--maxiter", type=int, default=2, help="FDDP iterations per step")
    parser.add_argument("--period", type=float, default=4.0, help="of the circle (s)")
    args = parser.parse_args(argv)

    controllers = {"ddpkit": Ddpkit(args), "ddpkit (maxiter + 1)": Ddpkit(args, True)}
    try:
        controllers["Crocoddyl"] = Crocoddyl(args)
    except ImportError as exc:
        print(f"Crocoddyl not measured: {exc}")
    reference = controllers["ddpkit"].problem
    task = reference.running_models[0]
    plant = type(task)(task.differential, args.control_dt)
    data = plant.create_data()
    xs = {name: np.empty((args.steps + 1, reference.nx)) for name in controllers}
    wall = {name: np.empty(args.steps) for name in controllers}
    cpu = {name: np.empty(args.steps) for name in controllers}
    for name in controllers:
        xs[name][0] = reference.x0
    for t in range(args.steps):
        target = circle(t * args.control_dt, args.period)
        for name, controller in controllers.items():
            x = xs[name][t]
            start, start_cpu = time.perf_counter(), time.thread_time()
            u = controller.step(x, target)
            wall[name][t] = time.perf_counter() - start
            cpu[name][t] = time.thread_time() - start_cpu
            plant.calc(data, x, u)
            xs[name][t + 1] = data.xnext

    settled = slice(args.steps // 4, args.steps)
    targets = np.array([circle(t * args.control_dt, args.period) for t in range(args.steps)])
    print(f"MPC step on the Panda: horizon {args.horizon} x {1e3 * args.dt:g} ms, FDDP "
          f"{args.maxiter} iterations per step, control every {1e3 * args.control_dt:g} "
          f"ms, {args.steps} steps (medians and 95th percentiles in ms; tracking error "
          "after the first quarter)")
    print("| controller | wall median | wall p95 | CPU median | CPU p95 | rate (wall median) "
          "| tracking error mean (mm) |")
    print("|---|---|---|---|---|---|---|")
    for name in controllers:
        w, c = 1e3 * wall[name], 1e3 * cpu[name]
        hand = np.array([frame_position(reference, x) for x in xs[name][:-1]])
        error = 1e3 * np.linalg.norm(hand - targets, axis=1)[settled].mean()
        print(f"| {name} | {np.median(w):.3f} | {np.percentile(w, 95):.3f} | "
              f"{np.median(c):.3f} | {np.percentile(c, 95):.3f} | "
              f"{1e3 / np.median(w):.0f} Hz | {error:.1f} |")
    same = np.array_equal(xs["ddpkit"], xs["ddpkit (maxiter + 1)"])
    print(f"ddpkit and ddpkit (maxiter + 1) closed loops identical: {same}")


if __name__ == "__main__":
    main()
