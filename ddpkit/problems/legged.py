"""Gait problems on legged robots: Crocoddyl's quadruped and biped locomotion problems.

A gait is planned first, as data: a list of :class:`Knot` (which feet hold the robot at
each node, where the centre of mass and the swinging feet should be), made by one small
function per gait from the robot's initial feet positions. Each knot then becomes one
node of one of two kinds:

- a contact node (:func:`_contact_node`): the rigid-contact forward dynamics of the feet
  in support (Budhiraja et al. 2018, "Differential dynamic programming for multi-phase
  rigid contact dynamics"), integrated by semi-implicit Euler, with costs on the CoM, the
  swing feet, the contact forces (friction or wrench cones), the state and the controls;
  a flight node (no foot in support) has the free dynamics;
- an impulse node (:func:`_impulse_node`), a touch-down: the velocity jump of the feet
  that land, with costs on where they land and on the state; it has no controls.

The plans, the costs and their weights are those of Crocoddyl's example problems
(``crocoddyl.utils.quadruped.SimpleQuadrupedalGaitProblem`` and
``crocoddyl.utils.biped.SimpleBipedGaitProblem``), so that these problems have Crocoddyl's
optima (docs/problems.md, gait problems).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_choice, as_count, as_number, as_vector
from ddpkit.costs import (ActivationQuadBarrier, ActivationWeightedQuad, CostSum,
                          ResidualCoMPosition, ResidualControl, ResidualFramePlacement,
                          ResidualFrameTranslation, ResidualState)
from ddpkit.costs.contact import (FrictionCone, ResidualContactFrictionCone,
                                  ResidualContactWrenchCone, WrenchCone)
from ddpkit.multibody import ActuationFloatingBase, FreeFwdDynamics
from ddpkit.multibody.contact_fwd import ContactFwdDynamics
from ddpkit.multibody.contacts import Contact3D, Contact6D, ContactSet
from ddpkit.multibody.impulse import ImpulseFwdDynamics
from ddpkit.problem import ShootingProblem
from ddpkit.problems._common import INTEGRATORS, load_robot, merge_weights
from ddpkit.problems.info import ProblemInfo
from ddpkit.state import StateMultibody

#: Each robot's feet, in the order the plans name them: (left front, right front, left
#: hind, right hind) for a quadruped, (right, left) for a biped; and the reference
#: configuration of its standing state.
QUADRUPEDS = {"anymal": ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"),
              "solo12": ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"),
              "hyq": ("lf_foot", "rf_foot", "lh_foot", "rh_foot")}
BIPEDS = {"talos_legs": ("right_sole_link", "left_sole_link")}
STANDING = {"quadruped": "standing", "biped": "half_sitting"}

#: The phases of each periodic gait: "support" (support_knots nodes on all feet), "stand"
#: (one such node), or (the feet that swing, the step's length as a fraction of
#: step_length): step_knots nodes of swing and the touch-down of the feet that swung. The
#: last node of a gait is its terminal node.
QUADRUPED_STEPS = {
    "walking": ("support", (("rh",), 0.5), (("rf",), 0.5), "support", (("lh",), 1.0),
                (("lf",), 1.0), "stand"),
    "trotting": ("support", (("rf", "lh"), 0.5), "support", (("lf", "rh"), 1.0), "stand"),
    "pacing": ("support", (("rf", "rh"), 0.5), "support", (("lf", "lh"), 1.0), "stand"),
    "bounding": ("support", (("lf", "rf"), 1.0), "support", (("lh", "rh"), 1.0), "stand"),
}
BIPED_STEPS = {"walking": ("support", (("right",), 0.5), "support", (("left",), 1.0))}
QUADRUPED_FEET, BIPED_FEET = ("lf", "rf", "lh", "rh"), ("right", "left")

#: Each gait's parameters and their defaults (Crocoddyl's examples).
QUADRUPED_GAITS = {
    "walking": dict(step_length=0.25, step_height=0.15, time_step=1e-2, step_knots=25,
                    support_knots=2),
    "trotting": dict(step_length=0.15, step_height=0.1, time_step=1e-2, step_knots=25,
                     support_knots=2),
    "pacing": dict(step_length=0.15, step_height=0.1, time_step=1e-2, step_knots=25,
                   support_knots=5),
    "bounding": dict(step_length=0.15, step_height=0.1, time_step=1e-2, step_knots=25,
                     support_knots=5),
    "jumping": dict(jump_height=0.15, jump_length=(0.0, 0.3, 0.0), time_step=1e-2,
                    ground_knots=10, flying_knots=20),
}
BIPED_GAITS = {
    "walking": dict(step_length=0.6, step_height=0.1, time_step=0.03, step_knots=20,
                    support_knots=10),
    "jumping": dict(jump_height=0.1, jump_length=(0.0, 0.3, 0.0), time_step=0.03,
                    ground_knots=9, flying_knots=6),
}

#: The cost weights (Crocoddyl's): on contact nodes "com", "cone" (friction or wrench
#: cone), "foot" (swing-foot tracking), "state", "control", "state_bounds" (quadrupeds);
#: on touch-down nodes "impulse_foot" and "impulse_state".
QUADRUPED_WEIGHTS = {"com": 1e6, "cone": 1e1, "foot": 1e6, "state": 1e1, "control": 1e-1,
                     "state_bounds": 1e3, "impulse_foot": 1e7, "impulse_state": 1e1}
BIPED_WEIGHTS = {"com": 1e6, "cone": 1e1, "foot": 1e6, "state": 1e1, "control": 1e-1,
                 "impulse_foot": 1e8, "impulse_state": 1e1}
#: Friction coefficient, the ground's orientation, and a biped's sole (length, width) for
#: its wrench cone.
MU, GROUND, SOLE = 0.7, np.eye(3), (0.1, 0.05)


@dataclass(frozen=True)
class Knot:
    """One node of a plan. ``kind``: "contact" (contact dynamics over a time step) or
    "impulse" (a touch-down of the feet ``support``). ``support``: the feet in contact.
    ``com``: the CoM target (3,) or None. ``swing``: ((foot, target position), ...), the
    swinging feet's targets (on an impulse node: where the landing feet should be)."""

    kind: str
    support: tuple[str, ...]
    com: np.ndarray | None = None
    swing: tuple[tuple[str, np.ndarray], ...] = ()


