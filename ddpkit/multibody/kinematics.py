"""Each node's Pinocchio calls, made once, for the dynamics and every cost term.

A multibody stack evaluates its nodes one after the other in one workspace
``pinocchio.Data``. Right after node i's calls the workspace holds what the union of the
costs' ``needs`` asks for, and the cost sum's readers take what they need from it (a
per-node user residual runs its whole ``calc`` there). What the workspace holds:

- before the costs' calc phase: what ``pin.forwardKinematics(model, data, q, v)`` gives
  (``oMi``, ``liMi``, local ``v``; on a running node through ``pin.nonLinearEffects``),
  all frame placements ``oMf`` when some term is written per node (the built-in frame
  residuals update their own frame), and with "com" ``pin.centerOfMass(q, v)``;
- before the calc_diff phase, also: with "jacobians" ``data.J`` as
  ``pin.computeJointJacobians``; with "velocity_derivatives" what
  ``pin.getFrameVelocityDerivatives`` reads; with "com" ``data.Jcom``. On a running node
  ``pin.computeABADerivatives`` (or, with armature, ``pin.computeRNEADerivatives``) already
  fills ``data.J`` and the velocity derivatives.

A contact or impulse node (:mod:`ddpkit.multibody.contact_fwd`,
:mod:`ddpkit.multibody.impulse`) keeps the same contract: ``pin.constraintDynamics`` /
``pin.impulseDynamics`` leave ``oMi``, ``liMi``, ``data.J`` and what the velocity
derivatives read, but not the local ``v``, and their derivatives (for a contact node)
restore it; :func:`contact_calls` adds the rest.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import pinocchio as pin

#: The kinematic quantities a cost may ask its node for (a residual's ``needs``).
NEEDS = frozenset({"frames", "jacobians", "velocity_derivatives", "com"})


def calc_calls(model: pin.Model, needs: frozenset, frames: bool,
               running: bool) -> Callable[[pin.Data, np.ndarray, np.ndarray], None]:
    """``calls(data, q, v)``: a node's Pinocchio calls before the calc phase; on a running
    node M (``pin.crba``, both triangles) and b (``pin.nonLinearEffects``) too."""
    crba, nle, world = pin.crba, pin.nonLinearEffects, pin.Convention.WORLD
    fk, placements, com = pin.forwardKinematics, pin.updateFramePlacements, pin.centerOfMass
    with_com = "com" in needs

    def calls(data: pin.Data, q: np.ndarray, v: np.ndarray) -> None:
        if running:
            crba(model, data, q, world)
            nle(model, data, q, v)  # b, and liMi, oMi, local v as forwardKinematics
        else:
            fk(model, data, q, v)
        if frames:
            placements(model, data)
        if with_com:
            com(model, data, q, v)

    return calls


def diff_calls(model: pin.Model, needs: frozenset, frames: bool, running: bool
               ) -> Callable[[pin.Data, np.ndarray, np.ndarray], None] | None:
    """``calls(data, q, v)``: a node's Pinocchio calls before the calc_diff phase, after
    the dynamics derivatives on a running node; None when there are none to make."""
    with_com, placements = "com" in needs, pin.updateFramePlacements
    jacobian_com = pin.jacobianCenterOfMass
    if running:
        if not (with_com or frames):
            return None

        def calls(data: pin.Data, q: np.ndarray, v: np.ndarray) -> None:
            if with_com:
                jacobian_com(model, data, q)
            if frames:
                placements(model, data)

        return calls
    velocity, jacobians = "velocity_derivatives" in needs, "jacobians" in needs
    zero = np.zeros(model.nv)

    def terminal_calls(data: pin.Data, q: np.ndarray, v: np.ndarray) -> None:
        if velocity:  # also data.J
            pin.computeForwardKinematicsDerivatives(model, data, q, v, zero)
        elif jacobians:
            pin.computeJointJacobians(model, data, q)
        else:
            pin.forwardKinematics(model, data, q, v)
        if with_com:  # vcom too: a stack of terminal nodes last computed another node's
            pin.centerOfMass(model, data, q, v)
            jacobian_com(model, data, q)
        if frames:
            placements(model, data)

    return terminal_calls


def contact_calls(model: pin.Model, needs: frozenset, frames: bool, phase: str,
                  impulse: bool) -> Callable[[pin.Data, np.ndarray, np.ndarray], None]:
    """``calls(data, q, v)``: what a running contact (or ``impulse``) node adds to its
    dynamics' Pinocchio calls before the readers of ``phase`` ("calc" or "calc_diff"):
    the local joint velocities (``pin.forwardKinematics``, or ``pin.centerOfMass(q, v)``
    with "com", which also makes them) where the dynamics left them unset, Jcom with
    "com" in calc_diff, and all frame placements when some term reads them per node."""
    with_com, fk, com = "com" in needs, pin.forwardKinematics, pin.centerOfMass
    placements, jacobian_com = pin.updateFramePlacements, pin.jacobianCenterOfMass
    velocities = phase == "calc" or impulse  # a contact node's derivatives make them

    def calls(data: pin.Data, q: np.ndarray, v: np.ndarray) -> None:
        if with_com:
            com(model, data, q, v)
            if phase == "calc_diff":
                jacobian_com(model, data, q)
        elif velocities:
            fk(model, data, q, v)
        if frames:
            placements(model, data)

    return calls
