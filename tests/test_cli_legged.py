"""``ddpkit solve`` on the legged robots' gaits: a short ANYmal walk and a Talos jump
solved from Crocoddyl's guess, their outputs, and gait arguments refused before solving."""

import json

import numpy as np
import pytest

import ddpkit as dk
from ddpkit import viz
from ddpkit.cli import main

#: Short horizons: the tests time the command's wiring, not the gaits.
WALK = ["--step-knots", "5", "--support-knots", "1"]


def test_solve_anymal_walking_writes_json_and_draws_the_forces(tmp_path, capsys,
                                                               monkeypatch):
    drawn = []
    monkeypatch.setattr(viz, "export_html", lambda *args, **kwargs: drawn.append(
        (args, kwargs)))
    out = tmp_path / "walk.json"
    code = main(["solve", "anymal", "--gait", "walking", *WALK, "--quiet", "--json",
                 str(out), "--html", str(tmp_path / "walk.html")])
    printed = capsys.readouterr().out
    assert code == 0, printed
    problem = dk.problems.quadruped_gait("anymal", "walking", step_knots=5, support_knots=1)
    assert f"anymal walking (N = {problem.N}) with fddp: converged" in printed
    assert "4 footsteps, the feet land within" in printed and "animation written" in printed
    data = json.loads(out.read_text())
    assert data["problem"] == "anymal" and data["gait"] == "walking" and data["converged"]
    # Crocoddyl-style controls: none at the four touch-downs
    assert [len(u) for u in data["us"]] == list(problem.nus)
    assert problem.nus.tolist().count(0) == 4
    # the problem solved is the builder's: its cost at the solution is the one reported
    assert problem.calc(np.array(data["xs"]), data["us"]) == pytest.approx(data["cost"],
                                                                          rel=1e-12)
    # the animation is drawn with the solution's controls: the contact forces
    ((args, kwargs),) = drawn
    assert np.array_equal(args[1], data["xs"]) and str(args[2]).endswith("walk.html")
    assert [len(u) for u in kwargs["us"]] == list(problem.nus)


def test_solve_talos_jumping(capsys):
    code = main(["solve", "talos_legs", "--gait", "Jumping", "--ground-knots", "2",
                 "--flying-knots", "2", "--maxiter", "5", "--quiet"])
    printed = capsys.readouterr().out
    assert code == 1  # not converged in 5 iterations
    assert "talos_legs jumping (N = 7) with fddp:" in printed
    assert "2 footsteps" in printed  # both soles land at once


@pytest.mark.parametrize("arguments, message", [
    (["anymal", "--gait", "flying"], "--gait: anymal has no gait 'flying'; expected one of "
                                     "walking, trotting, pacing, bounding, jumping"),
    (["talos_legs", "--gait", "trotting"], "--gait: talos_legs has no gait 'trotting'; "
                                           "expected one of walking, jumping"),
    (["panda", "--gait", "walking"], "--gait: panda is not a legged robot; the gaits are "
                                     "those of anymal, solo12, hyq, talos_legs"),
    (["cartpole", "--step-knots", "3"], "--step-knots: cartpole is not a legged robot"),
    (["anymal", "--gait", "jumping", "--step-knots", "3"],
     "--step-knots: the jumping gait does not take it (it takes --ground-knots and "
     "--flying-knots)"),
    (["anymal", "--flying-knots", "3"], "--flying-knots: the walking gait does not take it"),
    (["hyq", "--step-knots", "0"], "--step-knots must be a positive integer"),
    (["solo12", "--solver", "boxfddp"], "--solver boxfddp: the gait problems have no control "
                                        "bounds to box"),
    (["anymal", "--weights", "seed"], "--weights: only the cart-pole has weight sets"),
])
def test_bad_gait_arguments_refused_before_solving(arguments, message, capsys, monkeypatch):
    def no_build(*args, **kwargs):
        raise AssertionError("built a problem before refusing a bad argument")

    monkeypatch.setattr(dk.problems, "quadruped_gait", no_build)
    monkeypatch.setattr(dk.problems, "biped_gait", no_build)
    assert main(["solve", *arguments]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    (line,) = captured.err.splitlines()
    assert line.startswith("ddpkit solve: error: ") and message in line


def test_list_and_help_name_the_gaits(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert all(robot in out for robot in ("anymal", "solo12", "hyq", "talos_legs"))
    assert "quadruped_gait() and biped_gait()" in out
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    out = capsys.readouterr().out
    for option in ("--gait", "--step-knots", "--support-knots", "--ground-knots",
                   "--flying-knots", "walking, trotting, pacing, bounding, jumping"):
        assert option in out
