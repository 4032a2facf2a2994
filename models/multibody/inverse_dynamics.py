r"""Inverse dynamics of a multibody system, free or in contact: the control is the acceleration (and the contact
forces), the torques follow from RNEA.

Crocoddyl's ``DifferentialActionModelFreeInvDynamics``: ``u = a`` (nv), ``ẋ = (v, a)``, the generalized
torques ``τ = RNEA(q, v, a)`` (``= M a + b(q, v)``, armature included), the actuated joints' efforts
``u_τ = M_τ τ`` (``M_τ = B⁺`` for an actuation ``τ = B u_τ``, Crocoddyl's ``commands``) and, when the robot is
under-actuated, the **equality constraint** ``τ_k = 0`` on every coordinate ``k`` the actuation cannot drive
(``(B B⁺)_kk = 0``, Crocoddyl's ``tau_set``) — on running nodes only, as Crocoddyl's ``"tau"`` constraint.
``ocp.SolverIntro`` enforces it (so does ``ocp.SolverCSQP``); FDDP ignores it, and says so.

Crocoddyl's ``DifferentialActionModelContactInvDynamics``: ``u = (a, λ)`` (nv + nc: the acceleration, then each
contact's force in its reference, in declaration order), ``τ = RNEA(q, v, a) − Jcᵀ λ`` and, besides ``"tau"``, the
equality ``"<contact>_acc"``: the contact's acceleration ``Jc a + a₀`` (Baumgarte terms included) is zero.
"""

from __future__ import annotations

from functools import cached_property
from typing import Literal, Sequence

import casadi as ca
import numpy as np

from ... import ocp
from ...ocp.intermediates import Intermediate, SymbolMemo
from ...ocp.actions.lq import tangent_jacobian
from .actuation import ActuationAbstract, actuation_of
from .contacts import ContactAbstract, ForceSource, check_constraints
from .dynamics import balance_gravity, quasi_static_function
from .robot import Robot
from .state import StateMultibody


