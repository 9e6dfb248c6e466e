"""The three reference problems of docs/problems.md, built in Crocoddyl 3.2.1.

These builders are the Crocoddyl side of the ddpkit-vs-Crocoddyl comparison:
each returns ``(problem, init_xs, init_us)`` where ``problem`` is a
``crocoddyl.ShootingProblem`` and the initial guess is the one docs/problems.md
prescribes (lists of numpy arrays).  ``solve`` runs one of Crocoddyl's solvers
on it and returns a small summary dict.

Conventions (all as in docs/problems.md and Crocoddyl):

* ``IntegratedActionModelEuler`` is semi-implicit: ``v+ = v + dt a``,
  ``q+ = q (+) dt v+``.  A running node's cost is ``dt * l(x, u)``; the
  terminal node's cost is not scaled.
* A cost term of weight ``w`` on residual ``r`` is ``w * 0.5 * ||r||^2``
  (Crocoddyl's default quadratic activation).

Crocoddyl is imported lazily inside the functions, so this module imports fine
without it.  Crocoddyl 3.2.1 needs ``pin==4.0.0`` next to it (with pin 4.1.0
its frame residuals crash).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from ddpkit.models import CARTPOLE_URDF

__all__ = [
    "CARTPOLE_URDF",
    "cartpole",
    "cartpole_dynamics",
    "gait",
    "panda_reaching",
    "quadrotor",
    "solve",
]

_INSTALL_HINT = "pip install crocoddyl==3.2.1 pin==4.0.0"

# docs/problems.md, Panda reaching (Panda reaching).
PANDA_TARGET = np.array([0.4, 0.2, 0.4])
PANDA_HAND_FRAME = "panda_hand"
PANDA_LOCKED_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")

# docs/problems.md, quadrotor (quadrotor).
QUAD_TARGET = np.array([1.0, 0.0, 1.0])
QUAD_FRAME = "base_link"
QUAD_D_COG = 0.1525
QUAD_CF = 6.6e-5
QUAD_CM = 1e-6
QUAD_U_MIN = 0.1
QUAD_U_MAX = 5.0

# docs/problems.md, cart-pole swing-up (cart-pole swing-up).
CARTPOLE_M_CART = 1.0
CARTPOLE_M_POLE = 0.1
CARTPOLE_LENGTH = 1.0
CARTPOLE_GRAVITY = 9.81
CARTPOLE_X0 = np.array([0.0, math.pi, 0.0, 0.0])
CARTPOLE_GOAL = np.zeros(4)
CARTPOLE_W_U = 0.01
CARTPOLE_W_TERMINAL = np.array([100.0, 100.0, 10.0, 10.0])


def _require(module: str, needed_by: str):
    """Import ``module`` or raise an ImportError that says how to install it."""
    import importlib

    hint = ("pip install example-robot-data" if module == "example_robot_data"
            else _INSTALL_HINT)
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(f"{needed_by} needs {module}: `{hint}` ({exc})") from exc


def _crocoddyl():
    return _require("crocoddyl", "benchmarks.crocoddyl_problems")


def _pinocchio():
    return _require("pinocchio", "benchmarks.crocoddyl_problems")


def _example_robot_data():
    return _require("example_robot_data", "the Panda and quadrotor problems")


def _set_control_bounds(model, lb, ub):
    """Set control bounds on an integrated action model (and its differential model)."""
    lb = np.asarray(lb, dtype=float)
    ub = np.asarray(ub, dtype=float)
    diff = getattr(model, "differential", None)
    if diff is not None:
        diff.u_lb = lb
        diff.u_ub = ub
    model.u_lb = lb
    model.u_ub = ub


def _unbounded(model, nu):
    _set_control_bounds(model, np.full(nu, -np.inf), np.full(nu, np.inf))


# ---------------------------------------------------------------------------
# 1. Panda reaching
# ---------------------------------------------------------------------------


def panda_model():
    """The Panda of docs/problems.md, Panda reaching: fingers locked at "default" -> nq = nv = 7.

    Returns ``(model, q0)``.
    """
    pin = _pinocchio()
    erd = _example_robot_data()
    robot = erd.load("panda")
    full = robot.model
    q_default = np.array(full.referenceConfigurations["default"])
    locked = [full.getJointId(name) for name in PANDA_LOCKED_JOINTS]
    model = pin.buildReducedModel(full, locked, q_default)
    q0 = q_default[: model.nq].copy()
    return model, q0


def panda_reaching(N: int = 100, dt: float = 0.01, bounded: bool = False):
    """Panda reaching (docs/problems.md, Panda reaching) in Crocoddyl.

    Running ``l = 1·½‖p_hand − p*‖² + 1·½‖[q − q0; v]‖² + 0.01·½‖u − g(q0)‖²``,
    terminal ``1e4·½‖p_hand − p*‖² + 1e2·½‖v‖²``; free forward dynamics with full
    actuation and semi-implicit Euler.  ``bounded=True`` sets
    ``|u| <= effortLimit`` (for BoxFDDP/BoxDDP); otherwise the controls are
    unbounded.  Initial guess: ``xs = [x0]*(N+1)``, ``us = [g(q0)]*N``.
    """
    croc = _crocoddyl()
    pin = _pinocchio()
    model, q0 = panda_model()
    data = model.createData()
    g0 = np.array(pin.computeGeneralizedGravity(model, data, q0))

    state = croc.StateMultibody(model)
    actuation = croc.ActuationModelFull(state)
    nu = actuation.nu
    x0 = np.concatenate([q0, np.zeros(model.nv)])
    frame_id = model.getFrameId(PANDA_HAND_FRAME)

    goal = croc.CostModelResidual(
        state, croc.ResidualModelFrameTranslation(state, frame_id, PANDA_TARGET, nu)
    )
    x_reg = croc.CostModelResidual(state, croc.ResidualModelState(state, x0, nu))
    u_reg = croc.CostModelResidual(state, croc.ResidualModelControl(state, g0))
    v_weights = np.concatenate([np.zeros(model.nv), np.ones(model.nv)])
    v_term = croc.CostModelResidual(
        state,
        croc.ActivationModelWeightedQuad(v_weights),
        croc.ResidualModelState(state, x0, nu),
    )

    running_costs = croc.CostModelSum(state, nu)
    running_costs.addCost("goal", goal, 1.0)
    running_costs.addCost("xReg", x_reg, 1.0)
    running_costs.addCost("uReg", u_reg, 1e-2)
    terminal_costs = croc.CostModelSum(state, nu)
    terminal_costs.addCost("goal", goal, 1e4)
    terminal_costs.addCost("vel", v_term, 1e2)

    running = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(state, actuation, running_costs), dt
    )
    terminal = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(state, actuation, terminal_costs), 0.0
    )
    for m in (running, terminal):
        if bounded:
            _set_control_bounds(m, -model.effortLimit, model.effortLimit)
        else:
            _unbounded(m, nu)

    problem = croc.ShootingProblem(x0, [running] * N, terminal)
    init_xs = [x0.copy() for _ in range(N + 1)]
    init_us = [g0.copy() for _ in range(N)]
    return problem, init_xs, init_us


def panda_hand_position(q):
    """World position of ``panda_hand`` for a 7-dof configuration ``q``."""
    pin = _pinocchio()
    model, _ = _panda_model_cached()
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q)[: model.nq])
    return np.array(data.oMf[model.getFrameId(PANDA_HAND_FRAME)].translation)


@functools.lru_cache(maxsize=1)
def _panda_model_cached():
    return panda_model()


# ---------------------------------------------------------------------------
# 2. Quadrotor
# ---------------------------------------------------------------------------


def quadrotor(N: int = 33, dt: float = 3e-2, bounded: bool = False):
    """Crocoddyl's quadrotor example (docs/problems.md, quadrotor).

    Hector with 4 thrusters at (±d, 0, 0) CCW and (0, ±d, 0) CW,
    d = 0.1525, torque coefficient cm/cf.  Running
    ``1e-6·½ rᵀ diag([0.1]*3 + [1000]*3 + [1000]*6) r`` (``r = x ⊖ zero``)
    ``+ 1e-6·½‖u‖² + 1e-2·½‖log6(M⁻¹M*)‖²``, terminal ``3·½‖log6(M⁻¹M*)‖²``.
    ``bounded=True`` sets ``0.1 <= u <= 5`` (otherwise unbounded).
    Initial guess: ``xs = [zero]*(N+1)``, ``us = 0``.
    """
    croc = _crocoddyl()
    pin = _pinocchio()
    erd = _example_robot_data()
    hector = erd.load("hector")
    model = hector.model
    state = croc.StateMultibody(model)

    ctorque = QUAD_CM / QUAD_CF
    eye = np.eye(3)
    d = QUAD_D_COG
    thrusters = [
        croc.Thruster(pin.SE3(eye, np.array([d, 0.0, 0.0])), ctorque, croc.ThrusterType.CCW),
        croc.Thruster(pin.SE3(eye, np.array([0.0, d, 0.0])), ctorque, croc.ThrusterType.CW),
        croc.Thruster(pin.SE3(eye, np.array([-d, 0.0, 0.0])), ctorque, croc.ThrusterType.CCW),
        croc.Thruster(pin.SE3(eye, np.array([0.0, -d, 0.0])), ctorque, croc.ThrusterType.CW),
    ]
    actuation = croc.ActuationModelFloatingBaseThrusters(state, thrusters)
    nu = actuation.nu

    x_weights = np.array([0.1] * 3 + [1000.0] * 3 + [1000.0] * model.nv)
    x_reg = croc.CostModelResidual(
        state,
        croc.ActivationModelWeightedQuad(x_weights),
        croc.ResidualModelState(state, state.zero(), nu),
    )
    u_reg = croc.CostModelResidual(state, croc.ResidualModelControl(state, nu))
    target = pin.SE3(np.eye(3), QUAD_TARGET)
    goal = croc.CostModelResidual(
        state, croc.ResidualModelFramePlacement(state, model.getFrameId(QUAD_FRAME), target, nu)
    )

    running_costs = croc.CostModelSum(state, nu)
    running_costs.addCost("xReg", x_reg, 1e-6)
    running_costs.addCost("uReg", u_reg, 1e-6)
    running_costs.addCost("trackPose", goal, 1e-2)
    terminal_costs = croc.CostModelSum(state, nu)
    terminal_costs.addCost("goalPose", goal, 3.0)

    running = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(state, actuation, running_costs), dt
    )
    terminal = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(state, actuation, terminal_costs), dt
    )
    for m in (running, terminal):
        if bounded:
            _set_control_bounds(m, np.full(nu, QUAD_U_MIN), np.full(nu, QUAD_U_MAX))
        else:
            _unbounded(m, nu)

    x0 = np.array(state.zero())
    problem = croc.ShootingProblem(x0, [running] * N, terminal)
    init_xs = [x0.copy() for _ in range(N + 1)]
    init_us = [np.zeros(nu) for _ in range(N)]
    return problem, init_xs, init_us


def quadrotor_base_position(x):
    """World position of the hector ``base_link`` frame for state ``x``."""
    pin = _pinocchio()
    model = _hector_model_cached()
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(x)[: model.nq])
    return np.array(data.oMf[model.getFrameId(QUAD_FRAME)].translation)


@functools.lru_cache(maxsize=1)
def _hector_model_cached():
    return _example_robot_data().load("hector").model


# ---------------------------------------------------------------------------
# 3. Cart-pole swing-up
# ---------------------------------------------------------------------------


def cartpole_dynamics(x, u):
    """Analytic cart-pole of docs/problems.md, cart-pole swing-up.

    Returns ``(acc, dacc_dx, dacc_du)``: ``acc = [p_dd, theta_dd]`` (2,),
    ``dacc_dx`` (2, 4) with respect to ``[p, theta, v, omega]`` and ``dacc_du`` (2,).
    """
    M, m, l, g = CARTPOLE_M_CART, CARTPOLE_M_POLE, CARTPOLE_LENGTH, CARTPOLE_GRAVITY
    th, om = float(x[1]), float(x[3])
    u = float(np.asarray(u).reshape(-1)[0])
    s, c = math.sin(th), math.cos(th)
    den = M + m * s * s
    dden = 2.0 * m * s * c
    n1 = u + m * s * (l * om * om - g * c)
    n2 = -u * c - m * l * om * om * c * s + (M + m) * g * s
    p_dd = n1 / den
    th_dd = n2 / (l * den)
    dn1_dth = m * l * om * om * c - m * g * (c * c - s * s)
    dn1_dom = 2.0 * m * l * om * s
    dn2_dth = u * s - m * l * om * om * (c * c - s * s) + (M + m) * g * c
    dn2_dom = -2.0 * m * l * om * c * s
    dacc_dx = np.zeros((2, 4))
    dacc_dx[0, 1] = (dn1_dth * den - n1 * dden) / (den * den)
    dacc_dx[0, 3] = dn1_dom / den
    dacc_dx[1, 1] = (dn2_dth * den - n2 * dden) / (l * den * den)
    dacc_dx[1, 3] = dn2_dom / (l * den)
    dacc_du = np.array([1.0 / den, -c / (l * den)])
    return np.array([p_dd, th_dd]), dacc_dx, dacc_du


@functools.lru_cache(maxsize=1)
def _cartpole_classes():
    """Crocoddyl subclasses for the cart-pole (defined lazily: crocoddyl is optional)."""
    croc = _crocoddyl()

    class CartActuation(croc.ActuationModelAbstract):
        """tau = [u, 0]: only the cart (joint 0) is driven."""

        def __init__(self, state):
            croc.ActuationModelAbstract.__init__(self, state, 1)
            self._dtau_du = np.array([[1.0], [0.0]])
            self._Mtau = np.array([[1.0, 0.0]])

        def calc(self, data, x, u):
            data.tau[0] = u[0]
            data.tau[1] = 0.0

        def calcDiff(self, data, x, u):
            # dtau/du = [1; 0] is constant; dtau/dx = 0 (its default).
            data.dtau_du = self._dtau_du

        def commands(self, data, x, tau):
            data.u[0] = tau[0]

        def torqueTransform(self, data, x, u):
            data.Mtau = self._Mtau

    class CartpoleActionModel(croc.ActionModelAbstract):
        """Discrete-time cart-pole (analytic dynamics, semi-implicit Euler).

        Running node: cost ½·w_u·u² (no dt factor); terminal node: cost
        ½ (x − xg)ᵀ W (x − xg) and no dynamics.
        """

        def __init__(self, dt, terminal=False):
            croc.ActionModelAbstract.__init__(self, croc.StateVector(4), 1, 1)
            self.dt = float(dt)
            self.terminal = bool(terminal)
            self.w_u = CARTPOLE_W_U
            self.W = np.diag(CARTPOLE_W_TERMINAL)
            self.xg = CARTPOLE_GOAL.copy()

        def _step(self, x, u):
            acc, dacc_dx, dacc_du = cartpole_dynamics(x, u)
            dt = self.dt
            v_next = x[2:] + dt * acc
            q_next = x[:2] + dt * v_next
            return np.concatenate([q_next, v_next]), dacc_dx, dacc_du

        def calc(self, data, x, u=None):
            x = np.asarray(x)
            if self.terminal or u is None:
                e = x - self.xg
                data.cost = 0.5 * float(e @ self.W @ e)
                data.xnext = x.copy()
                return
            data.xnext, _, _ = self._step(x, u)
            data.cost = 0.5 * self.w_u * float(u[0]) ** 2

        def calcDiff(self, data, x, u=None):
            x = np.asarray(x)
            if self.terminal or u is None:
                e = x - self.xg
                data.Lx = self.W @ e
                data.Lxx = self.W.copy()
                return
            dt = self.dt
            _, dacc_dx, dacc_du = self._step(x, u)
            Fx = np.eye(4)
            Fx[0, 2] = Fx[1, 3] = dt
            Fx[:2] += dt * dt * dacc_dx
            Fx[2:] += dt * dacc_dx
            Fu = np.concatenate([dt * dt * dacc_du, dt * dacc_du]).reshape(4, 1)
            data.Fx = Fx
            data.Fu = Fu
            data.Lx = np.zeros(4)
            data.Lxx = np.zeros((4, 4))
            data.Lu = np.array([self.w_u * float(u[0])])
            data.Luu = np.array([[self.w_u]])
            data.Lxu = np.zeros((4, 1))

    return CartActuation, CartpoleActionModel


def cartpole(
    N: int = 100,
    dt: float = 0.02,
    model: str = "urdf",
    u_bound: float | None = None,
    actuation: str = "python",
    pole_penalty: float = 1e10,
):
    """Cart-pole swing-up (docs/problems.md, cart-pole swing-up) in Crocoddyl.

    ``model="urdf"``: ddpkit/models/cartpole.urdf through Pinocchio,
    ``DifferentialActionModelFreeFwdDynamics`` and ``IntegratedActionModelEuler``.
    Crocoddyl multiplies the running cost by dt, so the control weight is
    ``0.01/dt``, which makes the per-node cost exactly ``½·0.01·u²``.
    Crocoddyl 3.2.1 has no C++ actuation that drives only the *first* joint
    (``ActuationModelFloatingBase`` drives the trailing joints,
    ``ActuationModelFloatingBaseThrusters`` needs a 6-dof root and
    ``ActuationModelFull`` also drives the pole; since the pole hangs off the
    cart, ``cart_joint`` is always joint 0), so:

    * ``actuation="python"`` (default, exact): a small Python
      ``ActuationModelAbstract`` with ``tau = [u, 0]`` (nu = 1); the ABA
      dynamics, its derivatives and the costs stay in C++.
    * ``actuation="penalty"`` (all C++, *not* exact): ``ActuationModelFull``
      (nu = 2, u = [cart force, pole torque]) with a running cost
      ``½·pole_penalty·u₁²`` per node that pins the pole torque near zero.
      With the default 1e10 it gives the same 31 FDDP iterations and a cost
      within ~2e-10 (relative) of the exact one, |u₁| ~ 1e-10, about 3x faster
      per iteration than the Python actuation.  Initial us are then zeros(2).

    ``model="python"``: the whole discrete-time action model in Python
    (analytic dynamics and derivatives, semi-implicit Euler); ``actuation``
    is ignored.

    ``u_bound``: if given, ``|u| <= u_bound`` on the cart force (for
    BoxFDDP/BoxDDP); otherwise unbounded.
    Initial guess: ``xs = [x0]*(N+1)`` with ``x0 = [0, π, 0, 0]``, ``us = 0``.
    """
    croc = _crocoddyl()
    CartActuation, CartpoleActionModel = _cartpole_classes()
    x0 = CARTPOLE_X0.copy()
    inf = math.inf

    if model == "urdf":
        pin = _pinocchio()
        if not CARTPOLE_URDF.is_file():
            raise FileNotFoundError(CARTPOLE_URDF)
        pmodel = pin.buildModelFromUrdf(str(CARTPOLE_URDF))
        state = croc.StateMultibody(pmodel)
        if actuation == "python":
            act = CartActuation(state)
            u_weights = np.array([CARTPOLE_W_U / dt])
        elif actuation == "penalty":
            act = croc.ActuationModelFull(state)
            u_weights = np.array([CARTPOLE_W_U / dt, float(pole_penalty) / dt])
        else:
            raise ValueError(f'actuation must be "python" or "penalty", not {actuation!r}')
        nu = act.nu

        running_costs = croc.CostModelSum(state, nu)
        running_costs.addCost(
            "uReg",
            croc.CostModelResidual(
                state,
                croc.ActivationModelWeightedQuad(u_weights),
                croc.ResidualModelControl(state, nu),
            ),
            1.0,
        )
        terminal_costs = croc.CostModelSum(state, nu)
        terminal_costs.addCost(
            "goal",
            croc.CostModelResidual(
                state,
                croc.ActivationModelWeightedQuad(CARTPOLE_W_TERMINAL.copy()),
                croc.ResidualModelState(state, CARTPOLE_GOAL.copy(), nu),
            ),
            1.0,
        )
        running = croc.IntegratedActionModelEuler(
            croc.DifferentialActionModelFreeFwdDynamics(state, act, running_costs), dt
        )
        terminal = croc.IntegratedActionModelEuler(
            croc.DifferentialActionModelFreeFwdDynamics(state, act, terminal_costs), 0.0
        )
    elif model == "python":
        nu = 1
        running = CartpoleActionModel(dt)
        terminal = CartpoleActionModel(dt, terminal=True)
    else:
        raise ValueError(f'model must be "urdf" or "python", not {model!r}')

    lb = np.full(nu, -inf)
    ub = np.full(nu, inf)
    if u_bound is not None:
        lb[0], ub[0] = -float(u_bound), float(u_bound)
    for m in (running, terminal):
        _set_control_bounds(m, lb, ub)

    problem = croc.ShootingProblem(x0, [running] * N, terminal)
    init_xs = [x0.copy() for _ in range(N + 1)]
    init_us = [np.zeros(nu) for _ in range(N)]
    return problem, init_xs, init_us


# ---------------------------------------------------------------------------
# Solving
# ---------------------------------------------------------------------------

_SOLVERS = {
    "ddp": "SolverDDP",
    "fddp": "SolverFDDP",
    "boxddp": "SolverBoxDDP",
    "boxfddp": "SolverBoxFDDP",
}


#: Crocoddyl's gait examples: robot, feet frames, builder class, method, its arguments.
GAITS = {
    "anymal_walking": ("anymal", ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"), "quadruped",
                       "createWalkingProblem", (0.25, 0.15, 1e-2, 25, 2)),
    "anymal_trotting": ("anymal", ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"), "quadruped",
                        "createTrottingProblem", (0.15, 0.1, 1e-2, 25, 2)),
    "talos_walking": ("talos_legs", ("right_sole_link", "left_sole_link"), "biped",
                      "createWalkingProblem", (0.6, 0.1, 0.03, 20, 10)),
}


def gait(name: str):
    """Crocoddyl's own gait problem ``name`` (a key of :data:`GAITS`) from
    ``crocoddyl.utils``, with its examples' guess: xs = [x0]*(N+1), us = quasi-static."""
    croc = _crocoddyl()
    erd = _example_robot_data()
    robot, feet, kind, method, args = GAITS[name]
    model = erd.load(robot).model
    if kind == "quadruped":
        from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem as Builder
        reference = "standing"
    else:
        from crocoddyl.utils.biped import SimpleBipedGaitProblem as Builder
        reference = "half_sitting"
    builder = Builder(model, *feet)
    x0 = np.concatenate([model.referenceConfigurations[reference], np.zeros(model.nv)])
    problem = getattr(builder, method)(x0, *args)
    del croc
    xs = [x0.copy() for _ in range(problem.T + 1)]
    us = list(problem.quasiStatic(xs[:-1]))
    return problem, xs, us


