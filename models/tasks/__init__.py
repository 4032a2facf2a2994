"""Ready-made problems on the multibody models: arm reaching (Panda and any arm), legged gaits (Crocoddyl's
quadruped and biped gait builders re-declared) and a receding-horizon quadruped gait re-planned at every MPC step."""

from .arm import PANDA_ARMATURE, PANDA_LOCKED, gravity_compensation, reaching_costs, reaching_problem
from .gaits import BipedGaits, Gait, QuadrupedGaits
from .locomotion_mpc import QuadrupedMPC, base_tilt, base_yaw

__all__ = ["BipedGaits", "Gait", "PANDA_ARMATURE", "PANDA_LOCKED", "QuadrupedGaits", "QuadrupedMPC", "base_tilt", "base_yaw",
           "gravity_compensation", "reaching_costs", "reaching_problem"]
