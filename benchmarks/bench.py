"""ddpkit against Crocoddyl on the reference problems of docs/problems.md.

    python scripts/bench.py [--problems panda quadrotor cartpole] [--repeat 7]
                            [--scaling | --no-scaling] [--quick] [--json FILE]

For every problem (Panda reaching, quadrotor, cart-pole swing-up) and every matched pair of
solvers (ddpkit FDDP / Crocoddyl SolverFDDP, ddpkit ILQR / Crocoddyl SolverDDP, which is
Gauss-Newton too, ddpkit BoxFDDP / Crocoddyl SolverBoxFDDP) the problem is built in both
libraries and solved from the same initial guess. One warm-up solve of each, then
``--repeat`` rounds, each one ddpkit solve followed by one Crocoddyl solve (interleaved, so
that a change of machine load hits both). Printed per case: the cost at the guess (both
libraries evaluate the same problem), iterations, final cost (checked equal, relative
1e-6), solve time, time per iteration (solve time / iterations) and the times of the parts
of one iteration at the initial guess: calc, calc_diff, backward pass, one forward pass
(alpha = 1), with the ratio ddpkit/Crocoddyl. Every time is a median over the rounds.

Then the targets (PASS/FAIL), the scaling of the time per iteration with the horizon N
(Panda, log-log slope) and with the number of dofs (Panda 7, solo12 18, talos 38: floating
base without contacts), and the first-call compile time of ddpkit's numba kernels.

Crocoddyl is optional: install it beside ddpkit with

    pip install crocoddyl==3.2.1 pin==4.0.0

(Crocoddyl 3.2.1's frame residuals crash next to pin 4.1.0). Without it ddpkit runs alone.

Conventions: Crocoddyl's "iterations" are the passes it ran (``solver.iter + 1`` when it
stopped inside its loop, as benchmarks.crocoddyl_problems.solve); ddpkit's are its
forward passes (its last backward pass, the stopping test, has none). Both stop at
1e-9 (ddpkit's tol_stop, Crocoddyl's th_stop, set explicitly since Crocoddyl's box solvers
default to 5e-5). Crocoddyl runs single-threaded, as ddpkit: the 3.2.1 wheel has OpenMP
and its ShootingProblem defaults to one thread per core, so ``nthreads`` is set to 1 (a
problem with Python-written models runs on one thread anyway; Crocoddyl's warning about it
is kept off the output). OpenBLAS is held to one thread.
"""

from __future__ import annotations

import os
import sys

# Before numpy, when this file is the first thing imported (scripts/bench.py does the same
# before importing ddpkit); otherwise _limit_blas_threads() fixes it at run time.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import ctypes  # noqa: E402
import glob  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from typing import Callable  # noqa: E402

import numpy as np  # noqa: E402

INSTALL_LINE = "pip install crocoddyl==3.2.1 pin==4.0.0"
PROBLEMS = ("panda", "quadrotor", "cartpole", "anymal_walking", "anymal_trotting", "talos_walking")
#: Gait problems: ddpkit's builder and its keywords (Crocoddyl's side: crocoddyl_problems.GAITS).
GAITS = {
    "anymal_walking": ("quadruped_gait", dict(robot="anymal", gait="walking")),
    "anymal_trotting": ("quadruped_gait", dict(robot="anymal", gait="trotting",
                                               step_length=0.15, step_height=0.1)),
    "talos_walking": ("biped_gait", dict(robot="talos_legs", gait="walking")),
}
#: (ddpkit key, ddpkit name, Crocoddyl key): ILQR and Crocoddyl's DDP are both Gauss-Newton.
SOLVER_PAIRS = (("fddp", "FDDP", "fddp"), ("ilqr", "ILQR", "ddp"),
                ("boxfddp", "BoxFDDP", "boxfddp"))
COST_RTOL = 1e-6
TH_STOP = 1e-9
MAXITER = 500
SCALING_N = (50, 100, 200, 400, 800)
SCALING_MAXITER = 10
DOFS_N = 100
DOFS_MAXITER = 5
CROC_NAMES = {"fddp": "SolverFDDP", "ddp": "SolverDDP", "boxfddp": "SolverBoxFDDP"}

# -- environment ---------------------------------------------------------------------------


def _openblas_libs() -> list:
    """The OpenBLAS libraries numpy (and scipy) ship, loaded with ctypes."""
    libs = []
    for pkg in ("numpy", "scipy"):
        try:
            mod = __import__(pkg)
        except ImportError:
            continue
        base = os.path.dirname(os.path.dirname(mod.__file__))
        for path in glob.glob(os.path.join(base, f"{pkg}.libs", "lib*openblas*.so*")):
            try:
                libs.append(ctypes.CDLL(path))
            except OSError:
                pass
    return libs


