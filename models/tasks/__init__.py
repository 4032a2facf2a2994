"""Ready-made problems on the multibody models: arm reaching (Panda and any arm) and legged gaits (Crocoddyl's
quadruped and biped gait builders re-declared)."""

from .arm import PANDA_ARMATURE, PANDA_LOCKED, gravity_compensation, reaching_costs, reaching_problem
from .gaits import BipedGaits, Gait, QuadrupedGaits

__all__ = ["BipedGaits", "Gait", "PANDA_ARMATURE", "PANDA_LOCKED", "QuadrupedGaits", "gravity_compensation", "reaching_costs",
           "reaching_problem"]
