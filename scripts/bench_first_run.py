"""The first run of ddpkit, each number measured in fresh processes, with its target:

- ``ddpkit demo`` with an empty kernel cache (a new, empty ``NUMBA_CACHE_DIR``), < 4 s;
- ``ddpkit demo`` again on the cache that run wrote, < 1 s;
- ``ddpkit.warmup.warm_up()`` with an empty kernel cache, < 10 s;
- ``import ddpkit`` then ``ddpkit.problems.panda_reaching()``, < 0.2 s in all.

    python scripts/bench_first_run.py                  # this checkout, 1 cold and 3 warm runs
    python scripts/bench_first_run.py --repeat 3 --cold-repeat 2
    python scripts/bench_first_run.py --roots /path/a /path/b   # two trees, interleaved

Each row gives the medians of wall time and of CPU time (user + system of the child
process, which leaves out the waits for a core on a busy machine). The children run the
interpreter directly (``sys.executable``, not the ``ddpkit`` script a version manager may
wrap) with one BLAS thread, and with Python's bytecode cache as an installed package has it
(``__pycache__/*.pyc`` of the measured tree, written before timing; ``--no-bytecode``
measures with ``PYTHONDONTWRITEBYTECODE=1``, where every import compiles ddpkit's sources
again, 0.3 to 0.5 s). With ``--roots`` the rounds alternate between the trees so that a change of the
machine's load affects them alike.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DEMO = "import sys; from ddpkit.cli import main; sys.exit(main(['demo']))"
WARM_UP = "import ddpkit.warmup as w; w.warm_up()"
PANDA = """import json, time
start = time.perf_counter()
import ddpkit
imported = time.perf_counter()
ddpkit.problems.panda_reaching()
built = time.perf_counter()
print(json.dumps({"import": imported - start, "build": built - imported}))"""

#: The measures, their targets in seconds (wall time), in the order printed.
TARGETS = {"demo, cold cache": 4.0, "demo, warm cache": 1.0, "warm_up(), cold cache": 10.0,
           "panda_reaching() with import": 0.2, "  import ddpkit": None,
           "  panda_reaching() alone": None}


#: The environment of the children beyond ddpkit's path and numba's cache (set by main).
ENV: dict[str, str] = {}


def run(code: str, root: Path, cache: Path) -> tuple[float, float, str]:
    """Wall and CPU seconds of ``python -c code`` in a fresh process with ddpkit from
    ``root`` and numba's cache in ``cache``; and its standard output."""
    env = dict(ENV, PYTHONPATH=str(root), NUMBA_CACHE_DIR=str(cache))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=cache,
                          capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):  # the demo exits 1 when its solve did not converge
        raise RuntimeError(f"{code!r} failed:\n{done.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def one_round(root: Path, warm_repeat: int, cold: bool) -> dict[str, list[tuple]]:
    """The measures of one round on ``root``: (wall, cpu) samples by measure."""
    samples: dict[str, list[tuple]] = {name: [] for name in TARGETS}
    with tempfile.TemporaryDirectory(prefix="ddpkit-first-run-") as tmp:
        demo_cache = Path(tmp) / "demo"
        demo_cache.mkdir()
        if cold:
            samples["demo, cold cache"].append(run(DEMO, root, demo_cache)[:2])
        else:
            run(DEMO, root, demo_cache)  # fills the cache for the warm runs
        for _ in range(warm_repeat):
            samples["demo, warm cache"].append(run(DEMO, root, demo_cache)[:2])
            wall, cpu, out = run(PANDA, root, demo_cache)
            parts = json.loads(out.strip().splitlines()[-1])
            samples["panda_reaching() with import"].append((wall, cpu))
            samples["  import ddpkit"].append((parts["import"], float("nan")))
            samples["  panda_reaching() alone"].append((parts["build"], float("nan")))
        if cold:
            warm_up_cache = Path(tmp) / "warm_up"
            warm_up_cache.mkdir()
            samples["warm_up(), cold cache"].append(run(WARM_UP, root, warm_up_cache)[:2])
    return samples


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--roots", nargs="+", type=Path, default=[ROOT],
                        help="ddpkit trees to measure (default: this checkout)")
    parser.add_argument("--repeat", type=int, default=3, help="warm runs per round")
    parser.add_argument("--cold-repeat", type=int, default=1,
                        help="rounds with the cold-cache runs (each takes tens of seconds)")
    parser.add_argument("--no-bytecode", action="store_true",
                        help="no bytecode cache (PYTHONDONTWRITEBYTECODE=1) in the children")
    args = parser.parse_args(argv)
    ENV.update(os.environ, OPENBLAS_NUM_THREADS="1", OMP_THREAD_LIMIT="1", MPLBACKEND="Agg")
    ENV.pop("PYTHONDONTWRITEBYTECODE", None)
    if args.no_bytecode:
        ENV["PYTHONDONTWRITEBYTECODE"] = "1"
    else:
        with tempfile.TemporaryDirectory() as tmp:
            for root in args.roots:  # writes the bytecode of ddpkit's sources, once
                run("import ddpkit.cli, ddpkit.demo, ddpkit.warmup", root, Path(tmp))
    results = {root: {name: [] for name in TARGETS} for root in args.roots}
    for round_ in range(max(1, args.cold_repeat)):
        for root in args.roots:
            for name, values in one_round(root, args.repeat, args.cold_repeat > 0).items():
                results[root][name].extend(values)
    for root in args.roots:
        print(f"\n{root} (medians of wall and CPU seconds; n = samples)\n")
        print(f"| {'measure':30s} | {'wall s':>7s} | {'CPU s':>7s} | {'n':>2s} | target |")
        print(f"|:{'-' * 30}-|-{'-' * 6}:|-{'-' * 6}:|-{'-':>1s}:|-------:|")
        for name, target in TARGETS.items():
            values = results[root][name]
            if not values:
                continue
            wall = statistics.median(v[0] for v in values)
            cpu = statistics.median(v[1] for v in values)
            cpu_text = "" if cpu != cpu else f"{cpu:7.3f}"
            target_text = "" if target is None else f"< {target:g} s"
            print(f"| {name:30s} | {wall:7.3f} | {cpu_text:>7s} | {len(values):2d} | "
                  f"{target_text:>6s} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
