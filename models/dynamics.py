"""Free forward dynamics of a multibody system, driven through an actuation model."""

from __future__ import annotations

from functools import cached_property
from typing import Literal, Sequence

import casadi as ca
import numpy as np

from .. import ocp
from .actuation import ActuationAbstract, actuation_of
from .robot import Robot, check_inertia
from .state import StateMultibody


class FreeFwdDynamics(ocp.DynamicsAbstract):
    r"""``ẋ = (v, a)`` with ``a = ABA(q, v, τ(x, u))`` (``= (M + diag(armature))⁻¹ (τ − b(q, v))``).

    ``actuation``: an actuation model (:mod:`crocas.models.actuation`: ``ActuationFull``,
    ``ActuationFloatingBase``, ``ActuationJoints``, ``ActuationThrusters``, ``ActuationExpression``)
    or the names ``"full"`` / ``"floating_base"``; ``nu`` is its. Crocoddyl's
    ``DifferentialActionModelFreeFwdDynamics`` with the corresponding ``ActuationModel*``.
    """

    def __init__(
        self,
        robot: Robot,
        armature: Sequence[float] | np.ndarray | None = None,
        actuation: Literal["full", "floating_base"] | ActuationAbstract = "full",
    ):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        self.actuation = actuation_of(robot, actuation)
        self.robot = robot if armature is None else robot.with_armature(armature)
        check_inertia(self.robot.model, self.robot.name)   # ABA would return inf/NaN
        self.armature = np.asarray(self.robot.model.armature, dtype=float).copy()
        self.state = StateMultibody(self.robot)
        self.nu = self.actuation.nu

    def constraint_jacobians(self, q: ca.SX) -> list[ca.SX]:
        """The Jacobians ``Jc (nc, nv)`` of the constraints on the motion (none for free dynamics)."""
        return []

    @cached_property
    def _quasi_static_fn(self) -> ca.Function:
        q, u = ca.SX.sym("q", self.robot.nq), ca.SX.sym("u", self.nu)
        x = ca.vertcat(q, ca.SX.zeros(self.robot.nv))
        S = ca.substitute(ca.jacobian(self.tau(x, u), u), u, ca.DM.zeros(self.nu))
        A = ca.horzcat(S, *[J.T for J in self.constraint_jacobians(q)])
        return ca.Function("quasi_static", [q], [A, self.robot.gravity(q)], ["q"], ["A", "g"])

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        r"""The control (nu,) that, with the constraint forces, balances gravity at ``q`` with ``v = 0``:
        the first nu entries of ``[∂τ/∂u, Jcᵀ]⁺ g(q)`` (Crocoddyl's ``quasiStatic``, same pseudo-inverse
        tolerance)."""
        A, g = (np.asarray(o) for o in self._quasi_static_fn(x[: self.robot.nq]))
        return (np.linalg.pinv(A, rcond=np.finfo(float).eps * max(A.shape)) @ g.ravel())[: self.nu]

    def tau(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """Generalized torques of the control ``u`` at the state ``x``."""
        return self.actuation.tau(x, u)

    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        nq = self.robot.nq
        q, v = x[:nq], x[nq:]
        return ca.vertcat(v, self.robot.aba(q, v, self.tau(x, u)))