class FreeInvDynamics(ocp.DynamicsAbstract):
    r"""``ẋ = (v, u)`` with the control ``u = a ∈ ℝⁿᵛ``; ``τ = RNEA(q, v, a)`` as an intermediate whose
    Jacobians are Pinocchio's RNEA derivatives (``[∂τ/∂q, ∂τ/∂v]``, ``∂τ/∂a = M``).

    ``actuation``: ``"full"``, ``"floating_base"`` or an actuation model whose ``τ = B u_τ`` is linear in its
    input with a constant ``B`` (nv × nu_τ) — every crocas actuation but a general ``ActuationExpression``;
    ``armature`` (nv,) as for :class:`~crocas.models.FreeFwdDynamics` (``τ`` then includes ``armature ⊙ a``).
    :meth:`joint_torques` are the actuated efforts ``u_τ = B⁺ τ`` (what ``JointEffort(dynamics)`` costs) and
    :attr:`unactuated` the coordinates of ``τ`` the ``"tau"`` equality constraint pins to zero.
    """

    #: The control is the generalized acceleration, not an actuation input (see ``ocp.DynamicsAbstract.controls``).
    controls = "accelerations"

    def __init__(self, robot: Robot, actuation: Literal["full", "floating_base"] | ActuationAbstract = "full",
                 armature: Sequence[float] | np.ndarray | None = None):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        self.actuation = actuation_of(robot, actuation)
        # RNEA needs no invertible mass matrix (no check_inertia, unlike forward dynamics); the armature, as
        # FreeFwdDynamics', joins the Pinocchio model: τ = (M + diag(armature)) a + b
        self.robot = robot if armature is None else robot.with_armature(armature)
        self.armature = np.asarray(self.robot.model.armature, dtype=float).copy()
        self.state = StateMultibody(self.robot)
        self.nu = robot.nv
        #: ``B = ∂τ/∂u_τ`` (nv × nu_τ): actuated efforts → generalized torques.
        self.actuation_matrix = B = self._actuation_matrix()
        #: ``M_τ = B⁺`` (nu_τ × nv): generalized torques → actuated efforts (Crocoddyl's ``Mtau``).
        self.torque_map = np.linalg.pinv(B)
        S = B @ self.torque_map
        #: The coordinates of τ the actuation drives (Crocoddyl's ``tau_set``: ``|(B B⁺)_kk| ≥ ε``).
        self.actuated = np.abs(np.diag(S)) >= np.finfo(float).eps
        #: Indices of the coordinates it cannot drive: the ``"tau"`` constraint's rows.
        self.unactuated = np.flatnonzero(~self.actuated)

    def _actuation_matrix(self) -> np.ndarray:
        """``B = ∂τ/∂u_τ``, refused unless constant (τ linear in u_τ, independent of x)."""
        a = self.actuation
        x, u = ca.SX.sym("x", self.state.nx), ca.SX.sym("u", a.nu)
        tau = a.tau(x, u)
        B = ca.jacobian(tau, u)
        if ca.depends_on(B, ca.vertcat(x, u)) or ca.depends_on(ca.substitute(tau, u, ca.DM.zeros(a.nu)), x) \
                or ca.symvar(B):
            raise ValueError(f"actuation: inverse dynamics need τ = B u with a constant B (the actuated efforts are B⁺ τ), "
                             f"got {a!r} whose τ is not linear in u with a constant matrix")
        return np.array(ca.DM(ca.evalf(B)), dtype=float).reshape(self.robot.nv, a.nu)

    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return ca.vertcat(x[self.robot.nq :], u)

    def tau(self, x: ca.SX, u: ca.SX) -> ca.SX:
        r"""``τ = RNEA(q, v, a = u)`` (nv,); at the node's own symbols an intermediate with the analytic derivatives."""
        return self._memo.get([x, u], lambda: self._rnea(x, u))

    @cached_property
    def _memo(self) -> SymbolMemo:
        return SymbolMemo(owner=self)

    def _rnea(self, x: ca.SX, u: ca.SX) -> ca.SX:
        robot = self.robot
        q, v = x[: robot.nq], x[robot.nq :]
        if not (x.is_valid_input() and u.is_valid_input()):   # an integrator's stage point: plain AD
            return robot.rnea(q, v, u)
        tau, dtau_dq, dtau_dv, M = robot.rnea_derivatives(q, v, u)
        return self._memo.keep([Intermediate("tau", tau, x, u, ca.horzcat(dtau_dq, dtau_dv), M)])[0]

    def joint_torques(self, x: ca.SX, u: ca.SX) -> ca.SX:
        r"""The actuated efforts ``u_τ = M_τ τ`` (nu_τ,) that produce the acceleration ``u`` (Crocoddyl's ``joint.tau``)."""
        return ca.mtimes(ca.DM(self.torque_map), self.tau(x, u))

    def node_constraints(self) -> ocp.Constraints:
        """The ``"tau"`` equality ``τ_k = 0`` (k in :attr:`unactuated`) every running node of these dynamics carries;
        empty when fully actuated."""
        c = ocp.Constraints()
        if self.unactuated.size:
            c.add("tau", UnactuatedTorques(self), 0.0, 0.0)
        return c

    def quasi_static(self, x: np.ndarray, values: dict | None = None) -> np.ndarray:
        """Zero acceleration (Crocoddyl's ``quasiStatic`` of inverse-dynamics models)."""
        return np.zeros(self.nu)

    def __repr__(self) -> str:
        return f"FreeInvDynamics(robot={self.robot.name!r}, actuation={self.actuation!r})"


class UnactuatedTorques(ocp.ResidualAbstract):
    r"""``r = τ_k`` for the coordinates ``k`` inverse ``dynamics`` cannot actuate (Crocoddyl's
    ``ResidualModelActuation`` inside ``DifferentialActionModelFreeInvDynamics``)."""

    def __init__(self, dynamics: FreeInvDynamics):
        if not isinstance(dynamics, FreeInvDynamics):
            raise ValueError(f"dynamics: expected a models.FreeInvDynamics, got {type(dynamics).__name__}")
        self.dynamics = dynamics
        self.nr, self.nx, self.nu = int(dynamics.unactuated.size), dynamics.state.nx, dynamics.nu

    def expr(self, x, u):
        tau = self.dynamics.tau(x, u)
        return ca.vertcat(*[tau[int(k)] for k in self.dynamics.unactuated])


