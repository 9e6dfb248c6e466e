"""MPC on the Panda: the hand tracks a target moving on a circle.

Between control steps the target moves along a circle in the y-z plane in front of the
robot; the MPC (default horizon N = 30 nodes of 10 ms) sees it by the reassignment of the
``p_ref`` of the "hand" cost terms (ResidualFrameTranslation) of the running and terminal
models, and re-solves from each measured state. The whole horizon aims at the target's
current position (no prediction of its motion), so the hand lags behind it; ``--lead``
aims it at the target's position that many seconds ahead instead (the circle is known).

The control period is the plant's time step, ``--control-dt`` (default: the nodes' dt).
A shorter one than the nodes' (mim-solvers' iiwa MPC: 10 nodes of 50 ms at 500 Hz) keeps
the horizon in place between steps (``MPC(shift=False)``): the previous plan, a control
step later, is a closer warm start than the plan shifted by a whole node.

    python scripts/mpc_panda.py [--steps 400] [--solver fddp] [--rti] [--plot FILE]
    python scripts/mpc_panda.py --horizon 10 --dt 0.05 --control-dt 0.002   # 500 Hz
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only cost
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

import ddpkit as dk  # noqa: E402
from ddpkit.control.mpc import MPC  # noqa: E402
from ddpkit.problems import frame_position  # noqa: E402
from ddpkit.control.simulation import simulate_closed_loop  # noqa: E402

SOLVERS = {"ilqr": dk.ILQR, "ddp": dk.DDP, "fddp": dk.FDDP, "boxddp": dk.BoxDDP,
           "boxfddp": dk.BoxFDDP}
CENTRE, RADIUS = np.array([0.45, 0.0, 0.45]), 0.15


def circle(t: float, period: float) -> np.ndarray:
    """The target at time t: on the circle of RADIUS around CENTRE in the y-z plane (its
    start, fixed, for a period of 0)."""
    phase = 2 * np.pi * t / period if period else 0.0
    return CENTRE + RADIUS * np.array([0.0, np.cos(phase), np.sin(phase)])


def set_target(problem: dk.ShootingProblem, target: np.ndarray) -> None:
    """Move the reference of every "hand" cost term of the problem's models to target."""
    models = {id(m): m for m in [*problem.running_models, problem.terminal_model]}
    for model in models.values():
        model.differential.costs.terms["hand"].residual.p_ref = target
    problem.info.target = target


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=None,
                        help="control steps (default: 4 s of them)")
    parser.add_argument("--solver", choices=sorted(SOLVERS), default="fddp")
    parser.add_argument("--rti", action="store_true",
                        help="real-time iteration (prepare/feedback) instead of step()")
    parser.add_argument("--maxiter", type=int, default=2, help="iterations per step")
    parser.add_argument("--horizon", type=int, default=30, help="nodes N of the horizon")
    parser.add_argument("--dt", type=float, default=0.01, help="time step of a node (s)")
    parser.add_argument("--control-dt", type=float, default=None,
                        help="control period, the plant's time step (s; default: --dt)")
    parser.add_argument("--period", type=float, default=4.0,
                        help="of the circle (s); 0: a fixed target")
    parser.add_argument("--lead", type=float, default=0.0,
                        help="aim at the target's position this many seconds ahead")
    parser.add_argument("--plot", metavar="FILE", help="PNG of the tracking error")
    args = parser.parse_args(argv)

    problem = dk.problems.panda_reaching(target=circle(args.lead, args.period), N=args.horizon,
                                         dt=args.dt, bounded=args.solver.startswith("box"))
    task = problem.running_models[0]
    dt = args.dt if args.control_dt is None else args.control_dt
    plant = task if dt == args.dt else type(task)(task.differential, dt)
    steps = round(4.0 / dt) if args.steps is None else args.steps
    mpc = MPC(problem, SOLVERS[args.solver], maxiter=args.maxiter, shift=dt >= args.dt)
    first = mpc.solver.solve(maxiter=100)  # start from a converged plan to the first target
    mpc.reset(first.xs, first.us)
    run = simulate_closed_loop(
        mpc, plant, problem.x0, steps, rti=args.rti, progress=False,
        before_step=lambda t, mpc: set_target(problem, circle(t * dt + args.lead, args.period)))
    targets = np.array([circle(t * dt, args.period) for t in range(steps)])
    hand = np.array([frame_position(problem, x) for x in run.xs[:-1]])
    errors = np.linalg.norm(hand - targets, axis=1)
    times, iterations, latencies = run.solve_times, run.iterations, run.latencies
    errors, times = 1e3 * errors, 1e3 * times

    mode = "RTI (1 iteration, prepare/feedback)" if args.rti else f"maxiter {args.maxiter}"
    per_step = "per step (preparation)" if args.rti else "per step"
    speed = 2 * np.pi * RADIUS / args.period if args.period else 0.0
    control = "" if dt == args.dt else f", control every {1e3 * dt:g} ms (horizon kept)"
    target = (f"target on a circle of radius {RADIUS} m, period {args.period:g} s "
              f"({speed:.3f} m/s), aimed {args.lead:g} s ahead" if speed
              else f"a fixed target {np.round(circle(0.0, 0.0), 3).tolist()} m")
    print(f"MPC Panda, {type(mpc.solver).__name__}, {mode}, horizon {args.horizon} x "
          f"{1e3 * args.dt:g} ms{control}; {target}")
    print("  time (s)  tracking error (mm)")
    for t in range(0, steps, max(steps // 10, 1)):
        print(f"  {t * dt:8.2f}  {errors[t]:8.1f}")
    settled = errors[min(steps // 4, steps - 1):]
    print(f"  after the first quarter: mean {settled.mean():.1f} mm, max {settled.max():.1f}"
          " mm" + (f" (the target moves that far in {settled.mean() / speed:.0f} ms)"
                   if speed else f", at the end {errors[-1]:.1f} mm"))
    median = np.median(times)
    print(f"  {per_step}: {np.mean(iterations):.2f} iterations, {median:.2f} ms median "
          f"({1e3 / median:.0f} Hz), {np.percentile(times, 95):.2f} ms 95th percentile"
          + (f"; feedback {1e6 * np.median(latencies):.1f} us median" if args.rti else ""))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        hand, targets = np.array(hand), np.array(targets)
        fig, (ax_e, ax_p) = plt.subplots(1, 2, figsize=(9, 3.6))
        ax_e.plot(dt * np.arange(steps), errors)
        ax_e.set_xlabel("time (s)")
        ax_e.set_ylabel("tracking error (mm)")
        ax_e.grid(alpha=0.3)
        ax_p.plot(targets[:, 1], targets[:, 2], "--", label="target")
        ax_p.plot(hand[:, 1], hand[:, 2], label="hand")
        ax_p.set_xlabel("y (m)")
        ax_p.set_ylabel("z (m)")
        ax_p.set_aspect("equal")
        ax_p.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
        print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
