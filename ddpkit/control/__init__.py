"""Control with the solvers: model predictive control and closed-loop simulation."""

from ddpkit.control.mpc import MPC, StepStats
from ddpkit.control.simulation import ClosedLoopResult, simulate_closed_loop, simulate_policy

__all__ = ["ClosedLoopResult", "MPC", "StepStats", "simulate_closed_loop", "simulate_policy"]