# -- plans ---------------------------------------------------------------------------------

def _step(plan: list, com: np.ndarray, feet: dict, swing: tuple, length: float,
          height: float, knots: int) -> None:
    """Append a step: ``knots`` nodes where the feet ``swing`` move ``length`` forward on
    an arc of ``height`` (up for half the knots, down for the other half) and the CoM moves
    its share of ``length``, then their touch-down. Moves ``com`` and ``feet`` on."""
    support = tuple(foot for foot in feet if foot not in swing)
    share, half = len(swing) / len(feet), knots / 2
    for k in range(knots):
        dx = length * (k + 1) / knots
        dz = (height * k / half if k < half else height if k == half
              else height * (1 - (k - half) / half))
        targets = tuple((foot, feet[foot] + np.array([dx, 0.0, dz])) for foot in swing)
        plan.append(Knot("contact", support, np.array([dx, 0.0, 0.0]) * share + com, targets))
    plan.append(Knot("impulse", swing, None, targets))
    com += [length * share, 0.0, 0.0]
    for foot in swing:
        feet[foot] += [length, 0.0, 0.0]


def periodic_plan(steps: Sequence, feet: dict, com: np.ndarray, step_length: float,
                  step_height: float, step_knots: int, support_knots: int) -> list[Knot]:
    """The knots of the periodic gait ``steps`` (see :data:`QUADRUPED_STEPS`) from the feet
    positions ``feet`` {foot: (3,)} and the CoM's ``com``."""
    feet, com = {foot: np.array(p, dtype=float) for foot, p in feet.items()}, com.copy()
    every, plan = tuple(feet), []
    for step in steps:
        if step in ("support", "stand"):
            plan += [Knot("contact", every)] * (support_knots if step == "support" else 1)
        else:
            swing, fraction = step
            _step(plan, com, feet, swing, fraction * step_length, step_height, step_knots)
    return plan


