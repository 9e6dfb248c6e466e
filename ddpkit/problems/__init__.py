"""Builders of the reference problems: each returns a ShootingProblem."""

from ddpkit.problems.cartpole import cartpole_swingup

__all__ = ["cartpole_swingup"]
