r"""The kernels of the DDP family: one CasADi Function per phase, each covering the horizon.

- :func:`derivatives_function`: every node's derivatives (batched ``map`` per node group) plus the
  gaps ``fs₀ = x0 ⊖ xs₀``, ``fsₜ₊₁ = f(xsₜ, usₜ) ⊖ xsₜ₊₁`` and their ∞-norm.
- :func:`backward_function`: the Riccati recursion folded over the horizon with ``mapaccum`` on
  reversed inputs; it reports a positive-definiteness/finiteness flag instead of raising.
- :func:`forward_function`: the (gap-closing) nonlinear rollout folded with ``mapaccum`` per node
  group, for one step length.

Like Crocoddyl's ``raiseIfNaN``, a pass fails when a value reaches :data:`BLOWUP` (1e30), not only
when it is NaN or inf: an exploding rollout is a failed trial, never an accepted step.

With ``codegen`` the solvers evaluate the same passes from compiled C that does not depend on the
horizon (``ddp.compiled_kernels``): :mod:`.derivatives_c` (each model's compiled ``diff_fn`` writing
into the stacked arrays), :mod:`.riccati_c` for the backward pass and :mod:`.rollout_c` for the
forward pass (built from :func:`rollout_step` and :func:`terminal_step`).

The solvers evaluate them in place on NumPy arrays (:mod:`.buffers`), the backward pass reading
the derivative kernel's outputs directly. Gains follow Crocoddyl's sign convention:
``uₜ ← usₜ − α kₜ − Kₜ (xsₜ ⊖ xₜ)`` with ``k = Quu⁻¹Qu``, ``K = Quu⁻¹Qux``.
"""

from __future__ import annotations

import casadi as ca

from .._validation import casadi_name
from ..problem import ShootingProblem
from ..states import StateAbstract


