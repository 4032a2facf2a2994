r"""The node Functions of the sensitivity problem: exact first and second derivatives of each node in the
local chart of the solution, including the parameter derivatives ``Fp, Hxp, Hup`` and the dynamics'
curvature.

At a solution ``(x̄, ū)`` of the OCP with parameters ``p̄``, node ``t`` is written in the chart of the
solution's states: ``xₜ = x̄ₜ ⊕ δxₜ``, and its transition as the tangent map

    φₜ(δx, δu, p) = fₜ(x̄ₜ ⊕ δx, ūₜ + δu, p) ⊖ x̄ₜ₊₁,       so that   δxₜ₊₁ = φₜ(δxₜ, δuₜ, p)

is the dynamics constraint in these coordinates (``φₜ(0, 0, p̄) = 0`` at a feasible solution). Its cost
is ``cₜ(δx, δu, p) = ℓₜ(x̄ₜ ⊕ δx, ūₜ + δu, p)``. With the costate ``λₜ₊₁`` (the multiplier of that
constraint), the node's Lagrangian is ``𝓛ₜ = cₜ + λₜ₊₁ᵀ φₜ``, and at ``δ = 0``:

- :func:`first_order` — ``Fx = ∂φ/∂δx`` (ndx, ndx), ``Fu = ∂φ/∂δu`` (ndx, nu), ``Lx = ∂c/∂δx`` (ndx,),
  ``Lu = ∂c/∂δu`` (nu,): what the costate recursion ``λₜ = Lxₜ + Fxₜᵀλₜ₊₁`` and the stationarity check
  ``Luₜ + Fuₜᵀλₜ₊₁ = 0`` need;
- :func:`second_order` — the exact Hessian of ``𝓛ₜ`` in ``(δx, δu)`` — ``Hxx`` (ndx, ndx), ``Hxu`` (ndx, nu),
  ``Huu`` (nu, nu), the cost's full Hessian (not Gauss-Newton) plus ``Σᵢ λᵢ ∇²φᵢ`` — and its derivatives in
  ``p``: ``Hxp = ∂²𝓛/∂δx∂p`` (ndx, np), ``Hup`` (nu, np), with ``Fp = ∂φ/∂p`` (ndx, np) (zero columns for the entries
  of discrete parameters, :func:`continuous_entries`: a switch has no derivative).

The terminal node has ``c_T(δx, p) = ℓ_T(x̄_T ⊕ δx, p)`` only: ``Lx``, and ``Hxx, Hxp``. Where the dynamics
supply their curvature (:mod:`crocas.ocp.intermediates`), the first-order kernel also outputs the intermediates'
values ``z`` and tangent Jacobians ``Z`` and the second-order one reads them (:func:`shared_curvature`).

:func:`kink_margins` finds where a node is not twice differentiable: every ``fmin``/``fmax``, comparison
(``if_else``), ``fabs`` and ``sign`` in its expressions, as the signed distance of its arguments from the
switch, relative to their size. A solution at which one of them is (numerically) zero sits on a kink — a
barrier exactly at its bound, a clamp exactly at its limit — where the sensitivities do not exist.
"""

from __future__ import annotations

import casadi as ca

from ..actions.base import ActionModelAbstract
from ..actions.symbolic import node_expressions
from ..actions.lq import integrate_jacobian
from ..backend.steps import all_below
from ..intermediates import (curvature_groups, curvature_jacobian, jacobians, lagrangian_hessian,
                             parameter_jacobian, resolve)
from ..linalg import cholesky_factor, cholesky_solve
from ..parameters import stacked_symbol
from ..validation import casadi_name

#: CasADi operations whose derivative jumps where their arguments meet (``dep0 − dep1`` is the margin).
_BINARY_SWITCHES = (ca.OP_FMIN, ca.OP_FMAX, ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE)
#: ... where their argument crosses zero (``dep0`` is the margin).
_UNARY_SWITCHES = (ca.OP_FABS, ca.OP_SIGN)


def continuous_entries(model: ActionModelAbstract) -> list[int]:
    """The entries of the node's stacked parameter vector that can be differentiated: all but those of discrete
    parameters (``allowed`` values, e.g. a contact's on/off status), whose columns of ``Hxp, Hup, Fp`` are zero."""
    out, k = [], 0
    for q in model.parameters:
        if q.allowed is None:
            out.extend(range(k, k + q.size))
        k += q.size
    return out


