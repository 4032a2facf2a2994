r"""Crocoddyl's Riccati recursion in NumPy, node by node (the reference backend's ``"riccati"`` variant).

Per node, from the next node's ``V′x, V′xx`` and at regularisation ``μ``::

    Qx = Lx + Fxᵀ V′x,  Qu = Lu + Fuᵀ V′x
    Qxx = Lxx + Fxᵀ V′xx Fx,  Qxu = Lxu + Fxᵀ V′xx Fu,  Quu = Luu + Fuᵀ V′xx Fu + μI
    [K k] = Quu⁻¹ [Qxuᵀ Qu]   (Cholesky: a pivot ≤ 0 fails the pass)
    Vx = Qx − Kᵀ Qu,  Vxx = sym(Qxx − Qxu K) + μI,  and on an infeasible iterate  Vx += Vxx fs

with ``V_T = (Lx_T + Vxx_T fs_T, Lxx_T + μI)``; the expected-improvement terms are
``dg_u = Σ Quᵀk``, ``dq_u = −Σ kᵀQuu k``, ``dg_f = −Σ Vxᵀfs``, ``dq_f = Σ fsᵀVxx fs`` (all nodes).
"""

from __future__ import annotations

import numpy as np

from ..protocol import BLOWUP


def blocks(M: np.ndarray, T: int, width: int) -> np.ndarray:
    """(rows, T·width) column blocks → (T, rows, width)."""
    return M.reshape(M.shape[0], width, T, order="F").transpose(2, 0, 1)


def write_blocks(out: np.ndarray, A: np.ndarray) -> None:
    """(T, rows, width) → the (rows, T·width) column-major ``out``, in place (inverse of :func:`blocks`)."""
    T, rows, width = A.shape
    out[:, :] = A.transpose(1, 2, 0).reshape(rows, T * width, order="F")


def q_terms(d: dict, t: int, Vx: np.ndarray, Vxx: np.ndarray, preg: float) -> tuple:
    """``Qx, Qu, Qxx, Qxu, Quu`` of node ``t`` from its derivatives ``d`` (per-node blocks) and ``V′x, V′xx``."""
    Fx, Fu = d["Fx"][t], d["Fu"][t]
    FxTV = Fx.T @ Vxx
    Qx = d["Lx"][t] + Fx.T @ Vx
    Qu = d["Lu"][t] + Fu.T @ Vx
    Qxx = d["Lxx"][t] + FxTV @ Fx
    Qxu = d["Lxu"][t] + FxTV @ Fu
    Quu = d["Luu"][t] + Fu.T @ Vxx @ Fu + preg * np.eye(Fu.shape[1])
    return Qx, Qu, Qxx, Qxu, Quu


def value_update(Qx, Qu, Qxx, Qxu, K, k, preg: float) -> tuple[np.ndarray, np.ndarray]:
    """``Vx = Qx − Kᵀ Qu`` and ``Vxx = sym(Qxx − Qxu K) + μI``."""
    V = Qxx - Qxu @ K
    return Qx - K.T @ Qu, 0.5 * (V + V.T) + preg * np.eye(Qx.size)


def node_blocks(deriv: dict, T: int, ndx: int, nu: int) -> dict:
    """The stacked derivative arrays as per-node blocks (``Lx`` etc. as (T, n) rows)."""
    d = {n: blocks(deriv[n], T, w) for n, w in (("Fx", ndx), ("Fu", nu), ("Lxx", ndx), ("Lxu", nu), ("Luu", nu))}
    d["Lx"], d["Lu"] = deriv["Lx"].T, deriv["Lu"].T
    return d


def finite_below(*arrays: np.ndarray) -> bool:
    """Every entry finite and of magnitude below :data:`BLOWUP` (NaN compares false)."""
    return all(np.all(np.abs(a) < BLOWUP) for a in arrays if a.size)


