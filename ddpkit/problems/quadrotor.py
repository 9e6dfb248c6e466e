"""The reference quadrotor problem (Crocoddyl's quadrotor example)."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_vector
from ddpkit.multibody.actuation import ActuationThrusters, Thruster
from ddpkit.costs import (ActivationWeightedQuad, CostSum, ResidualControl,
                          ResidualFramePlacement, ResidualState)
from ddpkit.problem import ShootingProblem
from ddpkit.multibody.free_fwd import quasi_static_controls
from ddpkit.problems._common import (annotate, check_frame, load_robot,
                                     merge_weights, multibody_problem)
from ddpkit.state import StateMultibody

#: The cost weights of the reference problem.
QUADROTOR_WEIGHTS = {"state": 1e-6, "control": 1e-6, "goal": 1e-2, "terminal_goal": 3.0}
#: The state regularisation's activation weights: base position, base orientation, velocity.
QUADROTOR_STATE_ACTIVATION = (0.1,) * 3 + (1000.0,) * 3 + (1000.0,) * 6
#: The rotors' distance to the centre, their torque coefficient cm/cf, and thrust bounds.
QUADROTOR_ARM = 0.1525
QUADROTOR_CTORQUE = 1e-6 / 6.6e-5
QUADROTOR_THRUST_BOUNDS = (0.1, 5.0)
#: The rotors in the base frame: position direction and spin.
QUADROTOR_ROTORS = (((1, 0, 0), "ccw"), ((0, 1, 0), "cw"), ((-1, 0, 0), "ccw"),
                    ((0, -1, 0), "cw"))


def quadrotor_thrusters(d: float = QUADROTOR_ARM,
                        ctorque: float = QUADROTOR_CTORQUE) -> list[Thruster]:
    """Hector's four rotors at distance ``d`` along ±x (CCW) and ±y (CW) of the base, thrust
    along the base z axis, drag torque ``ctorque`` times the thrust."""
    return [Thruster(pin.SE3(np.eye(3), d * np.array(axis, dtype=float)), ctorque, spin)
            for axis, spin in QUADROTOR_ROTORS]


def quadrotor(target: Sequence[float] = (1.0, 0.0, 1.0), N: int = 33, dt: float = 3e-2,
              weights: Mapping[str, float] | None = None, bounded: bool = False,
              integrator: str = "semi-implicit") -> ShootingProblem:
    """Fly the hector quadrotor from rest at the origin to hover at ``target`` with the
    identity orientation, in N steps of dt (the reference quadrotor problem with the defaults).

    The free-flyer base (nq = 7, nv = 6) is driven by four thrusters
    (:func:`quadrotor_thrusters`), u = their thrusts (nu = 4). From x0 = state.zero(),
    each running node costs ``dt * l``::

        l = state · ½ rᵀ diag([0.1]*3 + [1000]*3 + [1000]*6) r   (r = x ⊖ zero)
            + control · ½‖u‖² + goal · ½‖log6(M(q)⁻¹ M*)‖²

    with M(q) the placement of ``base_link`` and M* = (identity, target); the terminal node
    costs ``terminal_goal · ½‖log6(M(q)⁻¹ M*)‖²``.

    Parameters
    ----------
    target: the base's goal position in the world (3,).
    N, dt: the number of running nodes and their time step.
    weights: a dict overriding some of :data:`QUADROTOR_WEIGHTS` ("state" 1e-6,
        "control" 1e-6, "goal" 1e-2, "terminal_goal" 3).
    bounded: add the box 0.1 <= u <= 5 on every thrust for the box solvers.
    integrator: "semi-implicit" (Crocoddyl's Euler), "euler" or "rk4".

    ``problem.info`` (a :class:`ProblemInfo`) carries ``robot_model``, ``visual_model``
    (loaded when first read), ``frame`` ("base_link"), ``frame_id``, ``target``, ``dt``, the
    ``weights`` used and ``quasi_static``, the hover thrusts (m g / 4 each). The initial
    guess is x0 and the hover thrusts at every node (Crocoddyl's quasiStatic), from which
    every solver reaches the optimum (0.0052086); zero thrust would suit multiple shooting
    too, but single shooting (ILQR) rolls it out into a 5 m fall and ends in another local
    minimum (0.00725).
    """
    weights = merge_weights(QUADROTOR_WEIGHTS, weights)
    target = as_vector(target, 3, "target")
    robot = load_robot("hector")
    model = robot.model
    frame_id = check_frame(model, "base_link")
    state = StateMultibody(model)
    actuation = ActuationThrusters(state, quadrotor_thrusters())
    nu = actuation.nu
    x0 = state.zero()

    goal = ResidualFramePlacement(state, frame_id, pin.SE3(np.eye(3), target), nu)
    running = CostSum(state, nu)
    running.add("state", ResidualState(state, x0, nu), weights["state"],
                ActivationWeightedQuad(QUADROTOR_STATE_ACTIVATION))
    running.add("control", ResidualControl(state, nu), weights["control"])
    running.add("goal", goal, weights["goal"])
    terminal = CostSum(state, nu)
    terminal.add("goal", goal, weights["terminal_goal"])

    bounds = ([np.full(nu, bound) for bound in QUADROTOR_THRUST_BOUNDS] if bounded
              else (None, None))
    problem = multibody_problem(state, actuation, running, terminal, x0, N, dt, integrator,
                                *bounds)
    hover = quasi_static_controls(actuation, x0[:model.nq])
    return annotate(problem, "quadrotor", robot, frame_id, target, weights, hover,
                    quasi_static=hover)
