"""Multibody residuals: frame translation / rotation / placement / velocity, control − gravity.

The targets of the frame residuals are run-time :class:`~crocas.ocp.Parameter` objects: the one
given, or one made from the given numbers and named after the cost it is added to (``"<cost>.target"``,
or ``"<cost>.rotation"`` / ``"<cost>.translation"`` for a placement), so a problem changes them with
``problem.set_parameter`` without rebuilding anything.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .. import ocp
from ..ocp.parameters import Parameter, target_parameter
from .actuation import ActuationAbstract
from .cones import FrictionCone, WrenchCone
from .contacts import ForceSource
from .impulses import ImpulseDynamics
from .robot import Robot
from .se3 import log3, log6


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


# ---- contacts, impulses and the centre of mass -------------------------------------------------

def _force_source(dynamics, contact: str, what: str):
    """The contact (or impulse) called ``contact`` of ``dynamics`` (a ContactFwdDynamics or an ImpulseDynamics)."""
    if not isinstance(dynamics, ForceSource):   # what ContactFwdDynamics and ImpulseDynamics are
        raise ValueError(f"dynamics: expected a ContactFwdDynamics or an ImpulseDynamics for {what}, got {type(dynamics).__name__}")
    table = dynamics.constraints
    if contact not in table:
        raise ValueError(f"contact: {dynamics!r} has no contact called {contact!r}, expected one of {list(table)}")
    return table[contact]


class _ForceResidual(ocp.ResidualAbstract):
    def __init__(self, dynamics, contact: str, what: str):
        self.constraint = _force_source(dynamics, contact, what)
        self.dynamics, self.contact = dynamics, contact
        self.nx, self.nu = dynamics.state.nx, dynamics.nu

    def _force(self, x, u):
        return self.dynamics.force(x, u, self.contact)


class ContactForce(_ForceResidual):
    r"""``r = λ − λ*`` (nc,): the force (3D) or wrench (6D) of ``contact`` minus a target (a Parameter
    ``"<cost>.target"`` unless given), in the contact's reference. ``dynamics`` is the node's
    :class:`~crocas.models.ContactFwdDynamics` or :class:`~crocas.models.ImpulseDynamics` (then the
    impulse). Crocoddyl: ``ResidualModelContactForce(state, id, fref, nc, nu)``."""

    def __init__(self, dynamics, contact: str, target: Sequence[float] | np.ndarray | Parameter | None = None):
        super().__init__(dynamics, contact, "ContactForce")
        nc = self.constraint.nc
        self.nr = nc
        self.target = target_parameter(np.zeros(nc) if target is None else target, "target", (nc, 1))
        self.parameters = (self.target,)

    def expr(self, x, u):
        return self._force(x, u) - self.target.sym


class ContactFrictionCone(_ForceResidual):
    r"""``r = A λ`` (nf + 1,) for a 3D contact's force and a :class:`~crocas.models.FrictionCone`
    ``cone`` (activate with ``ocp.QuadraticBarrier(cone.lb, cone.ub)``). Crocoddyl:
    ``ResidualModelContactFrictionCone(state, id, cone, nu)``."""

    def __init__(self, dynamics, contact: str, cone):
        super().__init__(dynamics, contact, "ContactFrictionCone")
        if not isinstance(cone, FrictionCone):
            raise ValueError(f"cone: expected a crocas.models.FrictionCone, got {type(cone).__name__}")
        if self.constraint.nc != 3:
            raise ValueError(f"contact: a friction cone needs a 3D contact, {contact!r} has nc = {self.constraint.nc} (use ContactWrenchCone)")
        self.cone, self.nr = cone, cone.nr

    def expr(self, x, u):
        return ca.mtimes(ca.DM(self.cone.A), self._force(x, u))


class ContactWrenchCone(_ForceResidual):
    r"""``r = A w`` (nf + 13,) for a 6D contact's wrench and a :class:`~crocas.models.WrenchCone`
    ``cone``. Crocoddyl: ``ResidualModelContactWrenchCone(state, id, cone, nu)``."""

    def __init__(self, dynamics, contact: str, cone):
        super().__init__(dynamics, contact, "ContactWrenchCone")
        if not isinstance(cone, WrenchCone):
            raise ValueError(f"cone: expected a crocas.models.WrenchCone, got {type(cone).__name__}")
        if self.constraint.nc != 6:
            raise ValueError(f"contact: a wrench cone needs a 6D contact, {contact!r} has nc = {self.constraint.nc}")
        self.cone, self.nr = cone, cone.nr

    def expr(self, x, u):
        return ca.mtimes(ca.DM(self.cone.A), self._force(x, u))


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
