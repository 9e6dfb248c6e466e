"""The ddpkit command: list, solve with JSON and plot outputs, demo, errors, help."""

import json

import numpy as np
import pytest

import ddpkit as dk
from ddpkit.cli import main


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for word in ("cartpole", "panda", "quadrotor", "ilqr", "ddp", "fddp", "boxddp", "boxfddp"):
        assert word in out


@pytest.mark.parametrize("solver", ["ilqr", "boxfddp"])
def test_solve_cartpole_writes_json_and_plot(solver, tmp_path, capsys):
    out_json, out_png = tmp_path / "solution.json", tmp_path / "convergence.png"
    code = main(["solve", "cartpole", "--solver", solver, "--json", str(out_json),
                 "--plot", str(out_png)])
    assert code == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[0].split()[:2] == ["iter", "cost"]
    data = json.loads(out_json.read_text())
    assert np.array(data["xs"]).shape == (101, 4) and np.array(data["us"]).shape == (100, 1)
    assert np.array(data["K"]).shape == (100, 1, 4) and np.array(data["k"]).shape == (100, 1)
    assert data["converged"] and len(data["history"]["cost"]) == data["iterations"] + 1
    assert set(data["history"]) >= {"cost", "qu_inf", "mu", "alpha", "gaps", "active"}
    assert {"problem", "solver", "status", "solve_time", "gaps", "weights"} <= set(data)
    assert data["weights"] == "upright" and 0 < data["solve_time"] < 60
    # the "upright" weights of dk.problems.cartpole_swingup() and of `ddpkit demo`
    expected = 38.12263284 if solver == "boxfddp" else 34.40766215
    assert data["cost"] == pytest.approx(expected, rel=1e-6)
    back = dk.SolverResult.load(out_json)  # the JSON reads back as a result
    assert back.cost == data["cost"] and back.xs.shape == (101, 4)
    assert back.history.cost == data["history"]["cost"]
    if solver == "boxfddp":
        assert np.abs(data["us"]).max() <= 10.0
    assert out_png.read_bytes()[:4] == b"\x89PNG"