def _columns(J: ca.SX, cols: list[int], n: int) -> ca.SX:
    """``J`` (m × len(cols)) as the columns ``cols`` of an (m × n) matrix, zeros elsewhere."""
    if len(cols) == n:
        return J
    out = ca.SX(J.size1(), n)
    for j, c in enumerate(cols):
        out[:, c] = J[:, j]
    return out


def _node_symbols(model: ActionModelAbstract):
    nx, ndx, nu, npar = model.nx, model.ndx, model.nu, model.nparam
    S = ca.SX.sym
    return S("x", nx), S("u", nu), S("p", npar), S("xref", nx), S("dx", ndx), S("du", nu), S("lam", ndx)


def _chart(model: ActionModelAbstract, terminal: bool):
    """``(symbols, c, φ)``: the node's cost and tangent transition in the chart of ``(x, u)`` (``φ`` None for
    a terminal node), as SX expressions of ``dx, du`` and the node's inputs."""
    x, u, p, xref, dx, du, lam = _node_symbols(model)
    st = model.state
    out = model.calc_fn(x=st.integrate(x, dx), u=ca.DM.zeros(model.nu) if terminal else u + du, p=p)
    phi = None if terminal else st.difference(xref, out["xnext"])
    return (x, u, p, xref, dx, du, lam), out["cost"], phi


def _at_zero(exprs, *syms):
    z = ca.vertcat(*syms)
    return [ca.densify(ca.substitute(e, z, ca.DM.zeros(z.size1()))) for e in exprs]


def first_order(model: ActionModelAbstract, terminal: bool = False) -> ca.Function:
    """``(x, u, p, xref) -> (Fx, Fu, Lx, Lu, gap)`` of a running node, ``(x, p) -> Lx`` of a terminal one (see the
    module docstring); ``xref`` is the next state of the solution (the chart of ``φ``), ``gap = φ(0, 0)``. A running
    node with :func:`shared_curvature` groups also outputs ``z`` and ``Z``, which :func:`second_order` reads."""
    name = casadi_name(f"{model.name}_sens1{'_T' if terminal else ''}")
    fast = _first_order_through_intermediates(model, terminal, name)
    if fast is not None:
        return fast
    (x, u, p, xref, dx, du, _), c, phi = _chart(model, terminal)
    if terminal:
        (Lx,) = _at_zero([ca.gradient(c, dx)], dx)
        return ca.Function(name, [x, p], [Lx], ["x", "p"], ["Lx"])
    outs = _at_zero([ca.jacobian(phi, dx), ca.jacobian(phi, du), ca.gradient(c, dx), ca.gradient(c, du), phi], dx, du)
    return ca.Function(name, [x, u, p, xref], outs, ["x", "u", "p", "xref"], ["Fx", "Fu", "Lx", "Lu", "gap"])


def second_order(model: ActionModelAbstract, terminal: bool = False, pad: int = 0) -> ca.Function:
    """``(x, u, p, lam, xref) -> (Hxx, Hxu, Huu, Hxp, Hup, Fp)`` of a running node, ``(x, p) -> (Hxx, Hxp)``
    of a terminal one (see the module docstring). ``pad``: the last ``pad`` controls are a problem's inert
    padding (:class:`~crocas.ocp.problem.PaddedNode`), fixed at zero: ``Huu`` gets an identity block there. A running
    node with :func:`shared_curvature` groups also takes ``z`` and ``Z`` (inputs after ``xref``: :func:`first_order`'s
    outputs at the same point)."""
    name = casadi_name(f"{model.name}_sens2{'_T' if terminal else ''}")
    fast = _second_order_through_intermediates(model, pad, name, terminal)
    if fast is not None:
        return fast
    (x, u, p, xref, dx, du, lam), c, phi = _chart(model, terminal)
    cols = continuous_entries(model)
    pc = p[cols] if cols else ca.SX(0, 1)
    if terminal:
        H, g = ca.hessian(c, dx)
        outs = _at_zero([H, _columns(ca.jacobian(g, pc), cols, p.size1())], dx)
        return ca.Function(name, [x, p], outs, ["x", "p"], ["Hxx", "Hxp"])
    z = ca.vertcat(dx, du)
    H, g = ca.hessian(c + ca.dot(lam, phi), z)   # symmetric: fewer instructions than jacobian(gradient)
    ndx, nu = model.ndx, model.nu
    Hxx, Hxu, Huu = H[:ndx, :ndx], H[:ndx, ndx:], H[ndx:, ndx:]
    if pad:
        Huu = Huu + ca.diag(ca.vertcat(ca.DM.zeros(nu - pad), ca.DM.ones(pad)))
    Gp = _columns(ca.jacobian(g, pc), cols, p.size1())
    outs = _at_zero([Hxx, Hxu, Huu, Gp[:ndx, :], Gp[ndx:, :], _columns(ca.jacobian(phi, pc), cols, p.size1())], dx, du)
    return ca.Function(name, [x, u, p, lam, xref], outs, ["x", "u", "p", "lam", "xref"],
                       ["Hxx", "Hxu", "Huu", "Hxp", "Hup", "Fp"])


