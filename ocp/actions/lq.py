r"""Symbolic local quadratic models of costs, in tangent coordinates.

An :class:`LQ` holds CasADi expressions of the cost and its derivatives with respect to a tangent
perturbation ``(δx, δu)`` of ``(x, u)``::

    ℓ(x ⊕ δx, u + δu) ≈ l + Lxᵀδx + Luᵀδu + ½ δxᵀLxx δx + δxᵀLxu δu + ½ δuᵀLuu δu

For a residual cost ``w · a(r(x, u))`` the Hessian is Gauss-Newton,
``[Lxx Lxu; Lux Luu] = w Jᵀ Arr J`` with ``J = [Rx Ru]``; an explicit scalar cost gets its exact
Hessian. Stages of an integrator pull an LQ back through ``δy = Yx δx + Yu δu`` keeping first-order
terms of the map (Crocoddyl's Gauss-Newton treatment of RK4 costs).
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca

from ..activations import ActivationAbstract
from ..costs import Costs, ScalarCost
from ..intermediates import factored_jacobians, jacobians, resolve
from ..parameters import Parameter
from ..states import StateAbstract


class LQ(NamedTuple):
    """Cost value and tangent-space derivatives (shapes: (), (ndx,), (nu,), (ndx,ndx), (ndx,nu), (nu,nu))."""

    l: ca.SX
    Lx: ca.SX
    Lu: ca.SX
    Lxx: ca.SX
    Lxu: ca.SX
    Luu: ca.SX

    @staticmethod
    def zero(ndx: int, nu: int) -> "LQ":
        return LQ(ca.SX(1, 1), ca.SX(ndx, 1), ca.SX(nu, 1), ca.SX(ndx, ndx), ca.SX(ndx, nu), ca.SX(nu, nu))

    def __add__(self, other: "LQ") -> "LQ":  # type: ignore[override]
        return LQ(*[a + b for a, b in zip(self, other)])

    def scale(self, c: float) -> "LQ":
        return LQ(*[c * a for a in self])

    def pull_back(self, Yx: ca.SX, Yu: ca.SX) -> "LQ":
        """The LQ of ``(δx, δu) ↦ self(Yx δx + Yu δu, δu)`` (self's x-derivatives are in δy)."""
        ly, lu, lyy, lyu, luu = self.Lx, self.Lu, self.Lxx, self.Lxu, self.Luu
        YuT_lyu = ca.mtimes(Yu.T, lyu)
        return LQ(
            self.l,
            ca.mtimes(Yx.T, ly),
            ca.mtimes(Yu.T, ly) + lu,
            ca.mtimes([Yx.T, lyy, Yx]),
            ca.mtimes([Yx.T, lyy, Yu]) + ca.mtimes(Yx.T, lyu),
            ca.mtimes([Yu.T, lyy, Yu]) + YuT_lyu + YuT_lyu.T + luu,
        )


def integrate_jacobian(state: StateAbstract, x: ca.SX) -> ca.SX | None:
    """``∂ integrate(x, δ) / ∂δ`` at ``δ = 0`` (nx × ndx); None for vector states (identity)."""
    if state.is_vector:
        return None
    d = ca.SX.sym("d", state.ndx)
    J = ca.jacobian(state.integrate(x, d), d)
    return ca.substitute(J, d, ca.DM.zeros(state.ndx))


def difference_jacobian(state: StateAbstract, y: ca.SX) -> ca.SX | None:
    """``∂ difference(y, z) / ∂z`` at ``z = y`` (ndx × nx); None for vector states (identity)."""
    if state.is_vector:
        return None
    y0 = ca.SX.sym("y0", state.nx)
    z = ca.SX.sym("z", state.nx)
    J = ca.jacobian(state.difference(y0, z), z)
    return ca.Function("Jdiff", [y0, z], [J])(y, y)


def tangent_jacobian(expr: ca.SX, state: StateAbstract, x: ca.SX) -> ca.SX:
    """Derivative of ``expr(x)`` with respect to a tangent perturbation of ``x`` (plain AD, any
    intermediates resolved first)."""
    J = ca.jacobian(resolve([expr])[0], x)
    Dint = integrate_jacobian(state, x)
    return J if Dint is None else ca.mtimes(J, Dint)


def point_jacobians(state: StateAbstract, y: ca.SX, x: ca.SX, u: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Tangent Jacobians ``(Yx, Yu)`` of a point ``y(x, u)`` of ``state``: ``δy ≈ Yx δx + Yu δu``
    (through the supplied derivatives of the intermediates defined at ``(x, u)``)."""
    Yx, Yu = jacobians(y, x, u, integrate_jacobian(state, x))
    Ddiff = difference_jacobian(state, y)
    if Ddiff is not None:
        Yx, Yu = ca.mtimes(Ddiff, Yx), ca.mtimes(Ddiff, Yu)
    return Yx, Yu


def gram(A: ca.SX, HA: ca.SX) -> ca.SX:
    """``Aᵀ H A`` (n × n) from ``A`` and ``HA = H A`` for a symmetric ``H``: the upper triangle computed,
    the lower one the same expressions — half the products of ``mtimes(A.T, HA)``, which CasADi
    computes entry by entry (a scalar SX kernel pays for every one of them)."""
    n = A.size2()
    rows, cols, values = [], [], []
    for j in range(n):
        col = ca.mtimes(A[:, : j + 1].T, HA[:, j])   # entries (0..j, j)
        for k, i in enumerate(col.sparsity().row()):
            v = col.nz[k]
            rows.append(i), cols.append(j), values.append(v)
            if i != j:
                rows.append(j), cols.append(i), values.append(v)
    if not values:
        return ca.SX(n, n)
    return ca.SX.triplet(rows, cols, ca.vertcat(*values), n, n)


def residual_lq(
    state: StateAbstract, x: ca.SX, u: ca.SX, r: ca.SX, activation: ActivationAbstract, weight: float | ca.SX
) -> LQ:
    """Gauss-Newton LQ of ``weight · activation(r(x, u))``. A residual of a few entries of
    intermediates (``r = ρ(z)``, e.g. a cone on a contact force) goes through them:
    ``Jᵀ Arr J = Zᵀ (Eᵀ Arr E) Z`` with ``E = ∂ρ/∂z`` (:func:`~crocas.ocp.intermediates.factored_jacobians`)."""
    a, Ar, Arr = activation.derivatives(r)
    factored = factored_jacobians(r, x, u)
    if factored is not None:
        E, Rx, Ru = factored
        Ar, Arr = ca.mtimes(E.T, Ar), ca.mtimes([E.T, Arr, E])
    else:
        Rx, Ru = jacobians(r, x, u, integrate_jacobian(state, x))
    ArrRx, ArrRu = ca.mtimes(Arr, Rx), ca.mtimes(Arr, Ru)
    return LQ(
        weight * a,
        weight * ca.mtimes(Rx.T, Ar),
        weight * ca.mtimes(Ru.T, Ar),
        weight * gram(Rx, ArrRx),
        weight * ca.mtimes(Rx.T, ArrRu),
        weight * gram(Ru, ArrRu),
    )


def exact_lq(state: StateAbstract, x: ca.SX, u: ca.SX, cost: ca.SX) -> LQ:
    """LQ of an explicit scalar cost with its exact Hessian in tangent coordinates (second order:
    intermediates resolved first)."""
    cost = resolve([cost])[0]
    if state.is_vector:
        z = ca.vertcat(x, u)
        H, g = ca.hessian(cost, z)
    else:
        d = ca.SX.sym("d", state.ndx)
        du = ca.SX.sym("du", u.size1())
        z = ca.vertcat(d, du)
        c = ca.substitute(cost, ca.vertcat(x, u), ca.vertcat(state.integrate(x, d), u + du))
        H, g = ca.hessian(c, z)
        zero = ca.DM.zeros(z.size1())
        H, g = ca.substitute(H, z, zero), ca.substitute(g, z, zero)
    n = state.ndx
    # two-index slices: g[n:] of a 1×1 g (nx = 1, nu = 0) is 1×0, not the 0×1 Lu
    return LQ(cost, g[:n, :], g[n:, :], H[:n, :n], H[:n, n:], H[n:, n:])


def scalar_cost_lq(state: StateAbstract, x: ca.SX, u: ca.SX, term: ScalarCost) -> LQ:
    """LQ of a :class:`~crocas.ocp.ScalarCost`: exact, with the Hessian blocks it gives replaced."""
    term.check_hessian_shapes(state.ndx, u.size1())
    cost, blocks = term.expressions(x, u)
    lq = exact_lq(state, x, u, cost)
    return lq._replace(**blocks)


def costs_lq(costs: Costs, state: StateAbstract, x: ca.SX, u: ca.SX) -> LQ:
    """Sum of the LQs of the active items of ``costs``: Gauss-Newton for residual terms, exact (or
    as given) for :class:`~crocas.ocp.ScalarCost` terms."""
    total = LQ.zero(state.ndx, u.size1())
    for item in costs.active_items:
        w = item.weight.sym if isinstance(item.weight, Parameter) else item.weight
        if isinstance(item.residual, ScalarCost):
            total = total + scalar_cost_lq(state, x, u, item.residual).scale(w)
        else:
            total = total + residual_lq(state, x, u, item.residual.expr(x, u), item.activation, w)
    return total
