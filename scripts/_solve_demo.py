"""What scripts/panda_reaching.py and scripts/quadrotor.py share: ``ddpkit solve PROBLEM``
with the scripts' defaults (500 iterations, ||Qu||_inf <= 1e-8), which the command line
may override."""

from __future__ import annotations

import os
import sys
from pathlib import Path

# The solvers make many products of small matrices: a multithreaded BLAS only adds
# overhead, and on a busy machine it can slow a solve down tenfold.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ddpkit.cli import main as ddpkit_main  # noqa: E402


def main(problem: str, argv: list[str]) -> int:
    """``ddpkit solve problem --maxiter 500 --tol-grad 1e-8 *argv``; its exit code."""
    return ddpkit_main(["solve", problem, "--maxiter", "500", "--tol-grad", "1e-8", *argv])
