"""What a built-in problem carries besides its nodes: :class:`ProblemInfo`, attached by the
builders as ``problem.info`` (the robot, the task's frame and target, the weights used) and
read through :func:`problem_info`; a hand-built problem reads as an empty one."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from ddpkit.problem import ShootingProblem


@dataclass(frozen=True)
class RobotSource:
    """Where a robot's display geometry comes from: example-robot-data's robot ``name``
    with ``locked_joints`` locked at its configuration ``reference`` (None: neutral).
    Small to pickle, unlike the meshes it stands for."""

    name: str
    locked_joints: tuple[str, ...] = ()
    reference: str | None = None

    def visual_model(self) -> pin.GeometryModel:
        """A fresh copy of the robot's visual model (loaded once per process)."""
        from ddpkit.problems._common import load_robot

        return load_robot(self.name, self.locked_joints, self.reference).visual_model


class _LoadedOnFirstRead:
    """ProblemInfo.visual_model: the value set, else ``robot``'s, loaded on first read."""

    def __get__(self, info, owner=None):
        if info is None:  # the dataclass field's default
            return None
        if info.__dict__.get("_visual_model") is None and info.robot is not None:
            info.__dict__["_visual_model"] = info.robot.visual_model()
        return info.__dict__.get("_visual_model")

    def __set__(self, info, value) -> None:
        if value is not None and not isinstance(value, pin.GeometryModel):
            raise ValueError("visual_model: expected a pin.GeometryModel or None, got "
                             f"{type(value).__name__}")
        info.__dict__["_visual_model"] = value


@dataclass(repr=False, eq=False)
class ProblemInfo:
    """What a problem carries for users and displays; every field may be None.

    ``name``: the builder's name. ``robot_model``: the ``pin.Model`` of the nodes (a copy
    of the problem's own). ``visual_model``: the ``pin.GeometryModel`` to draw; with
    ``robot`` (a :class:`RobotSource`) it is loaded from there on first read and left out
    of pickles, which keeps ``pickle.dumps(panda_reaching())`` free of the meshes.
    ``frame``, ``frame_id``: the task's frame (name, id in ``robot_model``). ``target``:
    its goal position (3,). ``weights``: the cost weights used. ``dt``: the nodes' time
    step. ``quasi_static``: the controls that hold the robot still at x0. ``q0``: the
    initial configuration.
    """

    name: str | None = None
    robot_model: pin.Model | None = None
    visual_model: pin.GeometryModel | None = _LoadedOnFirstRead()
    robot: RobotSource | None = None
    frame: str | None = None
    frame_id: int | None = None
    target: np.ndarray | None = None
    weights: dict | None = None
    dt: float | None = None
    quasi_static: np.ndarray | None = None
    q0: np.ndarray | None = None

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        if self.robot is not None:  # reloaded from the source when read again
            state.pop("_visual_model", None)
        return state

    def __repr__(self) -> str:
        shown = {"name": self.name, "robot": self.robot and self.robot.name,
                 "frame": self.frame, "target": self.target, "dt": self.dt}
        text = ", ".join(f"{key}={np.asarray(value).tolist() if key == 'target' else value!r}"
                         for key, value in shown.items() if value is not None)
        return f"ProblemInfo({text})"


def problem_info(problem: ShootingProblem) -> ProblemInfo:
    """``problem.info``, or an empty :class:`ProblemInfo` for a problem built by hand (it has
    none): the one way readers ask a problem what it carries."""
    info = getattr(problem, "info", None)
    if info is None:
        return ProblemInfo()
    if not isinstance(info, ProblemInfo):
        raise ValueError(f"problem.info: expected a ProblemInfo, got {type(info).__name__}")
    return info
