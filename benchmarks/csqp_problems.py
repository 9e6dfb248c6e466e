"""The constrained reference problems built in Crocoddyl 3.2.1 for mim-solvers' CSQP
(an SQP whose per-iteration QP is solved by ADMM, Jordana et al. 2025).

The same problems as ``ddpkit.problems.cartpole_rail``, ``panda_limits`` and
``quadrotor_window``, with Crocoddyl's constraint models (``ConstraintModelResidual`` in a
``ConstraintModelManager`` of each differential model): CSQP takes control bounds as
constraints only, so a box of the ddpkit problem is a control constraint here. Each builder
returns ``(problem, init_xs, init_us)`` with ddpkit's default guess; :func:`solve_csqp`
runs CSQP and returns a summary.

mim_solvers 0.3.0's extension finds its Boost libraries only once Crocoddyl has loaded
them, so Crocoddyl is imported first.
"""

from __future__ import annotations

import math
import time

import numpy as np

from benchmarks import crocoddyl_problems as cp

UPRIGHT_TERMINAL = np.array([1e3, 1e4, 1e2, 1e3])


def mim_solvers():
    """The mim_solvers module (after Crocoddyl, whose Boost it needs), or ImportError."""
    cp._crocoddyl()
    import mim_solvers as ms

    return ms


def _manager(croc, state, nu, constraints) -> object:
    """A ConstraintModelManager of (name, residual, lb, ub, at the terminal node)."""
    manager = croc.ConstraintModelManager(state, nu)
    for name, residual, lb, ub, terminal in constraints:
        manager.addConstraint(name, croc.ConstraintModelResidual(
            state, residual, np.asarray(lb, float), np.asarray(ub, float), terminal))
    return manager


def cartpole_rail(cart: float = 0.8, force: float = 20.0, N: int = 100, dt: float = 0.02):
    """The cart-pole on a rail: ddpkit's URDF cart-pole (Pinocchio's ABA in C++, the
    cart-only actuation in Python, as benchmarks.crocoddyl_problems.cartpole), running cost
    1/2 0.01 u^2 per node, terminal 1/2 x' diag(1e3, 1e4, 1e2, 1e3) x, |p| <= cart at
    every node and |u| <= force on the running nodes."""
    croc, pin = cp._crocoddyl(), cp._pinocchio()
    CartActuation, _ = cp._cartpole_classes()
    model = pin.buildModelFromUrdf(str(cp.CARTPOLE_URDF))
    state = croc.StateMultibody(model)
    actuation = CartActuation(state)
    nu = actuation.nu
    inf = math.inf

    def node(costs, terminal):
        rail = ("cart", croc.ResidualModelState(state, np.zeros(state.nx), nu),
                [-cart, -inf, -inf, -inf], [cart, inf, inf, inf], True)
        items = [rail] if terminal else [rail, (
            "force", croc.ResidualModelControl(state, nu), [-force], [force], False)]
        diff = croc.DifferentialActionModelFreeFwdDynamics(state, actuation, costs,
                                                           _manager(croc, state, nu, items))
        return croc.IntegratedActionModelEuler(diff, 0.0 if terminal else dt)

    running_costs = croc.CostModelSum(state, nu)
    running_costs.addCost("uReg", croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuad(np.array([cp.CARTPOLE_W_U / dt])),
        croc.ResidualModelControl(state, nu)), 1.0)
    terminal_costs = croc.CostModelSum(state, nu)
    terminal_costs.addCost("goal", croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuad(UPRIGHT_TERMINAL.copy()),
        croc.ResidualModelState(state, cp.CARTPOLE_GOAL.copy(), nu)), 1.0)
    x0 = cp.CARTPOLE_X0.copy()
    problem = croc.ShootingProblem(x0, [node(running_costs, False)] * N,
                                   node(terminal_costs, True))
    return problem, [x0.copy() for _ in range(N + 1)], [np.zeros(nu) for _ in range(N)]


