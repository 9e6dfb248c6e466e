"""Robot description files shipped with ddpkit as package data, so that an installed
(non-editable) ddpkit finds them too."""

from pathlib import Path

#: The cart-pole (joints ``cart_joint``, prismatic x, and ``pole_joint``, revolute y;
#: theta = 0 upright), for display and the URDF peer models.
CARTPOLE_URDF = Path(__file__).resolve().with_name("cartpole.urdf")

__all__ = ["CARTPOLE_URDF"]
