"""What the multibody problem builders share: robots from example-robot-data (loaded once),
argument checks, the integrator by name, and the assembly of a ShootingProblem."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from os.path import join
from typing import Mapping

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_choice, as_count, as_dt, as_frame, as_number
from ddpkit.multibody.actuation import ActuationModel
from ddpkit.costs import CostSum
from ddpkit.multibody.integrators import (IntegratedActionModel, IntegratedEuler, IntegratedRK4,
                                          IntegratedSemiImplicitEuler)
from ddpkit.multibody import FreeFwdDynamics
from ddpkit.problem import ShootingProblem
from ddpkit.problems.info import ProblemInfo, RobotSource, problem_info
from ddpkit.state import StateMultibody

#: The integrators a builder accepts, by name.
INTEGRATORS: dict[str, type[IntegratedActionModel]] = {
    "semi-implicit": IntegratedSemiImplicitEuler,
    "euler": IntegratedEuler,
    "rk4": IntegratedRK4,
}


@dataclass(frozen=True)
class Robot:
    """A robot's kinematic model, reference configuration and source; its visual model
    (meshes, slow to load) is read from the source when asked for."""

    model: pin.Model
    q_ref: np.ndarray
    source: RobotSource

    @property
    def visual_model(self) -> pin.GeometryModel:
        return _load_visual(self.source).copy()


def _loader(name: str):
    try:
        from example_robot_data import robots_loader
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(f"the {name} problem needs example-robot-data: "
                          f"`pip install example-robot-data` ({exc})") from exc
    return robots_loader


def _kinematic_model(name: str) -> pin.Model:
    """The robot's model as example-robot-data's loader builds it (URDF, free flyer,
    SRDF reference configurations and rotor parameters), without its meshes: a tenth of
    the time of ``example_robot_data.load``. Robots whose loader does more (an SDF file,
    its own post-processing, such as talos_legs) are loaded whole."""
    rl = _loader(name)
    cls = rl.ROBOTS[name]
    if not cls.urdf_filename or cls.__init__ is not rl.RobotLoader.__init__:
        return rl.load(name).model
    df_path = join(cls.path, cls.urdf_subpath, cls.urdf_filename)
    model_path = cls.model_path or rl.getModelPath(df_path)
    urdf = join(model_path, df_path)
    model = (pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer()) if cls.free_flyer
             else pin.buildModelFromUrdf(urdf))
    if cls.srdf_filename:  # the reference configurations and rotor parameters
        srdf = join(model_path, cls.path, cls.srdf_subpath, cls.srdf_filename)
        rl.readParamsFromSrdf(model, srdf, False, cls.has_rotor_parameters, cls.ref_posture)
    if cls.free_flyer:  # as the loader's addFreeFlyerJointLimits
        model.upperPositionLimit[:7], model.lowerPositionLimit[:7] = 1.0, -1.0
    return model


def _reduced(source: RobotSource, model: pin.Model, visual=None):
    """``model`` (and ``visual``) with the source's locked joints locked at its reference
    configuration; the reference configuration of the kept joints."""
    q_ref = (pin.neutral(model) if source.reference is None
             else np.array(model.referenceConfigurations[source.reference]))
    if not source.locked_joints:
        return model, visual, q_ref
    ids = [model.getJointId(joint) for joint in source.locked_joints]
    if visual is None:
        reduced = pin.buildReducedModel(model, ids, q_ref)
    else:
        reduced, visual = pin.buildReducedModel(model, visual, ids, q_ref)
    kept = [model.joints[model.getJointId(name)] for name in reduced.names[1:]]
    return reduced, visual, np.concatenate([q_ref[j.idx_q:j.idx_q + j.nq] for j in kept])


@functools.lru_cache(maxsize=None)
def _load(source: RobotSource) -> Robot:
    model, _, q_ref = _reduced(source, _kinematic_model(source.name))
    q_ref.setflags(write=False)
    return Robot(model, q_ref, source)


@functools.lru_cache(maxsize=None)
def _load_visual(source: RobotSource) -> pin.GeometryModel:
    robot = _loader(source.name).load(source.name)
    return _reduced(source, robot.model, robot.visual_model)[1]


def load_robot(name: str, locked_joints: tuple[str, ...] = (),
               reference: str | None = None) -> Robot:
    """The example-robot-data robot ``name`` with ``locked_joints`` locked at its reference
    configuration ``reference`` (None: the neutral one), as fresh copies of a model that is
    loaded and reduced once per process (its meshes only when the visual model is read)."""
    robot = _load(RobotSource(name, tuple(locked_joints), reference))
    return Robot(robot.model.copy(), robot.q_ref.copy(), robot.source)


def check_frame(model: pin.Model, frame) -> int:
    """The id of ``frame`` (name or id) in ``model``, or raise ValueError listing its frames."""
    try:
        return as_frame(model, frame)
    except ValueError as exc:
        names = [f.name for f in model.frames]
        raise ValueError(f"{exc}; its frames are {names}") from None


def merge_weights(defaults: Mapping[str, float], weights: Mapping[str, float] | None,
                  ) -> dict[str, float]:
    """``defaults`` overridden by ``weights``; unknown keys or values that are not finite
    numbers >= 0 raise ValueError."""
    if weights is None:
        return dict(defaults)
    if not isinstance(weights, Mapping):
        raise ValueError(f"weights: expected a dict overriding some of {sorted(defaults)}, "
                         f"got {type(weights).__name__}")
    unknown = sorted(set(weights) - set(defaults), key=str)
    if unknown:
        raise ValueError(f"weights: unknown key(s) {unknown}, expected some of "
                         f"{sorted(defaults)}")
    merged = dict(defaults)
    for key, value in weights.items():
        merged[key] = as_number(value, f"weights[{key!r}]", strict=False,
                                what="a finite number >= 0")
    return merged


def multibody_problem(state: StateMultibody, actuation: ActuationModel, running: CostSum,
                      terminal: CostSum, x0: np.ndarray, N: int, dt: float,
                      integrator: str, u_lb=None, u_ub=None) -> ShootingProblem:
    """N identical running nodes (free forward dynamics under ``running`` costs, bounds
    ``u_lb``/``u_ub``, integrated with ``integrator`` at ``dt``) and a terminal node with
    ``terminal`` costs, from ``x0``."""
    Integrator = INTEGRATORS[as_choice(integrator, INTEGRATORS, "integrator")]
    N, dt = as_count(N, "N", 1), as_dt(dt)
    running_model = Integrator(FreeFwdDynamics(state, actuation, running, u_lb=u_lb,
                                               u_ub=u_ub), dt)
    terminal_model = Integrator(FreeFwdDynamics(state, actuation, terminal), dt)
    return ShootingProblem(x0, [running_model] * N, terminal_model)


def annotate(problem: ShootingProblem, name: str, robot: Robot, frame_id: int,
             target: np.ndarray, weights: dict[str, float], u_guess: np.ndarray,
             **more) -> ShootingProblem:
    """Give ``problem`` its initial guess (x0 and ``u_guess`` at every node) and its
    ``info``: the robot (visual model loaded when drawn), frame, target, weights, dt and
    ``more`` fields."""
    problem.default_xs = "x0"
    problem.default_us = np.tile(u_guess, (problem.N, 1))
    problem.info = ProblemInfo(name=name, robot_model=robot.model, robot=robot.source,
                               frame=robot.model.frames[frame_id].name, frame_id=frame_id,
                               target=target, weights=weights,
                               dt=problem.running_models[0].dt, **more)
    return problem


def _task(problem: ShootingProblem, needs: tuple[str, ...]) -> ProblemInfo:
    """``problem_info(problem)``, or a ValueError naming the problem if it lacks ``needs``."""
    info = problem_info(problem)
    missing = [key for key in needs if getattr(info, key) is None]
    if missing:
        name = f"{info.name}()" if info.name else "built by hand"
        raise ValueError(f"problem: {name}, it carries no frame/target "
                         f"(problem.info has no {', '.join(missing)}); build it with "
                         "panda_reaching() or quadrotor(), or attach a ProblemInfo with "
                         "robot_model, frame_id and target as problem.info")
    return info


def frame_position(problem: ShootingProblem, x) -> np.ndarray:
    """World position (3,) of the problem's frame (``problem.info.frame``) at the state
    ``x``: where a reaching task's hand or a flight's base ends up."""
    info = _task(problem, ("robot_model", "frame_id"))
    model = info.robot_model
    q = np.asarray(x, dtype=float).ravel()
    if q.size < model.nq:
        raise ValueError(f"x: expected a state of {model.nq + model.nv} values (or a "
                         f"configuration of {model.nq}), got {q.size}")
    data = model.createData()
    pin.framesForwardKinematics(model, data, q[:model.nq])
    return np.array(data.oMf[info.frame_id].translation)


def distance_to_target(problem: ShootingProblem, x) -> float:
    """Distance (m) from the problem's frame at the state ``x`` to ``problem.info.target``:
    how far a solution ends from its task's goal."""
    info = _task(problem, ("robot_model", "frame_id", "target"))
    return float(np.linalg.norm(frame_position(problem, x) - info.target))