def jumping_plan(feet: dict, com: np.ndarray, ground_z: float, jump_height: float,
                 jump_length: np.ndarray, ground_knots: int, flying_knots: int,
                 landed_knots: int) -> list[Knot]:
    """The knots of a jump by ``jump_length`` (3,) from the feet positions ``feet`` (their
    heights set to 0): ``ground_knots`` on all feet, ``flying_knots`` of flight pulling
    the CoM up to half the jump plus ``jump_height``, ``flying_knots`` of free flight, the
    touch-down of every foot at its position plus ``jump_length``, and ``landed_knots`` on
    all feet holding the CoM at ``com`` moved by the jump, its height by ``jump_length[2]
    - ground_z``."""
    every = tuple(feet)
    up = np.array([jump_length[0] / 2.0, jump_length[1] / 2.0,
                   jump_length[2] / 2.0 + jump_height])
    landing = tuple((foot, p + jump_length) for foot, p in feet.items())
    shift = np.array([jump_length[0], jump_length[1], jump_length[2] - ground_z])
    return ([Knot("contact", every)] * ground_knots
            + [Knot("contact", (), up * (k + 1) / flying_knots + com)
               for k in range(flying_knots)]
            + [Knot("contact", ())] * flying_knots
            + [Knot("impulse", every, None, landing)]
            + [Knot("contact", every, com + shift)] * landed_knots)


# -- nodes ---------------------------------------------------------------------------------

@dataclass
class _Legs(ABC):
    """What the nodes of one robot's gaits share: its state, actuation, feet frames and
    the cost weights; the quadruped and biped families differ in their contacts, cones,
    foot tasks, state weights and state bounds (Crocoddyl's two classes)."""

    state: StateMultibody
    frames: dict  # foot -> frame id
    weights: dict
    x_ref: np.ndarray  # the state regularisation's reference, the standing state
    actuation: ActuationFloatingBase = field(init=False)

    def __post_init__(self) -> None:
        self.actuation = ActuationFloatingBase(self.state)

    def frame(self, foot: str) -> str:
        """The foot's frame name."""
        return self.state.pin_model.frames[self.frames[foot]].name

    @abstractmethod
    def state_activation(self, impulse: bool) -> ActivationWeightedQuad:
        """The state regularisation's weights W on a contact or a touch-down node."""

    @abstractmethod
    def contact(self, foot: str, impulse: bool):
        """The foot's contact (its Baumgarte gains unused at a touch-down)."""

    @abstractmethod
    def cone(self, foot: str, nu: int) -> tuple:
        """(residual, activation) of the foot's force cone."""

    @abstractmethod
    def foot_task(self, foot: str, target: np.ndarray, nu: int):
        """The residual of the foot's task: reach ``target`` (3,)."""

    @abstractmethod
    def foot_reference(self, target: np.ndarray):
        """The foot task's reference for ``target`` (3,), as its residual takes it."""

    def state_bounds(self, nu: int) -> tuple | None:
        """(residual, activation) of the state bounds, or None (no bounds)."""
        return None


class _Quadruped(_Legs):
    """Point feet: 3D contacts (Baumgarte Kd = 50), friction cones (4 facets, outer
    approximation), swing feet tracking their positions, joint position and velocity
    bounds as a barrier."""

    gains = (0.0, 50.0)

    def state_activation(self, impulse: bool) -> ActivationWeightedQuad:
        n = self.state.nv - 6
        w = ([1.0] * 6 + [10.0] * n + [10.0] * (n + 6) if impulse else
             [0.0] * 3 + [500.0] * 3 + [0.01] * n + [10.0] * 6 + [1.0] * n)
        return ActivationWeightedQuad(np.square(w))

    def contact(self, foot: str, impulse: bool):
        return Contact3D(self.state, self.frames[foot], None, pin.LOCAL_WORLD_ALIGNED,
                         (0.0, 0.0) if impulse else self.gains)

    def cone(self, foot: str, nu: int) -> tuple:
        cone = FrictionCone(GROUND, MU, 4, False)
        return (ResidualContactFrictionCone(self.state, self.frames[foot], cone, nu),
                ActivationQuadBarrier(cone.lb, cone.ub))

    def foot_task(self, foot: str, target: np.ndarray, nu: int):
        return ResidualFrameTranslation(self.state, self.frames[foot], target, nu)

    def foot_reference(self, target: np.ndarray) -> np.ndarray:
        return target

    def state_bounds(self, nu: int) -> tuple:
        """r = x ⊖ zero within Crocoddyl's state limits: none on the base (Crocoddyl's NaN
        there reads unbounded), the joints' position limits, their velocity limits."""
        model, free = self.state.pin_model, np.full(6, np.inf)
        lb = np.r_[-free, model.lowerPositionLimit[7:], -free, -model.velocityLimit[6:]]
        ub = np.r_[free, model.upperPositionLimit[7:], free, model.velocityLimit[6:]]
        return ResidualState(self.state, None, nu), ActivationQuadBarrier(lb, ub)


