#!/usr/bin/env python
"""Solvers from random starts: how often each one converges to a KKT point, and to the
best cost any solver found from the same start.

    python scripts/bench_random_starts.py [--problems quadrotor double_pendulum panda]
        [--starts 100] [--ddp-starts 10] [--solvers ILQR DDP FDDP mim-DDP ...]
        [--workers 2] [--quick]

The starts (seeded, so every solver sees the same ones):

- quadrotor: ``dk.problems.quadrotor()`` from x0 = (``pin.randomConfiguration`` of hector's
  model after ``pin.seed(1)``, zero velocity), 200 iterations at most;
- double_pendulum: Crocoddyl's double-pendulum example (``dk.problems.double_pendulum``:
  the first joint actuated, as its ``actLink=1``) from x0 = [π(2 r1 − 1), 0, 0, 0],
  ``r = rng.rand(2)`` per start with ``rng = np.random.RandomState(1)`` (r2 is drawn and
  not used), 500 iterations at most;
- panda: ``dk.problems.panda_reaching(target=p)`` with p the hand's position at
  ``pin.randomConfiguration`` of the (fingers locked) model within its joint limits after
  ``pin.seed(2)``, 200 iterations at most.

Every solver starts from xs = [x0]*(N+1) (the single-shooting solvers too: their first
step is a rollout from x0 under the policy computed there, as Crocoddyl's DDP) and us =
``problem.quasi_static()``: hover thrust for the quadrotor, gravity
compensation for the Panda, and for the double pendulum the least-squares gravity
compensation by its one actuated joint (its model offers quasi-static controls).

A start is *solved* when the solver says it converged and the KKT residual of the
trajectory it returned (:func:`kkt_residual`, evaluated on ddpkit's problem, whichever
solver produced it) is below 1e-4. A start reaches the *best cost* when its trajectory is
feasible (gaps <= 1e-6) and its cost, evaluated on ddpkit's problem, is within a relative
1e-6 of the lowest cost of the solved runs on that start (of the feasible runs if none
solved it).

ddpkit's ILQR, DDP and FDDP run with ``dk.solve_many(..., executor="processes")``; DDP
(finite-difference second derivatives, slow on the Panda) runs on the first
``--ddp-starts`` starts only. Where mim-solvers is installed (``pip install
mim-solvers==0.3.0`` beside crocoddyl 3.2.1 and pin 4.0.0), its DDP, FDDP, FDDP with the
filter line search and SQP solve the same problems built in Crocoddyl
(benchmarks/crocoddyl_problems.py, and Crocoddyl's own ``crocoddyl.utils.pendulum`` for
the double pendulum) from the same guesses, with their default tolerances, on local
processes. Prints, per problem and solver: solved / starts, best cost / starts, the median
number of iterations and the milliseconds per iteration (total solve time over total
iterations; the workers share the machine).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import ddpkit as dk  # noqa: E402

PROBLEMS = ("quadrotor", "double_pendulum", "panda")
DDPKIT_SOLVERS = ("ILQR", "DDP", "FDDP")
MIM_SOLVERS = ("mim-DDP", "mim-FDDP", "mim-FDDP-filter", "mim-SQP")
#: Iterations at most, per problem.
MAXITER = {"quadrotor": 200, "double_pendulum": 500, "panda": 200}
#: The KKT residual below which a converged run counts as solved.
KKT_TOL = 1e-4
#: Relative distance to the best cost, and the largest gap, of a run that reaches it.
BEST_RTOL, FEASIBLE_GAP = 1e-6, 1e-6


# -- the starts ---------------------------------------------------------------------------

def build(name: str, start: dict) -> dk.ShootingProblem:
    """ddpkit's problem ``name`` at one start (a dict with ``x0`` or ``target``)."""
    if name == "quadrotor":
        problem = dk.problems.quadrotor()
        problem.x0 = start["x0"]
        return problem
    if name == "double_pendulum":
        return dk.problems.double_pendulum(x0=start["x0"])
    if name == "panda":
        return dk.problems.panda_reaching(target=start["target"])
    raise ValueError(f"problem: expected one of {PROBLEMS}, got {name!r}")


