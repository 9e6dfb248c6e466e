"""What scripts/convergence_rates.py and scripts/box_comparison.py share: single-threaded
BLAS, the repository on the import path, timing medians and markdown tables."""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

# The solvers multiply many small matrices: a multithreaded BLAS only adds overhead, and on
# a busy machine it slows a solve down tenfold. Set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(ROOT))


def median_times(runs: Sequence[Callable[[], object]], repeat: int = 5
                 ) -> tuple[list, list[float]]:
    """Call every function of ``runs`` once per round, ``repeat`` rounds (so that a change
    of the machine's load affects them all alike): their last results and the medians of
    their CPU times (process time, seconds, which leaves out the waits for a core)."""
    results, times = [None] * len(runs), [[] for _ in runs]
    for _ in range(repeat):
        for i, run in enumerate(runs):
            start = time.process_time()
            results[i] = run()
            times[i].append(time.process_time() - start)
    return results, [statistics.median(t) for t in times]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]],
                   align: str | None = None) -> str:
    """A GitHub markdown table; ``align`` has one letter per column, "l" or "r"
    (default: the first column left, the others right)."""
    align = align or "l" + "r" * (len(header) - 1)
    rule = ["---:" if a == "r" else ":---" for a in align]
    lines = [header, rule] + [[str(cell) for cell in row] for row in rows]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)


def sci(value: float | None, digits: int = 2) -> str:
    """``value`` in scientific notation, "–" for None or a non-finite value."""
    if value is None or value != value or value in (float("inf"), float("-inf")):
        return "–"
    return f"{value:.{digits}e}"
