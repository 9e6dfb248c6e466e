#!/usr/bin/env python
"""Hard constraints: SQP and AugLagDDP on the constrained reference problems, against
IPOPT (casadi) and mim-solvers' CSQP where they are installed.

    python scripts/bench_constraints.py [--repeat 3]
                                        [--problems cartpole panda quadrotor solo12]
                                        [--no-csqp] [--csqp-maxiter 500]

Targets (issue 15): on every problem a constraint violation (inf-norm) <= 1e-6 and a KKT
residual <= 1e-4 at the returned solution (ddpkit.solvers.kkt, recomputed from the
derivatives at the solution, not read from the solver); on the cart-pole the cost of an
independent NLP solver (IPOPT on the same discretised problem, benchmarks/ipopt_cartpole.py)
to 1e-5 relative.

- cartpole: ``cartpole_rail()``, |p| <= 0.8 m at every node, |u| <= 20 N, upright weights;
  the force bound as the models' box (Box-FDDP inside) and as a constraint (FDDP inside).
  At that optimum the force peaks at 19.69 N, so only the rail binds; with |u| <= 15 N
  (the second case) both bind.
- panda: ``panda_limits()``, joint position and velocity limits at every node, the hand
  above z = 0.45 along the whole path (the target lies below it).
- quadrotor: ``quadrotor_window()``, thrusts in [0.1, 5] (box), through a window at the
  middle node (x = 0.25 exactly, |y - 0.15| <= 0.1, |z - 0.4| <= 0.1); from zero thrust
  (the guess of CSQP's build) and from the builder's guess, hover thrust.
- solo12: ``solo12_com_circle()``, the CoM once around a circle of 0.05 m in 1 s on four
  contacts (N = 50, dt = 0.02) with the feet's friction cones as hard constraints, at
  mu = 0.1 (the cones bind) and mu = 0.8; target also a solve under 2 s (wall) at
  mu = 0.1; at most 200 iterations; CSQP on benchmarks/csqp_problems.py's Crocoddyl
  build of it (the same cost, dynamics and cone values to rounding).

Each solve runs once to compile, then ``--repeat`` rounds, ddpkit and CSQP interleaved;
times are medians of CPU time (process time: the machine may be shared) and of wall time.
CSQP (mim_solvers 0.3.0 on Crocoddyl 3.2.1, benchmarks/csqp_problems.py) runs with its
defaults (ADMM eps 1e-4, at most 1000 QP iterations) from the same guess, at its default
termination tolerance (1e-6 on its own KKT measure) and at 1e-4; its solution is
evaluated in ddpkit as well (cost, violation, gaps). Prints one table per problem and the
PASS/FAIL of the targets.
"""

from __future__ import annotations

import argparse
import statistics
import time

import _tables  # noqa: F401  (single-threaded BLAS, the repository on sys.path)
import numpy as np

import ddpkit as dk

TOL_VIOLATION, TOL_KKT, TOL_COST = 1e-6, 1e-4, 1e-5
TOL_SOLO12_SECONDS = 2.0


def timed(run, repeat: int):
    """(last result, median CPU seconds, median wall seconds) of ``repeat`` calls."""
    cpu, wall, result = [], [], None
    for _ in range(repeat):
        c, w = time.process_time(), time.perf_counter()
        result = run()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return result, statistics.median(cpu), statistics.median(wall)


def active_rows(problem: dk.ShootingProblem, result, tol: float = 1e-5) -> int:
    """Constraint rows within tol of a bound with a non-zero multiplier at the solution."""
    problem.calc(result.xs, result.us)
    lb, ub = problem.constraint_bounds()
    count = 0
    for k, nu in enumerate(result.multipliers):
        g = problem.g[k, :nu.size]
        near = (np.abs(g - lb[k, :nu.size]) <= tol) | (np.abs(g - ub[k, :nu.size]) <= tol)
        count += int(np.count_nonzero(near & (np.abs(nu) > 1e-8)))
    return count


def ddpkit_case(Solver, label: str, build, repeat: int, guess=None,
                maxiter: int = 500) -> dict:
    """``Solver`` (dk.SQP or dk.AugLagDDP) on ``build()`` from the builder's guess, or from
    the controls of ``guess(problem)``, at most ``maxiter`` iterations."""
    problem = build()
    solver = Solver(problem)
    init_us = None if guess is None else guess(problem)
    solver.solve(init_us=init_us, maxiter=maxiter)  # compile
    result, cpu, wall = timed(lambda: solver.solve(init_us=init_us, maxiter=maxiter), repeat)
    return dict(label=label, library=Solver.__name__, iterations=result.iterations,
                cpu=cpu, wall=wall, cost=result.cost, violation=result.violation,
                kkt=result.kkt, converged=result.converged, status=result.status,
                active=active_rows(problem, result), result=result, problem=problem)


def csqp_case(label: str, build_croc, problem: dk.ShootingProblem, repeat: int,
              maxiter: int, tolerance: float) -> dict:
    from benchmarks import csqp_problems as cq

    def run():
        croc_problem, xs, us = build_croc()
        return cq.solve_csqp(croc_problem, xs, us, maxiter=maxiter,
                             termination_tolerance=tolerance)

    run()
    out, cpu, wall = timed(run, repeat)
    xs, us = np.array(out["xs"]), np.array(out["us"])
    cost = problem.calc(xs, us)  # CSQP's solution, evaluated by ddpkit
    return dict(label=label, library=f"mim-solvers CSQP tol {tolerance:g}",
                iterations=out["iterations"],
                cpu=cpu, wall=wall, cost=out["cost"], ddpkit_cost=cost,
                violation=problem.constraint_violation(),
                gaps=float(np.abs(problem.gaps(xs)).max()), kkt=out["kkt"],
                converged=out["converged"], qp_iters=out["qp_iters"])


