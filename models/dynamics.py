"""Free forward dynamics of a multibody system, with full or floating-base actuation."""

from __future__ import annotations

from typing import Literal, Sequence

import casadi as ca
import numpy as np

from .. import ocp
from .robot import Robot, check_inertia
from .state import StateMultibody


class FreeFwdDynamics(ocp.Dynamics):
    r"""``ẋ = (v, a)`` with ``a = ABA(q, v, τ)`` (``= (M + diag(armature))⁻¹ (τ − b(q, v))``).

    ``actuation``: ``"full"`` (``τ = u``, ``nu = nv``) or ``"floating_base"`` (``τ = (0₆, u)``,
    ``nu = nv − 6``; the robot must have a free-flyer root). Crocoddyl's
    ``DifferentialActionModelFreeFwdDynamics`` with ``ActuationModelFull`` /
    ``ActuationModelFloatingBase``.
    """

    def __init__(
        self,
        robot: Robot,
        armature: Sequence[float] | np.ndarray | None = None,
        actuation: Literal["full", "floating_base"] = "full",
    ):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        if actuation not in ("full", "floating_base"):
            raise ValueError(f"actuation: expected 'full' or 'floating_base', got {actuation!r}")
        if actuation == "floating_base" and not robot.has_free_flyer:
            raise ValueError(f"actuation: 'floating_base' needs a free-flyer root, robot {robot.name!r} has none")
        self.robot = robot if armature is None else robot.with_armature(armature)
        check_inertia(self.robot.model, self.robot.name)   # ABA would return inf/NaN
        self.armature = np.asarray(self.robot.model.armature, dtype=float).copy()
        self.actuation = actuation
        self.state = StateMultibody(self.robot)
        nv = self.robot.nv
        self.nu = nv if actuation == "full" else nv - 6

    def tau(self, u: ca.SX) -> ca.SX:
        """Joint torques of the control ``u``."""
        return u if self.actuation == "full" else ca.vertcat(ca.SX.zeros(6), u)

    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        nq = self.robot.nq
        q, v = x[:nq], x[nq:]
        return ca.vertcat(v, self.robot.aba(q, v, self.tau(u)))