def test_solve_quadrotor_quietly(capsys):
    assert main(["solve", "quadrotor", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert not out.lstrip().startswith("iter") and "mm from the target" in out


def test_demo(capsys):
    assert main(["demo", "--weights", "seed"]) == 0
    out = capsys.readouterr().out
    assert "final angle" in out and "solve in" in out
    assert "first call in this process:" in out and "not counted" in out


def test_solve_cartpole_has_the_library_and_demo_weights(capsys):
    """`ddpkit solve cartpole` solves dk.problems.cartpole_swingup() as built by default,
    the "upright" weights of the demo; --weights seed gives the other set."""
    expected = dk.FDDP(dk.problems.cartpole_swingup()).solve().cost
    assert main(["solve", "cartpole", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "(upright weights)" in out and f"cost {expected:.10g} " in out
    assert main(["solve", "cartpole", "--weights", "seed", "--solver", "ilqr",
                 "--quiet"]) == 0
    assert "cost 25.65760487 " in capsys.readouterr().out


def test_solver_and_problem_names_in_any_case(capsys):
    assert main(["solve", "CartPole", "--solver", "FDDP", "--weights", "Upright",
                 "--maxiter", "3", "--quiet"]) == 1  # not converged in 3 iterations
    assert "cartpole (upright weights) with fddp:" in capsys.readouterr().out


def test_times_exclude_the_first_call(capsys):
    """The solve time printed is the timed solve's; the warm-up solve before it is printed
    apart, as the first call."""
    assert main(["solve", "quadrotor", "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    (timed,) = [line for line in lines if "solve in" in line]
    (first,) = [line for line in lines if "first call in this process:" in line]
    assert "N = 3" in first and "not counted" in first
    assert float(timed.split("solve in ")[1].split(" ms")[0]) > 0


@pytest.mark.parametrize("arguments, message", [
    (["--tol-grad", "-1"], "--tol-grad: expected a non-negative finite number, got -1.0"),
    (["--tol-grad", "nan"], "--tol-grad: expected a non-negative finite number, got nan"),
    (["--tol-grad", "inf"], "--tol-grad: expected a non-negative finite number, got inf"),
    (["--maxiter", "0"], "--maxiter must be a positive integer"),
    (["--html", "/nonexistent/dir/x.html"], "--html: the directory /nonexistent/dir does "
                                            "not exist"),
    (["--json", "/nonexistent/dir/x.json"], "--json: the directory /nonexistent/dir does "
                                            "not exist"),
    (["--plot", "/nonexistent/dir/x.png"], "--plot: the directory /nonexistent/dir does "
                                           "not exist"),
    (["--plot", "{tmp}/x.txt"], "--plot: matplotlib cannot write .txt files"),
    (["--html", "{tmp}"], "is a directory, expected a file name"),
    (["--json", "{tmp}/a", "--html", "{tmp}/a"], "--json and --html: the same file"),
    (["--init-us", "quasi-static"], "--init-us quasi-static: cartpole has none"),
])
def test_bad_solve_arguments_refused_before_solving(arguments, message, tmp_path, capsys,
                                                     monkeypatch):
    """One line on stderr, exit status 2, and no solve (no iteration table, no output)."""
    monkeypatch.setattr(dk.FDDP, "solve", _no_solve)
    arguments = [a.replace("{tmp}", str(tmp_path)) for a in arguments]
    assert main(["solve", "cartpole", *arguments]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and list(tmp_path.iterdir()) == []
    (line,) = captured.err.splitlines()
    assert line.startswith("ddpkit solve: error: ") and message in line


def _no_solve(*args, **kwargs):
    raise AssertionError("solved before refusing a bad argument")


def test_weights_refused_for_a_problem_without_weight_sets(capsys):
    assert main(["solve", "panda", "--weights", "seed"]) == 2
    assert capsys.readouterr().err == ("ddpkit solve: error: --weights: only the cart-pole "
                                       "has weight sets (upright, seed), not panda\n")


@pytest.mark.parametrize("arguments, message", [
    (["solve", "pendulum"], "argument problem: invalid choice: 'pendulum'"),
    (["solve", "panda", "--solver", "newton"], "argument --solver: invalid choice: 'newton'"),
    (["solve", "cartpole", "--weights", "heavy"], "argument --weights: invalid choice"),
    (["solve", "panda", "--maxiter", "many"], "argument --maxiter: invalid int value"),
    (["solve", "panda", "--tol-grad", "small"], "argument --tol-grad: invalid float value"),
    (["demo", "--weights", "heavy"], "argument --weights: invalid choice"),
])
def test_argparse_errors_are_one_line(arguments, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(arguments)
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"ddpkit {arguments[0]}: error: ") and message in line


def test_demo_refuses_an_unwritable_plot_before_solving(capsys):
    assert main(["demo", "--plot", "/nonexistent/dir/x.png"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == ("ddpkit demo: error: --plot: the directory /nonexistent/dir "
                            "does not exist\n")


def test_no_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([])
    assert exit_info.value.code == 2
    assert "required: COMMAND" in capsys.readouterr().err


def test_help_explains_each_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for command in ("solve", "demo", "bench", "list", "warmup"):
        assert command in out
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    out = capsys.readouterr().out
    for option in ("--solver", "--maxiter", "--viz", "--html", "--plot", "--json",
                   "--weights"):
        assert option in out
    assert "feasibility-driven" in out and "the reference reaching problem" in out


def test_bench_runs_and_reports_the_targets(capsys):
    """A smoke run of the benchmark (its numbers are read by people, not asserted here)."""
    pytest.importorskip("crocoddyl", reason="the benchmark compares with Crocoddyl")
    assert main(["bench", "--quick", "--problems", "cartpole", "--no-scaling",
                 "--no-compile"]) == 0
    out = capsys.readouterr().out
    assert "time/iteration [ms]" in out and "same final cost" in out
    assert "cart-pole FDDP time/iteration, ddpkit/Crocoddyl C++ URDF" in out


def test_solve_options_tolerance_and_quasi_static_guess(capsys):
    """ILQR on the quadrotor from hover thrust reaches the benchmark's optimum."""
    assert main(["solve", "quadrotor", "--solver", "ilqr", "--init-us", "quasi-static",
                 "--tol-grad", "1e-8", "--quiet"]) == 0
    assert "cost 0.0052086" in capsys.readouterr().out
    assert main(["solve", "cartpole", "--init-us", "quasi-static"]) == 2
    assert "has none" in capsys.readouterr().err


def test_pinocchio_floor_script_lists_the_calls_of_an_iteration():
    """scripts/bench_floor.py times the Pinocchio calls of one FDDP iteration (a smoke run
    on a short quadrotor: the calls are listed and their times are positive)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "bench_floor.py"
    spec = importlib.util.spec_from_file_location("bench_floor", path)
    floor = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(floor)
    problem = dk.problems.quadrotor(N=3)
    xs = np.tile(problem.x0, (4, 1))
    rows = floor._calls(problem, xs, np.zeros((3, 4)))
    names = {name for _, name, _ in rows}
    assert {"computeABADerivatives", "crba", "dIntegrate", "log6"} <= names
    assert all(t > 0 for _, _, t in rows)


def test_user_residual_script_compares_the_two_residuals(capsys):
    """scripts/bench_user_residual.py solves the Panda with the built-in hand residual and
    with the same residual written per node: same optimum, and a ratio printed."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "bench_user_residual.py"
    spec = importlib.util.spec_from_file_location("bench_user_residual", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert "ratio user / built-in" in out and "same optimum: yes" in out


def test_sweep_command_writes_a_dataset_and_refuses_bad_input(tmp_path, capsys):
    from ddpkit import sweep

    spec = tmp_path / "s.toml"
    spec.write_text('builder = "cartpole_swingup"\n[options]\nmaxiter = 300\n'
                    '[random]\nseed = 2\ncount = 3\nx0 = { tangent = 0.1 }\n')
    out = tmp_path / "s.h5"
    assert main(["sweep", str(spec), "--out", str(out), "--executor", "serial",
                 "--no-progress"]) == 0
    assert "3 of 3 tasks done, 3 converged" in capsys.readouterr().out
    assert sweep.load(out)["xs"].shape == (3, 101, 4)
    assert main(["sweep", str(tmp_path / "none.toml"), "--out", str(out)]) == 2
    assert "spec: no such file" in capsys.readouterr().err
    assert main(["sweep", str(spec), "--out", str(tmp_path / "no" / "x.h5")]) == 2
    assert "out: the directory" in capsys.readouterr().err
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "0"]) == 2