class _Biped(_Legs):
    """Flat feet: 6D contacts (Baumgarte Kd = 30), wrench cones on the soles, swing feet
    tracking their placements, no state bounds."""

    gains = (0.0, 30.0)

    def state_activation(self, impulse: bool) -> ActivationWeightedQuad:
        n = self.state.nv - 6
        w = ([1.0] * 6 + [0.1] * n + [10.0] * (n + 6) if impulse else
             [0.0] * 3 + [500.0] * 3 + [0.01] * n + [10.0] * (n + 6))
        return ActivationWeightedQuad(np.square(w))

    def contact(self, foot: str, impulse: bool):
        return Contact6D(self.state, self.frames[foot], None, pin.LOCAL_WORLD_ALIGNED,
                         (0.0, 0.0) if impulse else self.gains)

    def cone(self, foot: str, nu: int) -> tuple:
        cone = WrenchCone(GROUND, MU, np.array(SOLE))
        return (ResidualContactWrenchCone(self.state, self.frames[foot], cone, nu),
                ActivationQuadBarrier(cone.lb, cone.ub))

    def foot_task(self, foot: str, target: np.ndarray, nu: int):
        return ResidualFramePlacement(self.state, self.frames[foot],
                                      self.foot_reference(target), nu)

    def foot_reference(self, target: np.ndarray) -> pin.SE3:
        return pin.SE3(np.eye(3), target)


def _contacts(legs: _Legs, feet: tuple, impulse: bool) -> ContactSet:
    contacts = ContactSet(legs.state)
    for foot in feet:
        contacts.add(legs.frame(foot), legs.contact(foot, impulse))
    return contacts


def _contact_node(legs: _Legs, knot: Knot, dt: float, integrator, terminal: bool = False):
    """A contact node: the feet ``knot.support`` hold (free dynamics when none does),
    costs ``com`` · ½‖c − c*‖², ``cone`` · barrier(A f) per support foot, ``foot`` ·
    ½‖task‖² per swinging foot, ``state`` · ½‖x ⊖ x_ref‖²_W, ``control`` · ½‖u‖², and on a
    quadruped ``state_bounds`` · barrier(x ⊖ zero). The terminal node keeps the terms that
    depend on x alone: Crocoddyl evaluates it without controls and without forces."""
    state, w, nu = legs.state, legs.weights, legs.actuation.nu
    costs = CostSum(state, nu)
    if knot.com is not None:
        costs.add("com", ResidualCoMPosition(state, knot.com, nu), w["com"])
    if not terminal:
        for foot in knot.support:
            residual, activation = legs.cone(foot, nu)
            costs.add(f"{legs.frame(foot)}_cone", residual, w["cone"], activation)
    for foot, target in knot.swing:
        costs.add(f"{legs.frame(foot)}_foot", legs.foot_task(foot, target, nu), w["foot"])
    costs.add("state", ResidualState(state, legs.x_ref, nu), w["state"],
              legs.state_activation(impulse=False))
    if not terminal:
        costs.add("control", ResidualControl(state, nu), w["control"])
    bounds = legs.state_bounds(nu)
    if bounds is not None:
        costs.add("state_bounds", bounds[0], w["state_bounds"], bounds[1])
    if knot.support:
        dynamics = ContactFwdDynamics(state, legs.actuation,
                                      _contacts(legs, knot.support, False), costs)
    else:
        dynamics = FreeFwdDynamics(state, legs.actuation, costs)
    return integrator(dynamics, dt)


def _phase(knot: Knot) -> tuple:
    """What a knot's node is made of, its targets aside: knots of one phase share a model."""
    return knot.kind, knot.support, knot.com is None, tuple(foot for foot, _ in knot.swing)


def _targets(legs: _Legs, knot: Knot) -> list[tuple[str, object]]:
    """(cost term, reference) of each of a knot's targets: the CoM's and the swing feet's
    (as their foot tasks take them)."""
    targets = [] if knot.com is None else [("com", knot.com)]
    return targets + [(f"{legs.frame(foot)}_foot", legs.foot_reference(target))
                      for foot, target in knot.swing]


