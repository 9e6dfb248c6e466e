"""The double pendulum of Crocoddyl's example (examples/double_pendulum_fwddyn.py)."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ddpkit.costs import ActivationWeightedQuad, CostSum, Residual, ResidualControl
from ddpkit.multibody.actuation import ActuationSelect
from ddpkit.problem import ShootingProblem
from ddpkit.multibody.free_fwd import quasi_static_controls
from ddpkit.problems._common import (annotate, check_frame, load_robot, merge_weights,
                                     multibody_problem)
from ddpkit.stack import Stack
from ddpkit.state import StateMultibody

#: The cost weights of the reference problem. Crocoddyl's example writes the running ones
#: as 1e-4 / dt and 1e-5 / dt with dt = 1e-2.
DOUBLE_PENDULUM_WEIGHTS = {"control": 1e-2, "upright": 1e-3, "terminal_upright": 100.0}
#: The upright residual's activation weights: sin q1, sin q2, 1 - cos q1, 1 - cos q2, v1, v2.
DOUBLE_PENDULUM_ACTIVATION = (1.0,) * 4 + (0.1,) * 2
#: The example's initial state: hanging down (q1 = 3.14), at rest.
DOUBLE_PENDULUM_X0 = (3.14, 0.0, 0.0, 0.0)


class ResidualUpright(Residual):
    """r = [sin q1, sin q2, 1 - cos q1, 1 - cos q2, v1, v2] (size 6), zero upright at rest:
    the residual of Crocoddyl's CostModelDoublePendulum, written for batches of nodes."""

    constant_jacobians = False

    def __init__(self, state: StateMultibody, nu: int) -> None:
        if state.nq != 2 or state.nv != 2:
            raise ValueError(f"state: expected a double pendulum (nq = nv = 2), got "
                             f"nq = {state.nq}, nv = {state.nv}")
        super().__init__(state, 6, nu)

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        stack = super().create_stack(n, pin_data, **views)
        stack.Rx[:] = 0.0
        stack.Rx[:, 4, 2] = stack.Rx[:, 5, 3] = 1.0  # the velocity block, constant
        return stack

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        q = xs[:, :2]
        stack.r[:, 0:2] = np.sin(q)
        stack.r[:, 2:4] = 1.0 - np.cos(q)
        stack.r[:, 4:6] = xs[:, 2:4]

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        c, s = np.cos(xs[:, :2]), np.sin(xs[:, :2])
        stack.Rx[:, 0, 0], stack.Rx[:, 1, 1] = c[:, 0], c[:, 1]
        stack.Rx[:, 2, 0], stack.Rx[:, 3, 1] = s[:, 0], s[:, 1]

    def calc_hessian_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
                           w: np.ndarray, H: np.ndarray) -> None:
        """∂²(sin q)/∂q² = -sin q, ∂²(1 - cos q)/∂q² = cos q; the velocities are linear."""
        c, s = np.cos(xs[:, :2]), np.sin(xs[:, :2])
        H[:, 0, 0] += w[:, 2] * c[:, 0] - w[:, 0] * s[:, 0]
        H[:, 1, 1] += w[:, 3] * c[:, 1] - w[:, 1] * s[:, 1]


def double_pendulum(x0: Sequence[float] = DOUBLE_PENDULUM_X0, N: int = 100, dt: float = 1e-2,
                    weights: Mapping[str, float] | None = None, actuated: str = "joint1",
                    integrator: str = "semi-implicit",
                    exact_hessian: bool = True) -> ShootingProblem:
    """Swing example-robot-data's ``double_pendulum`` up from ``x0`` to upright at rest in N
    steps of dt, with one joint actuated (the reference double pendulum with the defaults).

    As in Crocoddyl's example, ``ActuationModelDoublePendulum(state, actLink=1)`` drives
    the first joint only (``actuated="joint1"``, a pendubot; "joint2" gives the acrobot),
    u = its torque (nu = 1). Each running node costs ``dt * l``::

        l = control · ½ u² + upright · ½ rᵀ diag([1]*4 + [0.1]*2) r

    with r = [sin q1, sin q2, 1 - cos q1, 1 - cos q2, v1, v2] (:class:`ResidualUpright`);
    the terminal node costs ``terminal_upright · ½ rᵀ diag([1]*4 + [0.1]*2) r``. q = 0 is
    upright. No state regularisation: the example builds one but does not add it.

    Parameters
    ----------
    x0: the initial state [q1, q2, v1, v2].
    N, dt: the number of running nodes and their time step (100, 1e-2).
    weights: a dict overriding some of :data:`DOUBLE_PENDULUM_WEIGHTS` ("control" 1e-2,
        "upright" 1e-3, "terminal_upright" 100).
    actuated: the driven joint, "joint1" or "joint2".
    integrator: "semi-implicit" (Crocoddyl's Euler), "euler" or "rk4".
    exact_hessian: the cost sums' Hessians exact, with the residual's curvature
        (:meth:`ResidualUpright.calc_hessian_batch`), as Crocoddyl's example writes its
        cost's Lxx; False gives Gauss-Newton's.

    ``problem.info`` carries ``robot_model``, ``frame`` ("link2"), ``frame_id``, ``target``
    (link2's position upright), ``dt``, the ``weights`` used and ``quasi_static``, the
    controls that best balance gravity at x0 (least squares: one joint cannot hold both).
    The initial guess is x0 at every node with those controls.
    """
    weights = merge_weights(DOUBLE_PENDULUM_WEIGHTS, weights)
    robot = load_robot("double_pendulum")
    model = robot.model
    frame_id = check_frame(model, "link2")
    state = StateMultibody(model)
    x0 = state.check(np.asarray(x0, dtype=float), "x0")
    actuation = ActuationSelect(state, [actuated])
    nu = actuation.nu

    upright = ResidualUpright(state, nu)
    activation = ActivationWeightedQuad(DOUBLE_PENDULUM_ACTIVATION)
    running = CostSum(state, nu, exact_hessian=exact_hessian)
    running.add("control", ResidualControl(state, nu), weights["control"])
    running.add("upright", upright, weights["upright"], activation)
    terminal = CostSum(state, nu, exact_hessian=exact_hessian)
    terminal.add("upright", upright, weights["terminal_upright"], activation)

    problem = multibody_problem(state, actuation, running, terminal, x0, N, dt, integrator)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    target = np.array(data.oMf[frame_id].translation)
    u_static = quasi_static_controls(actuation, x0[:model.nq])
    return annotate(problem, "double_pendulum", robot, frame_id, target, weights, u_static,
                    quasi_static=u_static)
