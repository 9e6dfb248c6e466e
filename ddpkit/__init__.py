"""ddpkit: DDP, iLQR, FDDP and their box-constrained variants on Pinocchio."""

from ddpkit import costs, problems
from ddpkit.action import ActionBatch, ActionData, ActionModel, NumDiff, check_derivatives
from ddpkit.analytic import CartPoleModel, LQModel
from ddpkit.batch import FailedSolve, solve_many
from ddpkit.constraints import ConstraintSet
from ddpkit.costs import (Activation, ActivationQuad, ActivationQuadBarrier,
                          ActivationWeightedQuad, ActivationWeightedQuadBarrier, CoPSupport,
                          CostSum, FrictionCone, Residual, ResidualCoMPosition,
                          ResidualCoMVelocity, ResidualContactCoPPosition,
                          ResidualContactForce, ResidualContactFrictionCone,
                          ResidualContactWrenchCone, ResidualControl, ResidualFramePlacement,
                          ResidualFrameRotation, ResidualFrameTranslation,
                          ResidualFrameVelocity, ResidualImpulseCoM, ResidualState,
                          WrenchCone)
from ddpkit.control.mpc import MPC
from ddpkit.control.simulation import simulate_closed_loop
from ddpkit.multibody import (ActuationFloatingBase, ActuationFull, ActuationModel,
                              ActuationSelect, ActuationThrusters, Contact3D, Contact6D,
                              ContactFwdDynamics, ContactSet, ContactWorkspace,
                              DifferentialActionModel, FreeFwdDynamics, ImpulseFwdDynamics,
                              IntegratedActionModel, IntegratedEuler, IntegratedRK4,
                              IntegratedSemiImplicitEuler, LinearActuation, Thruster)
from ddpkit.problem import ShootingProblem
from ddpkit.solvers import (DDP, FDDP, ILQR, SQP, AugLagDDP, BoxDDP, BoxFDDP, History,
                            SolverResult)
from ddpkit.stack import Row, Stack
from ddpkit.state import State, StateMultibody, StateVector

__version__ = "0.1.0"

#: Modules imported when first used (meshcat, matplotlib and h5py load only then).
_LAZY = ("viz", "plot", "sweep")


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"ddpkit.{name}")
    raise AttributeError(f"module 'ddpkit' has no attribute {name!r}")

__all__ = [
    "ActionBatch", "ActionData", "ActionModel", "Activation", "ActivationQuad",
    "ActivationQuadBarrier", "ActivationWeightedQuad", "ActivationWeightedQuadBarrier",
    "ActuationFloatingBase", "ActuationFull", "ActuationModel", "ActuationSelect",
    "ActuationThrusters", "AugLagDDP", "BoxDDP", "BoxFDDP", "CartPoleModel", "CoPSupport",
    "ConstraintSet", "Contact3D", "Contact6D", "ContactFwdDynamics", "ContactSet",
    "ContactWorkspace", "CostSum", "DDP", "DifferentialActionModel", "FDDP", "FailedSolve", "FreeFwdDynamics", "FrictionCone",
    "History", "ILQR", "ImpulseFwdDynamics", "IntegratedActionModel", "IntegratedEuler",
    "IntegratedRK4", "IntegratedSemiImplicitEuler", "LQModel", "LinearActuation", "MPC",
    "NumDiff", "Residual", "ResidualCoMPosition", "ResidualCoMVelocity",
    "ResidualContactCoPPosition", "ResidualContactForce", "ResidualContactFrictionCone",
    "ResidualContactWrenchCone", "ResidualControl", "ResidualFramePlacement",
    "ResidualFrameRotation", "ResidualFrameTranslation", "ResidualFrameVelocity",
    "ResidualImpulseCoM", "ResidualState", "Row", "SQP", "ShootingProblem", "SolverResult", "Stack",
    "State", "StateMultibody", "StateVector", "Thruster", "WrenchCone", "check_derivatives",
    "costs", "problems", "simulate_closed_loop", "solve_many",
]
