r"""Actuation models: the generalized torques ``τ(x, u) ∈ ℝⁿᵛ`` a control ``u ∈ ℝⁿᵘ`` produces.

The counterpart of Crocoddyl's ``ActuationModel*``: :class:`~crocas.models.FreeFwdDynamics` takes one
(``actuation=``) and computes ``ẋ = (v, ABA(q, v, τ(x, u)))``. Each model is a CasADi expression, so
its derivatives come with the dynamics'.

- :class:`ActuationFull` — ``τ = u`` (``nu = nv``), Crocoddyl's ``ActuationModelFull``.
- :class:`ActuationFloatingBase` — ``τ = (0₆, u)`` (``nu = nv − 6``), ``ActuationModelFloatingBase``.
- :class:`ActuationJoints` — only the named joints are driven, ``τ = S u`` with a selection matrix
  ``S`` (underactuated systems such as the acrobot).
- :class:`ActuationThrusters` — a floating base driven by thrusters (and the remaining joints by
  torques), ``τ = W u``; Crocoddyl's ``ActuationModelFloatingBaseThrusters``.
- :class:`ActuationExpression` — any ``τ(x, u)`` written as a CasADi expression.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal, Sequence

import casadi as ca
import numpy as np

from ...ocp.parameters import depends_only_on
from ...ocp.validation import as_matrix, as_vector, column, distinct_symbols, positive, symbol
from .robot import Robot


class ActuationAbstract(ABC):
    """``τ(x, u)`` (nv,) for a control of size ``nu``; ``robot`` is the robot it drives."""

    robot: Robot
    nu: int

    @abstractmethod
    def tau(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """Generalized torques (nv,) as an expression of the state and control symbols."""

    def check_robot(self, robot: Robot) -> None:
        """Raise if this actuation was declared for another robot (sizes differ)."""
        if (robot.nq, robot.nv) != (self.robot.nq, self.robot.nv):
            raise ValueError(
                f"actuation: declared for a robot with (nq, nv) = {(self.robot.nq, self.robot.nv)}, "
                f"the dynamics' robot {robot.name!r} has {(robot.nq, robot.nv)}"
            )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(robot={self.robot.name!r}, nu={self.nu})"


def _check_robot(robot) -> Robot:
    if not isinstance(robot, Robot):
        raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
    return robot


class ActuationFull(ActuationAbstract):
    """``τ = u``: every degree of freedom is driven (``nu = nv``)."""

    def __init__(self, robot: Robot):
        self.robot = _check_robot(robot)
        self.nu = robot.nv

    def tau(self, x, u):
        return u


def _free_flyer(robot: Robot, what: str) -> None:
    if not robot.has_free_flyer:
        raise ValueError(f"robot: {what} needs a free-flyer root, robot {robot.name!r} has none")


class ActuationFloatingBase(ActuationAbstract):
    """``τ = (0₆, u)``: the joints are driven, the free-flyer base is not (``nu = nv − 6``)."""

    def __init__(self, robot: Robot):
        self.robot = _check_robot(robot)
        _free_flyer(robot, "ActuationFloatingBase")
        if robot.nv == 6:
            raise ValueError(f"robot: {robot.name!r} has no joint besides its free flyer, so floating-base actuation "
                             "would drive nothing (nu = 0); a flying base needs ActuationThrusters")
        self.nu = robot.nv - 6

    def tau(self, x, u):
        return ca.vertcat(ca.SX.zeros(6), u)


class ActuationJoints(ActuationAbstract):
    """Only the joints named in ``joints`` are driven: ``τ = S u`` with ``S`` (nv × nu) selecting
    their velocity coordinates, in the order given (``nu`` = their total number of DoF)."""

    def __init__(self, robot: Robot, joints: Sequence[str]):
        self.robot = _check_robot(robot)
        if isinstance(joints, str) or not isinstance(joints, (list, tuple)) or not joints:
            raise ValueError(f"joints: expected a non-empty list of joint names, got {joints!r}")
        model, cols = robot.model, []
        for name in joints:
            if not isinstance(name, str) or not model.existJointName(name):
                names = [n for n in model.names[1:]]
                raise ValueError(f"joints: robot {robot.name!r} has no joint {name!r} (its joints: {names})")
            j = model.joints[model.getJointId(name)]
            cols.extend(range(j.idx_v, j.idx_v + j.nv))
        if len(set(cols)) != len(cols):
            raise ValueError(f"joints: expected each joint once, got {list(joints)}")
        self.joints = tuple(joints)
        self.selection = np.zeros((robot.nv, len(cols)))
        self.selection[cols, np.arange(len(cols))] = 1.0
        self.nu = len(cols)

    def tau(self, x, u):
        return ca.mtimes(ca.DM(self.selection), u)


@dataclass(frozen=True)
class Thruster:
    """A thruster fixed to the floating base: its ``rotation`` (3×3) and ``translation`` (3,) in
    the base frame (it pushes along its own z axis), the ratio ``ctorque`` of its drag torque to its
    thrust, and its spinning direction ``"cw"`` or ``"ccw"`` (Crocoddyl's ``Thruster``)."""

    rotation: np.ndarray
    translation: np.ndarray
    ctorque: float
    direction: Literal["cw", "ccw"] = "cw"

    @staticmethod
    def at(pose, ctorque: float, direction: Literal["cw", "ccw"] = "cw") -> "Thruster":
        """From a ``pinocchio.SE3`` or a ``(rotation, translation)`` pair."""
        R, p = (pose.rotation, pose.translation) if hasattr(pose, "rotation") else pose
        R, p = as_matrix(R, "pose rotation", (3, 3)), as_vector(p, "pose translation", 3)
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ValueError(f"pose rotation: expected a rotation matrix, got {R.tolist()}")
        if direction not in ("cw", "ccw"):
            raise ValueError(f"direction: expected 'cw' or 'ccw', got {direction!r}")
        return Thruster(R, p, positive(ctorque, "ctorque", strict=False), direction)


class ActuationThrusters(ActuationAbstract):
    r"""A free-flyer base driven by thrusters, the other joints by torques: ``τ = W u`` with
    ``u = (thrusts, joint torques)`` (``nu = n_thrusters + nv − 6``). Thruster i adds to the base
    wrench (local frame) the force ``fᵢ = Rᵢ e_z`` and the moment ``pᵢ × fᵢ ± ctorqueᵢ fᵢ``
    (+ for ``"cw"``, − for ``"ccw"``), as Crocoddyl's ``ActuationModelFloatingBaseThrusters``."""

    def __init__(self, robot: Robot, thrusters: Sequence[Thruster]):
        self.robot = _check_robot(robot)
        _free_flyer(robot, "ActuationThrusters")
        if not isinstance(thrusters, (list, tuple)) or not thrusters or not all(isinstance(t, Thruster) for t in thrusters):
            raise ValueError(f"thrusters: expected a non-empty list of models.Thruster, got {thrusters!r}")
        n, nv = len(thrusters), robot.nv
        self.thrusters, self.nu = tuple(thrusters), n + nv - 6
        W = np.zeros((nv, self.nu))
        for i, t in enumerate(thrusters):
            f = t.rotation[:, 2]
            W[:3, i] = f
            W[3:6, i] = np.cross(t.translation, f) + (1.0 if t.direction == "cw" else -1.0) * t.ctorque * f
        W[6:, n:] = np.eye(nv - 6)
        self.W = W

    def tau(self, x, u):
        return ca.mtimes(ca.DM(self.W), u)


class ActuationExpression(ActuationAbstract):
    """Any ``τ(x, u)``: ``tau`` is a CasADi expression (nv,) of the symbols ``x`` (nq + nv) and
    ``u`` (nu) — and of :class:`~crocas.ocp.Parameter` objects, e.g. a motor constant."""

    def __init__(self, robot: Robot, x: ca.SX, u: ca.SX, tau: ca.SX):
        self.robot = _check_robot(robot)
        x, u = symbol(x, "x"), symbol(u, "u")
        distinct_symbols(x, u)
        if x.size1() != robot.nq + robot.nv:
            raise ValueError(f"x: expected a state symbol of size nq + nv = {robot.nq + robot.nv}, got size {x.size1()}")
        tau = column(tau, "tau")
        if tau.size1() != robot.nv:
            raise ValueError(f"tau: expected size nv = {robot.nv}, got size {tau.size1()}")
        depends_only_on(tau, [x, u], "tau")
        self.nu = u.size1()
        self._fn = ca.Function("tau", [x, u], [tau], {"allow_free": True})  # parameters stay symbols

    def tau(self, x, u):
        return self._fn(x, u)


def actuation_of(robot: Robot, actuation) -> ActuationAbstract:
    """``actuation`` as an object: an :class:`ActuationAbstract` (checked against ``robot``) or one
    of the names ``"full"`` / ``"floating_base"``."""
    if isinstance(actuation, ActuationAbstract):
        actuation.check_robot(robot)
        return actuation
    if actuation == "full":
        return ActuationFull(robot)
    if actuation == "floating_base":
        if not robot.has_free_flyer:
            raise ValueError(f"actuation: 'floating_base' needs a free-flyer root, robot {robot.name!r} has none")
        return ActuationFloatingBase(robot)
    raise ValueError(f"actuation: expected 'full', 'floating_base' or a models.Actuation* object, got {actuation!r}")
