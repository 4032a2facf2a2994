"""Free forward dynamics of a multibody system, driven through an actuation model."""

from __future__ import annotations

from functools import cached_property
from typing import Literal, Sequence

import casadi as ca
import numpy as np

from ... import ocp
from ...ocp.actions.lq import tangent_jacobian
from ...ocp.intermediates import Curvature, Intermediate, SymbolMemo
from .actuation import ActuationAbstract, actuation_of
from .robot import Robot, check_inertia
from .state import StateMultibody


def quasi_static_function(robot: Robot, q: ca.SX, S: ca.SX, jacobians: Sequence[ca.SX]) -> ca.Function:
    """``q -> (A, g)``: ``A = [S, Jc₁ᵀ, Jc₂ᵀ, …]`` (nv × ·) — the actuation's ``∂τ/∂u`` and the constraint Jacobians,
    expressions of the symbol ``q`` — and the generalized gravity ``g(q)``, for :func:`balance_gravity`."""
    return ca.Function("quasi_static", [q], [ca.horzcat(S, *[J.T for J in jacobians]), robot.gravity(q)], ["q"], ["A", "g"])


def balance_gravity(A: np.ndarray, g) -> np.ndarray:
    """``A⁺ g``: the actuation and constraint forces that hold a configuration at rest, with Crocoddyl's
    ``quasiStatic`` pseudo-inverse tolerance (``ε · max(A.shape)``)."""
    A = np.asarray(A)
    return np.linalg.pinv(A, rcond=np.finfo(float).eps * max(A.shape)) @ np.asarray(g).ravel()


