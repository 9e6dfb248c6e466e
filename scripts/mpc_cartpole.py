"""MPC on the cart-pole: swing up from hanging, balance, recover from a push on the pole.

The plant's pole is 20% heavier than the model's (CartPoleModel(m=0.12) against 0.1); the
MPC re-solves a 2 s horizon (N = 100 at 20 ms) from each measured state, warm-started from
its shifted previous solution. For comparison, the open-loop plan of one solve (swing up
in 2 s, then hold upright to the end of the run) is played without feedback under the
same push.

    python scripts/mpc_cartpole.py [--steps 400] [--solver fddp] [--rti] [--plot FILE]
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
from ddpkit.control.simulation import simulate_closed_loop  # noqa: E402

SOLVERS = {"ilqr": dk.ILQR, "ddp": dk.DDP, "fddp": dk.FDDP, "boxddp": dk.BoxDDP,
           "boxfddp": dk.BoxFDDP}
DT, HORIZON = 0.02, 100  # 2 s
HANGING = np.array([0.0, np.pi, 0.0, 0.0])


def wrap(theta):
    """Angles in (-pi, pi]: 0 is upright."""
    return np.angle(np.exp(1j * np.asarray(theta)))


def open_loop_plan(steps: int, u_bound: float | None) -> np.ndarray:
    """Controls of one solve over the whole run: swing up in 2 s, then stay upright (the
    swing-up's terminal weights on every later node), started from the converged 2 s
    swing-up followed by rest at its end (from zero controls FDDP stalls on this long,
    unstable problem)."""
    swing = dk.problems.cartpole_swingup(N=HORIZON, x0=HANGING, u_bound=u_bound)
    first = dk.FDDP(swing, tol_grad=1e-8).solve(maxiter=300)
    if steps <= HORIZON:
        return first.us[:steps]
    running = swing.running_models[0]
    hold = dk.CartPoleModel(dt=DT, Q=swing.terminal_model.Q, R=running.R,
                            u_lb=running.u_lb, u_ub=running.u_ub)
    rest = steps - HORIZON
    problem = dk.ShootingProblem(HANGING, [running] * HORIZON + [hold] * rest,
                                 swing.terminal_model)
    init_xs = np.vstack([first.xs, np.tile(first.xs[-1], (rest, 1))])
    init_us = np.vstack([first.us, np.zeros((rest, 1))])
    return dk.FDDP(problem, tol_grad=1e-8).solve(init_xs, init_us, maxiter=300).us


def play(model: dk.CartPoleModel, us: np.ndarray, disturbance) -> np.ndarray:
    """States of ``us`` played open loop on ``model`` from hanging, under ``disturbance``."""
    data, xs = model.create_data(), np.empty((len(us) + 1, 4))
    xs[0] = HANGING
    for t, u in enumerate(us):
        model.calc(data, xs[t], u)
        xs[t + 1] = data.xnext + disturbance(t, data.xnext)
    return xs


def plot(path: str, run, plans: dict, push_step: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = DT * np.arange(len(run.xs))
    fig, (ax_th, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    ax_th.plot(t, np.abs(wrap(run.xs[:, 1])), label="MPC (closed loop)")
    for label, xs in plans.items():
        ax_th.plot(t, np.abs(wrap(xs[:, 1])), "--", lw=1, label=label)
    ax_u.plot(t[:-1], run.us[:, 0], color="C0")
    for ax in (ax_th, ax_u):
        ax.axvline(DT * (push_step + 1), color="k", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    ax_th.set_ylabel("|angle from upright| (rad)")
    ax_th.legend(fontsize=8, loc="upper right")
    ax_u.set_ylabel("cart force u (N)")
    ax_u.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"plot: {path}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="control steps of 20 ms")
    parser.add_argument("--solver", choices=sorted(SOLVERS), default="fddp")
    parser.add_argument("--rti", action="store_true",
                        help="real-time iteration (prepare/feedback) instead of step()")
    parser.add_argument("--maxiter", type=int, default=3, help="iterations per step")
    parser.add_argument("--push", type=float, default=2.0,
                        help="the push: pole angular velocity impulse (rad/s)")
    parser.add_argument("--push-step", type=int, default=200)
    parser.add_argument("--u-bound", type=float, default=None,
                        help="|u| <= bound (default: 20 N for the box solvers, else none)")
    parser.add_argument("--plot", metavar="FILE", help="PNG of angle and force")
    args = parser.parse_args(argv)
    if not 0 <= args.push_step < args.steps:
        parser.error("--push-step must fall inside the run")
    u_bound = args.u_bound
    if u_bound is None and args.solver.startswith("box"):
        u_bound = 20.0

    plant = dk.CartPoleModel(dt=DT, m=0.12)  # the pole is 20% heavier than modelled
    push_step, push_dx = args.push_step, np.array([0.0, 0.0, 0.0, args.push])

    def push(t, x):
        return push_dx if t == push_step else np.zeros(4)

    problem = dk.problems.cartpole_swingup(N=HORIZON, x0=HANGING, u_bound=u_bound)
    mpc = MPC(problem, SOLVERS[args.solver], maxiter=args.maxiter)
    run = simulate_closed_loop(mpc, plant, HANGING, args.steps, disturbance=push,
                               rti=args.rti)
    theta = wrap(run.xs[:, 1])
    after = np.abs(theta[push_step + 1:])
    upright = np.flatnonzero(np.abs(theta) < 0.05)
    times = 1e3 * run.solve_times
    mode = "RTI (1 iteration, prepare/feedback)" if args.rti else f"maxiter {args.maxiter}"
    per_step = "per step (preparation)" if args.rti else "per step"
    print(f"MPC cart-pole, {type(mpc.solver).__name__}, {mode}, horizon {HORIZON * DT:g} s, "
          f"plant pole mass 0.12 (model 0.1), push {args.push:g} rad/s at "
          f"t = {DT * (push_step + 1):.2f} s")
    print(f"  first upright (|theta| < 0.05) at t = "
          f"{DT * upright[0]:.2f} s" if upright.size else "  never upright")
    print(f"  angle before the push {theta[push_step]:+.4f} rad, largest after "
          f"{after.max():.3f} rad, at the end {theta[-1]:+.4f} rad (cart at "
          f"{run.xs[-1, 0]:+.3f} m)")
    print(f"  closed-loop cost {run.cost:.4f}; {per_step}: {run.iterations.mean():.2f} "
          f"iterations, {np.median(times):.2f} ms median, {np.percentile(times, 95):.2f} ms "
          f"95th percentile" + (f"; feedback {1e6 * np.median(run.latencies):.1f} us median"
                                if args.rti else ""))
    outcome = "BALANCES" if abs(theta[-1]) < 0.05 and after.max() < 1.0 else "FALLS"
    print(f"  MPC {outcome}")

    us = open_loop_plan(args.steps, u_bound)
    plans = {}
    for label, model in (("open-loop plan, exact model", dk.CartPoleModel(dt=DT)),
                         ("open-loop plan, plant", plant)):
        for pushed in (False, True):
            xs = play(model, us, push if pushed else lambda t, x: np.zeros(4))
            th = wrap(xs[:, 1])
            fell = np.abs(th[push_step + 1:]).max() > 1.0
            print(f"  {label:<29} {'with' if pushed else 'no':>4} push: angle before the "
                  f"push {th[push_step]:+.4f} rad, at the end {th[-1]:+.3f} rad: "
                  f"{'FALLS' if fell else 'stays up'}")
            if pushed:
                plans[label + " + push"] = xs
    if args.plot:
        plot(args.plot, run, plans, push_step)


if __name__ == "__main__":
    main()
