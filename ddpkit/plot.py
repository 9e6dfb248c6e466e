"""Plots with matplotlib (imported lazily, on the non-interactive Agg backend): a solver's
convergence, a trajectory of a problem, a closed-loop MPC run.

Each function returns its matplotlib figure; given a ``path`` it saves the figure there
(PNG, or any format matplotlib infers from the suffix) and closes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddpkit.problem import ShootingProblem
from ddpkit._checks import as_dt, as_matrix
from ddpkit.control.simulation import ClosedLoopResult
from ddpkit.solvers.result import History, SolverResult
from ddpkit.viz import time_step

#: Above this many components, a panel gets no legend.
_MAX_LEGEND = 8
_INLINE = "module://matplotlib_inline.backend_inline"


def plot_convergence(history: History | SolverResult, path: str | Path | None = None,
                     title: str = "convergence"):
    """Per iteration: cost, ||Qu||_inf, the accepted step alpha, the regularisation mu,
    the largest gap and the number of active bounds, on log scales where the values
    span decades (a column holding zeros gets a scale linear near 0)."""
    if isinstance(history, SolverResult):
        history = history.history
    if not isinstance(history, History) or len(history) == 0:
        raise ValueError("history: expected a non-empty History or SolverResult")
    plt = _pyplot()
    h = history.as_arrays()
    it = np.arange(len(history))  # row 0 is the initial guess
    panels = [("cost", "cost", True), ("qu_inf", r"$\|Q_u\|_\infty$", True),
              ("alpha", r"step $\alpha$", False), ("mu", r"regularisation $\mu$", True),
              ("gaps", "largest gap", True), ("active", "active bounds", False)]
    fig, axes = plt.subplots(3, 2, sharex=True, figsize=(9.6, 7.2))
    _integer_ticks(axes[-1, 1])
    for ax, (column, label, log) in zip(axes.flat, panels):
        _iteration_panel(ax, it, h[column], label, log)
    for ax in axes[-1]:
        ax.set_xlabel("iteration")
    fig.suptitle(title)
    return _finish(fig, axes, path)


def plot_trajectory(problem: ShootingProblem, result_or_xs_us, path: str | Path | None = None,
                    title: str = "trajectory"):
    """States and controls of a trajectory of ``problem`` against time (``problem.info.dt``
    or its first node's ``dt``; the node index if neither exists), the controls' finite
    bounds dashed. ``result_or_xs_us``: a SolverResult or a pair ``(xs, us)`` of shapes
    (N+1, nx) and (N, nu). A multibody state is split into configuration and velocity."""
    if not isinstance(problem, ShootingProblem):
        raise ValueError(f"problem: expected a ShootingProblem, got {type(problem).__name__}")
    if isinstance(result_or_xs_us, SolverResult):
        result_or_xs_us = result_or_xs_us.xs, result_or_xs_us.us
    elif not (isinstance(result_or_xs_us, (tuple, list)) and len(result_or_xs_us) == 2):
        raise ValueError("result_or_xs_us: expected a SolverResult or a pair (xs, us), got "
                         f"{type(result_or_xs_us).__name__}")
    xs = as_matrix(result_or_xs_us[0], (problem.N + 1, problem.nx), "xs")
    us = problem.check_us(result_or_xs_us[1], "us")  # padded where nodes have fewer
    dt = time_step(problem)
    t = np.arange(problem.N + 1) * (dt or 1.0)
    nq = getattr(problem.state, "nq", None)
    groups = [("q", xs[:, :nq]), ("v", xs[:, nq:])] if nq is not None else [("x", xs)]
    plt = _pyplot()
    fig, axes = plt.subplots(len(groups) + 1, 1, sharex=True,
                             figsize=(6.4, 2.4 * (len(groups) + 1)))
    for ax, (name, values) in zip(axes, groups):
        _lines(ax, t, values, name)
    _lines(axes[-1], t, us, "u")
    lb, ub = problem.u_lb, problem.u_ub
    for i in range(problem.nu):
        for bound in (lb[:, i], ub[:, i]):
            if np.isfinite(bound).any():
                axes[-1].stairs(bound, t, baseline=None, ls="--", lw=1, color=f"C{i}")
    axes[-1].set_xlabel("time [s]" if dt else "node")
    fig.suptitle(title)
    return _finish(fig, axes, path)


def plot_closed_loop(run: ClosedLoopResult, dt: float, path: str | Path | None = None,
                     title: str = "closed loop"):
    """An MPC run of control period ``dt``: true states and applied controls against
    time, and the solver's iterations and wall time at each control step."""
    if not isinstance(run, ClosedLoopResult):
        raise ValueError(f"run: expected a ClosedLoopResult, got {type(run).__name__}")
    dt = as_dt(dt)
    steps = len(run.us)
    if steps == 0 or len(run.xs) != steps + 1 or len(run.stats) != steps:
        raise ValueError(f"run: expected steps+1 states, steps controls and steps stats "
                         f"(steps > 0), got {len(run.xs)}, {steps} and {len(run.stats)}")
    plt = _pyplot()
    t = np.arange(steps + 1) * dt
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(6.4, 8.0))
    _lines(axes[0], t, np.asarray(run.xs), "x")
    _lines(axes[1], t, np.asarray(run.us), "u")
    axes[2].stairs(run.iterations, t, baseline=None)
    axes[2].set_ylabel("solver iterations")
    _integer_ticks(axes[2])
    axes[3].stairs(1e3 * run.solve_times, t, baseline=None, color="C1")
    axes[3].axhline(1e3 * dt, ls="--", lw=1, color="k", label="control period")
    axes[3].set_ylabel("solve time [ms]")
    axes[3].legend(fontsize="small")
    axes[3].set_xlabel("time [s]")
    fig.suptitle(title)
    return _finish(fig, axes, path)


def _pyplot():
    """pyplot, on the Agg backend unless Jupyter's inline one is in use."""
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", _INLINE):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, axes, path: str | Path | None):
    """Grid every panel, lay the figure out, and save and close it if ``path`` is given."""
    for ax in np.ravel(axes):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
        _pyplot().close(fig)
    return fig


def _iteration_panel(ax, it: np.ndarray, values: np.ndarray, label: str, log: bool) -> None:
    """``values`` per iteration; if ``log``, on a log scale when all are positive, symlog
    (linear below the smallest positive value) with zeros among them, else linear."""
    ax.plot(it, values, "o-", ms=3)
    ax.set_ylabel(label)
    positive = values[values > 0]
    if not np.any(values):
        ax.set_yticks([0])
        ax.text(0.5, 0.6, "0 at every iteration", transform=ax.transAxes, ha="center",
                color="0.4")
    elif log and positive.size == values.size:
        ax.set_yscale("log")
    elif log and positive.size and np.all(values >= 0):
        ax.set_yscale("symlog", linthresh=positive.min())
        ax.set_ylim(bottom=0)


def _integer_ticks(ax) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))


def _lines(ax, t: np.ndarray, values: np.ndarray, name: str) -> None:
    """One line per column of ``values`` against ``t``, labelled name[i]: through the
    points if there is one row per time, else held constant between consecutive times
    (controls, one row fewer)."""
    for i, column in enumerate(values.T):
        style = {"color": f"C{i}", "label": f"{name}[{i}]", "lw": 1.5}
        if len(column) == len(t):
            ax.plot(t, column, **style)
        else:
            ax.stairs(column, t, baseline=None, **style)
    ax.set_ylabel(name)
    if 0 < values.shape[1] <= _MAX_LEGEND:
        ax.legend(fontsize="small", ncol=min(values.shape[1], 4), loc="best")
