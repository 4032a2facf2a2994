"""Frame residuals: translation, rotation, placement and velocity of a frame against targets.

The targets are run-time :class:`~crocas.ocp.Parameter` objects: the one given, or one made from the given
numbers and named after the cost it is added to (``"<cost>.target"``, or ``"<cost>.rotation"`` /
``"<cost>.translation"`` for a placement), so a problem changes them with ``problem.set_parameter``
without rebuilding anything.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .... import ocp
from ....ocp.parameters import Parameter, target_parameter
from ..robot import Robot
from ..se3 import log3, log6


class _FrameResidual(ocp.ResidualAbstract):
    def __init__(self, robot: Robot, frame: str, nr: int):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        self.robot, self.frame, self.frame_index = robot, frame, robot.frame_id(frame)
        self.nr, self.nx = nr, robot.nq + robot.nv
        self._placement = robot.frame_placement(frame)

    def _q(self, x: ca.SX) -> ca.SX:
        return x[: self.robot.nq]


class FrameTranslation(_FrameResidual):
    r"""``r = p_f(q) − p*`` (3,): position of ``frame`` in the world minus the target."""

    def __init__(self, robot: Robot, frame: str, target: Sequence[float] | np.ndarray | Parameter):
        super().__init__(robot, frame, 3)
        self.target = target_parameter(target, "target", (3, 1))
        self.parameters = (self.target,)

    def expr(self, x, u):
        return self._placement(self._q(x))[0] - self.target.sym


class FrameRotation(_FrameResidual):
    r"""``r = log₃(R*ᵀ R_f(q))`` (3,): rotation error of ``frame`` w.r.t. the target rotation."""

    def __init__(self, robot: Robot, frame: str, target: np.ndarray | Parameter):
        super().__init__(robot, frame, 3)
        self.target = target_parameter(target, "target", (3, 3))
        self.parameters = (self.target,)

    def expr(self, x, u):
        R = self._placement(self._q(x))[1]
        return log3(ca.mtimes(self.target.sym.T, R))


class FramePlacement(_FrameResidual):
    r"""``r = log₆(M*⁻¹ M_f(q))`` (6, linear then angular) for a target placement ``M* = (R*, p*)``
    (a ``pinocchio.SE3`` or a ``(rotation, translation)`` pair, either of them may be a Parameter)."""

    def __init__(self, robot: Robot, frame: str, target):
        super().__init__(robot, frame, 6)
        R, p = (target.rotation, target.translation) if hasattr(target, "rotation") else target
        self.target_rotation = target_parameter(R, "target rotation", (3, 3))
        self.target_translation = target_parameter(p, "target translation", (3, 1))
        self.parameters = (self.target_rotation, self.target_translation)

    def expr(self, x, u):
        p, R = self._placement(self._q(x))
        Rt = self.target_rotation.sym.T
        return log6(ca.mtimes(Rt, R), ca.mtimes(Rt, p - self.target_translation.sym))


class FrameVelocity(_FrameResidual):
    r"""``r = v_f(q, v) − v*`` (6, linear then angular), in ``reference`` (``"local"`` as Crocoddyl's
    default, or ``"local_world_aligned"``)."""

    def __init__(self, robot: Robot, frame: str, target: Sequence[float] | np.ndarray | Parameter = (0,) * 6,
                 reference: str = "local"):
        super().__init__(robot, frame, 6)
        self.target = target_parameter(target, "target", (6, 1))
        self.parameters = (self.target,)
        self._velocity = robot.frame_velocity(frame, reference)

    def expr(self, x, u):
        nq = self.robot.nq
        return self._velocity(x[:nq], x[nq:]) - self.target.sym
