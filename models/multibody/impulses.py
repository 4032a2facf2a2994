r"""Impulses: the instantaneous velocity jump of a touch-down (Crocoddyl's ``ImpulseModel3D/6D``,
``ImpulseModelMultiple`` and ``ActionModelImpulseFwdDynamics``).

At a touch-down the frames in ``impulses`` stop (or bounce back with restitution ``r``): the
configuration is unchanged and the velocity jumps to ``v⁺`` solving

.. math::
    \begin{bmatrix} M & J_c^\top \\ J_c & 0 \end{bmatrix}
    \begin{bmatrix} v^+ \\ -\Lambda \end{bmatrix} = \begin{bmatrix} M v \\ -r J_c v \end{bmatrix},

i.e. ``Λ = −(Jc M⁻¹ Jcᵀ + εI)⁻¹ (1 + r) Jc v`` and ``v⁺ = v + M⁻¹ Jcᵀ Λ`` (Pinocchio's
``impulseDynamics``; ε = ``damping``). The node has no control (nu = 0); its impulses ``Λ`` are
named expressions of the node's state (:meth:`ImpulseDynamics.force`), as contact forces are.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ... import ocp
from ...ocp.validation import positive
from ...ocp.actions.lq import costs_lq, tangent_jacobian
from ...ocp.actions.symbolic import SymbolicActionModel, check_costs_dims, check_residual_dynamics
from ...ocp.intermediates import SymbolMemo
from ...ocp.linalg import cholesky_solve
from .contacts import (
    ForceSource, RigidConstraint, check_constraints, kkt_curvature, kkt_intermediates,
)
from .robot import Robot, check_inertia
from .state import StateMultibody


class Impulse3D(RigidConstraint):
    """An impulse on the origin of ``frame`` (3 directions; ``Λ`` a linear impulse). Crocoddyl:
    ``ImpulseModel3D(state, id, type)``."""

    nc = 3

    def __init__(self, robot: Robot, frame: str, reference: str = "local", name: str | None = None):
        super().__init__(robot, frame, reference, name)


class Impulse6D(RigidConstraint):
    """An impulse on the whole spatial motion of ``frame`` (6 directions; ``Λ`` linear then
    angular). Crocoddyl: ``ImpulseModel6D(state, id, type)``."""

    nc = 6

    def __init__(self, robot: Robot, frame: str, reference: str = "local", name: str | None = None):
        super().__init__(robot, frame, reference, name)


class ImpulseDynamics(ForceSource):
    r"""The jump ``x = (q, v) → (q, v⁺)`` of a touch-down on ``impulses`` (see the module docstring).

    ``r_coeff`` ≥ 0 is the restitution coefficient, ``damping`` ε ≥ 0 regularises ``Jc M⁻¹ Jcᵀ``
    (Crocoddyl's ``r_coeff`` and ``JMinvJt_damping``); ``armature`` as for :class:`FreeFwdDynamics`.
    ``switchable``: each impulse's status is the run-time parameter ``<impulse>.active``, as for
    :class:`~crocas.models.ContactFwdDynamics` (an inactive frame does not stop: its impulse is 0).
    """

    nu = 0

    def __init__(self, robot: Robot, impulses: Sequence[RigidConstraint], r_coeff: float = 0.0, damping: float = 0.0,
                 armature: Sequence[float] | np.ndarray | None = None, switchable: bool = False):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        self.robot = robot if armature is None else robot.with_armature(armature)
        check_inertia(self.robot.model, self.robot.name)
        self.impulses = self.constraints = check_constraints(self.robot, impulses, kind=(Impulse3D, Impulse6D), what="impulses")
        if not self.impulses:
            raise ValueError("impulses: expected at least one impulse, got an empty list")
        self.r_coeff = positive(r_coeff, "r_coeff", strict=False)
        self.damping = positive(damping, "damping", strict=False)
        self.state = StateMultibody(self.robot)
        self.nc = sum(c.nc for c in self.impulses.values())
        self._switches(switchable)
        self._memo = SymbolMemo(owner=self)

    def _solve(self, x: ca.SX, u: ca.SX | None = None) -> tuple[ca.SX, dict]:
        return self._memo.get([x], lambda: self._jump(x))

    def _jump(self, x):
        robot = self.robot
        q, v = x[: robot.nq], x[robot.nq :]
        Jc, Minv, MinvJt, L = self._factor(q)
        lam = -cholesky_solve(L, (1.0 + self.r_coeff) * ca.mtimes(Jc, v))
        v_next = v + ca.mtimes(MinvJt, lam)
        if x.is_valid_input():   # at the node's own state symbol: closed-form derivatives
            v_next, lam = self._memo.keep(self._intermediates(x, v_next, lam, Jc, Minv, MinvJt, L))
        return v_next, self._split(lam)

    def _intermediates(self, x, v_val, lam_val, Jc, Minv, MinvJt, L):
        r"""``v⁺`` and ``Λ`` with implicit-function derivatives of ``F₁ = M(q)(v⁺ − v) − Jcᵀ Λ = 0``,
        ``F₂ = Jc (v⁺ + r v) = 0``; ``∂(M(q) Δ)/∂q`` from the bridge's analytic RNEA derivatives
        (``rnea(q, 0, Δ) = M Δ + g``)."""
        robot, u = self.robot, ca.SX.sym("u", 0)
        vn_s, lam_s = ca.SX.sym("v_next", robot.nv), ca.SX.sym("impulse", self.nc)
        q, v = x[: robot.nq], x[robot.nq :]
        def tangent(e):
            return tangent_jacobian(e, self.state, x)

        zero = ca.SX.zeros(robot.nv)
        dMd_dq = robot.rnea_derivatives(q, zero, vn_s - v)[1] - robot.rnea_derivatives(q, zero, zero)[1]
        R1x = ca.horzcat(dMd_dq, -robot.crba(q)) - tangent(ca.mtimes(Jc.T, lam_s))
        R2x = tangent(ca.mtimes(Jc, vn_s + self.r_coeff * v))
        vn, lam = kkt_intermediates(("v_next", v_val, vn_s), ("impulse", lam_val, lam_s), x, u, Minv, MinvJt, L,
                                    R1x, ca.SX(robot.nv, 0), R2x)
        def residual(xc, uc, vn, lam):
            q, v = xc[: robot.nq], xc[robot.nq :]
            Jq = self._masked(ca.vertcat(*[c.jacobian(q) for c in self.impulses.values()]))
            return (robot.rnea(q, zero, vn - v) - robot.gravity(q) - ca.mtimes(Jq.T, lam),
                    ca.mtimes(Jq, vn + self.r_coeff * v) + self._dual_diagonal() * lam)

        kkt_curvature(self.state, x, u, vn, lam, residual, Jc, Minv, MinvJt, L)
        return vn, lam

    def xnext(self, x: ca.SX) -> ca.SX:
        """``(q, v⁺)`` (nx,) as an expression of the node's state."""
        return ca.vertcat(x[: self.robot.nq], self._solve(x)[0])

    def velocity(self, x: ca.SX, u: ca.SX | None = None) -> ca.SX:
        """The velocity after the impulse ``v⁺`` (nv,)."""
        return self._solve(x)[0]

    def __repr__(self) -> str:
        return f"ImpulseDynamics({self.robot.name!r}, impulses={list(self.impulses)})"


class ImpulseActionModel(SymbolicActionModel):
    """A touch-down node: ``xnext = (q, v⁺)`` of ``dynamics`` (an :class:`ImpulseDynamics`), nu = 0, and
    the cost ``costs`` at ``x`` (undiscounted, as Crocoddyl's ``ActionModelImpulseFwdDynamics``; its
    residuals may use the impulses through :meth:`ImpulseDynamics.force`)."""

    def __init__(self, dynamics: ImpulseDynamics, costs: ocp.Costs | None = None, name: str = "impulse"):
        if not isinstance(dynamics, ImpulseDynamics):
            raise ValueError(f"dynamics: expected a crocas.models.ImpulseDynamics, got {type(dynamics).__name__}")
        self.dynamics = dynamics
        state = dynamics.state
        costs = ocp.Costs() if costs is None else costs
        check_costs_dims(costs, state.nx, 0)
        check_residual_dynamics(costs, dynamics)
        x, u = ca.SX.sym("x", state.nx), ca.SX.sym("u", 0)
        super().__init__(state, x, u, dynamics.xnext(x), costs_lq(costs.snapshot(), state, x, u), name=name,
                         dynamics=(dynamics,))
