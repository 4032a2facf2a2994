"""Ready-made models, all declared through the public ``ocp`` API, by concept:

- :mod:`~crocas.models.systems` — robot-free toys (unicycle, LQR, pendulum, cart-pole, n-link pendulum); no Pinocchio;
- :mod:`~crocas.models.multibody` — robots through the Pinocchio–CasADi bridge: :func:`load` (example-robot-data),
  :func:`from_urdf`, :class:`StateMultibody`, actuation, free and contact (forward) dynamics, free inverse dynamics, impulses, cones, residuals;
- :mod:`~crocas.models.tasks` — ready-made problems: arm reaching, legged gaits, a receding-horizon quadruped gait for MPC;
- :mod:`~crocas.models.viewer` — meshcat views;
- :mod:`~crocas.models.simulation` — a MuJoCo plant written from a robot (the optional extra `crocas[simulation]`) and a
  closed-loop MPC runner.

Every public name is reachable here (``models.unicycle``, ``models.load``, ``models.Contact3D``, …). The
robot-free systems are imported with this package; the others on first use, so that ``import crocas.models``
(or ``crocas.moto``) does not load Pinocchio unless a robot is asked for.
"""

from __future__ import annotations

import importlib

from .systems import *  # noqa: F401,F403  (robot-free: cheap, no Pinocchio)
from .systems import __all__ as _systems

_LAZY = {name: sub for sub, names in (
    ("multibody", ("ActuationAbstract", "ActuationExpression", "ActuationFloatingBase", "ActuationFull", "ActuationJoints",
                   "ActuationThrusters", "CoMPosition", "CoMVelocity", "Contact3D", "Contact6D", "ContactAcceleration", "ContactForce",
                   "ContactFrictionCone", "ContactFrictionConeMargin", "ContactFwdDynamics", "ContactInvDynamics", "ContactWrenchCone", "ControlGravity", "ForceSource",
                   "FramePlacement", "FrameRotation", "FrameTranslation", "FrameVelocity", "FreeFwdDynamics", "FreeInvDynamics", "FrictionCone",
                   "Impulse3D", "Impulse6D", "ImpulseActionModel", "ImpulseCoM", "ImpulseDynamics", "JointEffort", "Robot",
                   "StateMultibody", "Thruster", "UnactuatedTorques", "WrenchCone", "from_urdf", "load")),
    ("tasks", ("BipedGaits", "Gait", "PANDA_ARMATURE", "PANDA_LOCKED", "QuadrupedGaits", "QuadrupedMPC", "base_tilt", "base_yaw",
               "gravity_compensation", "reaching_costs", "reaching_problem")),
    ("viewer", ("MeshcatScene", "PendulumViewer", "Viewer")),
) for name in names}


def __getattr__(name: str):
    sub = _LAZY.get(name)
    if sub is None:
        raise AttributeError(f"module 'crocas.models' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{sub}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = sorted(set(_systems) | set(_LAZY))
