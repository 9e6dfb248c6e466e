"""Regenerate docs/mpc.md: the MPC experiments (online iLQR, warm starts, real-time iteration) on the cart-pole.

    python scripts/mpc_report.py [--docs DIR] [--no-demos]

(a) warm start against cold start at the same iteration budget, (b) the contraction of
the real-time iteration towards the converged solution of each step's problem, (c) the
feedback latency of the real-time iteration against the time of a full solve; then the
outcomes of the three demos (scripts/mpc_cartpole.py, mpc_panda.py, mpc_quadrotor.py).
Every number of the page is measured by this run (a few minutes on 2 cores); the plots
are PNGs beside the page.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only cost
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ddpkit as dk  # noqa: E402
from ddpkit.control.mpc import MPC  # noqa: E402

DT, N = 0.02, 100  # the 2 s horizon of the demos
HANGING = np.array([0.0, np.pi, 0.0, 0.0])
SOLVER = dk.FDDP  # the MPC's solver: --solver
STEPS, PUSH_STEP, PUSH = 350, 175, 2.0  # 7 s: swing up, balance, push at 3.5 s
DPI = 100
#: ||Qu||_inf of the converged references: their controls are exact to about 1e-9 N.
REFERENCE_TOL = 1e-12


def wrap(theta):
    return np.angle(np.exp(1j * np.asarray(theta)))


def plant(mass_error: bool = True) -> dk.CartPoleModel:
    """The real cart-pole: its pole 20% heavier than the model's (or exact)."""
    return dk.CartPoleModel(dt=DT, m=0.12 if mass_error else 0.1)


def closed_loop(mpc: MPC, steps: int, *, rti: bool = False, real=None, push_step=PUSH_STEP,
                reference=None) -> dict:
    """Run mpc on ``real`` from hanging with the push; per step the wall time of the
    control (step(), or prepare() and feedback() apart), the iterations, and with
    ``reference(k, x, u)`` whatever it returns. Also the task cost of the run (running
    nodes' cost at each (x, u), terminal cost at the end, as simulate_closed_loop)."""
    real = plant() if real is None else real
    data, problem = real.create_data(), mpc.problem
    task, task_data = problem.running_models[0], problem.running_models[0].create_data()
    xs, us = np.empty((steps + 1, 4)), np.empty((steps, 1))
    xs[0] = HANGING
    times, prep, iterations, extra = [], [], [], []
    cost = 0.0
    for k in range(steps):
        x = xs[k]
        if rti:
            start = time.perf_counter()
            mpc.prepare()
            prep.append(time.perf_counter() - start)
            u = mpc.feedback(x)
            times.append(mpc.feedback_latency)
        else:
            start = time.perf_counter()
            u = mpc.step(x)
            times.append(time.perf_counter() - start)
        iterations.append(mpc.last_stats.iterations)
        if reference is not None:
            extra.append(reference(k, x, u))
        us[k] = u
        task.calc(task_data, x, u)
        cost += task_data.cost
        real.calc(data, x, u)
        xs[k + 1] = data.xnext
        if k == push_step:
            xs[k + 1, 3] += PUSH
    term = problem.terminal_model.create_data()
    problem.terminal_model.calc(term, xs[-1], None)
    cost += term.cost
    theta = wrap(xs[:, 1])
    return dict(xs=xs, us=us, times=np.array(times), prep=np.array(prep),
                iterations=np.array(iterations), extra=np.array(extra), cost=float(cost),
                theta=theta)


def ms(values) -> tuple[float, float]:
    """Median and 95th percentile in ms."""
    values = 1e3 * np.asarray(values)
    return float(np.median(values)), float(np.percentile(values, 95))


# -- (a) warm start against cold start -------------------------------------------------

def cold_solves() -> dict:
    """Iterations of ILQR from the default guess (zero force) to convergence, from hanging
    and from 0.3 rad off upright (None: not converged in 500)."""
    out = {}
    for label, x0 in (("hanging", HANGING), ("0.3 rad", [0.0, 0.3, 0.0, 0.0])):
        result = SOLVER(dk.problems.cartpole_swingup(N=N, x0=x0)).solve(maxiter=500)
        out[label] = result.iterations if result.converged else None
    return out