def panda_limits(plane: float = 0.45, N: int = 100, dt: float = 0.01,
                 velocity_scale: float = 1.0):
    """Panda reaching (benchmarks.crocoddyl_problems.panda_reaching's costs) with the
    joint position and velocity limits at every node and the hand above z = plane."""
    croc, pin = cp._crocoddyl(), cp._pinocchio()
    model, q0 = cp.panda_model()
    g0 = np.array(pin.computeGeneralizedGravity(model, model.createData(), q0))
    state = croc.StateMultibody(model)
    actuation = croc.ActuationModelFull(state)
    nu = actuation.nu
    x0 = np.concatenate([q0, np.zeros(model.nv)])
    frame = model.getFrameId(cp.PANDA_HAND_FRAME)
    velocity = velocity_scale * model.velocityLimit
    inf = math.inf
    limits = [("joints", croc.ResidualModelState(state, np.zeros(state.nx), nu),
               np.r_[model.lowerPositionLimit, -velocity],
               np.r_[model.upperPositionLimit, velocity], True),
              ("plane", croc.ResidualModelFrameTranslation(state, frame, np.zeros(3), nu),
               [-inf, -inf, plane], [inf, inf, inf], True)]

    goal = croc.CostModelResidual(
        state, croc.ResidualModelFrameTranslation(state, frame, cp.PANDA_TARGET, nu))
    running_costs = croc.CostModelSum(state, nu)
    running_costs.addCost("goal", goal, 1.0)
    running_costs.addCost("xReg", croc.CostModelResidual(
        state, croc.ResidualModelState(state, x0, nu)), 1.0)
    running_costs.addCost("uReg", croc.CostModelResidual(
        state, croc.ResidualModelControl(state, g0)), 1e-2)
    terminal_costs = croc.CostModelSum(state, nu)
    terminal_costs.addCost("goal", goal, 1e4)
    terminal_costs.addCost("vel", croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuad(np.r_[np.zeros(model.nv), np.ones(model.nv)]),
        croc.ResidualModelState(state, x0, nu)), 1e2)

    def node(costs, step):
        diff = croc.DifferentialActionModelFreeFwdDynamics(
            state, actuation, costs, _manager(croc, state, nu, limits))
        return croc.IntegratedActionModelEuler(diff, step)

    problem = croc.ShootingProblem(x0, [node(running_costs, dt)] * N,
                                   node(terminal_costs, 0.0))
    return problem, [x0.copy() for _ in range(N + 1)], [g0.copy() for _ in range(N)]


def quadrotor_window(centre=(0.25, 0.15, 0.4), half_size=(0.1, 0.1), node: int | None = None,
                     N: int = 33, dt: float = 3e-2):
    """The quadrotor (benchmarks.crocoddyl_problems.quadrotor's costs) with its thrusts in
    [0.1, 5] as constraints of every running node and, at running node ``node`` (N // 2),
    the base in the window's plane x = centre[0] within |y - centre[1]| <= half_size[0],
    |z - centre[2]| <= half_size[1]."""
    croc = cp._crocoddyl()
    base, init_xs, init_us = cp.quadrotor(N=N, dt=dt, bounded=False)
    running, terminal = base.runningModels[0], base.terminalModel
    diff = running.differential
    state, actuation, nu = diff.state, diff.actuation, diff.nu
    frame = diff.costs.costs["trackPose"].cost.residual.id
    thrust = ("thrust", croc.ResidualModelControl(state, nu), np.full(nu, cp.QUAD_U_MIN),
              np.full(nu, cp.QUAD_U_MAX), False)
    centre = np.asarray(centre, float)
    hy, hz = half_size
    window = ("window", croc.ResidualModelFrameTranslation(state, frame, centre, nu),
              [0.0, -hy, -hz], [0.0, hy, hz], False)

    def like(items):
        constrained = croc.DifferentialActionModelFreeFwdDynamics(
            state, actuation, diff.costs, _manager(croc, state, nu, items))
        return croc.IntegratedActionModelEuler(constrained, dt)

    node = N // 2 if node is None else node
    models = [like([thrust])] * N
    models[node] = like([thrust, window])
    problem = croc.ShootingProblem(base.x0, models, terminal)
    return problem, init_xs, init_us


