"""ddpkit: DDP, iLQR, FDDP and their box-constrained variants on Pinocchio."""

from ddpkit import costs, problems
from ddpkit.action import ActionBatch, ActionData, ActionModel, NumDiff, check_derivatives
from ddpkit.actuation import (ActuationFloatingBase, ActuationFull, ActuationModel,
                              ActuationSelect, ActuationThrusters, LinearActuation, Thruster)
from ddpkit.analytic import CartPoleModel, LQModel
from ddpkit.costs import (ActivationQuad, ActivationQuadBarrier, ActivationWeightedQuad,
                          ActivationWeightedQuadBarrier, CostSum, ResidualCoMPosition,
                          ResidualControl, ResidualFramePlacement, ResidualFrameRotation,
                          ResidualFrameTranslation, ResidualFrameVelocity, ResidualState)
from ddpkit.integrator import (IntegratedActionModel, IntegratedEuler, IntegratedRK4,
                               IntegratedSemiImplicitEuler)
from ddpkit.control.mpc import MPC
from ddpkit.multibody import DifferentialActionModel, FreeFwdDynamics
from ddpkit.problem import ShootingProblem
from ddpkit.control.simulation import simulate_closed_loop
from ddpkit.solvers import DDP, FDDP, ILQR, BoxDDP, BoxFDDP, History, SolverResult
from ddpkit.state import State, StateMultibody, StateVector

__version__ = "0.1.0"

__all__ = [
    "ActionBatch", "ActionData", "ActionModel", "ActivationQuad", "ActivationQuadBarrier",
    "ActivationWeightedQuad", "ActivationWeightedQuadBarrier", "ActuationFloatingBase",
    "ActuationFull", "ActuationModel", "ActuationSelect", "ActuationThrusters", "BoxDDP",
    "BoxFDDP", "CartPoleModel", "CostSum", "DDP", "DifferentialActionModel", "FDDP",
    "FreeFwdDynamics", "History", "ILQR", "IntegratedActionModel", "IntegratedEuler",
    "IntegratedRK4", "IntegratedSemiImplicitEuler", "LQModel", "LinearActuation", "MPC",
    "NumDiff", "ResidualCoMPosition", "ResidualControl", "ResidualFramePlacement",
    "ResidualFrameRotation", "ResidualFrameTranslation", "ResidualFrameVelocity",
    "ResidualState", "ShootingProblem", "SolverResult", "State", "StateMultibody",
    "StateVector", "Thruster", "check_derivatives", "costs", "problems",
    "simulate_closed_loop",
]