def random_starts(name: str, n: int) -> list[dict]:
    """The first ``n`` seeded starts of problem ``name`` (see the module docstring)."""
    if name == "quadrotor":
        model = dk.problems.quadrotor(N=1).info.robot_model
        pin.seed(1)
        return [{"x0": np.concatenate([pin.randomConfiguration(model), np.zeros(model.nv)])}
                for _ in range(n)]
    if name == "double_pendulum":
        rng = np.random.RandomState(1)
        return [{"x0": np.array([math.pi * (2.0 * r[0] - 1.0), 0.0, 0.0, 0.0])}
                for r in (rng.rand(2) for _ in range(n))]
    if name == "panda":
        info = dk.problems.panda_reaching(N=1).info
        model, data = info.robot_model, info.robot_model.createData()
        pin.seed(2)
        targets = []
        for _ in range(n):
            pin.framesForwardKinematics(model, data, pin.randomConfiguration(model))
            targets.append({"target": np.array(data.oMf[info.frame_id].translation)})
        return targets
    raise ValueError(f"problem: expected one of {PROBLEMS}, got {name!r}")


def initial_guess(problem: dk.ShootingProblem) -> tuple[np.ndarray, np.ndarray]:
    """xs = [x0]*(N+1) and us = the quasi-static controls at x0."""
    return np.tile(problem.x0, (problem.N + 1, 1)), problem.quasi_static()


# -- the KKT residual ---------------------------------------------------------------------

def kkt_residual(problem: dk.ShootingProblem, xs, us) -> float:
    """The KKT residual of the discrete OCP at (xs, us), independent of any solver:
    ``max(max_k ||∇_u l_k + F_uᵀ λ_{k+1}||_∞, ||gaps||_∞)`` with the multipliers of the
    backward recursion λ_N = ∇_x l_N, λ_k = ∇_x l_k + F_xᵀ λ_{k+1} (tangent space, the
    problem's stacked derivatives after ``problem.calc_diff(xs, us)``)."""
    xs, us = problem.check_xs(xs), problem.check_us(us)
    with np.errstate(all="ignore"):
        problem.calc_diff(xs, us)
        gaps = problem.gaps(xs)
    lam = problem.Lx[problem.N].copy()
    stationarity = 0.0
    for k in range(problem.N - 1, -1, -1):
        grad_u = problem.Lu[k] + problem.Fu[k].T @ lam
        stationarity = max(stationarity, float(np.abs(grad_u).max(initial=0.0)))
        lam = problem.Lx[k] + problem.Fx[k].T @ lam
    residual = max(stationarity, float(np.abs(gaps).max()))
    return residual if np.isfinite(residual) else math.inf


def evaluate(problem: dk.ShootingProblem, xs, us) -> tuple[float, float, float]:
    """(cost, largest gap, KKT residual) of a trajectory on ddpkit's ``problem``."""
    if xs is None or not (np.isfinite(xs).all() and np.isfinite(us).all()):
        return math.inf, math.inf, math.inf
    kkt = kkt_residual(problem, xs, us)  # after calc at (xs, us): costs and gaps are fresh
    gap = float(np.abs(problem.gaps(xs)).max())
    return float(problem.costs.sum()), gap, kkt


# -- the solvers --------------------------------------------------------------------------

def mim_available() -> bool:
    """Whether mim-solvers (and Crocoddyl) import; Crocoddyl first, whose libraries
    mim-solvers' bindings need."""
    try:
        import crocoddyl  # noqa: F401
        import mim_solvers  # noqa: F401
    except ImportError:
        return False
    return True


def run_ddpkit(name: str, solver: str, starts: list[dict], guesses: list, workers: int
               ) -> list[dict]:
    """ddpkit's ``solver`` on every start, on local processes: one run dict per start."""
    params = [{"x0": start["x0"]} if "x0" in start else {"target": start["target"]}
              for start in starts]
    builder = {"quadrotor": dk.problems.quadrotor, "panda": dk.problems.panda_reaching,
               "double_pendulum": dk.problems.double_pendulum}[name]
    for p, (xs, us) in zip(params, guesses):
        p["init_xs"], p["init_us"] = xs, us
    results = dk.solve_many(builder, solver, "processes", workers, params=params,
                            progress=False, maxiter=MAXITER[name])
    runs = []
    for result in results:
        if isinstance(result, dk.FailedSolve):
            runs.append(dict(converged=False, xs=None, us=None, iterations=0, time=0.0,
                             status=result.status))
        else:
            runs.append(dict(converged=result.converged, xs=result.xs, us=result.us,
                             iterations=result.iterations, time=result.solve_time,
                             status=result.status))
    return runs


def crocoddyl_problem(name: str, start: dict):
    """The Crocoddyl version of ddpkit's problem ``name`` at one start."""
    import crocoddyl

    from benchmarks import crocoddyl_problems as cp

    if name == "quadrotor":
        problem = cp.quadrotor()[0]
        problem.x0 = start["x0"]
        return problem
    if name == "panda":
        problem = cp.panda_reaching()[0]
        goal = problem.runningModels[0].differential.costs.costs["goal"].cost
        goal.residual.reference = np.asarray(start["target"], dtype=float)
        return problem
    return _crocoddyl_double_pendulum(crocoddyl, start["x0"])