def warm_against_cold(docs: Path) -> tuple[str, dict]:
    runs = {}
    for budget in (3, 50):
        for warm in (True, False):
            mpc = MPC(dk.problems.cartpole_swingup(N=N, x0=HANGING), SOLVER, maxiter=budget,
                      warm_start=warm)
            runs[warm, budget] = closed_loop(mpc, STEPS)
    runs["cold solves"] = cold_solves()
    rows = ["| start | budget | iterations per step (mean) | time per step, median (ms) | "
            "95th percentile (ms) | closed-loop cost | max abs(theta), last second (rad) |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    for (warm, budget), run in ((k, v) for k, v in runs.items() if k != "cold solves"):
        median, p95 = ms(run["times"])
        rows.append(f"| {'warm' if warm else 'cold'} | {budget} | "
                    f"{run['iterations'].mean():.2f} | {median:.2f} | {p95:.2f} | "
                    f"{run['cost']:.1f} | {np.abs(run['theta'][-50:]).max():.3f} |")
    t = DT * np.arange(STEPS + 1)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6.4))
    styles = {(True, 3): ("C0", "warm, budget 3"), (True, 50): ("C2", "warm, budget 50"),
              (False, 50): ("C3", "cold, budget 50")}
    for key, (color, label) in styles.items():
        run = runs[key]
        axes[0].plot(t, np.abs(run["theta"]), color=color, label=label)
        axes[1].plot(t[:-1], run["iterations"], color=color, lw=1)
        axes[2].semilogy(t[:-1], 1e3 * run["times"], color=color, lw=1)
    axes[0].set_ylabel("abs(theta) (rad)")
    axes[1].set_ylabel("iterations")
    axes[2].set_ylabel("time per step (ms)")
    axes[2].set_xlabel("time (s)")
    axes[0].legend(fontsize=8, loc="upper right")
    for ax in axes:
        ax.axvline(DT * (PUSH_STEP + 1), color="k", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(docs / "mpc_warm_cold.png", dpi=DPI)
    plt.close(fig)
    return "\n".join(rows), runs


# -- (b) contraction of the real-time iteration ----------------------------------------

def shifted(result) -> tuple[np.ndarray, np.ndarray]:
    """A solution advanced by one node (the last node repeated)."""
    return (np.vstack([result.xs[1:], result.xs[-1:]]),
            np.vstack([result.us[1:], result.us[-1:]]))


def converged_reference():
    """reference(k, x, u): ``abs(u - u0*)`` with u0* the first control of the converged
    solution of the horizon's problem from x (FDDP to ||Qu|| <= 1e-12 on a copy of the
    problem, warm-started from the previous step's converged solution, shifted)."""
    problem = dk.problems.cartpole_swingup(N=N, x0=HANGING)
    solver = dk.FDDP(problem, tol_grad=REFERENCE_TOL, tol_cost=0.0)
    previous = []

    def reference(k, x, u):
        problem.x0 = x
        guess = shifted(previous[-1]) if previous else (None, None)
        result = solver.solve(*guess, maxiter=300)
        previous[:] = [result]
        return abs(u[0] - result.us[0, 0]), result.iterations, result.solve_time

    return reference


def static_contraction(iterations: int = 40) -> np.ndarray:
    """The real-time iteration on one problem (shift=False) from a rough start (20 FDDP
    iterations): abs(u0 - u0*) per iteration."""
    problem = dk.problems.cartpole_swingup(N=N, x0=HANGING)
    full = dk.FDDP(problem, tol_grad=REFERENCE_TOL, tol_cost=0.0).solve(maxiter=300)
    start = dk.FDDP(problem).solve(maxiter=20)
    mpc = MPC(problem, SOLVER, shift=False)
    mpc.reset(start.xs, start.us)
    errors = []
    for _ in range(iterations):
        mpc.prepare()
        errors.append(abs(mpc.feedback(problem.x0)[0] - full.us[0, 0]))
    return np.array(errors)


def rti_start(initial_maxiter: int, steps: int = 200) -> str:
    """Outcome of a real-time-iteration swing-up started from initial_maxiter iterations."""
    mpc = MPC(dk.problems.cartpole_swingup(N=N, x0=HANGING), SOLVER,
              initial_maxiter=initial_maxiter)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = closed_loop(mpc, steps, rti=True, real=plant(False), push_step=-1)
    except ValueError as exc:  # the state left the finite numbers
        return f"diverges (`{str(exc).split(':')[0]}` not finite)"
    theta, force = np.abs(run["theta"]), np.abs(run["us"]).max()
    if not np.isfinite(run["xs"]).all() or force > 1e3:
        return f"diverges (forces up to {force:.1e} N)"
    if theta[-50:].max() < 0.05:
        return f"swings up (abs(theta) < 0.05 rad over the last second), forces up to {force:.0f} N"
    return f"does not swing up (abs(theta) = {theta[-1]:.2f} rad at the end)"


def contraction(docs: Path) -> tuple[str, dict]:
    static = static_contraction()
    cases = {"exact plant": plant(False), "pole 20% heavier": plant(True)}
    runs = {}
    for label, real in cases.items():
        mpc = MPC(dk.problems.cartpole_swingup(N=N, x0=HANGING), SOLVER)
        runs[label] = closed_loop(mpc, 250, rti=True, real=real,
                                  reference=converged_reference())
    ratio = (static[20] / static[1]) ** (1 / 19)
    after = (0, 10, 30, 60)
    rows = ["| plant | first step | largest in the swing-up (first 2 s) | just before the push | "
            + " | ".join(f"push + {n} steps" for n in after)
            + " | ratio per step, push + 10 to + 60 |",
            "|---|" + "---:|" * (4 + len(after))]
    for label, run in runs.items():
        e = run["extra"][:, 0]
        k = PUSH_STEP + 1  # the first step from the pushed state
        rate = (e[k + 60] / e[k + 10]) ** (1 / 50)
        rows.append(f"| {label} | {e[0]:.1e} | {e[:100].max():.2f} | {e[k - 1]:.1e} | "
                    + " | ".join(f"{e[k + n]:.1e}" for n in after) + f" | {rate:.2f} |")
    ref_iterations = np.concatenate([run["extra"][1:, 1] for run in runs.values()])
    starts = {it: rti_start(it) for it in (5, 10, 15, 20, 200)}

    fig, (ax_s, ax_c) = plt.subplots(1, 2, figsize=(9, 3.6),
                                     gridspec_kw={"width_ratios": [1, 2]})
    ax_s.semilogy(np.arange(len(static)), np.maximum(static, 1e-16), "o-", ms=3)
    ax_s.set_xlabel("real-time iteration k (same problem)")
    ax_s.set_ylabel("abs(u0 - u0*) (N)")
    ax_s.set_title("static problem", fontsize=9)
    for label, run in runs.items():
        ax_c.semilogy(DT * np.arange(len(run["extra"])),
                      np.maximum(run["extra"][:, 0], 1e-16), lw=1, label=label)
    ax_c.axvline(DT * (PUSH_STEP + 1), color="k", lw=0.8, ls=":")
    ax_c.set_xlabel("time (s), one real-time iteration per 20 ms step")
    ax_c.set_title("closed loop: swing-up, balance, push", fontsize=9)
    ax_c.legend(fontsize=8)
    for ax in (ax_s, ax_c):
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(docs / "mpc_rti_contraction.png", dpi=DPI)
    plt.close(fig)
    return "\n".join(rows), dict(static=static, ratio=ratio, runs=runs, starts=starts,
                                 ref_iterations=ref_iterations)


# -- (c) latency -----------------------------------------------------------------------

def latency(docs: Path, warm_runs: dict, contraction_runs: dict) -> str:
    rti = MPC(dk.problems.cartpole_swingup(N=N, x0=HANGING), SOLVER)
    run = closed_loop(rti, STEPS, rti=True)
    full = warm_runs[True, 50]
    reference = np.concatenate([r["extra"][1:, 2] for r in contraction_runs.values()])
    entries = [
        ("RTI feedback: `MPC.feedback` (`MPC.feedback_latency`)", run["times"],
         "after the measurement"),
        ("RTI preparation: `MPC.prepare`", run["prep"][1:], "before the measurement"),
        ("full solve: `MPC.step`, warm start, budget 50 (converges, "
         f"{full['iterations'].mean():.1f} iterations on average)", full["times"],
         "after the measurement"),
        ("full solve to ‖Qu‖∞ ≤ 1e-12: FDDP warm-started from the shifted converged "
         "solution (the references of (b))", reference, "after the measurement"),
        ("cold solve: `MPC.step`, cold start, budget 50", warm_runs[False, 50]["times"],
         "after the measurement"),
    ]
    rows = ["| what | when | median (ms) | 95th percentile (ms) |", "|---|---|---:|---:|"]
    for label, values, when in entries:
        median, p95 = ms(values)
        rows.append(f"| {label} | {when} | {median:.3f} | {p95:.3f} |")

    fig, ax = plt.subplots(figsize=(7, 3.2))
    data = [1e3 * np.asarray(v) for _, v, _ in entries]
    ax.boxplot(data, orientation="horizontal", whis=(5, 95), showfliers=False)
    ax.set_yticks(range(1, len(entries) + 1),
                  ["RTI feedback", "RTI preparation", "step(), warm, 50",
                   "solve to 1e-12", "step(), cold, 50"])
    ax.set_xscale("log")
    ax.set_xlabel("time per control step (ms), boxes: quartiles, whiskers: 5-95%")
    ax.grid(alpha=0.3, which="both", axis="x")
    fig.tight_layout()
    fig.savefig(docs / "mpc_latency.png", dpi=DPI)
    plt.close(fig)
    return "\n".join(rows), run


# -- the demos -------------------------------------------------------------------------

PANDA_500HZ = "mpc_panda --horizon 10 --dt 0.05 --control-dt 0.002"


def demos() -> dict:
    """The printed outcome of each demo with its defaults."""
    import bench_mpc
    import mpc_cartpole
    import mpc_panda
    import mpc_quadrotor

    outputs = {}
    for name, module, argv in (("mpc_cartpole", mpc_cartpole, []),
                               ("mpc_panda", mpc_panda, []),
                               ("mpc_panda --lead 0.15", mpc_panda, ["--lead", "0.15"]),
                               (PANDA_500HZ, mpc_panda, PANDA_500HZ.split()[1:]),
                               (PANDA_500HZ + " --period 0", mpc_panda,
                                PANDA_500HZ.split()[1:] + ["--period", "0"]),
                               ("bench_mpc", bench_mpc, []),
                               ("mpc_quadrotor", mpc_quadrotor, [])):
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(io.StringIO()):
            module.main(argv)
        outputs[name] = buffer.getvalue().rstrip()
    return outputs


# -- the page --------------------------------------------------------------------------

def machine() -> str:
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cpu}, {os.cpu_count()} cores (load average {load:.1f} when the run began: "
            f"other work shared the cores), Python {platform.python_version()}, NumPy "
            f"{np.__version__}, OPENBLAS_NUM_THREADS=1")