def _limit_blas_threads() -> str:
    """Hold OpenBLAS to one thread even if numpy was imported before the environment variable
    was set (e.g. through ``ddpkit bench``). Returns a description for the header."""
    found = []
    for lib in _openblas_libs():
        for get, set_ in (("scipy_openblas_get_num_threads64_",
                           "scipy_openblas_set_num_threads64_"),
                          ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
                          ("openblas_get_num_threads", "openblas_set_num_threads")):
            if hasattr(lib, get) and hasattr(lib, set_):
                before = getattr(lib, get)()
                if before != 1:
                    getattr(lib, set_)(1)
                found.append(f"{before}->{getattr(lib, get)()}" if before != 1 else "1")
                break
    env = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    threads = ", ".join(found) if found else "library not found"
    return f"OPENBLAS_NUM_THREADS={env} (OpenBLAS threads: {threads})"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _crocoddyl():
    """(crocoddyl module or None, message)."""
    try:
        import crocoddyl
        import pinocchio
    except ImportError as exc:
        return None, f"Crocoddyl not available ({exc}); install it beside ddpkit: {INSTALL_LINE}"
    if not crocoddyl.__version__.startswith("3.2") or not pinocchio.__version__.startswith("4.0"):
        msg = (f"crocoddyl {crocoddyl.__version__} with pin {pinocchio.__version__}: the reference "
               f"is `{INSTALL_LINE}`")
    else:
        msg = f"crocoddyl {crocoddyl.__version__}, pin {pinocchio.__version__}"
    return crocoddyl, msg


# -- timing helpers ------------------------------------------------------------------------


def _median(values):
    values = [v for v in values if v is not None and np.isfinite(v)]
    return statistics.median(values) if values else math.nan


def _time_call(fn, inner: int = 3) -> float:
    """Mean seconds of ``inner`` calls of ``fn``."""
    t0 = time.perf_counter()
    for _ in range(inner):
        fn()
    return (time.perf_counter() - t0) / inner


def _ratio(a, b) -> float:
    return a / b if (np.isfinite(a) and np.isfinite(b) and b > 0) else math.nan


def _fmt_ms(seconds) -> str:
    if seconds is None or not np.isfinite(seconds):
        return "-"
    ms = 1e3 * seconds
    return f"{ms:.4f}" if ms < 1 else f"{ms:.3f}" if ms < 100 else f"{ms:.1f}"


def _fmt_ratio(r) -> str:
    return "-" if not np.isfinite(r) else f"{r:.2f}x"


# -- the two sides of a case ---------------------------------------------------------------


@dataclass
class Side:
    """One library's problem and solver for one case, with the samples of its timings."""

    label: str
    solve: Callable[[], dict]           # one solve from the guess: iterations, cost, ...
    components: Callable[[], dict]      # one timing of calc, calc_diff, backward, forward
    guess_cost: float
    samples: dict = field(default_factory=lambda: {k: [] for k in (
        "solve", "per_iteration", "calc", "calc_diff", "backward", "backward_loop",
        "forward")})
    last: dict = field(default_factory=dict)
    first_solve: float = math.nan
    error: str = ""

    def record_solve(self, out: dict) -> None:
        self.last = out
        self.samples["solve"].append(out["time"])
        self.samples["per_iteration"].append(out["time"] / max(out["iterations"], 1))

    def record_components(self, comp: dict) -> None:
        for key, value in comp.items():
            self.samples[key].append(value)

    def median(self, key: str) -> float:
        return _median(self.samples[key])


def _dk_side(label, problem, solver_cls, xs, us, maxiter, inner=3) -> Side:
    from ddpkit.solvers.forward import forward_pass

    def solve():
        solver = solver_cls(problem)
        t0 = time.perf_counter()
        res = solver.solve(xs, us, maxiter=maxiter)
        elapsed = time.perf_counter() - t0
        return dict(time=elapsed, iterations=int(res.iterations), cost=float(res.cost),
                    converged=bool(res.converged), status=res.status)

    solver = solver_cls(problem)
    xs0, us0 = solver.initial_guess(xs, us)  # the guess as the solver sees it (box: clipped)
    xs_try, us_try = np.empty_like(xs0), np.empty_like(us0)

    def components():
        p, bp = problem, solver.backward
        out = {"calc": _time_call(lambda: p.calc(xs0, us0), inner)}
        p.calc(xs0, us0)
        out["calc_diff"] = _time_call(lambda: p.calc_diff(xs0, us0, recalc=False), inner)
        gaps = p.gaps(xs0) if solver.multiple_shooting else None
        if gaps is not None and not np.abs(gaps).max() > 0:
            gaps = None  # what the solver does on a feasible guess
        bounds = solver.step_bounds(us0)
        mu = 0.0
        while not bp.run(p, mu, gaps, None, bounds):
            mu = max(1e-6, 10.0 * mu)
            if mu > 1e10:
                break
        out["backward"] = _time_call(lambda: bp.run(p, mu, gaps, None, bounds), inner)
        if solver.box:  # the solver's own loop: sweeps repeated as the active set grows
            solver.linearize(xs0, us0, recalc=False)
            out["backward_loop"] = _time_call(lambda: solver.compute_direction(mu), inner)
        out["forward"] = _time_call(lambda: forward_pass(p, xs0, us0, bp.k, bp.K, 1.0, xs_try,
                                                         us_try, gaps, clamp=solver.box), inner)
        return out

    return Side(label, solve, components, float(problem.calc(xs0, us0)))