def _declared(model: ActionModelAbstract):
    """``(inner, (x, u, xnext, cost), p)``: the symbolic model behind ``model`` (itself, or the model a problem's
    :class:`~crocas.ocp.problem.PaddedNode` pads), its declared expressions (intermediates unresolved) and its stacked
    parameter symbol; None when they are not known (another kind of model, or one unpickled here)."""
    from ..problem import PaddedNode

    inner = model.model if isinstance(model, PaddedNode) else model
    raw = node_expressions(inner)
    if raw is None:
        return None
    p = stacked_symbol(inner.parameters)
    return (inner, raw, p) if p.size1() == model.nparam else None


def shared_curvature(model: ActionModelAbstract):
    """The :class:`~crocas.ocp.intermediates.Curvature` groups of a running node whose members' values ``z`` and
    tangent Jacobians ``Z`` (:func:`~crocas.ocp.intermediates.curvature_jacobian`) :func:`first_order` outputs and
    :func:`second_order` reads instead of computing them again (a legged robot's contact accelerations and forces
    and their Jacobians: a third to a half of its second-order kernel), or None: the node has no declared
    expressions, or the chain rule through its intermediates does not apply."""
    declared = _declared(model)
    if declared is None:
        return None
    _, (x, u, xnext, cost), _ = declared
    return curvature_groups([cost, xnext], x, u)


def _members(groups) -> list:
    return [z for c in groups for z in c.members]


def _first_order_through_intermediates(model: ActionModelAbstract, terminal: bool, name: str) -> ca.Function | None:
    """:func:`first_order` by the chain rule through the node's intermediates and their supplied (tangent)
    Jacobians — the solvers' own derivatives (:func:`~crocas.ocp.intermediates.jacobians`: ``∂E/∂x · ∂(x ⊕ δx)/∂δx
    + ∂E/∂z · Z``) — instead of AD through their resolved values; None for a model without declared expressions.
    ``model`` may be a problem's padded view of a model (its padding: zero columns of ``Fu``, zero ``Lu``). With
    :func:`shared_curvature` groups, also ``z`` (their members' values, stacked) and ``Z`` (their Jacobians)."""
    declared = _declared(model)
    if declared is None:
        return None
    inner, (x, u, xnext, cost), p = declared
    T_map = integrate_jacobian(inner.state, x)
    X, U, P = ca.SX.sym("x", inner.nx), ca.SX.sym("u", model.nu), ca.SX.sym("p", p.size1())
    if terminal:
        Lx, _ = jacobians(cost, x, u, T_map)
        inner_fn = ca.Function(name + "_inner", [x, u, p], [ca.densify(e) for e in resolve([Lx.T])])
        return ca.Function(name, [X, P], [inner_fn(X, ca.DM.zeros(inner.nu), P)], ["x", "p"], ["Lx"])
    xref = ca.SX.sym("xref", inner.nx)
    phi = inner.state.difference(xref, xnext)
    Fx, Fu = jacobians(phi, x, u, T_map)
    Lx, Lu = jacobians(cost, x, u, T_map)
    pad = model.nu - inner.nu
    Fu, Lu = ca.horzcat(Fu, ca.SX(inner.ndx, pad)), ca.vertcat(Lu.T, ca.SX(pad, 1))
    outs, names = [Fx, Fu, Lx.T, Lu, phi], ["Fx", "Fu", "Lx", "Lu", "gap"]
    groups = shared_curvature(model)
    if groups is not None:
        outs += [ca.vertcat(*[z.sym for z in _members(groups)]), curvature_jacobian(groups)]
        names += ["z", "Z"]
    inner_fn = ca.Function(name + "_inner", [x, u, p, xref], [ca.densify(e) for e in resolve(outs)])
    XREF = ca.SX.sym("xref", inner.nx)
    return ca.Function(name, [X, U, P, XREF], inner_fn(X, U[: inner.nu], P, XREF), ["x", "u", "p", "xref"], names)


