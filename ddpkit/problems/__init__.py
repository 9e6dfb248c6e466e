"""Builders of the reference problems: each returns a ShootingProblem."""

from ddpkit.problems._common import distance_to_target, frame_position
from ddpkit.problems.cartpole import cartpole_swingup
from ddpkit.problems.panda import panda_reaching
from ddpkit.problems.quadrotor import quadrotor

__all__ = ["cartpole_swingup", "distance_to_target", "frame_position", "panda_reaching",
           "quadrotor"]
