"""Convergence plots with matplotlib (imported lazily, on the non-interactive Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddpkit.solvers.result import History, SolverResult


def _pyplot():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_convergence(history: History | SolverResult, path: str | Path | None = None,
                     title: str = "convergence"):
    """Cost and ||Qu||_inf per iteration on a log scale; saved as PNG when ``path`` is
    given. Returns the matplotlib figure."""
    if isinstance(history, SolverResult):
        history = history.history
    if not isinstance(history, History) or len(history) == 0:
        raise ValueError("history: expected a non-empty History or SolverResult")
    plt = _pyplot()
    h = history.as_arrays()
    it = np.arange(len(history))  # row 0 is the initial guess
    fig, (ax_cost, ax_grad) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 5.6))
    ax_cost.semilogy(it, h["cost"], "o-", ms=3)
    ax_cost.set_ylabel("cost")
    ax_grad.semilogy(it, np.maximum(h["qu_inf"], 1e-300), "o-", ms=3, color="C1")
    ax_grad.set_ylabel(r"$\|Q_u\|_\infty$")
    ax_grad.set_xlabel("iteration")
    for ax in (ax_cost, ax_grad):
        ax.grid(True, which="both", alpha=0.3)
    ax_cost.set_title(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig
