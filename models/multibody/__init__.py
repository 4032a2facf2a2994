"""Multibody systems on Pinocchio through the Pinocchio–CasADi bridge: robots (example-robot-data or a URDF),
their Lie-group state, actuation models, free and contact dynamics, impulses, friction and wrench cones, and
the residuals by family (frames, centre of mass, contact forces, efforts)."""

from .actuation import (
    ActuationAbstract, ActuationExpression, ActuationFloatingBase, ActuationFull, ActuationJoints, ActuationThrusters, Thruster,
)
from .cones import FrictionCone, WrenchCone
from .contacts import Contact3D, Contact6D, ContactFwdDynamics, ForceSource
from .dynamics import FreeFwdDynamics
from .inverse_dynamics import ContactAcceleration, ContactInvDynamics, FreeInvDynamics, UnactuatedTorques
from .impulses import Impulse3D, Impulse6D, ImpulseActionModel, ImpulseDynamics
from .residuals import (
    CoMPosition, CoMVelocity, ContactForce, ContactFrictionCone, ContactFrictionConeMargin, ContactWrenchCone, ControlGravity, FramePlacement, FrameRotation,
    FrameTranslation, FrameVelocity, ImpulseCoM, JointEffort,
)
from .robot import Robot, from_urdf, load
from .state import StateMultibody

__all__ = [
    "ActuationAbstract", "ActuationExpression", "ActuationFloatingBase", "ActuationFull", "ActuationJoints", "ActuationThrusters",
    "CoMPosition", "CoMVelocity", "Contact3D", "Contact6D", "ContactAcceleration", "ContactForce", "ContactFrictionCone", "ContactFrictionConeMargin", "ContactFwdDynamics", "ContactInvDynamics",
    "ContactWrenchCone", "ControlGravity", "ForceSource", "FramePlacement", "FrameRotation", "FrameTranslation", "FrameVelocity",
    "FreeFwdDynamics", "FreeInvDynamics", "FrictionCone", "Impulse3D", "Impulse6D", "ImpulseActionModel", "ImpulseCoM", "ImpulseDynamics",
    "JointEffort", "Robot", "StateMultibody", "Thruster", "UnactuatedTorques", "WrenchCone", "from_urdf", "load",
]