def print_rows(rows: list[dict], reference: float | None) -> None:
    print(f"  {'solver':<26} {'iter':>5} {'CPU s':>7} {'wall s':>7} {'cost':>15} "
          f"{'violation':>10} {'KKT':>9}  notes")
    for r in rows:
        notes = []
        if not r["library"].startswith("mim-solvers"):
            notes.append(f"{r['active']} rows active")
        else:
            notes.append(f"its own KKT; gaps {r['gaps']:.1e}; last QP {r['qp_iters']} ADMM "
                         f"iterations; cost in ddpkit {r['ddpkit_cost']:.10g}")
        if reference is not None:
            notes.append(f"vs IPOPT {abs(r['cost'] - reference) / abs(reference):.1e} rel")
        if not r["converged"]:
            notes.append("NOT converged")
        print(f"  {r['library']:<26} {r['iterations']:>5d} {r['cpu']:>7.3f} {r['wall']:>7.3f} "
              f"{r['cost']:>15.10g} {r['violation']:>10.2e} {r['kkt']:>9.2e}  "
              + "; ".join(notes))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed rounds (3)")
    names = ["cartpole", "panda", "quadrotor", "solo12"]
    parser.add_argument("--problems", nargs="+", default=names, choices=names)
    parser.add_argument("--no-csqp", action="store_true", help="skip mim-solvers' CSQP")
    parser.add_argument("--csqp-maxiter", type=int, default=500)
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be a positive integer")
    csqp = not args.no_csqp
    if csqp:
        try:
            from benchmarks import csqp_problems as cq
            cq.mim_solvers()
        except ImportError as exc:
            print(f"mim-solvers not available ({exc}): ddpkit alone")
            csqp = False
    problems = dk.problems
    # (problem, case title, ddpkit builds, Crocoddyl's build and its keywords, keywords
    # of the IPOPT reference)
    groups = []
    for force in (20.0, 15.0):
        groups.append(("cartpole", f"|p| <= 0.8 m, |u| <= {force:g} N", [
            ("box", lambda f=force: problems.cartpole_rail(force=f, force_as="box")),
            ("as a constraint",
             lambda f=force: problems.cartpole_rail(force=f, force_as="constraint"))],
            "cartpole_rail", dict(force=force), dict(force=force)))
    groups.append(("panda", "joint limits, hand above z = 0.45",
                   [("", problems.panda_limits)], "panda_limits", {}, None))
    zero_thrust = lambda problem: np.zeros((problem.N, problem.nu))  # noqa: E731
    groups.append(("quadrotor", "window at node 16, thrusts in [0.1, 5] (box)",
                   [("from zero thrust", problems.quadrotor_window, zero_thrust),
                    ("from hover", problems.quadrotor_window, None)],
                   "quadrotor_window", {}, None))
    for mu in (0.1, 0.8):
        groups.append(("solo12", f"CoM on a circle, friction cones of mu = {mu:g} "
                       "(N = 50, dt = 0.02)",
                       [(f"mu = {mu:g}", lambda mu=mu: problems.solo12_com_circle(mu=mu),
                         None, 200)], "solo12_com_circle", dict(mu=mu), None))
    failures = {"SQP": [], "AugLagDDP": []}
    for name, title, builds, croc_name, croc_kwargs, ipopt in groups:
        if name not in args.problems:
            continue
        reference = None
        print(f"\n{name}: {title}")
        if ipopt is not None:
            try:
                from benchmarks.ipopt_cartpole import cartpole_rail_ipopt
                start = time.perf_counter()
                reference, xs, us = cartpole_rail_ipopt(**ipopt)
                print(f"  IPOPT (casadi): cost {reference:.10f} in "
                      f"{time.perf_counter() - start:.2f} s, max |p| "
                      f"{np.abs(xs[:, 0]).max():.8f}, max |u| {np.abs(us).max():.6f}")
            except ImportError:
                print("  casadi not installed: no IPOPT reference (pip install casadi)")
        rows = []
        for label, build, *guess in builds:
            for Solver in (dk.SQP, dk.AugLagDDP):  # interleaved, case by case
                row = ddpkit_case(Solver, label, build, args.repeat, *guess)
                row["library"] = f"{Solver.__name__} {label}".strip()
                rows.append(row)
                ok = (row["converged"] and row["violation"] <= TOL_VIOLATION
                      and row["kkt"] <= TOL_KKT)
                if name == "solo12" and label == "mu = 0.1":
                    ok = ok and row["wall"] <= TOL_SOLO12_SECONDS
                if reference is not None:
                    ok = ok and abs(row["cost"] - reference) <= TOL_COST * abs(reference)
                if not ok:
                    failures[Solver.__name__].append(f"{name} ({title}): {label}")
        if csqp and croc_name is not None:
            from benchmarks import csqp_problems as cq
            build_croc = lambda b=getattr(cq, croc_name), kw=croc_kwargs: b(**kw)  # noqa: E731
            rows += [csqp_case(name, build_croc, rows[0]["problem"], args.repeat,
                               args.csqp_maxiter, tolerance) for tolerance in (1e-6, 1e-4)]
        print_rows(rows, reference)
    for solver, failed in failures.items():
        print(f"\n{solver}: targets violation <= 1e-6, KKT <= 1e-4 (cost to 1e-5 of IPOPT, "
              "solo12 mu = 0.1 under 2 s): "
              + ("PASS" if not failed else "FAIL " + ", ".join(failed)))
    return 1 if failures["SQP"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
