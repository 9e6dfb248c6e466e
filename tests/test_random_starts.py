"""scripts/bench_random_starts.py: a smoke run on two starts, and its KKT residual."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import ddpkit as dk

pytest.importorskip("example_robot_data")


def _script():
    path = Path(__file__).resolve().parents[1] / "scripts" / "bench_random_starts.py"
    spec = importlib.util.spec_from_file_location("bench_random_starts", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_random_starts_table_on_two_starts(capsys):
    """FDDP on 2 starts of the quadrotor and of the double pendulum: one table per
    problem with a row for FDDP, counts out of 2."""
    bench = _script()
    assert bench.main(["--problems", "quadrotor", "double_pendulum", "--starts", "2",
                       "--solvers", "FDDP", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    for name in ("quadrotor", "double_pendulum"):
        assert f"{name} (at most {bench.MAXITER[name]} iterations)" in out
    rows = [line.split() for line in out.splitlines() if line.strip().startswith("FDDP")]
    assert len(rows) == 2
    for row in rows:
        solved, best = row[1], row[2]
        assert solved.endswith("/2") and best.endswith("/2")
        assert 0 <= int(solved.split("/")[0]) <= 2
        assert float(row[3]) > 0 and float(row[4]) > 0


def test_random_starts_are_seeded():
    """The same starts on every call; the double pendulum's are [π(2r − 1), 0, 0, 0]."""
    bench = _script()
    for name in ("quadrotor", "double_pendulum"):
        a, b = bench.random_starts(name, 3), bench.random_starts(name, 3)
        assert all(np.array_equal(x["x0"], y["x0"]) for x, y in zip(a, b))
    rng = np.random.RandomState(1)
    x0 = bench.random_starts("double_pendulum", 1)[0]["x0"]
    assert x0 == pytest.approx([np.pi * (2 * rng.rand(2)[0] - 1), 0, 0, 0])


def test_kkt_residual_vanishes_at_a_solution_only():
    """The independent KKT residual: large at the guess, ~0 where FDDP converged."""
    bench = _script()
    problem = dk.problems.quadrotor()
    xs, us = bench.initial_guess(problem)
    assert bench.kkt_residual(problem, xs, us) > 1e-2
    result = dk.FDDP(problem).solve(init_xs=xs, init_us=us, maxiter=200)
    assert result.converged
    assert bench.kkt_residual(problem, result.xs, result.us) < 1e-5
