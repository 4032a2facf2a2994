"""Centre-of-mass residuals: its position and velocity against targets, and its velocity jump at a touch-down."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .... import ocp
from ....ocp.parameters import Parameter, target_parameter
from ..impulses import ImpulseDynamics
from ..robot import Robot


class CoMPosition(ocp.ResidualAbstract):
    r"""``r = c(q) − c*`` (3,): the centre of mass minus a target. Crocoddyl: ``ResidualModelCoMPosition``."""

    def __init__(self, robot: Robot, target: Sequence[float] | np.ndarray | Parameter):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        self.robot, self.nr, self.nx = robot, 3, robot.nq + robot.nv
        self.target = target_parameter(target, "target", (3, 1))
        self.parameters = (self.target,)

    def expr(self, x, u):
        nq = self.robot.nq
        return self.robot.com(x[:nq], x[nq:])[0] - self.target.sym


class CoMVelocity(CoMPosition):
    r"""``r = ċ(q, v) − ċ*`` (3,): the centre-of-mass velocity minus a target."""

    def __init__(self, robot: Robot, target: Sequence[float] | np.ndarray | Parameter = (0.0, 0.0, 0.0)):
        super().__init__(robot, target)

    def expr(self, x, u):
        nq = self.robot.nq
        return self.robot.com(x[:nq], x[nq:])[1] - self.target.sym


class ImpulseCoM(ocp.ResidualAbstract):
    r"""``r = Jc(q) (v⁺ − v)`` (3,): the jump of the centre-of-mass velocity at a touch-down of the
    node's ``dynamics`` (an :class:`~crocas.models.ImpulseDynamics`). Crocoddyl: ``ResidualModelImpulseCoM``."""

    def __init__(self, dynamics):
        if not isinstance(dynamics, ImpulseDynamics):
            raise ValueError(f"dynamics: expected a crocas.models.ImpulseDynamics, got {type(dynamics).__name__}")
        self.dynamics, self.robot = dynamics, dynamics.robot
        self.nr, self.nx, self.nu = 3, dynamics.state.nx, 0

    def expr(self, x, u):
        nq = self.robot.nq
        return ca.mtimes(self.robot.com_jacobian(x[:nq]), self.dynamics.velocity(x) - x[nq:])
