"""The multibody node: each node's Pinocchio calls (kinematics), actuation, free and
contact forward dynamics, impulse dynamics, and the integrators that make the continuous
ones discrete-time action models."""

from ddpkit.multibody.actuation import (ActuationFloatingBase, ActuationFull, ActuationModel,
                                        ActuationSelect, ActuationThrusters, LinearActuation,
                                        Thruster)
from ddpkit.multibody.contact_fwd import ContactFwdDynamics
from ddpkit.multibody.contacts import Contact3D, Contact6D, ContactSet, ContactWorkspace
from ddpkit.multibody.free_fwd import (AffinePlan, DifferentialActionModel, FreeFwdDynamics,
                                       affine_acceleration)
from ddpkit.multibody.impulse import ImpulseFwdDynamics
from ddpkit.multibody.integrators import (IntegratedActionModel, IntegratedEuler,
                                          IntegratedRK4, IntegratedSemiImplicitEuler)
from ddpkit.multibody.kinematics import NEEDS

__all__ = [
    "ActuationFloatingBase", "ActuationFull", "ActuationModel", "ActuationSelect",
    "ActuationThrusters", "AffinePlan", "Contact3D", "Contact6D", "ContactFwdDynamics",
    "ContactSet", "ContactWorkspace", "DifferentialActionModel", "FreeFwdDynamics",
    "ImpulseFwdDynamics", "IntegratedActionModel", "IntegratedEuler", "IntegratedRK4", "IntegratedSemiImplicitEuler",
    "LinearActuation", "NEEDS", "Thruster", "affine_acceleration",
]
