"""Ready-made models, all declared through the public ``ocp`` API; everything that needs Pinocchio.

Classical systems: unicycle, LQR, pendulum, cart-pole, n-link pendulum. Robots: :func:`load`
(example-robot-data) and :func:`from_urdf` give a :class:`Robot` whose algorithms are CasADi
Functions from the Pinocchio–CasADi bridge; :class:`StateMultibody`, :class:`FreeFwdDynamics` (with an
actuation model, :mod:`~crocas.models.actuation`), frame residuals and :class:`ControlGravity` build OCPs on it.
"""

from .actuation import (
    ActuationAbstract, ActuationExpression, ActuationFloatingBase, ActuationFull, ActuationJoints, ActuationThrusters, Thruster,
)
from .arm import PANDA_ARMATURE, PANDA_LOCKED, gravity_compensation, reaching_costs, reaching_problem
from .cones import FrictionCone, WrenchCone
from .contacts import Contact3D, Contact6D, ContactFwdDynamics
from .gaits import BipedGaits, Gait, QuadrupedGaits
from .impulses import Impulse3D, Impulse6D, ImpulseActionModel, ImpulseDynamics
from .cartpole import CartPoleDynamics, cartpole_problem
from .dynamics import FreeFwdDynamics
from .lqr import LQRData, lqr, lqr_data, random_lqr
from .nlink_pendulum import NLinkPendulumDynamics, nlink_swingup_problem
from .pendulum import PendulumDynamics, pendulum_problem
from .residuals import (
    CoMPosition, CoMVelocity, ContactForce, ContactFrictionCone, ContactWrenchCone, ControlGravity, FramePlacement, FrameRotation,
    FrameTranslation, FrameVelocity, ImpulseCoM, JointEffort,
)
from .robot import Robot, from_urdf, load
from .viewer import PendulumViewer, Viewer
from .state import StateMultibody
from .unicycle import unicycle

__all__ = [
    "ActuationAbstract", "ActuationExpression", "ActuationFloatingBase", "ActuationFull", "ActuationJoints", "ActuationThrusters",
    "Thruster", "PANDA_ARMATURE", "PANDA_LOCKED", "CartPoleDynamics", "CoMPosition", "CoMVelocity", "ContactForce", "ContactFrictionCone", "ContactWrenchCone", "FrictionCone", "WrenchCone",
    "BipedGaits", "Gait", "QuadrupedGaits", "Impulse3D", "Impulse6D", "ImpulseActionModel", "ImpulseCoM", "ImpulseDynamics", "JointEffort", "Contact3D", "Contact6D", "ContactFwdDynamics", "ControlGravity", "FramePlacement", "FrameRotation",
    "FrameTranslation", "FrameVelocity", "FreeFwdDynamics", "LQRData", "NLinkPendulumDynamics", "PendulumDynamics",
    "PendulumViewer", "Robot", "StateMultibody", "Viewer", "cartpole_problem", "from_urdf", "gravity_compensation", "load", "lqr", "lqr_data",
    "nlink_swingup_problem", "pendulum_problem", "random_lqr", "reaching_costs", "reaching_problem", "unicycle",
]
