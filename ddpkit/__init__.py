"""ddpkit: DDP, iLQR, FDDP and their box-constrained variants on Pinocchio."""

from ddpkit import problems
from ddpkit.action import ActionBatch, ActionData, ActionModel, NumDiff, check_derivatives
from ddpkit.analytic import CartPoleModel, LQModel
from ddpkit.problem import ShootingProblem
from ddpkit.solvers import DDP, FDDP, ILQR, BoxDDP, BoxFDDP, History, SolverResult
from ddpkit.state import State, StateMultibody, StateVector

__version__ = "0.1.0"

__all__ = [
    "ActionBatch", "ActionData", "ActionModel", "BoxDDP", "BoxFDDP", "CartPoleModel", "DDP",
    "FDDP", "History", "ILQR",
    "LQModel", "NumDiff", "ShootingProblem", "SolverResult", "State", "StateMultibody",
    "StateVector", "check_derivatives", "problems",
]