def _set_one_thread(problem) -> str:
    """``problem.nthreads = 1``; returns what Crocoddyl printed meanwhile (a build without
    OpenMP warns on stderr that the setting has no effect), kept off the benchmark's output."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        for fd in saved:
            os.dup2(tmp.fileno(), fd)
        try:
            problem.nthreads = 1
        finally:
            for fd, copy in saved.items():
                os.dup2(copy, fd)
                os.close(copy)
        tmp.seek(0)
        return tmp.read().decode(errors="replace")


def _croc_threads_note() -> str:
    """Crocoddyl's default ShootingProblem.nthreads, for the header."""
    from benchmarks import crocoddyl_problems as cp
    try:
        default = cp.cartpole(N=1, model="urdf", actuation="penalty")[0].nthreads
    except Exception as exc:  # pragma: no cover
        return f"Crocoddyl threads unknown ({type(exc).__name__})"
    return f"Crocoddyl ShootingProblem.nthreads set to 1 (its default here: {default})"


def _croc_side(label, croc, problem, solver_key, xs, us, feasible, maxiter, inner=3) -> Side:
    _set_one_thread(problem)
    xs = [np.array(x, dtype=float) for x in xs]
    us = [np.array(u, dtype=float) for u in us]
    cls = getattr(croc, CROC_NAMES[solver_key])

    def solve():
        s = cls(problem)
        s.th_stop = TH_STOP
        t0 = time.perf_counter()
        converged = s.solve(xs, us, int(maxiter), bool(feasible), math.nan)
        elapsed = time.perf_counter() - t0
        it = int(s.iter)
        iterations = it if it >= maxiter else it + 1  # as crocoddyl_problems.solve
        return dict(time=elapsed, iterations=iterations, cost=float(s.cost),
                    converged=bool(converged), status="")

    solver = cls(problem)
    solver.setCandidate(xs, us, bool(feasible))
    X, U = solver.xs, solver.us  # converted once: the timings hold no list conversion

    def components():
        out = {"calc": _time_call(lambda: problem.calc(X, U), inner)}
        out["calc_diff"] = _time_call(lambda: problem.calcDiff(X, U), inner)
        solver.setCandidate(X, U, bool(feasible))
        solver.calcDiff()  # the solver's own derivatives and gaps (fs), untimed
        for _ in range(30):
            try:
                solver.backwardPass()
                break
            except Exception:  # Quu not positive definite: regularise as the solver would
                solver.preg = max(1e-9, 10.0 * solver.preg)
        out["backward"] = _time_call(solver.backwardPass, inner)
        out["backward_loop"] = out["backward"]  # one sweep is Crocoddyl's whole backward pass
        out["forward"] = _time_call(lambda: solver.forwardPass(1.0), inner)
        return out

    return Side(label, solve, components, float(problem.calc(X, U)))


# -- the cases -----------------------------------------------------------------------------


@dataclass
class Case:
    problem: str
    solver: str            # ddpkit's name
    croc_solver: str       # Crocoddyl's
    guess: str             # description of the initial guess
    dk: Side
    croc: list             # Crocoddyl sides (the first one is the reference for targets)
    N: int


def _build_cases(names, pairs, croc, maxiter) -> list:
    import ddpkit as dk
    from ddpkit import problems
    cp = None
    if croc is not None:
        from benchmarks import crocoddyl_problems as cp

    solver_classes = {"fddp": dk.FDDP, "ilqr": dk.ILQR, "boxfddp": dk.BoxFDDP}
    cases = []
    for name in names:
        for key, dk_name, croc_key in pairs:
            box = key == "boxfddp"
            if name == "panda":
                p = problems.panda_reaching(bounded=box)
                us = p.initial_us()
                guess = "us = g(q0) at every node"
                croc_builders = [("Crocoddyl", lambda: cp.panda_reaching(N=p.N, bounded=box))]
            elif name == "quadrotor":
                p = problems.quadrotor(bounded=box)
                us = p.initial_us()
                guess = "us = hover thrust"
                croc_builders = [("Crocoddyl", lambda: cp.quadrotor(N=p.N, bounded=box))]
            elif name == "cartpole":
                bound = 10.0 if box else None
                p = problems.cartpole_swingup(weights="seed", u_bound=bound)
                us = p.initial_us()
                guess = "us = 0" + (", |u| <= 10 (active)" if box else "")
                croc_builders = [("Croc C++ URDF", lambda: cp.cartpole(
                    N=p.N, model="urdf", actuation="penalty", u_bound=bound))]
                if key == "fddp":
                    croc_builders += [
                        ("Croc URDF+Py act", lambda: cp.cartpole(N=p.N, model="urdf",
                                                                 actuation="python")),
                        ("Croc Python model", lambda: cp.cartpole(N=p.N, model="python"))]
            elif name in GAITS:
                if key != "fddp":
                    continue  # the gaits are FDDP problems (Crocoddyl's examples)
                builder, keywords = GAITS[name]
                p = getattr(problems, builder)(**keywords)
                us = p.initial_us()
                guess = "us = quasi-static"
                croc_builders = [("Crocoddyl", lambda name=name: cp.gait(name))]
            else:
                raise ValueError(name)
            if box:
                us = np.clip(us, p.u_lb, p.u_ub)
            if key == "ilqr":
                xs = p.rollout(us)
                guess = f"xs = rollout, {guess}"
            else:
                xs = np.tile(p.x0, (p.N + 1, 1))
                guess = f"xs = [x0]*(N+1), {guess}"
            dk_side = _dk_side("ddpkit", p, solver_classes[key], xs, us, maxiter)
            croc_sides = []
            if croc is not None:
                for label, build in croc_builders:
                    try:
                        cprob, _, cus = build()
                        if name in GAITS:  # each node's own controls, none at an impulse
                            cus = p.per_node(us)
                        else:  # the all-C++ cart-pole has nu = 2: its pole torque starts at 0
                            nu_c = len(cus[0])
                            cus = [np.r_[u, np.zeros(nu_c - len(u))] for u in us]
                        croc_sides.append(_croc_side(label, croc, cprob, croc_key, list(xs), cus,
                                                     key == "ilqr", maxiter))
                    except Exception as exc:  # pragma: no cover - depends on the peer
                        print(f"  ! {name} {label}: could not build ({type(exc).__name__}: {exc})")
            cases.append(Case(name, dk_name, CROC_NAMES[croc_key], guess, dk_side, croc_sides,
                              p.N))
    return cases