def solve(
    problem,
    init_xs,
    init_us,
    solver: str = "fddp",
    maxiter: int = 1000,
    th_stop: float | None = None,
    is_feasible: bool = False,
    init_reg: float | None = None,
):
    """Solve ``problem`` with one of Crocoddyl's DDP-family solvers.

    ``solver`` is one of "fddp", "ddp", "boxfddp", "boxddp"; ``th_stop``
    overrides the solver's default tolerance (Crocoddyl 3.2.1: 1e-9 for FDDP and
    DDP, 5e-5 for BoxFDDP and BoxDDP).  Returns a dict with ``solver``, ``converged``, ``iterations``
    (passes run, i.e. ``solver.iter + 1`` when it stopped inside its loop),
    ``crocoddyl_iter`` (the raw ``solver.iter``), ``cost``, ``stop``, ``xs``, ``us``,
    ``solve_time`` (s, wall clock around ``solve``), ``time_per_iteration``,
    ``th_stop`` and the solver object itself (``solver_obj``).
    """
    croc = _crocoddyl()
    key = solver.lower()
    if key not in _SOLVERS:
        raise ValueError(f"solver must be one of {sorted(_SOLVERS)}, not {solver!r}")
    s = getattr(croc, _SOLVERS[key])(problem)
    if th_stop is not None:
        s.th_stop = float(th_stop)
    xs = [np.asarray(x, dtype=float) for x in init_xs]
    us = [np.asarray(u, dtype=float) for u in init_us]
    reg = math.nan if init_reg is None else float(init_reg)
    t0 = time.perf_counter()
    converged = s.solve(xs, us, int(maxiter), bool(is_feasible), reg)
    elapsed = time.perf_counter() - t0
    # Crocoddyl's ``iter`` is the 0-based index of the last loop pass when
    # ``solve`` returns from inside its loop (converged, or regularisation at its
    # maximum), and ``maxiter`` when the loop ran out.  ``iterations`` counts the
    # passes (backward pass + line search) actually run.
    croc_iter = int(s.iter)
    iterations = croc_iter if croc_iter >= int(maxiter) else croc_iter + 1
    return {
        "solver": key,
        "converged": bool(converged),
        "iterations": iterations,
        "crocoddyl_iter": croc_iter,
        "cost": float(s.cost),
        "stop": float(s.stop),
        "th_stop": float(s.th_stop),
        "xs": [np.array(x) for x in s.xs],
        "us": [np.array(u) for u in s.us],
        "solve_time": elapsed,
        "time_per_iteration": elapsed / max(iterations, 1),
        "solver_obj": s,
    }
