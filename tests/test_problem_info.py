"""What the builders declare in ``problem.info`` (ProblemInfo), how a hand-built problem
reads (no info: an empty one, and clear errors from the frame queries), the display of a
problem through its info, and the visual model loaded lazily and kept out of pickles."""

from __future__ import annotations

import pickle

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from ddpkit import viz
from ddpkit.problems import (ProblemInfo, RobotSource, distance_to_target, frame_position,
                             problem_info)


def hand_built(nx: int = 2) -> dk.ShootingProblem:
    lq = dk.LQModel(np.eye(nx), np.ones((nx, 1)))
    return dk.ShootingProblem(np.zeros(nx), [lq] * 3, lq)


def test_hand_built_problem_reads_as_empty_info():
    problem = hand_built()
    assert not hasattr(problem, "info")
    info = problem_info(problem)
    assert isinstance(info, ProblemInfo)
    assert info.robot_model is None and info.visual_model is None and info.target is None
    assert repr(info) == "ProblemInfo()"


def test_frame_queries_on_a_hand_built_problem_name_it():
    problem = hand_built()
    with pytest.raises(ValueError, match=r"^problem: built by hand, it carries no frame/target"):
        distance_to_target(problem, np.zeros(2))
    with pytest.raises(ValueError, match=r"^problem: built by hand, it carries no frame/target"):
        frame_position(problem, np.zeros(2))


def test_cartpole_declares_its_info_but_has_no_frame():
    problem = dk.problems.cartpole_swingup(dt=0.05, weights="seed")
    info = problem.info
    assert info.name == "cartpole_swingup" and info.dt == 0.05
    assert info.weights == {"terminal": (100.0, 100.0, 10.0, 10.0), "control": 0.01}
    assert info.robot_model is None and info.quasi_static is None
    with pytest.raises(ValueError, match=r"^problem: cartpole_swingup\(\), it carries no "
                                         r"frame/target \(problem.info has no robot_model, "
                                         r"frame_id, target\)"):
        distance_to_target(problem, problem.x0)


def test_bad_info_and_bad_state_raise():
    problem = hand_built()
    problem.info = {"target": [0.0, 0.0, 1.0]}
    with pytest.raises(ValueError, match=r"^problem.info: expected a ProblemInfo, got dict"):
        problem_info(problem)
    with pytest.raises(ValueError, match="^visual_model: expected a pin.GeometryModel"):
        ProblemInfo(visual_model="meshes.dae")
    quad = dk.problems.quadrotor(N=2)
    with pytest.raises(ValueError, match="^x: expected a state of 13 values"):
        frame_position(quad, np.zeros(3))


def test_frame_position_and_distance_use_the_info():
    quad = dk.problems.quadrotor(N=2, target=(1.0, 2.0, 3.0))
    np.testing.assert_allclose(frame_position(quad, quad.x0), 0.0, atol=1e-12)
    assert distance_to_target(quad, quad.x0) == pytest.approx(np.sqrt(14.0))
    quad.info.target = np.array([0.0, 0.0, 2.0])  # a user's new target is the one measured
    assert distance_to_target(quad, quad.x0) == pytest.approx(2.0)


def test_display_draws_a_problem_by_its_info(tmp_path):
    """A hand-built problem on the cart-pole's state is drawn once its info carries the
    cart-pole's models; without them it gets the clear error."""
    model, visual = viz.cartpole_models()
    problem = hand_built(nx=4)
    xs = np.zeros((4, 4))
    with pytest.raises(ValueError, match="carries no robot_model"):
        viz.export_html(problem, xs, tmp_path / "none.html")
    problem.info = ProblemInfo(robot_model=model, visual_model=visual, dt=0.1)
    html = viz.export_html(problem, xs, tmp_path / "cartpole.html")
    assert html.stat().st_size > 10_000


def test_visual_model_loads_lazily_and_stays_out_of_pickles():
    info = dk.problems.panda_reaching(N=2).info
    assert vars(info)["_visual_model"] is None  # not loaded by the builder
    assert info.robot == RobotSource("panda", ("panda_finger_joint1", "panda_finger_joint2"),
                                     "default")
    visual = info.visual_model
    assert visual.ngeoms > 0 and info.visual_model is visual  # loaded once, then kept
    data = pickle.dumps(info)
    assert len(data) < 200_000  # the robot model, not the meshes (about 250 MB)
    again = pickle.loads(data)
    assert again.visual_model is not visual and again.visual_model.ngeoms == visual.ngeoms
    np.testing.assert_array_equal(again.target, info.target)


def test_visual_model_given_without_a_source_is_pickled():
    model, visual = viz.cartpole_models()
    again = pickle.loads(pickle.dumps(ProblemInfo(robot_model=model, visual_model=visual)))
    assert isinstance(again.visual_model, pin.GeometryModel)
    assert again.visual_model.ngeoms == visual.ngeoms