def _run_case(case: Case, repeat: int) -> None:
    sides = [case.dk] + case.croc
    for side in sides:  # warm-up (compiles or loads ddpkit's kernels on the first case)
        try:
            out = side.solve()
            side.first_solve = out["time"]
            side.components()
        except Exception as exc:  # pragma: no cover - reported, the others go on
            side.error = f"{type(exc).__name__}: {exc}"
    for _ in range(repeat):
        for side in sides:  # interleaved: ddpkit, then each Crocoddyl variant
            if not side.error:
                side.record_solve(side.solve())
        for side in sides:
            if not side.error:
                try:
                    side.record_components(side.components())
                except Exception as exc:  # pragma: no cover
                    side.error = f"components: {type(exc).__name__}: {exc}"


def _print_case(case: Case, repeat: int) -> list:
    """Print one case's table; returns its cost-mismatch warnings."""
    title = f"{case.problem} - ddpkit {case.solver}"
    if case.croc:
        title += f" vs Crocoddyl {case.croc_solver}"
    print(f"\n=== {title}  (N = {case.N}; {case.guess}) ===")
    cols = [case.dk] + case.croc
    width = 16
    head = f"{'':<24}{'ddpkit':>{width}}"
    for c in case.croc:
        head += f"{c.label:>{width + 2}}{'ratio':>8}"
    print(head)

    def row(name, fn_dk, fn_c=None, ratio=False):
        line = f"{name:<24}{fn_dk(case.dk):>{width}}"
        for c in case.croc:
            line += f"{(fn_c or fn_dk)(c):>{width + 2}}"
            line += f"{_fmt_ratio(_ratio(case.dk.median(ratio), c.median(ratio))):>8}" \
                if ratio else f"{'':>8}"
        print(line)

    row("cost at guess", lambda s: f"{s.guess_cost:.10g}")
    row("iterations", lambda s: str(s.last.get("iterations", "-")) if not s.error else "error")
    row("final cost", lambda s: f"{s.last['cost']:.11g}" if s.last else "-")
    row("converged", lambda s: ("yes" if s.last.get("converged") else "no") if s.last else "-")
    for key, name in (("solve", "solve [ms]"), ("per_iteration", "time/iteration [ms]"),
                      ("calc", "  calc [ms]"), ("calc_diff", "  calc_diff [ms]"),
                      ("backward", "  backward sweep [ms]"),
                      ("backward_loop", "  backward, box loop [ms]"),
                      ("forward", "  forward pass [ms]")):
        if key == "backward_loop" and not case.dk.samples[key]:
            continue
        row(name, lambda s, key=key: _fmt_ms(s.median(key)), ratio=key)
    row("warm-up solve [ms]", lambda s: _fmt_ms(s.first_solve))

    warnings = []
    for side in cols:
        if side.error:
            warnings.append(f"{case.problem} {case.solver}: {side.label} failed: {side.error}")
    if case.dk.last and case.croc:
        line = f"{'same final cost':<24}{'':>{width}}"
        for c in case.croc:
            if not c.last:
                line += f"{'-':>{width + 2}}{'':>8}"
                continue
            a, b = case.dk.last["cost"], c.last["cost"]
            rel = abs(a - b) / max(abs(b), 1e-300)
            g_rel = abs(case.dk.guess_cost - c.guess_cost) / max(abs(c.guess_cost), 1e-300)
            if g_rel > 1e-9:
                warnings.append(f"{case.problem} {case.solver}: the problems differ: cost at the "
                                f"guess {case.dk.guess_cost:.10g} (ddpkit) vs {c.guess_cost:.10g} "
                                f"({c.label}), rel {g_rel:.1e}")
            verdict = "yes" if rel <= COST_RTOL else "NO"
            line += f"{f'{verdict} (rel {rel:.0e})':>{width + 2}}{'':>8}"
            if rel > COST_RTOL:
                lower = "ddpkit lower" if a < b else f"{c.label} lower"
                warnings.append(f"COST MISMATCH {case.problem} {case.solver}: ddpkit {a:.10g} vs "
                                f"{c.label} {b:.10g} (rel {rel:.1e} > {COST_RTOL:g}; {lower})")
        print(line)
        for w in warnings:
            if w.startswith("COST MISMATCH"):
                print(f"  !! {w}")
    return warnings


