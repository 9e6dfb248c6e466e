"""The DDP family of solvers: one backward pass, one forward pass, several configurations."""

from ddpkit.solvers.ddp import ILQR, SolverDDPFamily
from ddpkit.solvers.result import History, SolverResult

__all__ = ["ILQR", "SolverDDPFamily", "History", "SolverResult"]
