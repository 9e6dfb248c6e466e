"""MPC on the quadrotor: hold the hover at the target through a lateral gust.

The hector quadrotor starts at rest at its target; the MPC (horizon N = 33 nodes of 30 ms)
re-solves from each measured state. A gust, a horizontal force F in the world frame for
a few control steps, enters through the closed loop's disturbance callback as a velocity
impulse dv = F dt / m on the base. The base velocity in x = [q, v] is expressed in the
base frame, so the world impulse is rotated by R^T (R the base orientation).

The hover holds about 1 mm above the target before the gust: the benchmark's control cost
pulls the thrusts toward zero, and each 1 s plan climbs a few mm to cut the thrust on
its last node. ``--hover-reference`` references the control cost to the hover thrusts
instead, which removes that offset.

    python scripts/mpc_quadrotor.py [--steps 200] [--solver fddp] [--rti] [--plot FILE]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only cost
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import ddpkit as dk  # noqa: E402
from ddpkit.control.mpc import MPC  # noqa: E402
from ddpkit.control.simulation import simulate_closed_loop  # noqa: E402

SOLVERS = {"ilqr": dk.ILQR, "ddp": dk.DDP, "fddp": dk.FDDP, "boxddp": dk.BoxDDP,
           "boxfddp": dk.BoxFDDP}
TARGET = (1.0, 0.0, 1.0)


def gust(force_world: np.ndarray, start: int, length: int, dt: float, mass: float):
    """The disturbance callback of a constant world-frame force on the base during the
    steps start .. start+length-1: the base velocity impulse F dt / m, in the base frame."""
    dv_world = np.asarray(force_world, dtype=float) * dt / mass
    dx = np.zeros(12)

    def disturbance(t, x):
        if not start <= t < start + length:
            return np.zeros(12)
        R = pin.XYZQUATToSE3(x[:7]).rotation
        dx[6:9] = R.T @ dv_world  # the linear velocity of x is in the base frame
        return dx.copy()

    return disturbance


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="control steps of 30 ms")
    parser.add_argument("--solver", choices=sorted(SOLVERS), default="fddp")
    parser.add_argument("--rti", action="store_true",
                        help="real-time iteration (prepare/feedback) instead of step()")
    parser.add_argument("--maxiter", type=int, default=3, help="iterations per step")
    parser.add_argument("--force", type=float, default=3.0,
                        help="the gust: a force along the world y axis (N)")
    parser.add_argument("--gust-start", type=int, default=50, help="first step of the gust")
    parser.add_argument("--gust-steps", type=int, default=10, help="its length in steps")
    parser.add_argument("--hover-reference", action="store_true",
                        help="control cost relative to the hover thrusts (not zero)")
    parser.add_argument("--plot", metavar="FILE", help="PNG of the position error")
    args = parser.parse_args(argv)
    end = args.gust_start + args.gust_steps
    if not 0 < args.gust_start < end < args.steps:
        parser.error("the gust must start after step 0 and end before the last step")

    problem = dk.problems.quadrotor(target=TARGET, bounded=args.solver.startswith("box"))
    dt, N = problem.info.dt, problem.N
    mass = pin.computeTotalMass(problem.info.robot_model)
    x0 = problem.state.zero()
    x0[:3] = TARGET  # at rest at the target, level
    problem.x0 = x0
    if args.hover_reference:
        problem.running_models[0].differential.costs.terms["control"].residual.u_ref = (
            problem.info.quasi_static)
    mpc = MPC(problem, SOLVERS[args.solver], maxiter=args.maxiter)
    first = mpc.solver.solve([x0] * (N + 1), [problem.info.quasi_static] * N, maxiter=100)
    mpc.reset(first.xs, first.us)  # start from the converged hover
    force = np.array([0.0, args.force, 0.0])
    run = simulate_closed_loop(mpc, problem.running_models[0], x0, args.steps, rti=args.rti,
                               disturbance=gust(force, args.gust_start, args.gust_steps, dt,
                                                mass), progress=False)
    xs, stats, latencies = run.xs, run.stats, run.latencies
    position = xs[:, :3] - np.array(TARGET)
    error = 1e3 * np.linalg.norm(position, axis=1)
    times = 1e3 * np.array([s.time for s in stats])
    iterations = np.array([s.iterations for s in stats])
    # The disturbance of step t changes the state t+1.
    before, during = error[:args.gust_start + 1], error[args.gust_start + 1:end + 1]
    after = error[end + 1:]
    tilt = np.degrees([np.arccos(np.clip(pin.XYZQUATToSE3(x[:7]).rotation[2, 2], -1, 1))
                       for x in xs])

    mode = "RTI (1 iteration, prepare/feedback)" if args.rti else f"maxiter {args.maxiter}"
    per_step = "per step (preparation)" if args.rti else "per step"
    print(f"MPC quadrotor, {type(mpc.solver).__name__}, {mode}, horizon {N} x "
          f"{1e3 * dt:g} ms, mass {mass:.3f} kg; gust {args.force:g} N along y for "
          f"{args.gust_steps} steps from t = {dt * (args.gust_start + 1):.2f} s "
          f"(impulse {args.force * args.gust_steps * dt / mass:.3f} m/s)")
    print(f"  position error before the gust: max {before.max():.2f} mm")
    print(f"  during the gust: at its end {during[-1]:.1f} mm, max tilt "
          f"{tilt[args.gust_start + 1:end + 1].max():.1f} deg")
    peak = int(np.argmax(after))
    settle = np.flatnonzero(after > 10.0)
    print(f"  after the gust: max {after.max():.1f} mm at t = "
          f"{dt * (end + 1 + peak):.2f} s, under 10 mm from t = "
          f"{dt * (end + 2 + settle[-1]) if settle.size else dt * (end + 1):.2f} s, "
          f"{error[-1]:.2f} mm at the end (t = {dt * args.steps:.2f} s)")
    print(f"  {per_step}: {iterations.mean():.2f} iterations, {np.median(times):.1f} ms "
          f"median, {np.percentile(times, 95):.1f} ms 95th percentile"
          + (f"; feedback {1e6 * np.median(latencies):.1f} us median" if args.rti
             else ""))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = dt * np.arange(args.steps + 1)
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for i, axis in enumerate("xyz"):
            ax.plot(t, 1e3 * position[:, i], label=f"{axis} error")
        ax.axvspan(dt * (args.gust_start + 1), dt * (end + 1), color="k", alpha=0.1,
                   label="gust")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("position error (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
        print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