def _second_order_through_intermediates(model: ActionModelAbstract, pad: int, name: str,
                                        terminal: bool = False) -> ca.Function | None:
    """:func:`second_order` of a node by the second-order chain rule through its
    dynamics' intermediates and their supplied curvature (:func:`~crocas.ocp.intermediates.lagrangian_hessian`: for
    ABA, the RNEA route — a fraction of the code of AD through ABA), or None where that rule does not apply (then
    plain AD). ``model`` may be a problem's padded view of a model (``pad`` inert controls)."""
    declared = _declared(model)
    if declared is None:
        return None
    inner, (x, u, xnext, cost), p = declared
    ndx, nu = inner.ndx, inner.nu
    cols = continuous_entries(inner)
    pc = p[cols] if cols else ca.SX(0, 1)
    if terminal:   # the cost alone, at u = 0
        found = lagrangian_hessian(cost, x, u, inner.state)
        if found is None:
            return None
        H, g = found
        Hxx, Hxp = resolve([H[:ndx, :ndx], _columns(parameter_jacobian(g[:ndx], pc), cols, p.size1())])
        inner_fn = ca.Function(name + "_inner", [x, u, p], [ca.densify(Hxx), ca.densify(Hxp)])
        X, P = ca.SX.sym("x", inner.nx), ca.SX.sym("p", p.size1())
        return ca.Function(name, [X, P], inner_fn(X, ca.DM.zeros(nu), P), ["x", "p"], ["Hxx", "Hxp"])
    lam, xref = ca.SX.sym("lam", ndx), ca.SX.sym("xref", inner.nx)
    phi = inner.state.difference(xref, xnext)
    groups = shared_curvature(model)
    Zexpr = None if groups is None else curvature_jacobian(groups)
    Zs = None if groups is None else ca.SX.sym("Z", Zexpr.size1(), ndx + nu)
    found = lagrangian_hessian(cost + ca.dot(lam, phi), x, u, inner.state, groups=groups, Z=Zs)
    if found is None:
        return None
    H, g = found
    if groups is not None and pc.numel():
        if ca.depends_on(resolve([Zexpr])[0], pc):   # ∂Z/∂p enters Hxp, Hup (a contact's Baumgarte target)
            g = ca.substitute(g, Zs, Zexpr)
    Gp = _columns(parameter_jacobian(g, pc), cols, p.size1())
    members = [] if groups is None else _members(groups)
    Hxx, Hxu, Huu, Hxp, Hup, Fp = resolve([H[:ndx, :ndx], H[:ndx, ndx:], H[ndx:, ndx:], Gp[:ndx, :], Gp[ndx:, :],
                                          _columns(parameter_jacobian(phi, pc), cols, p.size1())], keep=members)
    if pad:
        Hxu = ca.horzcat(Hxu, ca.SX(ndx, pad))
        Huu = ca.diagcat(Huu, ca.SX.eye(pad))
        Hup = ca.vertcat(Hup, ca.SX(pad, p.size1()))
    outs = [ca.densify(e) for e in (Hxx, Hxu, Huu, Hxp, Hup, Fp)]
    # the node's own input symbols (the declaration's x, u may be expressions of others: a vertcat of symbols)
    X, U, P, LAM, XREF = (ca.SX.sym(n, k) for n, k in (("x", inner.nx), ("u", model.nu), ("p", p.size1()),
                                                      ("lam", ndx), ("xref", inner.nx)))
    names, ins, inner_ins = ["x", "u", "p", "lam", "xref"], [X, U, P, LAM, XREF], [x, u, p, lam, xref]
    if groups is not None:   # the members' values and Jacobians: inputs (first_order's outputs)
        zs = ca.vertcat(*[z.sym for z in members])
        names += ["z", "Z"]
        ins += [ca.SX.sym("z", zs.size1()), ca.SX.sym("Z", *Zs.shape)]
        inner_ins += [zs, Zs]
    inner_fn = ca.Function(name + "_inner", inner_ins, outs)
    return ca.Function(name, ins, inner_fn(*ins[:1], ins[1][:nu], *ins[2:]), names,
                       ["Hxx", "Hxu", "Huu", "Hxp", "Hup", "Fp"])