def solve_csqp(problem, init_xs, init_us, maxiter: int = 500,
               termination_tolerance: float = 1e-6, max_qp_iters: int = 1000) -> dict:
    """CSQP (with its defaults but these) from the guess: iterations, wall time, cost,
    its KKT measure, the largest constraint violation (equality and inequality), the
    total ADMM iterations, the trajectory."""
    ms = mim_solvers()
    solver = ms.SolverCSQP(problem)
    solver.termination_tolerance = float(termination_tolerance)
    solver.max_qp_iters = int(max_qp_iters)
    solver.with_callbacks = False
    xs = [np.asarray(x, float) for x in init_xs]
    us = [np.asarray(u, float) for u in init_us]
    start = time.perf_counter()
    converged = solver.solve(xs, us, int(maxiter), False)
    elapsed = time.perf_counter() - start
    return {"converged": bool(converged), "iterations": int(solver.iter),
            "solve_time": elapsed, "cost": float(solver.cost), "kkt": float(solver.KKT),
            "violation": float(max(solver.constraint_norm, solver.gap_norm)),
            "qp_iters": int(solver.qp_iters), "xs": [np.array(x) for x in solver.xs],
            "us": [np.array(u) for u in solver.us]}


def solo12_com_circle(mu: float = 0.1, N: int = 50, dt: float = 0.02, weights=None):
    """solo12's CoM on a circle within its feet's friction cones, built in Crocoddyl from
    ``ddpkit.problems.solo12_com_circle``'s data (its pin model, standing configuration, CoM
    references and weights): four ``ContactModel3D`` (LOCAL_WORLD_ALIGNED, gains (0, 50))
    in ``DifferentialActionModelContactFwdDynamics``, the CoM tracking, the state and
    control regularisation, and ``FrictionCone(I, mu, 4, False)`` on each foot's force as
    ``ConstraintModelResidual`` s of every running node; semi-implicit Euler."""
    import ddpkit as dk
    from ddpkit.problems import constrained as dc

    croc, pin = cp._crocoddyl(), cp._pinocchio()
    reference = dk.problems.solo12_com_circle(mu=mu, N=N, dt=dt, weights=weights)
    info = reference.info
    model = info.robot_model
    state = croc.StateMultibody(model)
    actuation = croc.ActuationModelFloatingBase(state)
    nu = actuation.nu
    x0 = reference.x0.copy()
    data = model.createData()
    pin.framesForwardKinematics(model, data, info.q0)
    contacts = croc.ContactModelMultiple(state, nu)
    cone = croc.FrictionCone(np.eye(3), mu, 4, False)
    cones = []
    for foot in dc.SOLO12_FEET:
        fid = model.getFrameId(foot)
        contacts.addContact(foot, croc.ContactModel3D(
            state, fid, data.oMf[fid].translation.copy(), pin.LOCAL_WORLD_ALIGNED, nu,
            np.array([0.0, 50.0])))
        cones.append((foot, croc.ResidualModelContactFrictionCone(state, fid, cone, nu),
                      cone.lb, cone.ub, False))
    base_q, base_r, legs_q, base_v, legs_v = dc._SOLO12_STATE_WEIGHTS
    legs = state.nv - 6
    w = np.r_[[base_q] * 3, [base_r] * 3, [legs_q] * legs, [base_v] * 6, [legs_v] * legs]
    weight = info.weights

    def node(k: int, terminal: bool):
        costs = croc.CostModelSum(state, nu)
        costs.addCost("com", croc.CostModelResidual(
            state, croc.ResidualModelCoMPosition(state, info.target[k], nu)), weight["com"])
        costs.addCost("state", croc.CostModelResidual(
            state, croc.ActivationModelWeightedQuad(w ** 2),
            croc.ResidualModelState(state, x0, nu)),
            weight["state"] * (dt if terminal else 1.0))
        if not terminal:
            costs.addCost("control", croc.CostModelResidual(
                state, croc.ResidualModelControl(state, nu)), weight["control"])
        manager = (croc.ConstraintModelManager(state, nu) if terminal
                   else _manager(croc, state, nu, cones))
        diff = croc.DifferentialActionModelContactFwdDynamics(
            state, actuation, contacts, costs, manager, 0.0, True)
        return croc.IntegratedActionModelEuler(diff, dt)

    problem = croc.ShootingProblem(x0, [node(k, False) for k in range(N)], node(N, True))
    return (problem, [x.copy() for x in reference.default_xs],
            [u.copy() for u in reference.default_us])
