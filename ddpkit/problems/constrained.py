"""The reference problems with hard constraints (``ddpkit.SQP`` and ``ddpkit.AugLagDDP``
meet them): the
cart-pole on a short rail, the Panda within its joint limits above a table, the quadrotor
through a window, solo12 moving its centre of mass on a circle within its feet's friction
cones."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_choice, as_count, as_dt, as_number, as_vector
from ddpkit.analytic import CartPoleModel
from ddpkit.constraints import ConstraintSet
from ddpkit.costs import (ActivationWeightedQuad, CostSum, ResidualCoMPosition,
                          ResidualControl, ResidualFrameTranslation, ResidualState)
from ddpkit.costs.contact import FrictionCone, ResidualContactFrictionCone
from ddpkit.multibody.actuation import ActuationFloatingBase
from ddpkit.multibody.contact_fwd import ContactFwdDynamics
from ddpkit.multibody.contacts import Contact3D, ContactSet
from ddpkit.multibody.free_fwd import FreeFwdDynamics
from ddpkit.problem import ShootingProblem
from ddpkit.problems._common import INTEGRATORS, load_robot, merge_weights
from ddpkit.problems.cartpole import cartpole_swingup
from ddpkit.problems.info import ProblemInfo
from ddpkit.problems.panda import panda_reaching
from ddpkit.problems.quadrotor import quadrotor
from ddpkit.state import StateMultibody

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


SOLO12_FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
#: The state regularisation's weights (squared in the activation) on the base position,
#: orientation, leg joints, base and joint velocities, as in mim-solvers' solo12 example,
#: and the cost weights (that example's, but the CoM's 1e5 there).
_SOLO12_STATE_WEIGHTS = (0.0, 500.0, 0.01, 10.0, 1.0)
_SOLO12_WEIGHTS = dict(state=1e-1, control=1e-3, com=1e3)


def solo12_com_circle(mu: float = 0.1, N: int = 50, dt: float = 0.02, radius: float = 0.05,
                      turns: float = 1.0, gains: Sequence[float] = (0.0, 50.0),
                      weights: dict | None = None, integrator: str = "semi-implicit"
                      ) -> ShootingProblem:
    """solo12 standing on its four feet (example-robot-data's "standing" configuration,
    at rest) and moving its centre of mass on a horizontal circle, with the friction cone
    of each foot as a hard constraint on every running node.

    The CoM reference of node k is ``c_k = c_0 + radius (sin(w t_k), cos(w t_k) - 1, 0)``,
    ``t_k = k dt``, ``w = 2 pi turns / (N dt)``: a circle through the initial CoM c_0 (as in
    mim-solvers' solo12 example), ``turns`` times over the horizon; one running model
    serves every node, each node's CoM its own reference (``problem.set_reference(k,
    "com", c_k)``), so the nodes make one stack. Costs as there but for the CoM's weight:
    the CoM tracking (weight 1e3 on every node, 1e5 there: AugLagDDP then stalls, SQP
    does not, see docs/constraints.md), the state's regularisation towards x0
    (weight 1e-1, 1e-1 dt on the terminal node; its weights squared, 0 on the base
    position, 500 on its orientation, 0.01 on the legs' joints, 10 on the base's and 1 on
    the joints' velocities) and the controls' (1e-3); ``weights`` overrides some of
    ``{"com": 1e3, "state": 1e-1, "control": 1e-3}``. The contacts are 3D,
    LOCAL_WORLD_ALIGNED, at the feet's initial positions, with Baumgarte ``gains``
    (Kp, Kd). The cones: ``FrictionCone(I, mu, 4, inner_appr=False)`` on each foot's force,
    ``lb <= A f <= ub`` (4 facets ``|f_x|, |f_y| <= mu f_z`` and ``f_z >= 0``).

    With mu = 0.1 the cone binds: one turn in 1 s asks for a horizontal acceleration of
    radius w^2 = 1.97 m/s^2, 0.2 g, beyond what a friction of 0.1 g allows.
    """
    mu = as_number(mu, "mu")
    N, dt = as_count(N, "N", 1), as_dt(dt)
    radius = as_number(radius, "radius", 0.0, strict=False)
    turns = as_number(turns, "turns", 0.0, strict=False)
    Integrator = INTEGRATORS[as_choice(integrator, INTEGRATORS, "integrator")]
    weights = merge_weights(_SOLO12_WEIGHTS, weights)
    robot = load_robot("solo12", reference="standing")
    state = StateMultibody(robot.model)
    actuation = ActuationFloatingBase(state)
    nu = actuation.nu
    x0 = np.concatenate([robot.q_ref, np.zeros(state.nv)])
    contacts = _feet_contacts(state, robot.q_ref, gains)
    cones = _friction_cones(state, nu, FrictionCone(np.eye(3), mu, 4, False))
    c0 = pin.centerOfMass(robot.model, robot.model.createData(), robot.q_ref)
    w = 2.0 * np.pi * turns / (N * dt)
    t = dt * np.arange(N + 1)
    com = c0 + radius * np.column_stack([np.sin(w * t), np.cos(w * t) - 1.0, 0.0 * t])

    def node(terminal: bool):
        costs = _solo12_costs(state, x0, com[0], nu, weights, terminal, dt)
        dynamics = ContactFwdDynamics(state, actuation, contacts, costs,
                                      constraints=None if terminal else cones)
        return Integrator(dynamics, dt)

    # One running model for every node (one stack), each node's CoM its own reference.
    problem = ShootingProblem(x0, [node(False)] * N, node(True))
    for k in range(N + 1):
        problem.set_reference(k, "com", com[k])
    problem.default_xs = np.tile(x0, (N + 1, 1))
    problem.default_us = np.tile(problem.quasi_static()[0], (N, 1))
    problem.info = ProblemInfo(name="solo12_com_circle", robot_model=robot.model.copy(),
                               robot=robot.source, target=com, weights=weights, dt=dt,
                               quasi_static=problem.default_us[0].copy(), q0=robot.q_ref)
    return problem


def _feet_contacts(state: StateMultibody, q: np.ndarray, gains) -> ContactSet:
    """solo12's four feet held at their positions at ``q`` (3D, LOCAL_WORLD_ALIGNED)."""
    model, data = state.pin_model, state.pin_model.createData()
    pin.framesForwardKinematics(model, data, q)
    contacts = ContactSet(state)
    for foot in SOLO12_FEET:
        ref = data.oMf[model.getFrameId(foot)].translation.copy()
        contacts.add(foot, Contact3D(state, foot, ref, pin.LOCAL_WORLD_ALIGNED, gains))
    return contacts


def _friction_cones(state: StateMultibody, nu: int, cone: FrictionCone) -> ConstraintSet:
    """``cone.lb <= A f <= cone.ub`` on each foot's contact force."""
    cones = ConstraintSet(state, nu)
    for foot in SOLO12_FEET:
        cones.add(foot, ResidualContactFrictionCone(state, foot, cone, nu), cone.lb, cone.ub)
    return cones


def _solo12_costs(state: StateMultibody, x0: np.ndarray, c_ref: np.ndarray, nu: int,
                  weights: dict, terminal: bool, dt: float) -> CostSum:
    """The CoM tracking, the state's and (running nodes) the controls' regularisation."""
    base_q, base_r, legs_q, base_v, legs_v = _SOLO12_STATE_WEIGHTS
    legs = state.nv - 6
    w = np.r_[[base_q] * 3, [base_r] * 3, [legs_q] * legs, [base_v] * 6, [legs_v] * legs]
    costs = CostSum(state, nu)
    costs.add("com", ResidualCoMPosition(state, c_ref, nu), weights["com"])
    costs.add("state", ResidualState(state, x0, nu),
              weights["state"] * (dt if terminal else 1.0),
              ActivationWeightedQuad(w ** 2))
    if not terminal:
        costs.add("control", ResidualControl(state, nu), weights["control"])
    return costs