def kink_margins(model: ActionModelAbstract, terminal: bool = False) -> ca.Function | None:
    """``(x, u, p) -> m``: the relative margin ``|a − b| / (1 + |a| + |b|)`` of every switch of the node's
    transition and cost (see the module docstring) that is *live* at the point — ``+inf`` for the others — or None
    when they have none. A switch is live when the outputs depend on it there: ``fabs``/``fmin``/``fmax``/``sign``
    through differentiable operations and the taken branches of ``if_else`` (a ``sign`` in the branch not taken, an
    ``fabs`` that only feeds a comparison, are not), a comparison as the condition of a live ``if_else`` or in
    arithmetic. Liveness is part of the Function: evaluated at each point with the margins."""
    x, u, p = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("p", model.nparam)
    out = model.calc_fn(x=x, u=ca.DM.zeros(model.nu) if terminal else u, p=p)
    roots = [e for expr in ([out["cost"]] if terminal else [out["xnext"], out["cost"]]) for e in _elements(expr)]
    nodes, order = _topological(roots)
    D: dict[int, ca.SX] = {h: ca.SX(1) for h in (r.element_hash() for r in roots)}   # differentiably live
    S: dict[int, ca.SX] = {}                                                        # live as a condition
    either = lambda a, b: a if b is None else b if a is None else ca.fmax(a, b)  # noqa: E731
    margins = []
    for h in reversed(order):   # every node after all the nodes that read it
        e, d, c = nodes[h], D.get(h), S.get(h)
        op = e.op()
        deps = [e.dep(i) for i in range(e.n_dep())]
        if op == ca.OP_IF_ELSE_ZERO:
            if d is not None:
                cond, value = deps
                D[value.element_hash()] = either(D.get(value.element_hash()), d * cond)
                S[cond.element_hash()] = either(S.get(cond.element_hash()), d)
            continue
        if op in (ca.OP_NOT, ca.OP_AND, ca.OP_OR):
            live = either(c, d)
            for q in deps:
                if live is not None:
                    S[q.element_hash()] = either(S.get(q.element_hash()), live)
            continue
        if op in _BINARY_SWITCHES or op in _UNARY_SWITCHES:
            comparison = op not in (ca.OP_FMIN, ca.OP_FMAX, ca.OP_FABS, ca.OP_SIGN)
            live = either(c, d) if comparison else d
            if live is not None:
                a_, b_ = (deps[0], deps[1]) if op in _BINARY_SWITCHES else (deps[0], ca.SX(0))
                margins.append(ca.if_else(live > 0, ca.fabs(a_ - b_) / (1 + ca.fabs(a_) + ca.fabs(b_)), ca.inf))
            if comparison or op == ca.OP_SIGN:   # piecewise constant: nothing differentiable flows to the operands
                continue
        if d is not None:
            for q in deps:
                D[q.element_hash()] = either(D.get(q.element_hash()), d)
    if not margins:
        return None
    return ca.Function(casadi_name(f"{model.name}_kinks"), [x, u, p], [ca.vertcat(*margins)], ["x", "u", "p"], ["m"])


def _elements(expr: ca.SX) -> list[ca.SX]:
    return [expr.nz[i] for i in range(expr.nnz())]


def _topological(roots: list[ca.SX]) -> tuple[dict[int, ca.SX], list[int]]:
    """The nodes of the expression graph below ``roots`` by hash, and their hashes with every node after the
    nodes it reads (iterative depth-first post-order)."""
    nodes: dict[int, ca.SX] = {}
    order: list[int] = []
    stack = [(r, False) for r in roots]
    while stack:
        e, expanded = stack.pop()
        h = e.element_hash()
        if expanded:
            order.append(h)
            continue
        if h in nodes:
            continue
        nodes[h] = e
        stack.append((e, True))
        stack.extend((e.dep(i), False) for i in range(e.n_dep()))
    return nodes, order


