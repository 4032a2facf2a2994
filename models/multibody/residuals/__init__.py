"""Multibody residuals by family: frames, the centre of mass, contact forces and efforts."""

from .com import CoMPosition, CoMVelocity, ImpulseCoM
from .effort import ControlGravity, JointEffort
from .forces import ContactForce, ContactFrictionCone, ContactFrictionConeMargin, ContactWrenchCone
from .frames import FramePlacement, FrameRotation, FrameTranslation, FrameVelocity

__all__ = ["CoMPosition", "CoMVelocity", "ContactForce", "ContactFrictionCone", "ContactFrictionConeMargin", "ContactWrenchCone", "ControlGravity",
           "FramePlacement", "FrameRotation", "FrameTranslation", "FrameVelocity", "ImpulseCoM", "JointEffort"]
