"""The DDP family of solvers: one backward pass, one forward pass, several configurations."""

from ddpkit.solvers.ddp import DDP, FDDP, ILQR, BoxDDP, BoxFDDP, SolverDDPFamily
from ddpkit.solvers.auglag import AugLagDDP
from ddpkit.solvers.sqp import SQP
from ddpkit.solvers.kkt import KKTResidual, kkt_residual
from ddpkit.policy import apply_policy, control_law
from ddpkit.solvers.result import ConstrainedHistory, History, SolverResult, SQPHistory

__all__ = ["DDP", "FDDP", "ILQR", "BoxDDP", "BoxFDDP", "AugLagDDP", "SQP", "SolverDDPFamily",
           "History", "ConstrainedHistory", "SQPHistory", "SolverResult", "KKTResidual", "kkt_residual",
           "apply_policy", "control_law"]