def linear_rollout(ndx: int, nu: int, T: int) -> ca.Function:
    """``(dx0, Fx, Fu, K, k, c) -> (dx, du)``: the LQ's forward pass ``δuₜ = −kₜ − Kₜδxₜ``,
    ``δxₜ₊₁ = Fxₜδxₜ + Fuₜδuₜ + cₜ`` over ``T`` nodes from ``δx₀ = dx0`` (stacked layout: ``Fx (ndx, T·ndx)``,
    ``Fu (ndx, T·nu)``, ``K (nu, T·ndx)``, ``k (nu, T)``, ``c (ndx, T)``; ``dx (ndx, T+1)``, ``du (nu, T)``), one
    CasADi ``mapaccum`` of a node step (matrix–vector products: ~2 ndx² scalar operations as straight-line code)."""
    S = ca.SX
    dx, Fx, Fu, K, k, c = S.sym("dx", ndx), S.sym("Fx", ndx, ndx), S.sym("Fu", ndx, nu), S.sym("K", nu, ndx), \
        S.sym("k", nu), S.sym("c", ndx)
    du = -k - ca.mtimes(K, dx)
    step = ca.Function("lq_step", [dx, Fx, Fu, K, k, c], [ca.mtimes(Fx, dx) + ca.mtimes(Fu, du) + c, du])
    fold = step.mapaccum("lq_rollout", T, [0], [0])
    M = ca.MX.sym
    dx0, FX, FU, KK, kk, cc = M("dx0", ndx), M("Fx", ndx, T * ndx), M("Fu", ndx, T * nu), M("K", nu, T * ndx), \
        M("k", nu, T), M("c", ndx, T)
    xs, us = fold(dx0, FX, FU, KK, kk, cc)
    return ca.Function(f"lq_rollout_{ndx}_{nu}_{T}", [dx0, FX, FU, KK, kk, cc], [ca.horzcat(dx0, xs), us],
                       ["dx0", "Fx", "Fu", "K", "k", "c"], ["dx", "du"])


def costate(ndx: int, nu: int, T: int) -> ca.Function:
    """``(Fx, Fu, Lx, Lu, Lx_T) -> (lam, Qu)``: the costates ``λ_T = Lx_T``, ``λₜ = Lxₜ + Fxₜᵀλₜ₊₁`` (ndx, T+1)
    and the stationarity residuals ``Quₜ = Luₜ + Fuₜᵀλₜ₊₁`` (nu, T), one reversed ``mapaccum`` (matrix–vector products
    as straight-line code)."""
    from ..backend.interpreted.riccati import _reverse_blocks

    S = ca.SX
    lam, Fx, Fu, Lx, Lu = S.sym("lam", ndx), S.sym("Fx", ndx, ndx), S.sym("Fu", ndx, nu), S.sym("Lx", ndx), S.sym("Lu", nu)
    step = ca.Function("costate_step", [lam, Fx, Fu, Lx, Lu], [Lx + ca.mtimes(Fx.T, lam), Lu + ca.mtimes(Fu.T, lam)])
    fold = step.mapaccum("costate", T, [0], [0])
    M = ca.MX.sym
    FX, FU, LX, LU, LT = M("Fx", ndx, T * ndx), M("Fu", ndx, T * nu), M("Lx", ndx, T), M("Lu", nu, T), M("Lx_T", ndx)
    rev = _reverse_blocks
    lams, qus = fold(LT, rev(FX, T, ndx), rev(FU, T, nu), rev(LX, T, 1), rev(LU, T, 1))
    return ca.Function(f"costate_{ndx}_{nu}_{T}", [FX, FU, LX, LU, LT], [ca.horzcat(rev(lams, T, 1), LT), rev(qus, T, 1)],
                       ["Fx", "Fu", "Lx", "Lu", "Lx_T"], ["lam", "Qu"])