class FreeFwdDynamics(ocp.DynamicsAbstract):
    r"""``ẋ = (v, a)`` with ``a = ABA(q, v, τ(x, u))`` (``= (M + diag(armature))⁻¹ (τ − b(q, v))``).

    ``actuation``: an actuation model (:mod:`crocas.models.actuation`: ``ActuationFull``,
    ``ActuationFloatingBase``, ``ActuationJoints``, ``ActuationThrusters``, ``ActuationExpression``)
    or the names ``"full"`` / ``"floating_base"``; ``nu`` is its. Crocoddyl's
    ``DifferentialActionModelFreeFwdDynamics`` with the corresponding ``ActuationModel*``.
    """

    #: The control is the actuation model's input (torques, thrusts).
    controls = "actuation"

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
        return quasi_static_function(self.robot, q, S, self.constraint_jacobians(q))

    def quasi_static(self, x: np.ndarray, values: dict | None = None) -> np.ndarray:
        r"""The control (nu,) that, with the constraint forces, balances gravity at ``q`` with ``v = 0``:
        the first nu entries of ``[∂τ/∂u, Jcᵀ]⁺ g(q)`` (Crocoddyl's ``quasiStatic``, same pseudo-inverse
        tolerance) over the constraints that are on for the parameter ``values`` ``{name: value}``."""
        A, g = (np.asarray(o) for o in self._quasi_static_fn(x[: self.robot.nq]))
        return balance_gravity(A[:, self._quasi_static_columns(values)], g)[: self.nu]

    def _quasi_static_columns(self, values: dict | None) -> np.ndarray:
        """Which columns of ``[∂τ/∂u, Jcᵀ]`` take part (free dynamics: all of them)."""
        return np.ones(self.nu, dtype=bool)

    def tau(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """Generalized torques of the control ``u`` at the state ``x``."""
        return self.actuation.tau(x, u)

    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        nq = self.robot.nq
        return ca.vertcat(x[nq:], self.robot.aba(x[:nq], x[nq:], self.tau(x, u)))

    def node_xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return ca.vertcat(x[self.robot.nq :], self.free_acceleration(x, u))

    def free_acceleration(self, x: ca.SX, u: ca.SX) -> ca.SX:
        r"""``a = ABA(q, v, τ(x, u))`` (nv,) for :meth:`node_xdot`. At the node's own symbols it is an
        :class:`~crocas.ocp.intermediates.Intermediate` whose Jacobians are the bridge's analytic ABA
        derivatives (Crocoddyl's calcDiff): ``∂a/∂δx = [∂a/∂q, ∂a/∂v] + M⁻¹ ∂τ/∂δx``, ``∂a/∂u = M⁻¹ ∂τ/∂u``
        — less than half the SX code of CasADi's AD through ABA (Panda: Fx 24.6 k → 11.3 k instructions)."""
        return self._aba_memo.get([x, u], lambda: self._aba(x, u))

    @cached_property
    def _aba_memo(self) -> SymbolMemo:
        return SymbolMemo(owner=self)

    def _aba(self, x: ca.SX, u: ca.SX) -> ca.SX:
        robot = self.robot
        q, v = x[: robot.nq], x[robot.nq :]
        tau = self.tau(x, u)
        if not (x.is_valid_input() and u.is_valid_input()):   # elsewhere (an integrator's stage): plain AD
            return robot.aba(q, v, tau)
        a, da_dq, da_dv, da_dtau = robot.aba_derivatives(q, v, tau)
        tau_x = tangent_jacobian(tau, self.state, x) if ca.depends_on(tau, x) else ca.SX(robot.nv, self.state.ndx)
        jac_x = ca.horzcat(da_dq, da_dv) + ca.mtimes(da_dtau, tau_x)
        jac_u = ca.mtimes(da_dtau, ca.jacobian(tau, u))
        z = Intermediate("a", a, x, u, jac_x, jac_u)
        # (the closures hold what they need, not the dynamics: no reference cycle through the memo)
        Curvature([z], _aba_curvature(self._rnea_hessian_fn, self.state, robot.nq, x, u, tau, da_dtau, z.sym))
        z.jac_p = lambda p: ca.mtimes(da_dtau, ca.jacobian(tau, p))   # a motor constant, say: M⁻¹ ∂τ/∂p
        return self._aba_memo.keep([z])[0]

    @cached_property
    def _rnea_hessian_fn(self) -> ca.Function:
        """``(q, v, a, mu) -> ∇²(μᵀ RNEA(q ⊕ δq, v, a))`` in ``(δq, v, a)`` at ``δq = 0`` (3nv × 3nv, the chart of the
        configuration: on a vector space ``q + δq``), by AD of RNEA (~40 k instructions on a 7-joint arm, against ~100 k
        for the Hessian of ``λᵀ ABA`` it replaces); ``mu`` is held constant."""
        robot, n = self.robot, self.robot.nv
        q, dq = ca.SX.sym("q", robot.nq), ca.SX.sym("dq", n)
        v, a, mu = (ca.SX.sym(s, n) for s in ("v", "a", "mu"))
        qc = self.state.integrate(ca.vertcat(q, v), ca.vertcat(dq, ca.SX.zeros(n)))[: robot.nq]
        w = ca.vertcat(dq, v, a)
        H, _ = ca.hessian(ca.dot(mu, robot.rnea(qc, v, a)), w)
        H = ca.substitute(H, dq, ca.DM.zeros(n))
        return ca.Function("rnea_hessian", [q, v, a, mu], [H], ["q", "v", "a", "mu"], ["H"])


def _aba_curvature(rnea_hessian: ca.Function, state, nq: int, x, u, tau, da_dtau, a_sym):
    r"""The :class:`~crocas.ocp.intermediates.Curvature` function of ``a = ABA(q, v, τ(x, u))``: ``w -> (Cyy, Cyz,
    Czz)``, the factors of ``∇²_{(δx, δu)}(wᵀ a)``, through RNEA: ``RNEA(q, v, a) = τ`` for every ``(q, v, τ)`` — in
    any chart of ``q`` — so differentiating ``μᵀRNEA`` twice along ``z = (q ⊕ δq, v, a(y))`` gives ``Σₖ (Mμ)ₖ ∇²aₖ =
    −J_zᵀ ∇²_z(μᵀRNEA) J_z``; with ``μ = M⁻¹w`` (``∂a/∂τ = M⁻¹``), ``J_z = [I 0; Z]`` (``Z = ∂a/∂(δx, δu)``) and
    ``H = ∇²_z(μᵀRNEA)`` (``rnea_hessian``) in blocks of ``x = (q, v)`` and ``a``:

        ∇²(wᵀa) = −H_xx − H_xa Z − (H_xa Z)ᵀ − Zᵀ H_aa Z + ∇²(μᵀτ(x ⊕ δx, u + δu))      (μ held constant)

    (``H_aa = 0``: RNEA is linear in ``a``)."""
    ndx, nu = state.ndx, u.size1()
    Ht = None
    if ca.depends_on(tau, ca.vertcat(x, u)):
        m, dx, du = ca.SX.sym("m", tau.size1()), ca.SX.sym("dx", ndx), ca.SX.sym("du", nu)
        chart = ca.substitute([ca.dot(m, tau)], [x, u], [state.integrate(x, dx), u + du])[0]
        Ht, _ = ca.hessian(chart, ca.vertcat(dx, du))
        Ht = ca.substitute([Ht], [dx, du], [ca.DM.zeros(ndx), ca.DM.zeros(nu)])[0] if Ht.nnz() else None

    def fn(w):
        mu = ca.mtimes(da_dtau.T, w)
        H = rnea_hessian(x[:nq], x[nq:], a_sym, mu)
        Cyy = ca.diagcat(-H[:ndx, :ndx], ca.SX(nu, nu))
        if Ht is not None:
            Cyy = Cyy + ca.substitute(Ht, m, mu)
        return Cyy, ca.vertcat(-H[:ndx, ndx:], ca.SX(nu, H.size1() - ndx)), -H[ndx:, ndx:]

    return fn
