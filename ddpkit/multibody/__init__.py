"""The multibody node: each node's Pinocchio calls (kinematics), actuation, free forward
dynamics, and the integrators that make them discrete-time action models."""

from ddpkit.multibody.actuation import (ActuationFloatingBase, ActuationFull, ActuationModel,
                                        ActuationSelect, ActuationThrusters, LinearActuation,
                                        Thruster)
from ddpkit.multibody.free_fwd import (AffinePlan, DifferentialActionModel, FreeFwdDynamics,
                                       affine_acceleration)
from ddpkit.multibody.integrators import (IntegratedActionModel, IntegratedEuler,
                                          IntegratedRK4, IntegratedSemiImplicitEuler)
from ddpkit.multibody.kinematics import NEEDS

__all__ = [
    "ActuationFloatingBase", "ActuationFull", "ActuationModel", "ActuationSelect",
    "ActuationThrusters", "AffinePlan", "DifferentialActionModel", "FreeFwdDynamics",
    "IntegratedActionModel", "IntegratedEuler", "IntegratedRK4", "IntegratedSemiImplicitEuler",
    "LinearActuation", "NEEDS", "Thruster", "affine_acceleration",
]
