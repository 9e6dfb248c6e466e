"""The DDP family of solvers: one backward pass, one forward pass, several configurations."""

from ddpkit.solvers.ddp import DDP, FDDP, ILQR, BoxDDP, BoxFDDP, SolverDDPFamily
from ddpkit.policy import apply_policy, control_law
from ddpkit.solvers.result import History, SolverResult

__all__ = ["DDP", "FDDP", "ILQR", "BoxDDP", "BoxFDDP", "SolverDDPFamily", "History",
           "SolverResult", "apply_policy", "control_law"]
