"""Action models written out analytically (no Pinocchio): linear-quadratic and cart-pole."""

from ddpkit.analytic.cartpole import CartPoleModel
from ddpkit.analytic.lq import LQModel

__all__ = ["CartPoleModel", "LQModel"]
