"""The multibody state x = (q, v) on the configuration manifold × ℝⁿᵛ."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from ... import ocp
from .liegroups import VECTOR_JOINTS, configuration_residual
from .robot import Robot



class StateMultibody(ocp.StateAbstract):
    r"""``x = (q, v)``, ``nx = nq + nv``, ``ndx = 2 nv``.

    ``integrate(x, dx) = (q ⊕ dq, v + dv)`` and ``difference(x0, x1) = (q1 ⊖ q0, v1 − v0)`` use
    Pinocchio's Lie-group operations (through the bridge), so free-flyers and unbounded joints
    are handled on their manifold; on robots with only revolute/prismatic joints the state is a
    vector space and the tangent derivatives take the shortcut.
    """

    def __init__(self, robot: Robot):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        self.robot = robot
        self.nq, self.nv = robot.nq, robot.nv
        self.nx, self.ndx = self.nq + self.nv, 2 * self.nv
        self.is_vector = self.nq == self.nv and all(j.shortname() in VECTOR_JOINTS for j in robot.model.joints[1:])
        self._residual = configuration_residual(robot.model)

    def integrate(self, x: ca.SX, dx: ca.SX) -> ca.SX:
        q, v, dq, dv = x[: self.nq], x[self.nq :], dx[: self.nv], dx[self.nv :]
        qn = q + dq if self.is_vector else self.robot.integrate(q, dq)
        return ca.vertcat(qn, v + dv)

    def difference(self, x0: ca.SX, x1: ca.SX) -> ca.SX:
        q0, v0, q1, v1 = x0[: self.nq], x0[self.nq :], x1[: self.nq], x1[self.nq :]
        dq = q1 - q0 if self.is_vector else self.robot.difference(q0, q1)
        return ca.vertcat(dq, v1 - v0)

    def manifold_residual(self, x: ca.SX) -> ca.SX:
        """The unit norms of the configuration's quaternions and (cos, sin) pairs, minus one (nq − nv rows)."""
        return self._residual(x[: self.nq])

    def zero(self) -> np.ndarray:
        """``(neutral configuration, 0)``."""
        return np.concatenate([pin.neutral(self.robot.model), np.zeros(self.nv)])

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        r"""Bounds on ``StateResidual(state)`` (= ``x ⊖ zero``): position limits of the
        vector-space joints (in the tangent coordinates of ``q ⊖ neutral``), velocity limits;
        unbounded entries (free-flyer, unbounded joints) are ±inf."""
        m = self.robot.model
        lb, ub = np.full(self.ndx, -np.inf), np.full(self.ndx, np.inf)
        neutral = pin.neutral(m)
        for j in m.joints[1:]:
            if j.shortname() in VECTOR_JOINTS:
                lb[j.idx_v] = m.lowerPositionLimit[j.idx_q] - neutral[j.idx_q]
                ub[j.idx_v] = m.upperPositionLimit[j.idx_q] - neutral[j.idx_q]
        vlim = np.asarray(m.velocityLimit, dtype=float)
        lb[self.nv :], ub[self.nv :] = -vlim, vlim
        lb[~np.isfinite(lb) | (np.abs(lb) > 1e10)] = -np.inf
        ub[~np.isfinite(ub) | (np.abs(ub) > 1e10)] = np.inf
        return lb, ub

    def __eq__(self, other: object) -> bool:
        return isinstance(other, StateMultibody) and other.robot is self.robot

    def __hash__(self) -> int:
        return id(self.robot)

    def __repr__(self) -> str:
        return f"StateMultibody({self.robot.name!r}, nq={self.nq}, nv={self.nv})"
