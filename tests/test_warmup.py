"""Compiling at a known time: the cold-cache detection, its one-line notice, and
``ddpkit warmup`` on a really cold cache (a fresh NUMBA_CACHE_DIR) followed by a demo that
then compiles nothing."""

from __future__ import annotations

import importlib
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ddpkit import warmup

ROOT = Path(__file__).resolve().parents[1]


def test_kernel_modules_are_every_module_with_cached_kernels():
    """A new module of ``@njit(cache=True)`` kernels must join KERNEL_MODULES, or its
    compilation would go unannounced."""
    found = set()
    for path in (ROOT / "ddpkit").rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        # a decorator @njit(cache=True, ...) or the options dict that one is given
        if re.search(r"^(@njit\(|\w+ = dict\().*cache=True", text, re.M):
            found.add(".".join(path.relative_to(ROOT).with_suffix("").parts))
    assert found == set(warmup.KERNEL_MODULES)
    names = warmup.kernels()
    assert "ddpkit.solvers.kernels.backward_sweep" in names
    assert "ddpkit.policy.control_law" not in names  # inlined: never compiled alone


def test_cache_detection_follows_numba(tmp_path, monkeypatch):
    """A kernel is cold until its first call writes numba's cache, warm after it."""
    (tmp_path / "fresh_kernel.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    module = importlib.import_module("fresh_kernel")
    assert not warmup._cached(module.twice)
    assert module.twice(1.5) == 3.0
    assert warmup._cached(module.twice)
    assert list((tmp_path / "__pycache__").glob("fresh_kernel.twice-*.nbi"))


def test_notice_only_when_cold(monkeypatch):
    stream = io.StringIO()
    monkeypatch.setattr(warmup, "cold_kernels", lambda: [])
    assert not warmup.notice(stream) and stream.getvalue() == ""
    monkeypatch.setattr(warmup, "cold_kernels", lambda: ["a"] * 8)
    assert warmup.notice(stream)
    (line,) = stream.getvalue().splitlines()
    seconds = round(8 * warmup.SECONDS_PER_KERNEL)  # the measured rate, whatever it is now
    assert line.startswith("ddpkit: compiling ddpkit's kernels (8 not in numba's cache), "
                           f"once, about {seconds} s")


def test_notice_on_compile_waits_for_a_compilation(tmp_path, monkeypatch):
    """With on_compile, nothing is printed until numba compiles one of the kernels, then
    one line before that compilation; loading from the cache prints nothing."""
    (tmp_path / "cold_kernel.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef thrice(x):\n    return 3.0 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    module = importlib.import_module("cold_kernel")
    monkeypatch.setattr(warmup, "kernels", lambda: {"cold_kernel.thrice": module.thrice})
    stream = io.StringIO()
    assert warmup.notice(stream, on_compile=True)
    assert stream.getvalue() == ""
    assert module.thrice(2.0) == 6.0
    (line,) = stream.getvalue().splitlines()
    assert line.startswith("ddpkit: compiling the kernels this run needs that are not in "
                           "numba's cache (1 of the library's 1 are not), once")
    assert module.thrice(2) == 6.0  # another compilation: no second line
    assert len(stream.getvalue().splitlines()) == 1
    assert not warmup.notice(stream, on_compile=True)  # now cached: cold_kernels is empty


def test_warmup_command_on_a_cold_cache(tmp_path):
    """From an empty cache: the notice on stderr before compiling, the time taken, every
    kernel cached after it; then the demo prints no notice, and its first call is quick."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), MPLBACKEND="Agg")
    command = [sys.executable, "-m", "ddpkit.cli"]
    run = subprocess.run([*command, "warmup"], env=env, cwd=tmp_path, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    (line,) = run.stderr.splitlines()
    total = len(warmup.kernels())
    assert f"compiling ddpkit's kernels ({total} not in numba's cache), once, about" in line
    assert re.search(rf"{total} of {total} kernels compiled or loaded from numba's cache in "
                     r"\d+\.\d s", run.stdout)
    assert "panda_reaching, BoxFDDP" in run.stdout
    demo = subprocess.run([*command, "demo"], env=env, cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert demo.returncode == 0, demo.stderr
    assert "compiling" not in demo.stderr
    first = re.search(r"first call in this process: (\d+\.\d) ms", demo.stdout)
    assert first and float(first.group(1)) < 5000, demo.stdout


@pytest.mark.parametrize("problem", ["cartpole_swingup", "quadrotor"])
def test_warm_up_solver_times_a_tiny_solve(problem):
    from ddpkit import problems
    from ddpkit.solvers import FDDP

    seconds = warmup.warm_up_solver(FDDP, getattr(problems, problem), N=3)
    assert 0 < seconds < 60
