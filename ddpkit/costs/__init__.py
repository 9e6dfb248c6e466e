"""Cost library: residuals r(x, u) with analytic Jacobians, activations a(r), and CostSum.

A cost term is ``weight · a(r(x, u))``; :class:`CostSum` adds named terms and assembles the
Gauss-Newton derivatives. Every model is evaluated on stacks of nodes (a node's data is a
row); built-ins write the batch forms, and a user's residual or activation may write the
per-node ones (see :mod:`ddpkit.costs.residual` for the node loop contract). Names follow
Crocoddyl's without the ``Model`` suffix (``ResidualModelFramePlacement`` ->
:class:`ResidualFramePlacement`).
"""

from ddpkit.costs.activation import (Activation, ActivationQuad, ActivationQuadBarrier,
                                     ActivationWeightedQuad, ActivationWeightedQuadBarrier)
from ddpkit.costs.contact import (CoPSupport, FrictionCone, ResidualCoMVelocity,
                                  ResidualContactCoPPosition, ResidualContactForce,
                                  ResidualContactFrictionCone, ResidualContactWrenchCone,
                                  ResidualImpulseCoM, WrenchCone)
from ddpkit.costs.cost_sum import CostSum, CostTerm
from ddpkit.costs.frames import (ResidualCoMPosition, ResidualFramePlacement,
                                 ResidualFrameRotation, ResidualFrameTranslation,
                                 ResidualFrameVelocity)
from ddpkit.costs.residual import KINEMATICS, Residual, ResidualControl, ResidualState

__all__ = [
    "KINEMATICS", "Activation", "ActivationQuad", "ActivationQuadBarrier",
    "ActivationWeightedQuad", "ActivationWeightedQuadBarrier", "CoPSupport", "CostSum",
    "CostTerm", "FrictionCone", "Residual", "ResidualCoMPosition", "ResidualCoMVelocity",
    "ResidualContactCoPPosition", "ResidualContactForce", "ResidualContactFrictionCone",
    "ResidualContactWrenchCone", "ResidualControl", "ResidualFramePlacement",
    "ResidualFrameRotation", "ResidualFrameTranslation", "ResidualFrameVelocity",
    "ResidualImpulseCoM", "ResidualState", "WrenchCone",
]
