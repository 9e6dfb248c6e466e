"""Many problems at once: in this process, on local processes, or on a Dask cluster.

    results = dk.solve_many(problems, solver="FDDP", executor="processes", maxiter=200)
    results = dk.solve_many(dk.problems.quadrotor, params=[{"target": t} for t in targets])

A task is a problem, or a builder with one keyword set (the builder's own keywords, plus
``x0``, ``init_xs`` and ``init_us`` applied to the built problem and its solve). A worker
solves it with the same code and the same inputs as a serial loop, one thread each, so the
results are bit-identical whichever executor ran them. A task that raises gives a
:class:`FailedSolve` in its place; the others go on. Problems travel pickled: a
:class:`~ddpkit.problem.ShootingProblem` pickles as its models (32 kB for the Panda).
"""

from __future__ import annotations

import os
import sys
import traceback
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from ddpkit._checks import as_count
from ddpkit.problem import ShootingProblem
from ddpkit.solvers import DDP, FDDP, ILQR, BoxDDP, BoxFDDP, SolverResult
from ddpkit.solvers.ddp import SolverDDPFamily

if TYPE_CHECKING:  # concurrent.futures and multiprocessing load when processes are used
    from concurrent.futures import Executor, ProcessPoolExecutor

#: The solvers by name (any case).
SOLVERS = {cls.__name__.lower(): cls for cls in (ILQR, DDP, FDDP, BoxDDP, BoxFDDP)}
#: A task's keywords that are not the builder's: the problem's x0 (or ``dx0``, a tangent
#: step from the built problem's x0: x0 ⊕ dx0) and the solve's guess.
TASK_KEYS = ("x0", "dx0", "init_xs", "init_us")
#: ``solve()``'s own options; the others go to the solver's constructor.
SOLVE_OPTIONS = ("maxiter", "time_limit", "init_xs", "init_us")
#: Below this many tasks, no progress bar unless asked for.
PROGRESS_FROM = 50


@dataclass
class FailedSolve:
    """A task that raised: ``error`` its message, ``traceback`` where; never converged."""

    error: str
    traceback: str = ""
    params: dict = field(default_factory=dict)
    converged: bool = False

    @property
    def status(self) -> str:
        """"failed: <error>", as a SolverResult's status says why it stopped."""
        return f"failed: {self.error}"


def solver_class(solver) -> type[SolverDDPFamily]:
    """A solver class from a class of the DDP family or its name (any case)."""
    if isinstance(solver, type) and issubclass(solver, SolverDDPFamily):
        return solver
    if isinstance(solver, str) and solver.lower() in SOLVERS:
        return SOLVERS[solver.lower()]
    raise ValueError(f"solver: expected one of {[c.__name__ for c in SOLVERS.values()]} "
                     f"(any case) or a solver class, got {solver!r}")


def solve_task(problem, params: dict, solver: type[SolverDDPFamily],
               options: dict) -> SolverResult | FailedSolve:
    """One task: build the problem if it is a builder, solve it; a raise becomes a
    :class:`FailedSolve`."""
    try:
        params = dict(params)
        task = {key: params.pop(key) for key in TASK_KEYS if key in params}
        if not isinstance(problem, ShootingProblem):
            problem = problem(**params)
        if "x0" in task:
            problem.x0 = task["x0"]
        if "dx0" in task:
            problem.x0 = problem.state.integrate(problem.x0, np.asarray(task["dx0"], float))
        solve = {key: options[key] for key in SOLVE_OPTIONS if key in options}
        solve.update((key, task[key]) for key in ("init_xs", "init_us") if key in task)
        built = {key: value for key, value in options.items() if key not in SOLVE_OPTIONS}
        return solver(problem, **built).solve(**solve)
    except Exception as exc:  # the task's own failure, reported in its place
        return FailedSolve(f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                           dict(params))


def _run(task: tuple) -> tuple[int, SolverResult | FailedSolve]:
    index, problem, params, solver, options = task
    return index, solve_task(problem, params, solver, options)


