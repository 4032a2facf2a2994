"""Effort residuals: the control against gravity compensation, and the actuated joints' torques against a reference."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .... import ocp
from ....ocp.parameters import Parameter, target_parameter
from ..actuation import ActuationAbstract
from ..inverse_dynamics import FreeInvDynamics
from ..robot import Robot


class ControlGravity(ocp.ResidualAbstract):
    r"""``r = u − g(q)`` (nv,): torques minus the generalized gravity (full actuation)."""

    #: it reads the control as torques: refused on dynamics whose control is not the actuation input
    controls = "actuation"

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
    r"""``r = u_τ − u*`` (nu_τ,): the actuated joints' efforts minus a reference. Crocoddyl:
    ``ResidualModelJointEffort(state, actuation, uref)``.

    ``JointEffort(actuation)`` under forward dynamics, whose control *is* the effort (``u_τ = u``; refused on
    dynamics whose control is something else); ``JointEffort(dynamics)`` for inverse dynamics
    (:class:`~crocas.models.FreeInvDynamics`), whose efforts ``u_τ = M_τ RNEA(q, v, u)`` it reads."""

    def __init__(self, actuation, target: Sequence[float] | np.ndarray | Parameter | None = None):
        if isinstance(actuation, FreeInvDynamics):   # (ContactInvDynamics too)
            self.dynamics = actuation            # inverse dynamics: the efforts are computed from the acceleration
            self.actuation, self.nu = actuation.actuation, actuation.nu
        elif isinstance(actuation, ActuationAbstract):
            self.actuation, self.nu = actuation, actuation.nu
            self.controls = "actuation"          # the control is read as the efforts themselves
        else:
            raise ValueError(f"actuation: expected an actuation model (crocas.models.ActuationAbstract) or inverse dynamics "
                             f"(crocas.models.FreeInvDynamics), got {type(actuation).__name__}")
        self.nr = nr = self.actuation.nu
        self.target = target_parameter(np.zeros(nr) if target is None else target, "target", (nr, 1))
        self.parameters = (self.target,)

    def expr(self, x, u):
        if self.dynamics is not None:
            return self.dynamics.joint_torques(x, u) - self.target.sym
        return u - self.target.sym