def _per_iteration_ratio(cases, problem, solver, label=None):
    for case in cases:
        if case.problem == problem and case.solver == solver:
            for c in case.croc:
                if label is None or c.label == label:
                    return _ratio(case.dk.median("per_iteration"), c.median("per_iteration"))
    return math.nan


def _targets(cases, slope=math.nan) -> list:
    """(description, value, limit, ok) of the issue's targets that this run measured."""
    out = []

    def add(desc, value, limit, ok=None):
        if np.isfinite(value):
            out.append((desc, value, limit, value <= limit if ok is None else ok))

    add("Panda FDDP time/iteration, ddpkit/Crocoddyl", _per_iteration_ratio(cases, "panda", "FDDP"),
        1.5)
    add("quadrotor FDDP time/iteration, ddpkit/Crocoddyl",
        _per_iteration_ratio(cases, "quadrotor", "FDDP"), 2.0)
    add("cart-pole FDDP time/iteration, ddpkit/Crocoddyl C++ URDF",
        _per_iteration_ratio(cases, "cartpole", "FDDP", "Croc C++ URDF"), 1.0)
    add("cart-pole FDDP time/iteration, ddpkit/Crocoddyl Python model (>= 5x faster)",
        _per_iteration_ratio(cases, "cartpole", "FDDP", "Croc Python model"), 0.2)
    add("ANYmal walking FDDP time/iteration, ddpkit/Crocoddyl",
        _per_iteration_ratio(cases, "anymal_walking", "FDDP"), 1.5)
    add("Talos walking FDDP time/iteration, ddpkit/Crocoddyl",
        _per_iteration_ratio(cases, "talos_walking", "FDDP"), 1.5)
    if np.isfinite(slope):
        out.append(("Panda time/iteration against N, log-log slope (|slope - 1| <= 0.1)", slope,
                    None, abs(slope - 1.0) <= 0.1))
    return out


# -- scaling -------------------------------------------------------------------------------


def _floating_problems(name: str, N: int, dt: float = 0.01):
    """A floating-base robot without contacts (it falls): ActuationFloatingBase, running
    1e-1·½‖x ⊖ x0‖² + 1e-3·½‖u‖² + 1·½‖log6(M_base⁻¹ M*)‖², terminal
    1e2·½‖log6(...)‖² + 1e-1·½‖x ⊖ x0‖², M* = the standing base moved 0.1 m along x.
    Returns (ddpkit problem, Crocoddyl problem or None, xs, us) with xs = [x0]*(N+1), us = 0."""
    import pinocchio as pin

    from ddpkit.multibody.actuation import ActuationFloatingBase
    from ddpkit.costs import CostSum, ResidualControl, ResidualFramePlacement, ResidualState
    from ddpkit.problems._common import load_robot, multibody_problem
    from ddpkit.state import StateMultibody

    reference = {"solo12": "standing", "talos": "half_sitting"}[name]
    robot = load_robot(name, (), reference)
    model = robot.model
    q0 = robot.q_ref.copy()
    x0 = np.concatenate([q0, np.zeros(model.nv)])
    fid = model.getFrameId("base_link")
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    M_ref = pin.SE3(np.eye(3), data.oMf[fid].translation + np.array([0.1, 0.0, 0.0]))
    w_x, w_u, w_goal, w_goal_T, w_x_T = 1e-1, 1e-3, 1.0, 1e2, 1e-1

    state = StateMultibody(model)
    act = ActuationFloatingBase(state)
    nu = act.nu
    goal = ResidualFramePlacement(state, fid, M_ref, nu)
    running, terminal = CostSum(state, nu), CostSum(state, nu)
    running.add("state", ResidualState(state, x0, nu), w_x)
    running.add("control", ResidualControl(state, nu), w_u)
    running.add("goal", goal, w_goal)
    terminal.add("goal", goal, w_goal_T)
    terminal.add("state", ResidualState(state, x0, nu), w_x_T)
    dk_problem = multibody_problem(state, act, running, terminal, x0, N, dt, "semi-implicit")

    croc_problem = None
    croc, _ = _crocoddyl()
    if croc is not None:
        cmodel = model.copy()
        cstate = croc.StateMultibody(cmodel)
        cact = croc.ActuationModelFloatingBase(cstate)
        cgoal = croc.CostModelResidual(cstate, croc.ResidualModelFramePlacement(cstate, fid, M_ref,
                                                                                 nu))
        cx = croc.CostModelResidual(cstate, croc.ResidualModelState(cstate, x0, nu))
        cu = croc.CostModelResidual(cstate, croc.ResidualModelControl(cstate, nu))
        rc, tc = croc.CostModelSum(cstate, nu), croc.CostModelSum(cstate, nu)
        rc.addCost("state", cx, w_x)
        rc.addCost("control", cu, w_u)
        rc.addCost("goal", cgoal, w_goal)
        tc.addCost("goal", cgoal, w_goal_T)
        tc.addCost("state", cx, w_x_T)
        dam = croc.DifferentialActionModelFreeFwdDynamics
        run_m = croc.IntegratedActionModelEuler(dam(cstate, cact, rc), dt)
        term_m = croc.IntegratedActionModelEuler(dam(cstate, cact, tc), 0.0)
        for m in (run_m, term_m):
            m.u_lb, m.u_ub = np.full(nu, -np.inf), np.full(nu, np.inf)
        croc_problem = croc.ShootingProblem(x0, [run_m] * N, term_m)
    xs = np.tile(x0, (N + 1, 1))
    us = np.zeros((N, nu))
    return dk_problem, croc_problem, xs, us


