"""Effort residuals: the control against gravity compensation, and the actuated joints' torques against a reference."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .... import ocp
from ....ocp.parameters import Parameter, target_parameter
from ..actuation import ActuationAbstract
from ..robot import Robot


class ControlGravity(ocp.ResidualAbstract):
    r"""``r = u − g(q)`` (nv,): torques minus the generalized gravity (full actuation)."""

    def __init__(self, robot: Robot):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        if robot.has_free_flyer:
            raise ValueError(f"robot: ControlGravity needs full actuation, robot {robot.name!r} has a free-flyer root")
        self.robot = robot
        self.nr = self.nu = robot.nv
        self.nx = robot.nq + robot.nv

    def expr(self, x, u):
        return u - self.robot.gravity(x[: self.robot.nq])


class JointEffort(ocp.ResidualAbstract):
    r"""``r = u − u*`` (nu,): the actuated joints' torques (the control of forward-dynamics models) minus
    a reference. Crocoddyl: ``ResidualModelJointEffort(state, actuation, uref)`` under forward dynamics."""

    def __init__(self, actuation, target: Sequence[float] | np.ndarray | Parameter | None = None):
        if not isinstance(actuation, ActuationAbstract):
            raise ValueError(f"actuation: expected an actuation model (crocas.models.ActuationAbstract), got {type(actuation).__name__}")
        nu = actuation.nu
        self.actuation, self.nr, self.nu = actuation, nu, nu
        self.target = target_parameter(np.zeros(nu) if target is None else target, "target", (nu, 1))
        self.parameters = (self.target,)

    def expr(self, x, u):
        return u - self.target.sym
