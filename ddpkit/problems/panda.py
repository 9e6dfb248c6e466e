"""The reference Panda reaching problem."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ddpkit._checks import as_vector
from ddpkit.multibody.actuation import ActuationFull
from ddpkit.costs import (ActivationWeightedQuad, CostSum, ResidualControl,
                          ResidualFrameTranslation, ResidualState)
from ddpkit.problem import ShootingProblem
from ddpkit.multibody.free_fwd import quasi_static_controls
from ddpkit.problems._common import (annotate, check_frame, load_robot,
                                     merge_weights, multibody_problem)
from ddpkit.state import StateMultibody

#: The cost weights of the reference problem.
PANDA_WEIGHTS = {"hand": 1.0, "state": 1.0, "control": 0.01, "terminal_hand": 1e4,
                 "terminal_velocity": 1e2}
#: The finger joints, locked at the "default" reference configuration.
PANDA_LOCKED_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")


def panda_reaching(target: Sequence[float] = (0.4, 0.2, 0.4), N: int = 100, dt: float = 0.01,
                   weights: Mapping[str, float] | None = None, bounded: bool = False,
                   integrator: str = "semi-implicit",
                   frame: str = "panda_hand") -> ShootingProblem:
    """Bring the Panda's hand from rest at its "default" configuration to ``target``, and
    stop there, in N steps of dt (the reference reaching problem with the defaults).

    The arm (example-robot-data's ``panda``, fingers locked at "default": nq = nv = 7) is
    fully actuated, under free forward dynamics. From x0 = [q0, 0], each running node costs
    ``dt * l``::

        l = hand · ½‖p(q) − target‖² + state · ½‖[q − q0; v]‖² + control · ½‖u − g(q0)‖²

    with p the world position of ``frame`` and g(q0) the gravity torque at q0 (a constant
    reference); the terminal node costs
    ``terminal_hand · ½‖p(q) − target‖² + terminal_velocity · ½‖v‖²``.

    Parameters
    ----------
    target: the hand's goal position in the world (3,).
    N, dt: the number of running nodes and their time step.
    weights: a dict overriding some of :data:`PANDA_WEIGHTS` ("hand" 1, "state" 1,
        "control" 0.01, "terminal_hand" 1e4, "terminal_velocity" 1e2).
    bounded: add the box |u| <= effortLimit (87 N m on joints 1-4, 12 N m on 5-7) for the
        box solvers.
    integrator: "semi-implicit" (Crocoddyl's Euler), "euler" or "rk4".
    frame: the frame that reaches (a name or an id of the reduced model).

    ``problem.info`` (a :class:`ProblemInfo`) carries ``robot_model`` (the reduced model, a
    copy of its own), ``visual_model`` (loaded when first read), ``frame``, ``frame_id``,
    ``target``, ``q0``, ``quasi_static`` (g(q0): the controls that hold the arm still at q0,
    also the control cost's reference), ``dt`` and the ``weights`` used. The initial guess
    is x0 and ``quasi_static`` at every node.
    """
    weights = merge_weights(PANDA_WEIGHTS, weights)
    target = as_vector(target, 3, "target")
    robot = load_robot("panda", PANDA_LOCKED_JOINTS, "default")
    model, q0 = robot.model, robot.q_ref
    frame_id = check_frame(model, frame)
    state = StateMultibody(model)
    actuation = ActuationFull(state)
    nv, nu = model.nv, actuation.nu
    x0 = np.concatenate([q0, np.zeros(nv)])
    u_ref = quasi_static_controls(actuation, q0)  # g(q0)

    hand = ResidualFrameTranslation(state, frame_id, target, nu)
    running = CostSum(state, nu)
    running.add("hand", hand, weights["hand"])
    running.add("state", ResidualState(state, x0, nu), weights["state"])
    running.add("control", ResidualControl(state, nu, u_ref), weights["control"])
    terminal = CostSum(state, nu)
    terminal.add("hand", hand, weights["terminal_hand"])
    terminal.add("velocity", ResidualState(state, x0, nu), weights["terminal_velocity"],
                 ActivationWeightedQuad(np.r_[np.zeros(nv), np.ones(nv)]))

    bounds = (-model.effortLimit, model.effortLimit) if bounded else (None, None)
    problem = multibody_problem(state, actuation, running, terminal, x0, N, dt, integrator,
                                *bounds)
    return annotate(problem, "panda_reaching", robot, frame_id, target, weights, u_ref,
                    quasi_static=u_ref, q0=q0)