def store(out: dict, Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu, scalars: dict) -> None:
    """Write per-node results (first axis: node) into the stacked output arrays ``out``."""
    out["Vx"][:, :] = Vx.T
    write_blocks(out["Vxx"], Vxx)
    write_blocks(out["K"], K)
    out["k"][:, :] = k.T
    out["Qx"][:, :], out["Qu"][:, :] = Qx.T, Qu.T
    write_blocks(out["Qxx"], Qxx)
    write_blocks(out["Qxu"], Qxu)
    write_blocks(out["Quu"], Quu)
    out["Quuk"][:, :] = np.einsum("tij,tj->it", Quu, k)
    for key, v in scalars.items():
        out[key][0, 0] = v


def start(deriv: dict, fs: np.ndarray, preg: float, infeas: bool):
    """What a backward pass starts from: ``T, ndx, nu``, the per-node derivative blocks, the gap factor ``c`` (1 on an
    infeasible iterate), zero per-node arrays ``Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu`` (first axis: node) with the
    terminal value ``V_T = (Lx_T + c Vxx_T fs_T, Lxx_T + μI)`` in place."""
    ndx, T = fs.shape[0], fs.shape[1] - 1
    nu = deriv["Lu"].shape[0]
    c = 1.0 if infeas else 0.0
    Vx, Vxx = np.zeros((T + 1, ndx)), np.zeros((T + 1, ndx, ndx))
    arrays = (Vx, Vxx, np.zeros((T, nu, ndx)), np.zeros((T, nu)), np.zeros((T, ndx)), np.zeros((T, nu)), np.zeros((T, ndx, ndx)),
              np.zeros((T, ndx, nu)), np.zeros((T, nu, nu)))
    Vxx[T] = deriv["Lxx_T"] + preg * np.eye(ndx)
    Vx[T] = deriv["Lx_T"].ravel() + c * Vxx[T] @ fs[:, T]
    return T, ndx, nu, node_blocks(deriv, T, ndx, nu), c, arrays


def riccati(deriv: dict, fs: np.ndarray, preg: float, infeas: bool, out: dict) -> bool:
    """The backward pass into ``out`` (stacked arrays of ``BACKWARD_OUTPUTS``); False when some ``Quu`` is
    not positive definite or a value is not finite (``out`` is then partly written: the caller keeps
    the previous set)."""
    T, ndx, nu, d, c, (Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu) = start(deriv, fs, preg, infeas)
    for t in reversed(range(T)):
        Qx[t], Qu[t], Qxx[t], Qxu[t], Quu[t] = q_terms(d, t, Vx[t + 1], Vxx[t + 1], preg)
        if nu:
            try:
                L = np.linalg.cholesky(Quu[t])
            except np.linalg.LinAlgError:
                return False
            Kk = np.linalg.solve(L.T, np.linalg.solve(L, np.column_stack([Qxu[t].T, Qu[t]])))
            K[t], k[t] = Kk[:, :ndx], Kk[:, ndx]
        Vx[t], Vxx[t] = value_update(Qx[t], Qu[t], Qxx[t], Qxu[t], K[t], k[t], preg)
        Vx[t] = Vx[t] + c * Vxx[t] @ fs[:, t]
    return finish(out, fs, Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu)


def finish(out: dict, fs: np.ndarray, Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu) -> bool:
    """Store a backward pass's per-node results (first axis: node) with its expected-improvement terms
    ``dg_u = Σ Quᵀk``, ``dq_u = −Σ kᵀQuu k``, ``dg_f = −Σ Vxᵀfs``, ``dq_f = Σ fsᵀVxx fs`` into ``out``; whether every
    ``Vx, Vxx`` is finite and below :data:`BLOWUP`."""
    ok = finite_below(Vx, Vxx)
    Quuk = np.einsum("tij,tj->ti", Quu, k)
    scalars = {"ok": float(ok), "dg_u": float(np.sum(Qu * k)), "dq_u": float(-np.sum(k * Quuk)),
               "dg_f": float(-np.sum(Vx * fs.T)), "dq_f": float(np.einsum("ti,tij,tj->", fs.T, Vxx, fs.T))}
    store(out, Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu, scalars)
    return ok