def _impulse_node(legs: _Legs, knot: Knot):
    """A touch-down of the feet ``knot.support``: costs ``impulse_foot`` · ½‖task‖² per
    landing foot and ``impulse_state`` · ½‖x ⊖ x_ref‖²_W (no controls)."""
    state, w = legs.state, legs.weights
    costs = CostSum(state, 0)
    for foot, target in knot.swing:
        costs.add(f"{legs.frame(foot)}_foot", legs.foot_task(foot, target, 0),
                  w["impulse_foot"])
    costs.add("state", ResidualState(state, legs.x_ref, 0), w["impulse_state"],
              legs.state_activation(impulse=True))
    return ImpulseFwdDynamics(state, _contacts(legs, knot.support, True), costs)


# -- problems ------------------------------------------------------------------------------

@dataclass(repr=False, eq=False)
class GaitInfo(ProblemInfo):
    """A gait problem's :class:`ProblemInfo`, with ``gait`` (its name), ``feet`` {foot:
    frame name} (the plans' names "lf" ... or "right", "left"), ``plan`` (the N+1
    :class:`Knot`, the last one the terminal node's), ``contacts`` (per node the frame
    names of the feet in contact; at a touch-down those that land), ``footsteps``
    ((node, frame name, target position) of every touch-down) and ``impulses`` (the
    touch-down nodes). Its ``quasi_static`` is the default guess's controls, a list (empty
    at the touch-downs)."""

    gait: str | None = None
    feet: dict | None = None
    plan: tuple = ()
    contacts: tuple = ()
    footsteps: tuple = ()
    impulses: tuple = ()

    def __repr__(self) -> str:
        return (f"GaitInfo(name={self.name!r}, robot={self.robot and self.robot.name!r}, "
                f"gait={self.gait!r}, nodes={len(self.plan)}, impulses={self.impulses}, "
                f"dt={self.dt!r})")