def chol_solve(A: ca.SX, B: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Solve ``A X = B`` for symmetric ``A`` by a Cholesky factorisation written out in SX.

    Returns ``(X, min_pivot)``; ``A`` is positive definite iff ``min_pivot > 0`` (otherwise the
    result contains NaNs, which the caller's finiteness flag catches).
    """
    n = A.size1()
    L = [[ca.SX(0)] * n for _ in range(n)]
    pivots = []
    for j in range(n):
        d = A[j, j] - sum((L[j][k] ** 2 for k in range(j)), ca.SX(0))
        pivots.append(d)
        L[j][j] = ca.sqrt(d)
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    Y: list[ca.SX] = []  # forward substitution L Y = B
    for i in range(n):
        Y.append((B[i, :] - sum((L[i][k] * Y[k] for k in range(i)), ca.SX.zeros(1, B.size2()))) / L[i][i])
    X: list[ca.SX] = [ca.SX()] * n  # backward substitution Lᵀ X = Y
    for i in reversed(range(n)):
        X[i] = (Y[i] - sum((L[k][i] * X[k] for k in range(i + 1, n)), ca.SX.zeros(1, B.size2()))) / L[i][i]
    return ca.vertcat(*X), ca.mmin(ca.vertcat(*pivots))


#: Above this tangent size the Riccati step uses dense MX matrix products (loops) instead of
#: scalar-expanded SX, whose instruction count grows like ndx³ (344k for ndx = 37, nu = 12).
DENSE_NDX = 16


def riccati_step(ndx: int, nu: int, dense: bool | None = None) -> ca.Function:
    r"""One node of the backward pass (Crocoddyl's ``SolverDDP::backwardPass`` body).

    ``Qx = Lx + FxᵀV'x``, ``Qu = Lu + FuᵀV'x``, ``Qxx = Lxx + FxᵀV'xxFx``, ``Qxu = Lxu + FxᵀV'xxFu``,
    ``Quu = Luu + FuᵀV'xxFu + μI``; ``K = Quu⁻¹Qxuᵀ``, ``k = Quu⁻¹Qu``; ``Vx = Qx − KᵀQu``,
    ``Vxx = sym(Qxx − QxuK) + μI`` and, on an infeasible trajectory, ``Vx += Vxx fs``.

    ``dense`` (default: ``ndx > DENSE_NDX``) builds it from MX matrix products; the Cholesky
    solve of the small ``Quu`` is scalar-expanded SX in both cases.
    """
    dense = ndx > DENSE_NDX if dense is None else dense
    Sym = ca.MX if dense else ca.SX
    S = Sym.sym
    Vx_p, Vxx_p = S("Vx_p", ndx), S("Vxx_p", ndx, ndx)
    Fx, Fu = S("Fx", ndx, ndx), S("Fu", ndx, nu)
    Lx, Lu, Lxx, Lxu, Luu = S("Lx", ndx), S("Lu", nu), S("Lxx", ndx, ndx), S("Lxu", ndx, nu), S("Luu", nu, nu)
    fs, preg, infeas = S("fs", ndx), S("preg"), S("infeas")
    FxTVxx = ca.mtimes(Fx.T, Vxx_p)
    Qx = Lx + ca.mtimes(Fx.T, Vx_p)
    Qxx = Lxx + ca.mtimes(FxTVxx, Fx)
    if nu > 0:
        FuTVxx = ca.mtimes(Fu.T, Vxx_p)
        Qu = Lu + ca.mtimes(Fu.T, Vx_p)
        Quu = Luu + ca.mtimes(FuTVxx, Fu) + preg * Sym.eye(nu)
        Qxu = Lxu + ca.mtimes(FxTVxx, Fu)
        A, B = ca.SX.sym("A", nu, nu), ca.SX.sym("B", nu, ndx + 1)
        solve = ca.Function("chol_solve", [A, B], list(chol_solve(A, B)))
        Kk, min_pivot = solve(Quu, ca.horzcat(Qxu.T, Qu))
        K, k = Kk[:, :ndx], Kk[:, ndx]
        Quuk = ca.mtimes(Quu, k)
        Vx = Qx - ca.mtimes(K.T, Qu)
        Vxx = Qxx - ca.mtimes(Qxu, K)
    else:
        Qu, Quu, Qxu, K, k, Quuk = Sym(0, 1), Sym(0, 0), Sym(ndx, 0), Sym(0, ndx), Sym(0, 1), Sym(0, 1)
        min_pivot = Sym(1.0)
        Vx, Vxx = Qx, Qxx
    Vxx = 0.5 * (Vxx + Vxx.T) + preg * Sym.eye(ndx)
    Vx = Vx + infeas * ca.mtimes(Vxx, fs)
    dg_u, dq_u = ca.dot(Qu, k), -ca.dot(k, Quuk)
    dg_f, dq_f = -ca.dot(Vx, fs), ca.dot(fs, ca.mtimes(Vxx, fs))
    return ca.Function(
        "riccati_step",
        [Vx_p, Vxx_p, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, fs, preg, infeas],
        [Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu, Quuk, min_pivot, dg_u, dq_u, dg_f, dq_f],
        ["Vx_p", "Vxx_p", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "fs", "preg", "infeas"],
        ["Vx", "Vxx", "K", "k", "Qx", "Qu", "Qxx", "Qxu", "Quu", "Quuk", "min_pivot", "dg_u", "dq_u", "dg_f", "dq_f"],
    )


def _reverse_blocks(M: ca.MX, T: int, width: int) -> ca.MX:
    """Reverse the order of the ``T`` column blocks (each ``width`` wide) of ``M``."""
    if width == 0 or T <= 1:
        return M
    idx = [(T - 1 - t) * width + j for t in range(T) for j in range(width)]
    return M[:, idx]


#: Crocoddyl's ``raiseIfNaN``: a trial cost, state or value derivative of this size or larger (or
#: NaN/inf) fails the forward or backward pass like a non-finite one.
BLOWUP = 1e30


def _all_below(bound: float, *exprs: ca.MX) -> ca.MX:
    """1 when every entry satisfies ``|e| < bound`` (0 for NaN, whose comparisons are false): the
    smallest of the elementwise flags. (A sum of ``|e|`` overflowed on large finite values; ``e − e``
    would be simplified to 0 by CasADi.)"""
    flags = [ca.mmin(ca.fabs(e) < bound) for e in exprs if e.numel() > 0]
    return ca.mmin(ca.vertcat(*flags)) if flags else ca.MX(1)


def _all_finite(*exprs: ca.MX) -> ca.MX:
    """1 when every entry is finite, from the sum of all entries: a NaN or an infinity makes it NaN or
    infinite, and finite entries only make it infinite when their sum leaves the double range (above
    1e308 — far past :data:`BLOWUP`, and non-finite for any use). One pass over the data instead of
    three with full-size temporaries: the derivatives' check took ~0.45 ms of the Panda's 2 ms
    derivative pass at T = 200, this one ~0.1 ms."""
    sums = [ca.sum1(ca.sum2(e)) for e in exprs if e.numel() > 0]
    return ca.fabs(ca.sum1(ca.vertcat(*sums))) < ca.inf if sums else ca.MX(1)


def state_functions(state: StateAbstract) -> tuple[ca.Function, ca.Function]:
    """``integrate(x, dx)`` and ``difference(x0, x1)`` as Functions."""
    x, dx, x1 = ca.SX.sym("x", state.nx), ca.SX.sym("dx", state.ndx), ca.SX.sym("x1", state.nx)
    integrate = ca.Function("integrate", [x, dx], [state.integrate(x, dx)], ["x", "dx"], ["x_next"])
    difference = ca.Function("difference", [x, x1], [state.difference(x, x1)], ["x0", "x1"], ["dx"])
    return integrate, difference


#: Node derivatives as the derivative kernel returns them (besides ``cost, fs, ffeas, finite``).
DERIVATIVE_OUTPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T")


def derivatives_function(problem: ShootingProblem, nthreads: int = 1) -> ca.Function:
    """``(xs, us, x0, ps) -> (cost, fs, ffeas, finite, *DERIVATIVE_OUTPUTS)``; ``ps`` are the stacked
    node parameters (see :class:`~crocas.ocp.ShootingProblem`); ``nthreads`` threads evaluate the
    nodes of each group. (Compiled, the same pass is :mod:`.derivatives_c`.)"""
    T = problem.T
    xs, us, ps = problem._symbols()
    x0 = ca.MX.sym("x0", problem.nx)
    d = (problem.diff_fn if nthreads == 1 else problem.diff_function(nthreads=nthreads))(xs=xs, us=us, ps=ps)
    _, difference = state_functions(problem.state)
    fs = ca.horzcat(difference(xs[:, 0], x0), difference.map(T)(xs[:, 1:], d["xnext"]))
    cost = ca.sum2(d["costs"]) + d["cost_T"]
    names = list(DERIVATIVE_OUTPUTS)
    derivs = [ca.densify(d[n]) for n in names]   # dense: the solvers evaluate into dense arrays
    finite = _all_finite(cost, fs, *derivs)
    return ca.Function(
        "ddp_derivatives",
        [xs, us, x0, ps],
        [cost, fs, ca.mmax(ca.fabs(fs)), finite] + derivs,
        ["xs", "us", "x0", "ps"],
        ["cost", "fs", "ffeas", "finite"] + names,
    )


BACKWARD_OUTPUTS = ("Vx", "Vxx", "K", "k", "Qx", "Qu", "Qxx", "Qxu", "Quu", "Quuk", "ok", "dg_u", "dq_u", "dg_f", "dq_f")


def backward_function(problem: ShootingProblem) -> ca.Function:
    """The whole backward pass: ``(Fx, …, Luu, Lx_T, Lxx_T, fs, preg, infeas) -> BACKWARD_OUTPUTS``.

    Layout: ``Vx`` (ndx, T+1), ``Vxx`` (ndx, (T+1)·ndx), ``K`` (nu, T·ndx), ``k`` (nu, T), ``Q*`` stacked
    per node; ``ok`` is 1 when every ``Quu`` was positive definite and ``Vx, Vxx`` are finite.
    """
    T, ndx, nu = problem.T, problem.ndx, problem.nu
    S = ca.MX.sym
    Fx, Fu = S("Fx", ndx, T * ndx), S("Fu", ndx, T * nu)
    Lx, Lu, Lxx, Lxu, Luu = S("Lx", ndx, T), S("Lu", nu, T), S("Lxx", ndx, T * ndx), S("Lxu", ndx, T * nu), S("Luu", nu, T * nu)
    Lx_T, Lxx_T, fs, preg, infeas = S("Lx_T", ndx), S("Lxx_T", ndx, ndx), S("fs", ndx, T + 1), S("preg"), S("infeas")
    Vxx_T = Lxx_T + preg * ca.MX.eye(ndx)
    fs_T = fs[:, T]
    Vx_T = Lx_T + infeas * ca.mtimes(Vxx_T, fs_T)
    rev = _reverse_blocks
    fold = riccati_step(ndx, nu).mapaccum("riccati", T, 2)
    out = fold(
        Vx_T, Vxx_T, rev(Fx, T, ndx), rev(Fu, T, nu), rev(Lx, T, 1), rev(Lu, T, 1), rev(Lxx, T, ndx),
        rev(Lxu, T, nu), rev(Luu, T, nu), rev(fs[:, :T], T, 1), preg, infeas,
    )
    Vx_r, Vxx_r, K_r, k_r, Qx_r, Qu_r, Qxx_r, Qxu_r, Quu_r, Quuk_r, piv, dgu, dqu, dgf, dqf = out
    Vx = ca.horzcat(rev(Vx_r, T, 1), Vx_T)
    Vxx = ca.horzcat(rev(Vxx_r, T, ndx), Vxx_T)
    ok = ca.logic_and(ca.mmin(piv) > 0, _all_below(BLOWUP, Vx, Vxx))
    outputs = [
        Vx, Vxx, rev(K_r, T, ndx), rev(k_r, T, 1), rev(Qx_r, T, 1), rev(Qu_r, T, 1), rev(Qxx_r, T, ndx),
        rev(Qxu_r, T, nu), rev(Quu_r, T, nu), rev(Quuk_r, T, 1), ok,
        ca.sum2(dgu), ca.sum2(dqu),
        ca.sum2(dgf) - ca.dot(Vx_T, fs_T), ca.sum2(dqf) + ca.dot(fs_T, ca.mtimes(Vxx_T, fs_T)),
    ]
    return ca.Function(
        "ddp_backward",
        [Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, Lx_T, Lxx_T, fs, preg, infeas],
        outputs,
        ["Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "fs", "preg", "infeas"],
        list(BACKWARD_OUTPUTS),
    )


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


def forward_function(problem: ShootingProblem, clamp: bool = False) -> ca.Function:
    """The whole forward pass: ``(xs, us, K, k, fs, Vxx, x0, alpha, c, infeas, ps) ->
    (xs_try, us_try, cost, finite, dv)``, with ``dv = −Σ fsᵀ Vxx (xs ⊖ x̂)`` over all nodes."""
    T, nx, ndx, nu = problem.T, problem.nx, problem.ndx, problem.nu
    S = ca.MX.sym
    xs, us, ps = problem._symbols()
    K, k = S("K", nu, T * ndx), S("k", nu, T)
    fs, Vxx, x0 = S("fs", ndx, T + 1), S("Vxx", ndx, (T + 1) * ndx), S("x0", nx)
    alpha, c, infeas = S("alpha"), S("c"), S("infeas")
    integrate, difference = state_functions(problem.state)
    carry = x0
    xs_try, us_try, costs, dvs = [], [], [], []
    for g in problem.groups:
        a, b = g.start, g.stop
        fold = rollout_step(g.node, integrate, difference, clamp).mapaccum(casadi_name(g.node.name + "_fold"), g.size, 1)
        xn, xt, ut, ct, dv = fold(
            carry, xs[:, a:b], us[:, a:b], k[:, a:b], K[:, a * ndx : b * ndx], fs[:, a:b],
            Vxx[:, a * ndx : b * ndx], alpha, c, infeas, problem.group_parameters(ps, g),
        )
        carry = xn[:, -1]
        xs_try.append(xt)
        us_try.append(ut)
        costs.append(ct)
        dvs.append(dv)
    x_T, cost_T, dv_T = terminal_step(problem.terminal_model, integrate, difference)(
        carry, xs[:, T], fs[:, T], Vxx[:, T * ndx :], alpha, c, infeas, problem.terminal_parameters(ps))
    X, U = ca.horzcat(*xs_try, x_T), ca.horzcat(*us_try)
    cost = ca.sum2(ca.horzcat(*costs)) + cost_T
    dv = ca.sum2(ca.horzcat(*dvs)) + dv_T
    return ca.Function(
        "ddp_forward",
        [xs, us, K, k, fs, Vxx, x0, alpha, c, infeas, ps],
        [X, U, cost, _all_below(BLOWUP, cost, X), dv],
        ["xs", "us", "K", "k", "fs", "Vxx", "x0", "alpha", "c", "infeas", "ps"],
        ["xs_try", "us_try", "cost", "finite", "dv"],
    )