def _crocoddyl_double_pendulum(crocoddyl, x0):
    """Crocoddyl's double-pendulum example (examples/double_pendulum_fwddyn.py) from x0."""
    import example_robot_data
    from crocoddyl.utils.pendulum import (ActuationModelDoublePendulum,
                                          CostModelDoublePendulum)

    model = example_robot_data.load("double_pendulum").model
    state = crocoddyl.StateMultibody(model)
    actuation = ActuationModelDoublePendulum(state, actLink=1)
    nu, dt = actuation.nu, 1e-2
    u_reg = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu))
    upright = CostModelDoublePendulum(
        state, crocoddyl.ActivationModelWeightedQuad(np.array([1.0] * 4 + [0.1] * 2)), nu)
    running, terminal = crocoddyl.CostModelSum(state, nu), crocoddyl.CostModelSum(state, nu)
    running.addCost("uReg", u_reg, 1e-4 / dt)
    running.addCost("xGoal", upright, 1e-5 / dt)
    terminal.addCost("xGoal", upright, 100.0)
    models = [crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs), dt)
        for costs in (running, terminal)]
    return crocoddyl.ShootingProblem(np.asarray(x0, dtype=float), [models[0]] * 100,
                                     models[1])


def _mim_solver(problem, solver: str):
    import mim_solvers

    if solver == "mim-DDP":
        return mim_solvers.SolverDDP(problem)
    if solver == "mim-SQP":
        return mim_solvers.SolverSQP(problem)
    s = mim_solvers.SolverFDDP(problem)
    s.use_filter_line_search = solver == "mim-FDDP-filter"
    return s


def _run_mim(task: tuple) -> tuple[int, dict]:
    """One mim-solvers solve in a worker: (index, run dict)."""
    index, name, start, solver, xs, us = task
    try:
        import crocoddyl  # noqa: F401  (before mim_solvers: its libraries)

        s = _mim_solver(crocoddyl_problem(name, start), solver)
        begin = time.perf_counter()
        converged = s.solve(list(xs), list(us), MAXITER[name], False)
        elapsed = time.perf_counter() - begin
        iterations = int(s.iter) if int(s.iter) >= MAXITER[name] else int(s.iter) + 1
        return index, dict(converged=bool(converged), xs=np.array(s.xs), us=np.array(s.us),
                           iterations=iterations, time=elapsed, status="",
                           kkt_mim=float(getattr(s, "KKT", math.nan)))
    except Exception as exc:  # a solve that raises counts as not solved
        return index, dict(converged=False, xs=None, us=None, iterations=0, time=0.0,
                           status=f"{type(exc).__name__}: {exc}")


def _quiet() -> None:
    """Worker start: its standard output and error to /dev/null (mim-solvers' SolverDDP and
    SolverFDDP print a warning on every construction); the results, and the errors of a
    solve that raised, travel through the pool's pipe."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    os.close(devnull)


def run_mim(name: str, solver: str, starts: list[dict], guesses: list, workers: int
            ) -> list[dict]:
    """mim-solvers' ``solver`` on every start, on ``workers`` local processes."""
    tasks = [(i, name, start, solver, xs, us)
             for i, (start, (xs, us)) in enumerate(zip(starts, guesses))]
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    runs: list = [None] * len(tasks)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method),
                             initializer=_quiet) as pool:
        for index, run in pool.map(_run_mim, tasks):
            runs[index] = run
    return runs


# -- the table ----------------------------------------------------------------------------

def score(problems: list, runs: dict[str, list[dict]]) -> dict[str, dict]:
    """Per solver: solved, best-cost and run counts, median iterations, ms per iteration."""
    for solver, solver_runs in runs.items():
        for problem, run in zip(problems, solver_runs):
            run["cost"], run["gap"], run["kkt"] = evaluate(problem, run["xs"], run["us"])
            run["solved"] = run["converged"] and run["kkt"] < KKT_TOL
    rows = {solver: dict(solved=0, best=0, runs=0, iterations=[], time=0.0)
            for solver in runs}
    for i in range(len(problems)):
        here = [(solver, r[i]) for solver, r in runs.items() if i < len(r)]
        pool = [run["cost"] for _, run in here if run["solved"]] or \
            [run["cost"] for _, run in here if run["gap"] <= FEASIBLE_GAP]
        best = min(pool, default=math.inf)
        for solver, run in here:
            row = rows[solver]
            row["runs"] += 1
            row["solved"] += run["solved"]
            row["best"] += bool(run["gap"] <= FEASIBLE_GAP and math.isfinite(best)
                                and run["cost"] <= best + BEST_RTOL * max(abs(best), 1e-300))
            row["iterations"].append(run["iterations"])
            row["time"] += run["time"]
    for row in rows.values():
        total = sum(row["iterations"])
        row["median_iterations"] = float(np.median(row["iterations"])) if total else 0.0
        row["ms_per_iteration"] = 1e3 * row["time"] / total if total else math.nan
    return rows


