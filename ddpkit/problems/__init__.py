"""Builders of the reference problems: each returns a ShootingProblem whose ``info`` (a
ProblemInfo, read with problem_info) says what it carries."""

from ddpkit.problems._common import distance_to_target, frame_position
from ddpkit.problems.cartpole import cartpole_swingup
from ddpkit.problems.constrained import (cartpole_rail, panda_limits, quadrotor_window,
                                        solo12_com_circle)
from ddpkit.problems.double_pendulum import double_pendulum
from ddpkit.problems.legged import biped_gait, quadruped_gait
from ddpkit.problems.info import ProblemInfo, RobotSource, problem_info
from ddpkit.problems.panda import panda_reaching
from ddpkit.problems.quadrotor import quadrotor

__all__ = ["ProblemInfo", "RobotSource", "biped_gait", "cartpole_rail", "cartpole_swingup",
           "distance_to_target", "double_pendulum", "frame_position", "panda_limits",
           "panda_reaching", "problem_info", "quadrotor", "quadrotor_window",
           "quadruped_gait", "solo12_com_circle"]
