r"""The node-level CasADi Functions every backend builds the horizon from: the state's ``integrate`` /
``difference``, one node of the forward pass (:func:`rollout_step`, :func:`terminal_step`) and the
finiteness flags. The interpreted backend folds them over the horizon in CasADi; the compiled one
generates C from them, node by node.
"""

from __future__ import annotations

import casadi as ca

from ..validation import casadi_name
from ..states import StateAbstract


def all_below(bound: float, *exprs: ca.MX) -> ca.MX:
    """1 when every entry satisfies ``|e| < bound`` (0 for NaN, whose comparisons are false): the
    smallest of the elementwise flags. (A sum of ``|e|`` overflowed on large finite values; ``e − e``
    would be simplified to 0 by CasADi.)"""
    flags = [ca.mmin(ca.fabs(e) < bound) for e in exprs if e.numel() > 0]
    return ca.mmin(ca.vertcat(*flags)) if flags else ca.MX(1)


def all_finite(*exprs: ca.MX) -> ca.MX:
    """1 when every entry is finite, from the sum of all entries: a NaN or an infinity makes it NaN or
    infinite, and finite entries only make it infinite when their sum leaves the double range (above
    1e308 — far past :data:`BLOWUP`, and non-finite for any use). One pass over the data instead of
    three with full-size temporaries."""
    sums = [ca.sum1(ca.sum2(e)) for e in exprs if e.numel() > 0]
    return ca.fabs(ca.sum1(ca.vertcat(*sums))) < ca.inf if sums else ca.MX(1)


def state_functions(state: StateAbstract) -> tuple[ca.Function, ca.Function]:
    """``integrate(x, dx)`` and ``difference(x0, x1)`` as Functions."""
    x, dx, x1 = ca.SX.sym("x", state.nx), ca.SX.sym("dx", state.ndx), ca.SX.sym("x1", state.nx)
    integrate = ca.Function("integrate", [x, dx], [state.integrate(x, dx)], ["x", "dx"], ["x_next"])
    difference = ca.Function("difference", [x, x1], [state.difference(x, x1)], ["x0", "x1"], ["dx"])
    return integrate, difference


def rollout_step(model, integrate: ca.Function, difference: ca.Function, clamp: bool = False,
                 name: str | None = None) -> ca.Function:
    r"""One node of the forward pass (Crocoddyl's ``SolverFDDP::forwardPass`` body).

    ``x̂ = x ⊕ (α−1)c·fs`` (c = 1 while closing gaps), ``û = us − αk − K(xs ⊖ x̂)``,
    ``x' = f(x̂, û)``; also ``dv = −infeas · fsᵀ Vxx (xs ⊖ x̂)`` (``xs ⊖ x̂`` is
    ``difference(x̂, xs)``) for FDDP's expected improvement. With ``clamp`` (box solvers) the
    control is projected on the model's box ``[u_lb, u_ub]``.
    """
    nx, ndx, nu = model.nx, model.ndx, model.nu
    S = ca.MX.sym if model.is_numeric else ca.SX.sym  # callbacks take MX only
    x, xs, us, k, K, p = S("x", nx), S("xs", nx), S("us", nu), S("k", nu), S("K", nu, ndx), S("p", model.nparam)
    fs, Vxx, alpha, c, infeas = S("fs", ndx), S("Vxx", ndx, ndx), S("alpha"), S("c"), S("infeas")
    x_try = integrate(x, (alpha - 1) * c * fs)
    u_try = us - alpha * k - ca.mtimes(K, difference(xs, x_try))
    if clamp and model.has_control_limits:
        u_try = ca.fmin(ca.fmax(u_try, ca.DM(model.u_lb)), ca.DM(model.u_ub))
    out = model.calc_fn(x=x_try, u=u_try, p=p)
    dv = -infeas * ca.dot(fs, ca.mtimes(Vxx, difference(x_try, xs)))
    # dense outputs: generated code writes only the nonzeros of an output, so a structurally zero
    # cost (a cost-free node) would leave the caller's buffer as the previous node left it
    return ca.Function(
        name or casadi_name(f"{model.name}_rollout"),
        [x, xs, us, k, K, fs, Vxx, alpha, c, infeas, p],
        [ca.densify(e) for e in (out["xnext"], x_try, u_try, out["cost"], dv)],
        ["x", "xs", "us", "k", "K", "fs", "Vxx", "alpha", "c", "infeas", "p"],
        ["xnext", "x_try", "u_try", "cost", "dv"],
    )


def terminal_step(model, integrate: ca.Function, difference: ca.Function, name: str | None = None) -> ca.Function:
    r"""The terminal node of the forward pass: ``x_T = x ⊕ (α−1)c·fs_T`` from the last node's
    ``x``, its cost and ``dv_T = −infeas · fs_Tᵀ Vxx_T (xs_T ⊖ x_T)``."""
    nx, ndx = model.nx, model.ndx
    S = ca.MX.sym if model.is_numeric else ca.SX.sym
    x, xs, fs, Vxx, p = S("x", nx), S("xs", nx), S("fs", ndx), S("Vxx", ndx, ndx), S("p", model.nparam)
    alpha, c, infeas = S("alpha"), S("c"), S("infeas")
    x_T = integrate(x, (alpha - 1) * c * fs)
    cost = model.calc_fn(x=x_T, u=ca.DM.zeros(model.nu), p=p)["cost"]
    dv = -infeas * ca.dot(fs, ca.mtimes(Vxx, difference(x_T, xs)))
    return ca.Function(
        name or casadi_name(f"{model.name}_terminal_step"), [x, xs, fs, Vxx, alpha, c, infeas, p],
        [ca.densify(e) for e in (x_T, cost, dv)],
        ["x", "xs", "fs", "Vxx", "alpha", "c", "infeas", "p"], ["x_T", "cost", "dv"],
    )


