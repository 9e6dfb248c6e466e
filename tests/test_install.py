"""A non-editable install carries its package data and leaves the benchmark out.

ddpkit is installed from a copy of the checkout into a fresh venv that sees the system's
site packages (for pin, numpy and the other dependencies); from a directory outside the
checkout, that venv's ddpkit draws the cart-pole from the URDF inside the venv's
site-packages, has no ``benchmarks`` package, and its ``ddpkit bench`` says where the
benchmark is. About 10 s.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Run by the venv's Python: where ddpkit and the URDF are, and what the URDF holds.
CHECK = """
import importlib.util, json, sysconfig
import ddpkit.viz
model, visual = ddpkit.viz.cartpole_models()
print(json.dumps({"ddpkit": ddpkit.__file__, "urdf": str(ddpkit.viz.CARTPOLE_URDF),
                  "purelib": sysconfig.get_paths()["purelib"], "joints": list(model.names),
                  "geometries": visual.ngeoms,
                  "benchmarks": importlib.util.find_spec("benchmarks") is not None}))
"""


def _can_build_wheels() -> bool:
    """pip builds ddpkit's wheel with setuptools >= 70.1 or with the wheel package."""
    return (importlib.util.find_spec("wheel") is not None
            or importlib.util.find_spec("setuptools.command.bdist_wheel") is not None)


def _run(args: list, cwd: Path, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> tuple[Path, dict, Path]:
    """(the venv's python, the environment to run it in, a directory outside the
    checkout) with ddpkit installed non-editable."""
    pytest.importorskip("setuptools", reason="the install builds ddpkit with setuptools")
    tmp = tmp_path_factory.mktemp("install")
    source = tmp / "source"  # a copy: the build writes build/ and *.egg-info beside it
    shutil.copytree(ROOT / "ddpkit", source / "ddpkit",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip",
                    str(tmp / "venv")], check=True, timeout=120)
    python = tmp / "venv" / "bin" / "python"
    if _can_build_wheels():
        install = [python, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
                   "--no-index", "."]
    else:  # offline, setuptools alone: its own (non-editable) install, as pip's of old
        install = [python, "-c", "from setuptools import setup; setup()", "install",
                   "--single-version-externally-managed", "--record", tmp / "record.txt"]
    done = _run(install, source, env)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    outside = tmp / "elsewhere"
    outside.mkdir()
    return python, env, outside


def test_installed_ddpkit_draws_the_cartpole_from_its_package_data(venv):
    python, env, outside = venv
    done = _run([python, "-c", CHECK], outside, env)
    assert done.returncode == 0, done.stderr[-2000:]
    found = json.loads(done.stdout.strip().splitlines()[-1])
    purelib = Path(found["purelib"]).resolve()
    assert purelib.is_relative_to(python.parents[1].resolve())  # the venv's own
    assert Path(found["ddpkit"]).resolve().is_relative_to(purelib), found["ddpkit"]
    urdf = Path(found["urdf"]).resolve()
    assert urdf.is_relative_to(purelib) and urdf.is_file(), urdf
    assert {"cart_joint", "pole_joint"} <= set(found["joints"]) and found["geometries"] > 0
    assert not found["benchmarks"]  # the benchmark stays in the source tree


def test_installed_ddpkit_bench_says_the_benchmark_is_not_installed(venv):
    python, env, outside = venv
    done = _run([python, "-m", "ddpkit.cli", "bench", "--quick"], outside, env)
    assert done.returncode == 2
    assert "not installed" in done.stderr and "scripts/bench.py" in done.stderr
