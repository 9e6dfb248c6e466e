"""The reference problems with hard constraints (``ddpkit.AugLagDDP`` meets them): the
cart-pole on a short rail, the Panda within its joint limits above a table, the quadrotor
through a window."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ddpkit._checks import as_count, as_number, as_vector
from ddpkit.analytic import CartPoleModel
from ddpkit.constraints import ConstraintSet
from ddpkit.costs import ResidualControl, ResidualFrameTranslation, ResidualState
from ddpkit.multibody.free_fwd import FreeFwdDynamics
from ddpkit.problem import ShootingProblem
from ddpkit.problems.cartpole import cartpole_swingup
from ddpkit.problems.panda import panda_reaching
from ddpkit.problems.quadrotor import quadrotor

_INF = np.inf


def cartpole_rail(cart: float = 0.8, force: float | None = 20.0, force_as: str = "box",
                  N: int = 100, dt: float = 0.02, weights: str = "upright",
                  integrator: str = "semi-implicit") -> ShootingProblem:
    """:func:`~ddpkit.problems.cartpole_swingup` with the cart on a rail, |p_k| <= ``cart``
    at every node (the terminal one included), and the force |u_k| <= ``force`` (None:
    unbounded), as the models' control box (``force_as="box"``, kept by the box solvers'
    QP) or as a constraint (``"constraint"``).

    With the defaults (0.8 m, 20 N, upright weights) the optimum costs 41.4838275 (IPOPT
    on the same discretised problem, tests/test_auglag.py) with the pole up; the cart
    bound binds over a stretch of nodes, the force peaks at 19.69 N (so the 20 N bound
    does not bind: the swing-up without the rail, 34.4076622, peaks at 14.64 N).
    """
    if force_as not in ("box", "constraint"):
        raise ValueError(f"force_as: expected 'box' or 'constraint', got {force_as!r}")
    cart = as_number(cart, "cart")
    force = None if force is None else as_number(force, "force")
    base = cartpole_swingup(N=N, dt=dt, weights=weights, integrator=integrator,
                            u_bound=force if force_as == "box" else None)
    running, terminal = base.running_models[0], base.terminal_model
    state = running.state

    def limits(with_force: bool) -> ConstraintSet:
        cs = ConstraintSet(state, 1)
        cs.add("cart", ResidualState(state, np.zeros(4), 1), lb=[-cart] + [-_INF] * 3,
               ub=[cart] + [_INF] * 3)
        if with_force:
            cs.add("force", ResidualControl(state, 1), lb=-force, ub=force)
        return cs

    def like(model, constraints):
        return CartPoleModel(dt=model.dt, integrator=model.integrator, Q=model.Q, R=model.R,
                             x_ref=model.x_ref, M=model.M, m=model.m, l=model.l, g=model.g,
                             u_lb=model.u_lb, u_ub=model.u_ub, constraints=constraints)

    with_force = force is not None and force_as == "constraint"
    problem = ShootingProblem(base.x0, [like(running, limits(with_force))] * base.N,
                              like(terminal, limits(False)))
    problem.default_xs = base.default_xs
    problem.info = base.info
    problem.info.name = "cartpole_rail"
    return problem


def panda_limits(plane: float = 0.45, target: Sequence[float] = (0.4, 0.2, 0.4),
                 N: int = 100, dt: float = 0.01, velocity_scale: float = 1.0,
                 bounded: bool = False, integrator: str = "semi-implicit") -> ShootingProblem:
    """:func:`~ddpkit.problems.panda_reaching` with the arm's joint position limits and
    ``velocity_scale`` times its velocity limits (Pinocchio's ``lowerPositionLimit``,
    ``upperPositionLimit``, ``velocityLimit``) as constraints at every node, and the hand
    above the horizontal plane z = ``plane`` along the whole path (every node, the
    terminal one included). The default target (z = 0.4) lies below the default plane,
    so the hand ends on the plane, as close to the target as it can."""
    plane = as_number(plane, "plane", -_INF, what="a finite number")
    velocity_scale = as_number(velocity_scale, "velocity_scale")
    base = panda_reaching(target=target, N=N, dt=dt, bounded=bounded, integrator=integrator)
    return _with_constraints(base, lambda state, nu: _panda_set(
        state, nu, base.info.frame_id, plane, velocity_scale), "panda_limits")


def _panda_set(state, nu, frame, plane, velocity_scale) -> ConstraintSet:
    model = state.pin_model
    cs = ConstraintSet(state, nu)
    velocity = velocity_scale * model.velocityLimit
    cs.add("joints", ResidualState(state, state.zero(), nu),
           lb=np.r_[model.lowerPositionLimit, -velocity],
           ub=np.r_[model.upperPositionLimit, velocity])
    cs.add("plane", ResidualFrameTranslation(state, frame, np.zeros(3), nu),
           lb=[-_INF, -_INF, plane])
    return cs


def quadrotor_window(centre: Sequence[float] = (0.25, 0.15, 0.4),
                     half_size: Sequence[float] = (0.1, 0.1), node: int | None = None,
                     N: int = 33, dt: float = 3e-2, bounded: bool = True,
                     integrator: str = "semi-implicit") -> ShootingProblem:
    """:func:`~ddpkit.problems.quadrotor` flying through a window: at running node
    ``node`` (default N // 2) the base's position p must lie in the window's plane
    x = centre[0] (an equality) within its opening, |p_y - centre[1]| <= half_size[0] and
    |p_z - centre[2]| <= half_size[1]. The default window lies 0.15 m to the side of the
    straight flight, which therefore bends through its near edge. ``bounded`` keeps the
    thrusts in [0.1, 5] by the box (Box-FDDP inside AugLagDDP)."""
    centre = as_vector(centre, 3, "centre")
    half_size = as_vector(half_size, 2, "half_size")
    if (half_size < 0).any():
        raise ValueError(f"half_size: expected non-negative sizes, got {half_size.tolist()}")
    N = as_count(N, "N", 2)
    node = N // 2 if node is None else as_count(node, "node")
    if node >= N:
        raise ValueError(f"node: expected a running node in [0, {N}), got {node}")
    base = quadrotor(N=N, dt=dt, bounded=bounded, integrator=integrator)
    running = base.running_models[0]
    state, nu = running.state, running.nu
    window = ConstraintSet(state, nu)
    window.add("window", ResidualFrameTranslation(state, base.info.frame_id, centre, nu),
               lb=[0.0, -half_size[0], -half_size[1]], ub=[0.0, half_size[0], half_size[1]])
    crossing = type(running)(running.differential, running.dt, constraints=window)
    models = list(base.running_models)
    models[node] = crossing
    problem = ShootingProblem(base.x0, models, base.terminal_model)
    problem.default_xs, problem.default_us = base.default_xs, base.default_us
    problem.info = base.info
    problem.info.name = "quadrotor_window"
    return problem


def _with_constraints(base: ShootingProblem, make, name: str) -> ShootingProblem:
    """``base`` (N identical running nodes of free forward dynamics, one terminal node)
    rebuilt with ``make(state, nu)`` as the constraints of every node."""
    running, terminal = base.running_models[0], base.terminal_model

    def like(model):
        diff = model.differential
        constrained = FreeFwdDynamics(diff.state, diff.actuation, diff.costs, diff.armature,
                                      diff.u_lb, diff.u_ub,
                                      constraints=make(diff.state, diff.nu))
        return type(model)(constrained, model.dt)

    problem = ShootingProblem(base.x0, [like(running)] * base.N, like(terminal))
    problem.default_xs, problem.default_us = base.default_xs, base.default_us
    problem.info = base.info
    problem.info.name = name
    return problem