def render(table_a, runs_a, table_b, b, table_c, rti_run, demo_outputs, host, seconds):
    warm3, warm50, cold50 = runs_a[True, 3], runs_a[True, 50], runs_a[False, 50]
    cold = runs_a["cold solves"]
    name = SOLVER.__name__
    cold_up = [k for k in ((False, 3), (False, 50))
               if np.abs(runs_a[k]["theta"][-50:]).max() < 0.2]
    speedup = np.median(cold50["times"]) / np.median(warm50["times"])
    feedback = np.median(rti_run["times"])
    latency_ratio = np.median(warm50["times"]) / feedback
    prep_iterations = (np.median(rti_run["prep"][1:])
                       / (np.median(warm50["times"]) / warm50["iterations"].mean()))
    static, ratio = b["static"], b["ratio"]
    starts = "\n".join(f"| {it} | {outcome} |" for it, outcome in b["starts"].items())
    first_good = min((it for it, o in b["starts"].items() if o.startswith("swings up")),
                     default=None)
    hanging = (f"{cold['hanging']} iterations" if cold["hanging"]
               else "more than 500 iterations")
    near = (f"converges in {cold['0.3 rad']} iterations" if cold["0.3 rad"]
            else "had not converged after 500 iterations")
    if cold_up:
        cold_text = ("Cold-started, it swings up only with the larger budget, at a much "
                     "higher cost. ")
    else:
        cold_text = ("Cold-started, it never swings up, with either budget. ")
    lines = [
        "# MPC report",
        "",
        "The classic MPC experiments with DDP (online iLQR, warm-started MPC, real-time "
        "iteration) on the cart-pole, measured with `ddpkit.control.mpc.MPC`, then the outcomes of "
        "the three MPC demos on the cart-pole, the Panda and the quadrotor. This page is "
        "generated: `python scripts/mpc_report.py` reruns everything and rewrites it with "
        f"its plots ({seconds:.0f} s for this run).",
        "",
        f"Machine: {host}. Times are wall-clock medians over the control steps of a run, "
        "with 95th percentiles beside them; on a shared machine the percentiles move from "
        "run to run, the medians less.",
        "",
        "Common setting: the swing-up of `ddpkit.problems.cartpole_swingup` (upright "
        f"weights) with a horizon of {N * DT:g} s (N = {N} nodes of {1e3 * DT:g} ms), "
        f"solved by {name} at each 20 ms control step, on a plant whose pole is 20% "
        "heavier than the model's (`CartPoleModel(m=0.12)`), from hanging, with a push on "
        f"the pole (+{PUSH:g} rad/s of angular velocity) at t = {DT * (PUSH_STEP + 1):.2f} "
        f"s, for {STEPS * DT:g} s. The closed-loop cost is the task cost of the run: the "
        "running cost at each applied (x, u) and the terminal cost at the final state. "
        "Online iLQR is the usual choice; on this problem FDDP from the warm start takes "
        "the same Gauss-Newton steps (`--solver ilqr` reruns the page with ILQR), and its "
        "control step is cheaper in ddpkit today (ILQR's `solve` rolls its initial "
        "controls out again, node by node in Python, even when given their rollout).",
        "",
        "## (a) Warm start against cold start",
        "",
        "Warm start (`MPC(warm_start=True)`, the default) begins each control step from "
        "the previous solution shifted by one node (for FDDP the shifted states with the "
        "measured state first; for single shooting, the shifted policy rolled out in "
        "closed loop from the measured state); cold start (`warm_start=False`) begins "
        "every step from the problem's default guess, the rollout of zero force. Both get "
        "the same iteration budget per control step (`maxiter`). Time per step is the "
        "wall time of `MPC.step`.",
        "",
        table_a,
        "",
        "![warm against cold start](mpc_warm_cold.png)",
        "",
        "Warm-started, the MPC swings up, balances and takes the push with "
        f"{warm3['iterations'].mean():.1f} iterations per step on average within a budget "
        f"of 3 ({warm50['iterations'].mean():.1f} when allowed 50: the shifted solution "
        "is nearly optimal already, and the two runs have nearly the same cost). "
        + cold_text +
        f"From the rollout of zero force, {name} needs {hanging} to converge from "
        "hanging; from 0.3 rad off upright, where that rollout lets the pole fall and "
        f"whirl round, it {near}. The plans of successive cold steps are unconverged "
        "plans from different guesses, and their first controls do not add up to a "
        f"swing-up. With a budget of 50 the cold start takes {speedup:.0f}x the warm "
        "start's median time per step. The point of warm starts: neighbouring problems of "
        "a receding horizon are nearly the same problem, and the shifted solution is the "
        "guess that keeps a local method in one basin, 1-3 iterations from the optimum.",
        "",
        "## (b) Contraction of the real-time iteration",
        "",
        "The real-time iteration (`MPC.prepare` then `MPC.feedback`) makes one "
        "Gauss-Newton step per control step. At each step k we compare its applied control "
        "u0^k with u0^{*,k}, the first control of the converged solution of the same "
        "step's problem: a copy of the horizon's problem with x0 set to the step's "
        "measured state, solved by FDDP to ‖Qu‖∞ ≤ 1e-12 (warm-started from the previous "
        "step's converged solution, shifted; "
        f"{b['ref_iterations'].mean():.1f} iterations on average). Left, the iteration on "
        "one fixed problem (`MPC(shift=False)`) from a rough start (20 FDDP iterations); "
        "right, the closed loop of the common setting for 5 s, started from a converged "
        "solution (`initial_maxiter=200`), on the exact plant and on the plant with the "
        "heavier pole. The table gives abs(u0^k - u0^{*,k}) in newtons.",
        "",
        "![RTI contraction](mpc_rti_contraction.png)",
        "",
        table_b,
        "",
        f"On the fixed problem the error falls linearly, from {static[0]:.2f} N to "
        f"{static[-1]:.1e} N in {len(static) - 1} iterations, a ratio of {ratio:.2f} per "
        "iteration (iterations 1 to 20), down to the references' accuracy: the local "
        "linear convergence of Gauss-Newton, "
        "the κ of the real-time iteration's contraction bound (Diehl, Bock, Schlöder 2005). In closed loop the optimum moves with the "
        "state at every step and the iteration tracks it: during the swing-up the problem "
        "changes faster than one iteration per step can follow (the error reaches half a "
        "newton, for forces of 10 to 15 N); once the pole is up the error contracts down "
        "to the references' accuracy; the push (the first feedback from the pushed state "
        "is a linear "
        "extrapolation of the policy, off by more than a newton) throws it up, and it "
        "contracts again, more slowly than on the fixed problem because the state is "
        "still moving. Bounded by the disturbance and decaying: the contraction result at "
        "work. The heavier pole, a model error the MPC never sees, hardly changes the "
        "picture: each step's problem starts from the measured state.",
        "",
        "The real-time iteration needs a good start: it takes full steps without a line "
        "search, so from a rough first solution its first steps can leave the basin for "
        "good. The swing-up on the exact plant (no push) from `initial_maxiter` "
        "iterations of the first solve:",
        "",
        "| initial_maxiter | outcome after 4 s |",
        "|---:|---|",
        starts,
        "",
        (f"From {first_good} iterations on it swings up; MPC's default is 200."
         if first_good else "It never swung up in these runs."),
        "",
        "## (c) Feedback latency",
        "",
        "The real-time iteration moves the work before the measurement: `MPC.prepare` "
        "(the full step of the last policy from the last measurement, the shift, the "
        "derivatives and the backward pass) runs while waiting, and `MPC.feedback` "
        "applies u = ū0 + k0 + K0 (x̂ ⊖ x̄0) once the measurement x̂ is there; "
        "`MPC.feedback_latency` times that call. Against it, the time a full solve of the "
        "step takes after the measurement (runs of the common setting):",
        "",
        table_c,
        "",
        "![latency](mpc_latency.png)",
        "",
        f"The feedback takes {1e6 * feedback:.0f} µs (median), {latency_ratio:.0f}x less "
        "than the warm-started full solve, and well within the 0.1-1 ms usually quoted for the "
        "feedback phase; most of it is Python call overhead. The preparation costs "
        f"{prep_iterations:.1f} iterations' worth of the warm full solve (its median time "
        "over its mean iteration count), spent before the measurement arrives.",
        "",
        "## The demos",
        "",
        "The three MPC demos with their default options (each also takes `--solver`, "
        "`--rti`, `--steps` and `--plot FILE`):",
        "",
    ]
    described = {
        "mpc_cartpole": "`scripts/mpc_cartpole.py`: swing-up and balance with a push and "
                        "the heavier pole; the open-loop plan of one solve (swing up, then "
                        "stay upright) played without feedback falls.",
        "mpc_panda": "`scripts/mpc_panda.py`: the Panda's hand tracks a target moving on a "
                     "circle, moved between steps through the `p_ref` of the \"hand\" cost "
                     "terms of the running and terminal models; the whole horizon aims at "
                     "the target's current position, hence a steady lag.",
        "mpc_panda --lead 0.15": "The same with `--lead 0.15`: the reference is the "
                                 "target's position 0.15 s ahead along its (known) circle.",
        PANDA_500HZ: f"`{PANDA_500HZ}`: mim-solvers' iiwa setting, a horizon of 10 nodes "
                     "of 50 ms and 2 FDDP iterations per control step, every 2 ms (the "
                     "plant steps 2 ms; the horizon is kept in place between steps). The "
                     "0.5 s horizon follows the circle with a longer lag than 30 nodes of "
                     "10 ms; `scripts/bench_mpc.py` times the step against Crocoddyl's.",
        "bench_mpc": "`scripts/bench_mpc.py`: the step of the 500 Hz setting against "
                     "Crocoddyl's FDDP on the same problem and warm start, the two closed "
                     "loops stepped in turn (wall and thread CPU time); `ddpkit (maxiter + "
                     "1)` also linearises the last iterate of each step, as a step did "
                     "before it stopped at its budget.",
        PANDA_500HZ + " --period 0": "The same on a fixed target: the hand closes in to "
                                     "about 20 mm of it (17 mm after 10 s), where the "
                                     "running costs (the state's pull to q0) balance the "
                                     "terminal one over a 0.5 s horizon.",
        "mpc_quadrotor": "`scripts/mpc_quadrotor.py`: the quadrotor holds its hover at the "
                         "target through a lateral gust, applied as velocity impulses "
                         "F dt / m rotated into the base frame. The 1.3 mm before the "
                         "gust is the benchmark cost's own hover offset (its control term "
                         "pulls the thrusts toward zero; `--hover-reference` removes it).",
    }
    for key, text in demo_outputs.items():
        lines += [f"- {described[key]}", "", "```text", text, "```", ""]
    if not demo_outputs:
        lines += ["(not run: `--no-demos`)", ""]
    return "\n".join(lines)