def _scaling_sides(dk_problem, croc_problem, xs, us, croc, maxiter) -> list:
    """ddpkit's FDDP (and Crocoddyl's, when given) on one scaling problem."""
    import ddpkit as dk

    sides = [_dk_side("ddpkit", dk_problem, dk.FDDP, xs, us, maxiter)]
    if croc is not None and croc_problem is not None:
        sides.append(_croc_side("Crocoddyl", croc, croc_problem, "fddp", list(xs), list(us),
                                False, maxiter))
    return sides


def _interleaved(points: dict, repeat: int) -> None:
    """One warm-up solve of every side, then ``repeat`` rounds that each solve every side
    of every point once: a burst of machine load falls on all points alike instead of
    on the few measured while it lasts."""
    for sides in points.values():
        for side in sides:
            side.solve()
    for _ in range(repeat):
        for sides in points.values():
            for side in sides:
                side.record_solve(side.solve())


def _scaling_summary(sides: list) -> dict:
    dk_side = sides[0]
    out = {"ddpkit": dk_side.median("per_iteration"),
           "ddpkit_iterations": dk_side.last["iterations"],
           "ddpkit_guess_cost": dk_side.guess_cost,
           "ddpkit_samples": dk_side.samples["per_iteration"]}
    if len(sides) > 1:
        out.update(crocoddyl=sides[1].median("per_iteration"),
                   crocoddyl_iterations=sides[1].last["iterations"],
                   crocoddyl_guess_cost=sides[1].guess_cost,
                   crocoddyl_samples=sides[1].samples["per_iteration"])
    return out


def _slope(ns, ts) -> float:
    ns, ts = np.asarray(ns, float), np.asarray(ts, float)
    ok = np.isfinite(ts) & (ts > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(ns[ok]), np.log(ts[ok]), 1)[0])


def _scaling_horizon(croc, ns, repeat) -> dict:
    from ddpkit import problems
    cp = None
    if croc is not None:
        from benchmarks import crocoddyl_problems as cp
    print(f"\n=== Scaling with the horizon: Panda FDDP, maxiter = {SCALING_MAXITER}, "
          f"median of {repeat} after a warm-up, every N solved in each round ===")
    print(f"{'N':>6}{'iters dk/croc':>15}{'ddpkit ms/it':>14}{'Croc ms/it':>13}{'ratio':>8}"
          f"{'dk us/it/node':>15}{'croc us/it/node':>17}")
    sides = {}
    for N in ns:
        p = problems.panda_reaching(N=N)
        xs, us = np.tile(p.x0, (N + 1, 1)), p.initial_us()
        cprob = cp.panda_reaching(N=N)[0] if cp is not None else None
        sides[N] = _scaling_sides(p, cprob, xs, us, croc, SCALING_MAXITER)
    _interleaved(sides, repeat)
    points = {}
    for N in ns:
        pt = points[N] = _scaling_summary(sides[N])
        c = pt.get("crocoddyl", math.nan)
        its = f"{pt['ddpkit_iterations']}/{pt.get('crocoddyl_iterations', '-')}"
        print(f"{N:>6}{its:>15}{_fmt_ms(pt['ddpkit']):>14}{_fmt_ms(c):>13}"
              f"{_fmt_ratio(_ratio(pt['ddpkit'], c)):>8}{1e6 * pt['ddpkit'] / N:>15.2f}"
              f"{(f'{1e6 * c / N:.2f}' if np.isfinite(c) else '-'):>17}")
    s_dk = _slope(ns, [points[n]["ddpkit"] for n in ns])
    s_c = _slope(ns, [points[n].get("crocoddyl", math.nan) for n in ns])
    ok = abs(s_dk - 1.0) <= 0.1
    print(f"log-log slope of time/iteration against N: ddpkit {s_dk:.3f}, Crocoddyl "
          f"{s_c:.3f}  (target: ddpkit within 10% of 1: {'PASS' if ok else 'FAIL'})")
    if np.isfinite(s_c) and abs(s_c - 1.0) > 0.1:
        print("  note: Crocoddyl's sweep is linear in N too; its slope off 1 by more than 10% "
              "says this run's timings are noisy (machine load)")
    return {"N": list(ns), "points": points, "slope_ddpkit": s_dk, "slope_crocoddyl": s_c,
            "maxiter": SCALING_MAXITER}