class ContactInvDynamics(ForceSource, FreeInvDynamics):
    r"""``ẋ = (v, a)`` under rigid ``contacts`` with the control ``u = (a, λ)``: the acceleration (nv) and the
    contacts' forces (nc = Σ ncᵢ, each in its contact's reference, in the order given); the generalized torques
    ``τ = RNEA(q, v, a) − Jcᵀ λ`` (an intermediate with Pinocchio's RNEA derivatives, the ``Jcᵀ λ`` term's by AD).

    Each running node carries the equalities ``"tau"`` (the unactuated rows of τ, the free-flyer's six for
    ``"floating_base"``) and ``"<contact>_acc"`` (``Jc a + a₀ = 0``, :meth:`ContactAbstract.acceleration`); the
    forces are named expressions (:meth:`force`: slices of ``u``), so ``ContactForce``/``ContactFrictionCone``
    residuals read them as under forward dynamics. ``actuation``: default ``"floating_base"`` when the robot has
    a free-flyer root; ``armature`` as for :class:`FreeInvDynamics`. Crocoddyl: ``DifferentialActionModelContactInvDynamics(state, actuation, contacts, costs)``
    (all its contacts active).
    """

    def __init__(self, robot: Robot, contacts: Sequence[ContactAbstract], actuation: str | ActuationAbstract | None = None,
                 armature: Sequence[float] | np.ndarray | None = None):
        if actuation is None:
            actuation = "floating_base" if isinstance(robot, Robot) and robot.has_free_flyer else "full"
        super().__init__(robot, actuation, armature)
        self.contacts = self.constraints = check_constraints(self.robot, contacts)
        self.nc = sum(c.nc for c in self.contacts.values())
        self.nu = robot.nv + self.nc
        self.damping = 0.0
        self._switches(False)

    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return ca.vertcat(x[self.robot.nq :], u[: self.robot.nv])

    def force(self, x: ca.SX, u: ca.SX | None, contact: str) -> ca.SX:
        """The force ``λ`` (nc,) of ``contact`` (by name): its slice of the control."""
        if contact not in self.contacts:
            raise ValueError(f"contact: no contact called {contact!r} in {self!r}, expected one of {list(self.contacts)}")
        return self._split(u[self.robot.nv :])[contact]

    def _rnea(self, x: ca.SX, u: ca.SX) -> ca.SX:
        robot = self.robot
        nq, nv = robot.nq, robot.nv
        q, v, a, lam = x[:nq], x[nq:], u[:nv], u[nv:]
        Jc = ca.vertcat(*[c.jacobian(q) for c in self.contacts.values()]) if self.contacts else ca.SX(0, nv)
        JtF = ca.mtimes(Jc.T, lam) if self.contacts else ca.SX.zeros(nv)
        if not (x.is_valid_input() and u.is_valid_input()):   # an integrator's stage point: plain AD
            return robot.rnea(q, v, a) - JtF
        tau, dtau_dq, dtau_dv, M = robot.rnea_derivatives(q, v, a)
        JtF_x = tangent_jacobian(JtF, self.state, x) if self.contacts else ca.SX(nv, self.state.ndx)
        jac_x = ca.horzcat(dtau_dq, dtau_dv) - JtF_x
        jac_u = ca.horzcat(M, -Jc.T)
        return self._memo.keep([Intermediate("tau", tau - JtF, x, u, jac_x, jac_u)])[0]

    def node_constraints(self) -> ocp.Constraints:
        """``"tau"`` (when under-actuated) and ``"<contact>_acc"`` for every contact (Crocoddyl's names)."""
        c = super().node_constraints()
        for name in self.contacts:
            c.add(f"{name}_acc", ContactAcceleration(self, name), 0.0, 0.0)
        return c

    def quasi_static(self, x: np.ndarray, values: dict | None = None) -> np.ndarray:
        """Zero acceleration and the forces that, with the actuation, balance gravity at ``q`` with ``v = 0``: the
        force part of ``[B, Jcᵀ]⁺ g(q)`` (Crocoddyl's ``quasiStatic``, same pseudo-inverse tolerance)."""
        A, g = self._quasi_static_fn(np.asarray(x, dtype=float)[: self.robot.nq])
        return np.concatenate([np.zeros(self.robot.nv), balance_gravity(np.asarray(A), g)[self.actuation.nu :]])

    @cached_property
    def _quasi_static_fn(self) -> ca.Function:
        q = ca.SX.sym("q", self.robot.nq)
        return quasi_static_function(self.robot, q, ca.DM(self.actuation_matrix), [c.jacobian(q) for c in self.contacts.values()])

    def __repr__(self) -> str:
        return f"ContactInvDynamics(robot={self.robot.name!r}, contacts={list(self.contacts)})"


class ContactAcceleration(ocp.ResidualAbstract):
    r"""``r = Jc a + a₀`` (nc,): the acceleration of ``contact`` under inverse ``dynamics`` at the control's
    acceleration (Crocoddyl's ``ResidualModelContact`` inside ``DifferentialActionModelContactInvDynamics``)."""

    def __init__(self, dynamics: ContactInvDynamics, contact: str):
        if not isinstance(dynamics, ContactInvDynamics):
            raise ValueError(f"dynamics: expected a models.ContactInvDynamics, got {type(dynamics).__name__}")
        if contact not in dynamics.contacts:
            raise ValueError(f"contact: {dynamics!r} has no contact called {contact!r}, expected one of {list(dynamics.contacts)}")
        self.dynamics, self.contact = dynamics, dynamics.contacts[contact]
        self.nr, self.nx, self.nu = self.contact.nc, dynamics.state.nx, dynamics.nu

    def expr(self, x, u):
        nq, nv = self.dynamics.robot.nq, self.dynamics.robot.nv
        return self.contact.acceleration(x[:nq], x[nq:], u[:nv])
