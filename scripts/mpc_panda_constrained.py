#!/usr/bin/env python
"""Constrained MPC on the Panda: the hand tracks a target on a circle that dips below a
table, while staying above it, within the joint position and velocity limits.

The target moves on a circle of radius 0.15 m around (0.45, 0, 0.45) in the y-z plane
(as scripts/mpc_panda.py); the table is the plane z = ``--plane`` (0.4 m), which cuts the
lower part of the circle. The horizon (N = 30 nodes of 10 ms) carries, at every node,
``problems.panda_limits``' constraints: joint position and velocity limits and the hand
above the plane. AugLagDDP's real-time iteration (MPC.prepare / MPC.feedback: one
linearisation, one backward pass and one policy step per control step, on the augmented
Lagrangian of the multipliers of a first converged solve, shifted with the horizon, at a
moderate penalty ``--rho``) runs at 100 Hz on the model itself as the plant. (A stiff
penalty, 1e4 and more, makes the one-step iteration chatter between active sets; a
multiplier step per control step lets the multipliers of the horizon's last nodes, where
the terminal cost pulls the hand into the table, grow without bound.)

Printed: the hand's height over the run (the smallest, and how far below the plane it
ever went), the tracking error, the time of each control step (preparation + feedback:
it must stay under the 10 ms period) and, for comparison, the same MPC with FDDP, which
ignores the constraints and dips below the table.

    python scripts/mpc_panda_constrained.py [--steps 400] [--plane 0.4] [--period 4]
"""

from __future__ import annotations

import argparse
import time
import warnings

import _tables  # noqa: F401  (single-threaded BLAS, the repository on sys.path)
import numpy as np

import ddpkit as dk
from ddpkit.control.mpc import MPC
from ddpkit.problems import frame_position

from mpc_panda import CENTRE, RADIUS, circle, set_target  # the same moving target

PERIOD_MS = 10.0


def closed_loop(mpc: MPC, problem: dk.ShootingProblem, steps: int, period: float):
    """The real-time iteration on the model itself as the plant: (states, wall and CPU
    seconds of each control step (preparation + feedback), flagged steps)."""
    dt = problem.info.dt
    plant, data = problem.running_models[0], problem.running_models[0].create_data()
    xs = np.empty((steps + 1, problem.nx))
    xs[0] = problem.x0
    wall, cpu, flagged = np.empty(steps), np.empty(steps), 0
    for t in range(steps):
        set_target(problem, circle(t * dt, period))
        w, c = time.perf_counter(), time.process_time()
        mpc.prepare(xs[t])
        u = mpc.feedback(xs[t])
        wall[t], cpu[t] = time.perf_counter() - w, time.process_time() - c
        flagged += mpc.last_stats.flagged
        plant.calc(data, xs[t], u)
        xs[t + 1] = data.xnext
    return xs, wall, cpu, flagged


def run(solver_class, args) -> dict:
    """The closed loop of ``solver_class``'s real-time iteration; what it printed about."""
    problem = dk.problems.panda_limits(plane=args.plane, target=circle(0.0, args.period),
                                       N=args.horizon)
    dt = problem.info.dt
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # FDDP: "constraints ignored", the point here
        mpc = MPC(problem, solver_class, maxiter=args.maxiter)
    first = mpc.solver.solve(maxiter=200)  # a converged plan (and multipliers) to start
    mpc.reset(first.xs, first.us)
    if mpc.solver.handles_constraints:
        mpc.solver.set_penalty(args.rho)  # the real-time iteration's penalty
    xs, wall, cpu, flagged = closed_loop(mpc, problem, args.steps, args.period)
    hand = np.array([frame_position(problem, x) for x in xs])
    targets = np.array([circle(t * dt, args.period) for t in range(args.steps + 1)])
    model = problem.state.pin_model
    q, v = xs[:, :model.nq], xs[:, model.nq:]
    joint = max(float(np.max(q - model.upperPositionLimit)),
                float(np.max(model.lowerPositionLimit - q)),
                float(np.max(np.abs(v) - model.velocityLimit)))
    return dict(name=solver_class.__name__, lowest=float(hand[:, 2].min()),
                below=max(0.0, args.plane - float(hand[:, 2].min())), joint=joint,
                error=1e3 * np.linalg.norm(hand - targets, axis=1)[args.steps // 4:],
                wall_ms=1e3 * wall, cpu_ms=1e3 * cpu, flagged=flagged,
                converged=first.converged)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="control steps of 10 ms")
    parser.add_argument("--plane", type=float, default=0.4, help="table height (m)")
    parser.add_argument("--period", type=float, default=4.0, help="of the circle (s)")
    parser.add_argument("--horizon", type=int, default=30, help="nodes N of 10 ms")
    parser.add_argument("--maxiter", type=int, default=2, help="budget of a recovery")
    parser.add_argument("--rho", type=float, default=1e3,
                        help="AugLagDDP's penalty in the real-time iteration (1e3)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    rows = [run(dk.AugLagDDP, args), run(dk.FDDP, args)]
    print(f"MPC Panda, real-time iteration at {1e3 / PERIOD_MS:.0f} Hz, horizon "
          f"{args.horizon} x {PERIOD_MS:g} ms, {args.steps} steps; the target circles "
          f"(radius {RADIUS} m, period {args.period:g} s) down to z = "
          f"{CENTRE[2] - RADIUS:.2f} m, the table at z = {args.plane:g} m")
    print(f"  {'solver':<10} {'lowest hand z':>13} {'below table':>12} {'joint limits':>13} "
          f"{'error mean/max':>15} {'step CPU median/p95':>20} {'step wall median/p95':>21} "
          f"{'flagged':>8}")
    for r in rows:
        cpu, wall = r["cpu_ms"], r["wall_ms"]
        print(f"  {r['name']:<10} {r['lowest']:>13.4f} {1e3 * r['below']:>9.2f} mm "
              f"{r['joint']:>+13.3f} {r['error'].mean():>6.1f} / {r['error'].max():<5.1f}mm "
              f"{np.median(cpu):>9.2f} / {np.percentile(cpu, 95):<5.2f}ms "
              f"{np.median(wall):>9.2f} / {np.percentile(wall, 95):<5.2f}ms {r['flagged']:>6d}")
    constrained = rows[0]
    fast = np.percentile(constrained["cpu_ms"], 95) <= PERIOD_MS
    print("  (joint limits: the largest excess over a position or velocity limit, negative "
          "when within; a step is prepare + feedback, CPU time is the process's (the "
          "machine may be shared); both start from a converged plan, whose solve is not "
          f"timed; AugLagDDP's real-time iteration keeps that solve's multipliers, shifted "
          f"with the horizon, at the penalty rho = {args.rho:g})")
    print(f"target: AugLagDDP's control step within {PERIOD_MS:g} ms of CPU (95th "
          "percentile) -> " + ("PASS" if fast else "FAIL")
          + f"; total {time.perf_counter() - start:.0f} s")
    return 0 if fast else 1


if __name__ == "__main__":
    raise SystemExit(main())