def value_gradients(ndx: int, nu: int, T: int) -> ca.Function:
    """``(Fx, Fu, K, Quu_chol, Vxx, fs, qx, qu, qT) -> (Vx, k)``: the vector half of a Riccati pass on the factors of a
    previous one (``K``, the Cholesky factors ``L`` of ``Quu = L Lᵀ``, ``Vxx``: they do not depend on the linear terms),
    for new linear terms ``qx (ndx, T)``, ``qu (nu, T)``, ``qT (ndx,)`` and offsets ``fs (ndx, T+1)``: ``Vx_T = qT +
    Vxx_T fs_T``, then backwards ``Qx = qxₜ + Fxₜᵀ Vxₜ₊₁``, ``Qu = quₜ + Fuₜᵀ Vxₜ₊₁``, ``kₜ = Quuₜ⁻¹ Qu`` (two triangular
    solves), ``Vxₜ = Qx − Kₜᵀ Qu + Vxxₜ fsₜ`` — what the full pass computes for them (the backends' ``riccati``), at the
    cost of matrix–vector products (one reversed ``mapaccum``). Layout as the solvers': ``K (nu, T·ndx)``,
    ``Quu_chol (nu, T·nu)`` (lower triangles), ``Vxx (ndx, (T+1)·ndx)``."""
    from ..backend.interpreted.riccati import _reverse_blocks

    S = ca.SX   # matrix-vector products only: ~4 ndx² scalar operations per node as straight-line code
    Vn, Fx, Fu, K, Qi, Vxx, f, qx, qu = (S.sym("Vx", ndx), S.sym("Fx", ndx, ndx), S.sym("Fu", ndx, nu), S.sym("K", nu, ndx),
                                         S.sym("Qi", nu, nu), S.sym("Vxx", ndx, ndx), S.sym("fs", ndx), S.sym("qx", ndx),
                                         S.sym("qu", nu))
    Qx, Qu = qx + ca.mtimes(Fx.T, Vn), qu + ca.mtimes(Fu.T, Vn)
    step = ca.Function("value_gradient_step", [Vn, Fx, Fu, K, Qi, Vxx, f, qx, qu],
                       [Qx - ca.mtimes(K.T, Qu) + ca.mtimes(Vxx, f),
                        cholesky_solve([[Qi[i, j] for j in range(nu)] for i in range(nu)], Qu)])
    fold = step.mapaccum("value_gradients", T, [0], [0])
    M = ca.MX.sym
    FX, FU, KK, QI, VXX, FS, QX, QU, QT = (M("Fx", ndx, T * ndx), M("Fu", ndx, T * nu), M("K", nu, T * ndx),
                                           M("Quu_chol", nu, T * nu), M("Vxx", ndx, (T + 1) * ndx), M("fs", ndx, T + 1),
                                           M("qx", ndx, T), M("qu", nu, T), M("qT", ndx))
    rev = _reverse_blocks
    VT = QT + ca.mtimes(VXX[:, T * ndx :], FS[:, T])
    vxs, ks = fold(VT, rev(FX, T, ndx), rev(FU, T, nu), rev(KK, T, ndx), rev(QI, T, nu), rev(VXX[:, : T * ndx], T, ndx),
                   rev(FS[:, :T], T, 1), rev(QX, T, 1), rev(QU, T, 1))
    return ca.Function(f"value_gradients_{ndx}_{nu}_{T}", [FX, FU, KK, QI, VXX, FS, QX, QU, QT],
                       [ca.horzcat(rev(vxs, T, 1), VT), rev(ks, T, 1)],
                       ["Fx", "Fu", "K", "Quu_chol", "Vxx", "fs", "qx", "qu", "qT"], ["Vx", "k"])


def structural_nonzeros(fn: ca.Function, names: list[str]) -> dict[str, object]:
    """For the outputs ``names`` of an SX Function: boolean masks (rows, cols) of their entries that are not
    structurally zero (densified outputs keep their zeros as constants); None for another kind of Function."""
    if not fn.is_a("SXFunction"):
        return {n: None for n in names}
    import numpy as np

    outs = dict(zip(fn.name_out(), fn.call(fn.sx_in())))
    masks = {}
    for n in names:
        e = outs[n]
        mask = np.zeros(e.shape, bool, order="F")
        for j in range(e.size2()):
            for i in range(e.size1()):
                mask[i, j] = not e[i, j].is_zero()
        masks[n] = mask
    return masks


def _masked(sym: ca.SX, mask) -> ca.SX:
    """``sym`` with its entries outside ``mask`` structurally zero (products skip them); all of it for None."""
    if mask is None:
        return sym
    out = ca.SX(*sym.shape)
    for j in range(sym.size2()):
        for i in range(sym.size1()):
            if mask[i, j]:
                out[i, j] = sym[i, j]
    return out