def _scaling_dofs(croc, repeat) -> dict:
    from ddpkit import problems
    cp = None
    if croc is not None:
        from benchmarks import crocoddyl_problems as cp
    print(f"\n=== Scaling with the dofs: FDDP, N = {DOFS_N}, maxiter = {DOFS_MAXITER}, median "
          f"of {repeat} after a warm-up, every robot solved in each round (solo12, talos: "
          f"floating base, no contacts) ===")
    print(f"{'robot':<8}{'nv':>4}{'nu':>4}{'iters dk/croc':>15}{'ddpkit ms/it':>14}"
          f"{'Croc ms/it':>13}{'ratio':>8}{'same cost at guess':>20}")
    sides, sizes = {}, {}
    for name in ("panda", "solo12", "talos"):
        try:
            if name == "panda":
                p = problems.panda_reaching(N=DOFS_N)
                xs, us = np.tile(p.x0, (p.N + 1, 1)), p.initial_us()
                cprob = cp.panda_reaching(N=DOFS_N)[0] if cp is not None else None
            else:
                p, cprob, xs, us = _floating_problems(name, DOFS_N)
            sides[name] = _scaling_sides(p, cprob, xs, us, croc, DOFS_MAXITER)
        except Exception as exc:  # pragma: no cover - a robot may be missing
            print(f"{name:<8} failed: {type(exc).__name__}: {exc}")
            continue
        sizes[name] = int(p.state.ndx // 2), int(p.nu)
    _interleaved(sides, repeat)
    rows = {}
    for name in sides:
        pt = rows[name] = _scaling_summary(sides[name])
        pt["nv"], pt["nu"] = sizes[name]
        c = pt.get("crocoddyl", math.nan)
        same = "-"
        if "crocoddyl_guess_cost" in pt:
            rel = abs(pt["ddpkit_guess_cost"] - pt["crocoddyl_guess_cost"]) / max(
                abs(pt["crocoddyl_guess_cost"]), 1e-300)
            same = f"{'yes' if rel <= 1e-9 else 'NO'} ({rel:.0e})"
        its = f"{pt['ddpkit_iterations']}/{pt.get('crocoddyl_iterations', '-')}"
        print(f"{name:<8}{pt['nv']:>4}{pt['nu']:>4}{its:>15}{_fmt_ms(pt['ddpkit']):>14}"
              f"{_fmt_ms(c):>13}{_fmt_ratio(_ratio(pt['ddpkit'], c)):>8}{same:>20}")
    if len(rows) >= 2:
        nvs = [rows[r]["nv"] for r in rows]
        print(f"log-log slope of time/iteration against nv: ddpkit "
              f"{_slope(nvs, [rows[r]['ddpkit'] for r in rows]):.2f}, Crocoddyl "
              f"{_slope(nvs, [rows[r].get('crocoddyl', math.nan) for r in rows]):.2f}")
    return rows


# -- compile time --------------------------------------------------------------------------

_COMPILE_SNIPPET = (
    "import json, time\n"
    "t0 = time.perf_counter()\n"
    "import ddpkit\n"
    "from ddpkit.solvers import kernels\n"
    "t1 = time.perf_counter()\n"
    "kernels.warm_up()\n"
    "t2 = time.perf_counter()\n"
    "out = {'import': t1 - t0, 'warm_up': t2 - t1}\n"
    "for name in ('panda_reaching', 'quadrotor'):\n"
    "    t = time.perf_counter()\n"
    "    ddpkit.FDDP(getattr(ddpkit.problems, name)()).solve(maxiter=3)\n"
    "    out[name] = time.perf_counter() - t\n"
    "print(json.dumps(out))\n"
)


def _warm_up_subprocess(cache_dir: str | None) -> dict:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    proc = subprocess.run([sys.executable, "-c", _COMPILE_SNIPPET], env=env,
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _compile_times() -> dict:
    print("\n=== First call in a fresh process: kernels.warm_up() (the solver kernels), then "
          "a first 3-iteration FDDP solve of Panda and of the quadrotor (model kernels, "
          "robot loading) ===")
    tmp = tempfile.mkdtemp(prefix="ddpkit-numba-cold-")
    try:
        cold = _warm_up_subprocess(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    _warm_up_subprocess(None)  # make sure the normal cache holds the current kernels
    warm = _warm_up_subprocess(None)
    for label, r in (("cold (empty NUMBA_CACHE_DIR: compiles)", cold),
                     ("warm (normal on-disk cache: loads)", warm)):
        if "error" in r:
            print(f"  {label:<42} failed: {r['error']}")
        else:
            print(f"  {label:<42} warm_up {r['warm_up']:6.2f} s, first Panda solve "
                  f"{r['panda_reaching']:5.2f} s, first quadrotor solve {r['quadrotor']:5.2f} s"
                  f"   (import ddpkit {r['import']:.2f} s)")
    print("  Crocoddyl: none (C++ compiled ahead of time)")
    return {"cold": cold, "warm": warm}


# -- main ----------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="ddpkit bench",
        description="ddpkit against Crocoddyl on the problems of docs/problems.md. Crocoddyl is "
                    f"optional: `{INSTALL_LINE}`.")
    ap.add_argument("--problems", nargs="+", choices=PROBLEMS, default=list(PROBLEMS),
                    metavar="NAME", help=f"subset of {', '.join(PROBLEMS)} (default: all)")
    ap.add_argument("--repeat", type=int, default=None,
                    help="timed solves per library and case, after one warm-up (default 7; "
                         "3 with --quick)")
    ap.add_argument("--scaling", action=argparse.BooleanOptionalAction, default=True,
                    help="also time the scaling with N and with the dofs (default: on)")
    ap.add_argument("--quick", action="store_true",
                    help="short run: 3 repeats, FDDP only, N up to 200, 1 repeat for scaling")
    ap.add_argument("--no-compile", dest="compile", action="store_false",
                    help="skip the first-call compile timing (subprocesses)")
    ap.add_argument("--json", metavar="FILE", help="save the raw numbers as JSON")
    return ap


def _header(croc_msg: str, blas: str, repeat: int) -> dict:
    import numba
    import pinocchio

    import ddpkit
    info = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "python": platform.python_version(),
        "numpy": np.__version__, "numba": numba.__version__,
        "pinocchio": pinocchio.__version__, "ddpkit": ddpkit.__version__,
        "crocoddyl": croc_msg, "nproc": os.cpu_count(), "cpu": _cpu_model(),
        "loadavg": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "blas": blas, "repeat": repeat,
    }
    print("ddpkit benchmark against Crocoddyl (docs/problems.md)")
    print(f"  date {info['date']}; python {info['python']}, numpy {info['numpy']}, numba "
          f"{info['numba']}, pinocchio {info['pinocchio']}, ddpkit {info['ddpkit']}")
    print(f"  {croc_msg}")
    print(f"  machine: {info['nproc']} cores, {info['cpu']}; load average at start "
          f"{' '.join(f'{x:.2f}' for x in info['loadavg']) if info['loadavg'] else '?'}")
    croc_threads = _croc_threads_note() if _crocoddyl()[0] is not None else ""
    print(f"  threads: {blas}; ddpkit single-threaded; {croc_threads or 'no Crocoddyl'}")
    print(f"  timing: one warm-up, then {repeat} rounds of (ddpkit solve, Crocoddyl solve) "
          f"interleaved; medians. Components timed at the initial guess (mean of 3 calls per "
          f"round). Stop tolerance 1e-9 in both; same cost = relative {COST_RTOL:g}.")
    return info


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the exit code (0, or 2 on bad arguments)."""
    args = _parser().parse_args(argv)
    repeat = args.repeat if args.repeat is not None else (3 if args.quick else 7)
    if repeat < 1:
        print("ddpkit bench: --repeat must be a positive integer", file=sys.stderr)
        return 2
    t_start = time.perf_counter()
    blas = _limit_blas_threads()
    croc, croc_msg = _crocoddyl()
    info = _header(croc_msg, blas, repeat)
    if croc is None:
        print(f"\n  Crocoddyl is missing: ddpkit runs alone. Install it with\n      {INSTALL_LINE}")

    from ddpkit.solvers import kernels
    t0 = time.perf_counter()
    kernels.warm_up()
    print(f"  kernels.warm_up() in this process: {time.perf_counter() - t0:.2f} s")

    pairs = SOLVER_PAIRS[:1] if args.quick else SOLVER_PAIRS
    cases = _build_cases(args.problems, pairs, croc, MAXITER)
    warnings = []
    for case in cases:
        _run_case(case, repeat)
        warnings += _print_case(case, repeat)
        sys.stdout.flush()

    results = {"info": info, "cases": [], "warnings": warnings}
    for case in cases:
        results["cases"].append({
            "problem": case.problem, "solver": case.solver, "crocoddyl_solver": case.croc_solver,
            "N": case.N, "guess": case.guess,
            "sides": [{"label": s.label, "guess_cost": s.guess_cost, "last": s.last,
                       "first_solve": s.first_solve, "samples": s.samples, "error": s.error}
                      for s in [case.dk] + case.croc]})
    if args.scaling:
        ns = SCALING_N[:3] if args.quick else SCALING_N
        srep = 1 if args.quick else max(1, min(5, repeat))
        results["scaling_N"] = _scaling_horizon(croc, ns, srep)
        results["scaling_dofs"] = _scaling_dofs(croc, srep)
    if args.compile:
        results["compile"] = _compile_times()

    slope = results.get("scaling_N", {}).get("slope_ddpkit", math.nan)
    targets = _targets(cases, slope) if croc is not None else []
    results["targets"] = [dict(target=d, value=v, limit=l, passed=ok) for d, v, l, ok in targets]
    if targets:
        print("\n=== Targets (ratios of medians in this run) ===")
        for desc, value, limit, ok in targets:
            bound = f"<= {limit:g}x" if limit is not None else ""
            unit = "x" if limit is not None else " "
            print(f"  {desc:<74} {value:6.3f}{unit} {bound:>8}  {'PASS' if ok else 'FAIL'}")
    if warnings:
        print("\n=== Warnings ===")
        for w in warnings:
            print(f"  !! {w}")
    elapsed = time.perf_counter() - t_start
    results["elapsed"] = elapsed
    print(f"\nTotal time {elapsed:.0f} s; load average at the end "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(_finite(results), f, indent=1, default=_json_default)
        print(f"raw numbers saved to {args.json}")
    return 0


def _finite(obj):
    """``obj`` with NaN and infinities as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


if __name__ == "__main__":
    sys.exit(main())