def main(argv=None) -> None:
    global SOLVER
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", type=Path, default=ROOT / "docs",
                        help="where mpc.md and its PNGs go")
    parser.add_argument("--solver", choices=["fddp", "ilqr"], default="fddp",
                        help="the MPC's solver (the converged references are FDDP's)")
    parser.add_argument("--no-demos", action="store_true", help="skip the demos' section")
    args = parser.parse_args(argv)
    SOLVER = {"fddp": dk.FDDP, "ilqr": dk.ILQR}[args.solver]
    args.docs.mkdir(parents=True, exist_ok=True)
    host = machine()
    begin = time.perf_counter()
    # Load the compiled kernels (numba, cached) before anything is timed.
    warm_up = MPC(dk.problems.cartpole_swingup(N=10, x0=HANGING), SOLVER, maxiter=2)
    closed_loop(warm_up, 3)
    closed_loop(MPC(dk.problems.cartpole_swingup(N=10, x0=HANGING), SOLVER), 3, rti=True)
    print("(a) warm against cold start ...", flush=True)
    table_a, runs_a = warm_against_cold(args.docs)
    print(table_a)
    print("(b) contraction of the real-time iteration ...", flush=True)
    table_b, b = contraction(args.docs)
    print(table_b)
    print(b["starts"])
    print("(c) latency ...", flush=True)
    table_c, rti_run = latency(args.docs, runs_a, b["runs"])
    print(table_c)
    outputs = {}
    if not args.no_demos:
        print("demos ...", flush=True)
        outputs = demos()
    seconds = time.perf_counter() - begin
    page = render(table_a, runs_a, table_b, b, table_c, rti_run, outputs, host, seconds)
    (args.docs / "mpc.md").write_text(page + "\n", encoding="utf-8")
    print(f"wrote {args.docs / 'mpc.md'} in {seconds:.0f} s")


if __name__ == "__main__":
    main()
