"""Cost library: residuals r(x, u) with analytic Jacobians, activations a(r), and CostSum.

A cost term is ``weight · a(r(x, u))``; :class:`CostSum` adds named terms and assembles the
Gauss-Newton derivatives. Names follow Crocoddyl's without the ``Model`` suffix
(``ResidualModelFramePlacement`` -> :class:`ResidualFramePlacement`).
"""

from ddpkit.costs.activation import (Activation, ActivationData, ActivationQuad,
                                     ActivationQuadBarrier, ActivationWeightedQuad,
                                     ActivationWeightedQuadBarrier)
from ddpkit.costs.cost_sum import CostSum, CostSumData, CostTerm, CostTermData
from ddpkit.costs.frames import (ResidualCoMPosition, ResidualFramePlacement,
                                 ResidualFrameRotation, ResidualFrameTranslation,
                                 ResidualFrameVelocity)
from ddpkit.costs.residual import (KINEMATICS, Residual, ResidualControl, ResidualData,
                                   ResidualState)

__all__ = [
    "KINEMATICS", "Activation", "ActivationData", "ActivationQuad", "ActivationQuadBarrier",
    "ActivationWeightedQuad", "ActivationWeightedQuadBarrier", "CostSum", "CostSumData",
    "CostTerm", "CostTermData", "Residual", "ResidualCoMPosition", "ResidualControl",
    "ResidualData", "ResidualFramePlacement", "ResidualFrameRotation",
    "ResidualFrameTranslation", "ResidualFrameVelocity", "ResidualState",
]