def adjoint(ndx: int, nu: int, T: int, blocks: list[tuple], n_terminal: int) -> ca.Function:
    r"""``(Fx, Fu, K, Quu_chol, Vxx, gx, gu, Hxp, Hup, Fp, Hxp_T) -> (grad, mu0, finite)``: the whole adjoint of a loss with
    tangent gradients ``gx = ∂L/∂δxs`` (ndx, T+1) and ``gu = ∂L/∂us`` (nu, T), in one Function: the vector pass
    (:func:`value_gradients`) with linear terms ``−gx, −gu`` and no offsets, the rollout of its solution ``w``
    (:func:`linear_rollout` from ``w₀ = 0``), the multipliers ``μₜ = −(Vxxₜ wxₜ + Vxₜ)`` and

        dL/dpₜ = −Hxpₜᵀ wxₜ − Hupₜᵀ wuₜ + Fpₜᵀ μₜ₊₁,      dL/dp_T = −Hxp_Tᵀ wx_T,      dL/dx0 = μ₀

    for the stacked parameters of every node: ``blocks`` are the runs ``(start, stop, np, masks)`` of consecutive
    nodes with ``np`` parameters each (the problem's groups, in order) and the :func:`structural_nonzeros` of their
    ``Hxp, Hup, Fp`` (``{name: mask or None}``: the products skip the rest — a state-regularisation target's 37
    entries reach ``Hxp`` on a diagonal and ``Fp`` nowhere), ``n_terminal`` the terminal node's parameters; ``grad``
    is the stacked vector (running nodes in order, then the terminal); ``finite`` (2,) whether ``gx, gu`` and whether
    ``grad, mu0`` are finite (``all_below(inf, …)``: NaN-aware, exact for large finite values). Layout of the rest as :func:`value_gradients`."""
    M = ca.MX.sym
    nP = sum((b - a) * n for a, b, n, _ in blocks)
    FX, FU, KK, QI, VXX = (M("Fx", ndx, T * ndx), M("Fu", ndx, T * nu), M("K", nu, T * ndx), M("Quu_chol", nu, T * nu),
                           M("Vxx", ndx, (T + 1) * ndx))
    GX, GU, HXP, HUP, FP, HXPT = (M("gx", ndx, T + 1), M("gu", nu, T), M("Hxp", ndx, nP), M("Hup", nu, nP), M("Fp", ndx, nP),
                                  M("Hxp_T", ndx, n_terminal))
    Vx, k = value_gradients(ndx, nu, T)(FX, FU, KK, QI, VXX, ca.MX(ndx, T + 1), -GX[:, :T], -GU, -GX[:, T])
    wx, wu = linear_rollout(ndx, nu, T)(ca.MX(ndx, 1), FX, FU, KK, k, ca.MX(ndx, T))
    S = ca.SX.sym
    V, w, v = S("Vxx", ndx, ndx), S("w", ndx), S("Vx", ndx)
    mu = ca.Function("adjoint_multiplier", [V, w, v], [-(ca.mtimes(V, w) + v)]).map(T + 1)(VXX, wx, Vx)
    parts, col = [], 0
    for a, b, n, masks in blocks:
        if n == 0:
            continue
        hx, hu, fp, x_, u_, m_ = S("Hxp", ndx, n), S("Hup", nu, n), S("Fp", ndx, n), S("wx", ndx), S("wu", nu), S("mu", ndx)
        hxm, hum, fpm = (_masked(e, masks.get(name)) for e, name in ((hx, "Hxp"), (hu, "Hup"), (fp, "Fp")))
        node = ca.Function("adjoint_node", [hx, hu, fp, x_, u_, m_],
                           [ca.densify(-ca.mtimes(hxm.T, x_) - ca.mtimes(hum.T, u_) + ca.mtimes(fpm.T, m_))])
        cols = slice(col, col + (b - a) * n)
        parts.append(ca.vec(node.map(b - a)(HXP[:, cols], HUP[:, cols], FP[:, cols], wx[:, a:b], wu[:, a:b],
                                            mu[:, a + 1 : b + 1])))
        col += (b - a) * n
    parts.append(-ca.mtimes(HXPT.T, wx[:, T]))
    grad, mu0 = ca.vertcat(*parts), mu[:, 0]
    return ca.Function(f"adjoint_{ndx}_{nu}_{T}", [FX, FU, KK, QI, VXX, GX, GU, HXP, HUP, FP, HXPT],
                       [grad, mu0, ca.vertcat(all_below(ca.inf, GX, GU), all_below(ca.inf, grad, mu0))],
                       ["Fx", "Fu", "K", "Quu_chol", "Vxx", "gx", "gu", "Hxp", "Hup", "Fp", "Hxp_T"], ["grad", "mu0", "finite"])


def cholesky_factors(nu: int, T: int) -> ca.Function:
    """``Quu (nu, T·nu) -> L (nu, T·nu)``: the lower Cholesky factor of each of ``T`` symmetric positive-definite
    blocks (NaN where one is not), one ``map``."""
    Q = ca.SX.sym("Quu", nu, nu)
    L = cholesky_factor(Q)
    lower = ca.vertcat(*[ca.horzcat(*[L[i][j] if j <= i else ca.SX(0) for j in range(nu)]) for i in range(nu)])
    step = ca.Function("cholesky_block", [Q], [ca.densify(lower)])
    Qs = ca.MX.sym("Quu", nu, T * nu)
    return ca.Function(f"cholesky_factors_{nu}_{T}", [Qs], [step.map(T)(Qs)], ["Quu"], ["L"])