def table(name: str, rows: dict[str, dict]) -> str:
    """The printed table of one problem."""
    lines = [f"{name} (at most {MAXITER[name]} iterations)",
             f"  {'solver':<16} {'solved':>9} {'best cost':>10} {'median it':>10} "
             f"{'ms/it':>8}"]
    for solver, row in rows.items():
        lines.append(f"  {solver:<16} {row['solved']:>4}/{row['runs']:<4} "
                     f"{row['best']:>5}/{row['runs']:<4} {row['median_iterations']:>10.1f} "
                     f"{row['ms_per_iteration']:>8.2f}")
    return "\n".join(lines)


def bench(name: str, n: int, solvers: list[str], workers: int, ddp_starts: int,
          kkt_check: bool = True) -> str:
    """Every solver on the first ``n`` starts of problem ``name``; the table."""
    starts = random_starts(name, n)
    problems = [build(name, start) for start in starts]
    guesses = [initial_guess(problem) for problem in problems]
    runs: dict[str, list[dict]] = {}
    for solver in solvers:
        m = min(n, ddp_starts) if solver == "DDP" else n
        if solver in DDPKIT_SOLVERS:
            runs[solver] = run_ddpkit(name, solver, starts[:m], guesses[:m], workers)
        else:
            runs[solver] = run_mim(name, solver, starts, guesses, workers)
    rows = score(problems, runs)
    text = table(name, rows)
    if kkt_check and "mim-SQP" in runs:
        text += "\n" + _kkt_cross_check(problems, runs["mim-SQP"])
    return text


def _kkt_cross_check(problems: list, runs: list[dict]) -> str:
    """One converged mim-SQP start: its own KKT measure beside :func:`kkt_residual`."""
    for i, run in enumerate(runs):
        if run["converged"]:
            return (f"  KKT cross-check, start {i}: mim-SQP's KKT {run['kkt_mim']:.2e}, "
                    f"kkt_residual {run['kkt']:.2e}")
    return "  KKT cross-check: no converged mim-SQP start"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", choices=PROBLEMS, default=list(PROBLEMS))
    parser.add_argument("--starts", type=int, default=100, help="starts per problem (100)")
    parser.add_argument("--ddp-starts", type=int, default=10,
                        help="ddpkit's DDP runs on the first N starts only (10)")
    parser.add_argument("--solvers", nargs="+", choices=DDPKIT_SOLVERS + MIM_SOLVERS,
                        default=None, help="default: all (mim-solvers' where installed)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local processes (default: every core)")
    parser.add_argument("--quick", action="store_true",
                        help="10 starts, 3 for DDP: a check that everything runs")
    args = parser.parse_args(argv)
    if args.starts < 1 or args.ddp_starts < 0 or args.workers < 1:
        parser.error("--starts and --workers must be positive, --ddp-starts >= 0")
    if args.quick:
        args.starts, args.ddp_starts = min(args.starts, 10), min(args.ddp_starts, 3)
    have_mim = mim_available()
    solvers = args.solvers or list(DDPKIT_SOLVERS) + (list(MIM_SOLVERS) if have_mim else [])
    if not have_mim and any(s in MIM_SOLVERS for s in solvers):
        print("mim-solvers is not installed (pip install mim-solvers==0.3.0): its solvers "
              "are left out", file=sys.stderr)
        solvers = [s for s in solvers if s not in MIM_SOLVERS]
    if args.ddp_starts == 0:
        solvers = [s for s in solvers if s != "DDP"]
    print(f"random starts: {args.starts} per problem ({min(args.starts, args.ddp_starts)} "
          f"for DDP); solved = converged and KKT residual < {KKT_TOL:g}; best cost = "
          f"feasible and within {BEST_RTOL:g} of the best solved cost of the start")
    for name in args.problems:
        begin = time.perf_counter()
        print(bench(name, args.starts, solvers, args.workers, args.ddp_starts))
        print(f"  ({time.perf_counter() - begin:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
