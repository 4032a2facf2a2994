r"""The interpreted backend's ``"riccati"`` backward pass: Crocoddyl's Riccati step as a CasADi Function
(:func:`riccati_step`), folded over the reversed horizon with ``mapaccum`` (:func:`backward_function`).
Per node (``′`` the next node's)::

    Qx = Lx + FxᵀV′x,  Qu = Lu + FuᵀV′x,  Qxx = Lxx + FxᵀV′xxFx,  Qxu = Lxu + FxᵀV′xxFu
    Quu = Luu + FuᵀV′xxFu + μI,  [K k] = Quu⁻¹[Qxuᵀ Qu]
    Vx = Qx − KᵀQu,  Vxx = sym(Qxx − QxuK) + μI,  and on an infeasible iterate  Vx += Vxx fs

``ok`` reports that every ``Quu`` was positive definite (its Cholesky pivots) and ``Vx, Vxx`` are below
``BLOWUP``, instead of raising.
"""

from __future__ import annotations

import casadi as ca

from ...problem import ShootingProblem
from ..protocol import BACKWARD_OUTPUTS, BLOWUP
from ..steps import all_below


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
    ok = ca.logic_and(ca.mmin(piv) > 0, all_below(BLOWUP, Vx, Vxx))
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