def _finite(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def _parameters(gaits: dict, gait: str, given: dict) -> dict:
    """The parameters of ``gait``: the ``given`` ones (None: the default), checked; a
    parameter given that the gait does not take raises ValueError."""
    defaults = gaits[as_choice(gait, gaits, "gait")]
    for name, value in given.items():
        if value is not None and name not in defaults:
            raise ValueError(f"{name}: not a parameter of the {gait} gait (it takes "
                             f"{', '.join(defaults)})")
    p = {name: default if given[name] is None else given[name]
         for name, default in defaults.items()}
    for name in ("step_length", "step_height", "jump_height"):
        if name in p:
            p[name] = _finite(p[name], name)
    p["time_step"] = as_number(p["time_step"], "time_step")
    for name in ("step_knots", "support_knots", "ground_knots", "flying_knots"):
        if name in p:
            p[name] = as_count(p[name], name, 1)
    if "jump_length" in p:
        p["jump_length"] = as_vector(p["jump_length"], 3, "jump_length")
    return p


def gait_plan(kind: str, gait: str, model: pin.Model, ids: dict, q0: np.ndarray,
              p: dict) -> list[Knot]:
    """The knots of the ``kind`` ("quadruped" or "biped") robot's ``gait`` with the
    parameters ``p``, from the positions at ``q0`` of its feet (frame ids ``ids`` {foot:
    id}) and its CoM's: the CoM target starts at the feet's mean, at the CoM's height."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    feet = {foot: data.oMf[i].translation.copy() for foot, i in ids.items()}
    com_z = pin.centerOfMass(model, data, q0)[2]
    if gait == "jumping":
        right = "rf" if kind == "quadruped" else "right"
        ground_z = feet[right][2]
        for position in feet.values():
            position[2] = 0.0
    com = sum(feet.values()) / len(feet)
    com[2] = com_z
    if gait == "jumping":
        landed = p["ground_knots"] if kind == "quadruped" else p["ground_knots"] // 2
        return jumping_plan(feet, com, ground_z, p["jump_height"], p["jump_length"],
                            p["ground_knots"], p["flying_knots"], landed)
    steps = (QUADRUPED_STEPS if kind == "quadruped" else BIPED_STEPS)[gait]
    return periodic_plan(steps, feet, com, p["step_length"], p["step_height"],
                         p["step_knots"], p["support_knots"])


def _gait(kind: str, robot: str, gait: str, x0, given: dict, integrator: str,
          weights: Mapping[str, float] | None) -> ShootingProblem:
    """The ``kind`` ("quadruped" or "biped") gait problem: plan, nodes, guess and info."""
    robots, gaits, names = ((QUADRUPEDS, QUADRUPED_GAITS, QUADRUPED_FEET) if kind == "quadruped"
                            else (BIPEDS, BIPED_GAITS, BIPED_FEET))
    frames = robots[as_choice(robot, robots, "robot")]
    p = _parameters(gaits, gait, given)
    Integrator = INTEGRATORS[as_choice(integrator, INTEGRATORS, "integrator")]
    weights = merge_weights(QUADRUPED_WEIGHTS if kind == "quadruped" else BIPED_WEIGHTS,
                            weights)
    loaded = load_robot(robot, (), STANDING[kind])
    model = loaded.model
    state = StateMultibody(model)
    x_ref = np.concatenate([loaded.q_ref, np.zeros(model.nv)])
    x0 = x_ref.copy() if x0 is None else state.check(x0, "x0")
    ids = {foot: model.getFrameId(frame) for foot, frame in zip(names, frames)}
    Legs = _Quadruped if kind == "quadruped" else _Biped
    legs = Legs(state, ids, weights, x_ref)

    plan = gait_plan(kind, gait, model, ids, x0[:model.nq], p)

    # One model per phase: consecutive knots that differ only in their targets share one
    # model (one stack), each node's targets set as its references.
    dt, models = p["time_step"], []
    for k, knot in enumerate(plan[:-1]):
        if k == 0 or _phase(knot) != _phase(plan[k - 1]):
            models.append(_impulse_node(legs, knot) if knot.kind == "impulse"
                          else _contact_node(legs, knot, dt, Integrator))
        else:
            models.append(models[-1])
    last = plan[-1]
    terminal = (_impulse_node(legs, last) if last.kind == "impulse"
                else _contact_node(legs, last, dt, Integrator, terminal=True))
    problem = ShootingProblem(x0, models, terminal)
    for k, knot in enumerate(plan[:-1]):
        for term, value in _targets(legs, knot):
            problem.set_reference(k, term, value)

    problem.default_xs = "x0"
    problem.default_us = [model_k.quasi_static(x0) if model_k.nu else np.zeros(0)
                          for model_k in problem.running_models]
    frame_of = {foot: model.frames[i].name for foot, i in ids.items()}
    problem.info = GaitInfo(
        name=f"{kind}_gait", robot_model=model, robot=loaded.source, weights=weights, dt=dt,
        quasi_static=problem.default_us, q0=x0[:model.nq].copy(), gait=gait, feet=frame_of,
        plan=tuple(plan),
        contacts=tuple(tuple(frame_of[f] for f in knot.support) for knot in plan),
        footsteps=tuple((k, frame_of[f], target) for k, knot in enumerate(plan)
                        if knot.kind == "impulse" for f, target in knot.swing),
        impulses=tuple(k for k, knot in enumerate(plan) if knot.kind == "impulse"))
    return problem


def quadruped_gait(robot: str = "anymal", gait: str = "walking", x0=None,
                   step_length: float | None = None, step_height: float | None = None,
                   time_step: float | None = None, step_knots: int | None = None,
                   support_knots: int | None = None, jump_height: float | None = None,
                   jump_length: Sequence[float] | None = None,
                   ground_knots: int | None = None, flying_knots: int | None = None,
                   integrator: str = "semi-implicit",
                   weights: Mapping[str, float] | None = None) -> ShootingProblem:
    """Crocoddyl's quadruped gait problem ``gait`` on example-robot-data's ``robot``
    ("anymal", "solo12" or "hyq"; feet in :data:`QUADRUPEDS`), from ``x0`` (default: the
    "standing" configuration at rest).

    Gaits (parameters and their defaults, those of Crocoddyl's examples, in
    :data:`QUADRUPED_GAITS`; None takes the default):

    - "walking" (0.25, 0.15, 1e-2, 25, 2), "trotting" (0.15, 0.1, 1e-2, 25, 2), "pacing"
      and "bounding" (0.15, 0.1, 1e-2, 25, 5) take ``step_length`` (m), ``step_height``
      (m), ``time_step`` (s), ``step_knots`` (nodes per step) and ``support_knots`` (nodes
      on all four feet between steps). Walking moves one foot at a time (right hind,
      right front, left hind, left front), trotting the diagonal pairs, pacing the lateral
      pairs, bounding the front then the hind pair; the first steps of walking, trotting
      and pacing are half steps. Each step ends with the touch-down (an impulse node).
    - "jumping" takes ``jump_height`` (0.15 m: the CoM's target rises by it, and half the
      jump, over the flight's first half), ``jump_length`` ((0, 0.3, 0) m),
      ``time_step`` (1e-2 s), ``ground_knots`` (10, before and after the flight) and
      ``flying_knots`` (20 nodes up, as many down); the touch-down puts every foot at its
      start moved by ``jump_length`` (on the ground, z = 0, plus its z).

    Contact nodes cost (``weights`` overrides some of :data:`QUADRUPED_WEIGHTS`)::

        com · ½‖c(q) − c*‖² + foot · ½‖p_f(q) − p_f*‖² (swinging feet)
        + cone · barrier(A f) (supporting feet: friction cone, μ = 0.7, 4 facets)
        + state · ½‖x ⊖ x_ref‖²_W + control · ½‖u‖² + state_bounds · barrier(x ⊖ 0)

    (times the time step; x_ref the standing state), a touch-down
    ``impulse_foot · ½‖p_f − p_f*‖² + impulse_state · ½‖x ⊖ x_ref‖²_W``; the terminal
    node is the last knot's x-dependent terms. ``integrator``: "semi-implicit" (Crocoddyl's
    Euler, the default), "euler" or "rk4".

    ``problem.info`` is a :class:`GaitInfo`: the plan, the feet in contact at every node,
    the footsteps. The initial guess is Crocoddyl's: x0 at every node and the
    quasi-static controls at x0 (``problem.default_us``, empty at touch-downs).
    """
    given = dict(step_length=step_length, step_height=step_height, time_step=time_step,
                 step_knots=step_knots, support_knots=support_knots, jump_height=jump_height,
                 jump_length=jump_length, ground_knots=ground_knots, flying_knots=flying_knots)
    return _gait("quadruped", robot, gait, x0, given, integrator, weights)


def biped_gait(robot: str = "talos_legs", gait: str = "walking", x0=None,
               step_length: float | None = None, step_height: float | None = None,
               time_step: float | None = None, step_knots: int | None = None,
               support_knots: int | None = None, jump_height: float | None = None,
               jump_length: Sequence[float] | None = None, ground_knots: int | None = None,
               flying_knots: int | None = None, integrator: str = "semi-implicit",
               weights: Mapping[str, float] | None = None) -> ShootingProblem:
    """Crocoddyl's biped gait problem ``gait`` on example-robot-data's ``robot``
    ("talos_legs"; feet in :data:`BIPEDS`), from ``x0`` (default: the "half_sitting"
    configuration at rest).

    Gaits (defaults those of Crocoddyl's examples, :data:`BIPED_GAITS`):

    - "walking" takes ``step_length`` (0.6 m), ``step_height`` (0.1 m), ``time_step``
      (0.03 s), ``step_knots`` (20) and ``support_knots`` (10): double support, a half
      step of the right foot, double support, a full step of the left foot, whose
      touch-down is the terminal node.
    - "jumping" takes ``jump_height`` (0.1 m), ``jump_length`` ((0, 0.3, 0) m),
      ``time_step`` (0.03 s), ``ground_knots`` (9 before the flight, half as many after)
      and ``flying_knots`` (6 up, 6 down).

    The costs are the quadruped's (:func:`quadruped_gait`) with 6D sole contacts (Baumgarte
    Kd = 30), wrench cones (μ = 0.7, sole 0.1 × 0.05 m) instead of friction cones, the
    swinging feet's placements tracked (log6) instead of their positions, other state
    weights, no state bounds (weights :data:`BIPED_WEIGHTS`).
    """
    given = dict(step_length=step_length, step_height=step_height, time_step=time_step,
                 step_knots=step_knots, support_knots=support_knots, jump_height=jump_height,
                 jump_length=jump_length, ground_knots=ground_knots, flying_knots=flying_knots)
    return _gait("biped", robot, gait, x0, given, integrator, weights)