def _one_thread() -> None:
    """Worker start: one BLAS/OpenMP thread where the libraries are loaded afresh (a
    spawned worker); the products of a node are far below BLAS's threading threshold."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def _tasks(problems, params, solver, options) -> list[tuple]:
    """Checked tasks (index, problem or builder, params, solver class, options)."""
    if callable(problems) and not isinstance(problems, ShootingProblem):
        if params is None:
            raise ValueError("params: a builder needs a sequence of keyword sets, got None")
        try:
            params = [dict(p) for p in params]
        except (TypeError, ValueError):
            raise ValueError("params: expected a sequence of dicts of keywords") from None
        return [(i, problems, p, solver, options) for i, p in enumerate(params)]
    if isinstance(problems, ShootingProblem) or not isinstance(problems, Sequence):
        raise ValueError("problems: expected a sequence of ShootingProblem or a builder, "
                         f"got {type(problems).__name__}")
    for i, problem in enumerate(problems):
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problems[{i}]: expected a ShootingProblem, "
                             f"got {type(problem).__name__}")
    if params is not None:
        raise ValueError("params: only with a builder (problems is a list of problems)")
    return [(i, p, {}, solver, options) for i, p in enumerate(problems)]


def _bar(total: int, progress: bool | None):
    """A tqdm progress bar when wanted and available, else None."""
    if not (progress or (progress is None and total >= PROGRESS_FROM)):
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc="solve_many", unit="solve")


def solve_many(problems, solver="FDDP", executor="processes", workers: int | None = None,
               *, params: Sequence[dict] | None = None, progress: bool | None = None,
               on_result: Callable | None = None, **options) -> list:
    """Solve many problems; the results (a :class:`~ddpkit.solvers.SolverResult`, or a
    :class:`FailedSolve` for a task that raised) in input order.

    Parameters
    ----------
    problems: a sequence of ShootingProblem, or a builder (such as
        ``dk.problems.quadrotor``) called with each keyword set of ``params``; a set may
        also hold ``x0`` (set on the built problem) or ``dx0`` (x0 ⊕ dx0), ``init_xs``
        and ``init_us``.
    solver: a solver class of the DDP family or its name, any case ("fddp", "BoxDDP").
    executor: "serial" (this process), "processes" (local processes, one thread each), a
        Dask ``distributed.Client`` (its cluster's workers), or any
        ``concurrent.futures.Executor``.
    workers: the number of local processes (default: every core); only for "processes".
    progress: a progress bar (tqdm) on standard error; default for 50 tasks or more.
    on_result: ``on_result(index, result)`` in this process as each task finishes (in
        the order they finish): where a sweep writes its dataset.
    options: the solver's options (``tol_grad=...``) and ``solve()``'s (``maxiter``,
        ``time_limit``, ``init_xs``, ``init_us``), the same for every task.
    """
    solver = solver_class(solver)
    tasks = _tasks(problems, params, solver, options)
    if workers is not None:
        workers = as_count(workers, "workers", 1)
    bar = _bar(len(tasks), progress)
    results: list = [None] * len(tasks)

    def done(index: int, result) -> None:
        results[index] = result
        if on_result is not None:
            on_result(index, result)
        if bar is not None:
            bar.update(1)

    try:
        if isinstance(executor, str) and executor == "serial":
            for task in tasks:
                done(*_run(task))
        elif isinstance(executor, str) and executor == "processes":
            with _local_pool(workers or os.cpu_count() or 1) as pool:
                _gather(pool, tasks, done)
        elif _is_executor(executor):
            _gather(executor, tasks, done)
        elif _is_dask_client(executor):
            _gather_dask(executor, tasks, done)
        else:
            raise ValueError("executor: expected 'serial', 'processes', a Dask "
                             "distributed.Client or a concurrent.futures.Executor, "
                             f"got {executor!r}")
    finally:
        if bar is not None:
            bar.close()
    return results


def _is_executor(executor) -> bool:
    """Whether ``executor`` is a concurrent.futures.Executor (whose module is then loaded)."""
    futures = sys.modules.get("concurrent.futures")
    return futures is not None and isinstance(executor, futures.Executor)


def _local_pool(workers: int) -> ProcessPoolExecutor:
    """Local processes: forked where the platform allows (they start at once with the
    compiled kernels loaded), spawned elsewhere."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method),
                               initializer=_one_thread)


def _gather(pool: Executor, tasks: list, done: Callable) -> None:
    from concurrent.futures import as_completed

    futures = [pool.submit(_run, task) for task in tasks]
    for future in as_completed(futures):
        done(*future.result())


def _is_dask_client(executor) -> bool:
    try:
        from distributed import Client
    except ImportError:
        return False
    return isinstance(executor, Client)


def _gather_dask(client, tasks: list, done: Callable) -> None:
    from distributed import as_completed as dask_completed

    futures = client.map(_run, tasks, pure=False)
    for future in dask_completed(futures):
        done(*future.result())


def results_equal(a, b) -> bool:
    """True when two results hold the same trajectory, policy and cost, bit for bit."""
    if isinstance(a, FailedSolve) or isinstance(b, FailedSolve):
        return isinstance(a, FailedSolve) and isinstance(b, FailedSolve) and a.error == b.error
    return (a.cost == b.cost and a.iterations == b.iterations and a.status == b.status
            and all(_same(getattr(a, n), getattr(b, n)) for n in ("xs", "us", "k", "K")))


def _same(a, b) -> bool:
    """Equal arrays, or equal lists of each node's arrays (different control sizes)."""
    if isinstance(a, list) or isinstance(b, list):
        return (isinstance(a, list) and isinstance(b, list) and len(a) == len(b)
                and all(np.array_equal(x, y) for x, y in zip(a, b)))
    return np.array_equal(a, b)
