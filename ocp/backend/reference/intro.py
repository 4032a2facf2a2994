r"""Crocoddyl 3.2's ``SolverIntro`` backward pass in NumPy: the Riccati recursion with the equality constraints
``h(x, u) = 0`` of each node enforced to first order (the ``"intro"`` variant of every backend).

Per node, with ``Q*`` as in :mod:`~crocas.ocp.backend.reference.riccati` and the node's linearised constraint
``h + Hx δx + Hu δu = 0`` (nh rows), the step ``δu = −k − K δx`` minimises ``½δuᵀQuuδu + δuᵀ(Qu + Quxδx)`` on it:

- ``"lu_null"`` / ``"qr_null"`` (null space): ``Hu``'s row space ``Y`` and kernel ``Z`` (``Hu Z = 0``);
  ``kz = Y (Hu Y)⁻¹ h``, ``Kz = Y (Hu Y)⁻¹ Hx`` and, with ``Qzz = Zᵀ Quu Z`` (Cholesky: it must be positive
  definite, ``Quu`` itself need not be), ``k = kz + Z Qzz⁻¹ Zᵀ(Qu − Quu kz)``,
  ``K = Kz + Z Qzz⁻¹ Zᵀ(Qux − Quu Kz)``. ``"qr_null"`` takes ``Y, Z`` from the column-pivoted QR of ``Huᵀ``
  (Crocoddyl's ``QrNull``); ``"lu_null"`` takes ``Y = Huᵀ`` (Crocoddyl's ``LuNull``: ``(P Hu)ᵀ``) and ``Z`` from
  the SVD (Crocoddyl: the full-pivot LU's kernel) — every basis gives the same ``k, K`` up to round-off;
- ``"schur"``: the unconstrained ``k₀ = Quu⁻¹Qu``, ``K₀ = Quu⁻¹Qux`` corrected through the Schur complement
  ``Hu Quu⁻¹ Huᵀ``: ``k = k₀ + Quu⁻¹Huᵀ (Hu Quu⁻¹ Huᵀ)⁻¹ (h − Hu k₀)``, likewise ``K`` with ``Hx − Hu K₀``.

Nodes without constraints (or controls) take the plain Riccati gains. The value function is the one of the
constrained step (Crocoddyl's ``SolverIntro::computeValueFunction``): ``Vx = Qx − Qxu k − Kᵀ(Qu − Quu k)``,
``Vxx = sym(Qxx + KᵀQuu K − 2 Qxu K) + μI`` (``+ Vxx fs`` on an infeasible iterate).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..protocol import EQ_SOLVERS  # noqa: F401  (the strategies this module implements)
from .riccati import finish, q_terms, start


def _rank(s: np.ndarray, shape: tuple[int, int]) -> int:
    """Numerical rank from singular values or |diag R| (Eigen's default threshold: ε · max(rows, cols) relative)."""
    if s.size == 0 or s[0] == 0:
        return 0
    return int(np.sum(s > np.finfo(float).eps * max(shape) * s[0]))


def span_and_kernel(Hu: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray]:
    """``(Y, Z)``: a basis of ``Hu``'s row space (nu × rank) and of its kernel (nu × (nu − rank))."""
    nu = Hu.shape[1]
    if method == "qr_null":
        Q, R, _ = scipy.linalg.qr(Hu.T, mode="full", pivoting=True)
        rank = _rank(np.abs(np.diag(R)), Hu.shape)
        return Q[:, :rank], Q[:, rank:]
    _, s, Vt = np.linalg.svd(Hu, full_matrices=True)
    rank = _rank(s, Hu.shape)
    if rank == Hu.shape[0]:
        Y = Hu.T
    else:   # dependent rows: a row-space basis (as Crocoddyl's rank-revealing LU keeps ``rank`` of them)
        Y = Vt[:rank].T
    return Y, Vt[rank:].T.reshape(nu, nu - rank)


def constrained_gains(Qu, Quu, Qxu, h, Hx, Hu, method: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(K, k)`` of the step on ``h + Hx δx + Hu δu = 0``; None when the reduced Hessian is not positive definite."""
    try:
        if Hu.shape[0] == 0 or method == "schur":
            L = np.linalg.cholesky(Quu)
            solve = lambda B: scipy.linalg.cho_solve((L, True), B)  # noqa: E731
            K0k0 = solve(np.column_stack([Qxu.T, Qu]))
            K, k = K0k0[:, :-1], K0k0[:, -1]
            if Hu.shape[0] == 0:   # no constraint at this node: the Riccati gains
                return K, k
            QuuinvHuT = solve(Hu.T)
            S = np.linalg.cholesky(Hu @ QuuinvHuT)
            corr = scipy.linalg.cho_solve((S, True), np.column_stack([Hx - Hu @ K, h - Hu @ k]))
            Kk = np.column_stack([K, k]) + QuuinvHuT @ corr
            return Kk[:, :-1], Kk[:, -1]
        Y, Z = span_and_kernel(Hu, method)
        HuY = Hu @ Y
        rank = Y.shape[1]
        if rank:   # the rows' particular solution (least squares when they are dependent)
            sol = np.linalg.lstsq(HuY, np.column_stack([Hx, h]), rcond=None)[0] if rank < Hu.shape[0] \
                else np.linalg.solve(HuY, np.column_stack([Hx, h]))
            Kz, kz = Y @ sol[:, :-1], Y @ sol[:, -1]
        else:
            Kz, kz = np.zeros((Hu.shape[1], Hx.shape[1])), np.zeros(Hu.shape[1])
        if Z.shape[1] == 0:
            return Kz, kz
        L = np.linalg.cholesky(Z.T @ Quu @ Z)
        rhs = Z.T @ np.column_stack([Qxu.T - Quu @ Kz, Qu - Quu @ kz])
        w = scipy.linalg.cho_solve((L, True), rhs)
        Kk = np.column_stack([Kz, kz]) + Z @ w
        return Kk[:, :-1], Kk[:, -1]
    except np.linalg.LinAlgError:
        return None


def intro_riccati(deriv: dict, fs: np.ndarray, preg: float, infeas: bool, eq: dict, out: dict) -> bool:
    """The backward pass into ``out`` (stacked arrays of ``BACKWARD_OUTPUTS``) with the equality rows ``eq``:
    ``h`` (nc, T+1) residuals, ``Hx`` (nc, (T+1)·ndx), ``Hu`` (nc, T·nu), ``rows`` (nc, T+1) which rows a node
    has, ``method`` one of :data:`EQ_SOLVERS`. False when a reduced Hessian is not positive definite or a
    value is not finite (``out`` is then partly written: the caller keeps the previous set)."""
    T, ndx, nu, d, c, (Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu) = start(deriv, fs, preg, infeas)
    method = eq["method"]
    for t in reversed(range(T)):
        Qx[t], Qu[t], Qxx[t], Qxu[t], Quu[t] = q_terms(d, t, Vx[t + 1], Vxx[t + 1], preg)
        if nu:
            rows = eq["rows"][:, t]
            if rows.any():
                gains = constrained_gains(Qu[t], Quu[t], Qxu[t], eq["h"][rows, t], eq["Hx"][rows, t * ndx : (t + 1) * ndx],
                                          eq["Hu"][rows, t * nu : (t + 1) * nu], method)
            else:
                gains = constrained_gains(Qu[t], Quu[t], Qxu[t], np.zeros(0), np.zeros((0, ndx)), np.zeros((0, nu)), method)
            if gains is None:
                return False
            K[t], k[t] = gains
        Qk = Quu[t] @ k[t]
        Vx[t] = Qx[t] - Qxu[t] @ k[t] - K[t].T @ (Qu[t] - Qk)
        V = Qxx[t] + K[t].T @ Quu[t] @ K[t] - 2.0 * Qxu[t] @ K[t]
        Vxx[t] = 0.5 * (V + V.T) + preg * np.eye(ndx)
        Vx[t] = Vx[t] + c * Vxx[t] @ fs[:, t]
    return finish(out, fs, Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu)
