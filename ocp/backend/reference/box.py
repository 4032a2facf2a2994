r"""The box-constrained backward pass in NumPy (the reference backend's ``"box"`` variant; Tassa et al. 2014,
as Crocoddyl's ``SolverBoxDDP``).

The Riccati recursion of :mod:`~crocas.ocp.backend.reference.riccati`, except at the nodes with control limits: their gains come from the
box QP ``min_δu ½δuᵀQuu δu + Quᵀδu`` s.t. ``u_lb − us ≤ δu ≤ u_ub − us`` (warm-started with the previous
``k``): ``k = −δu*``, ``K = Quu_ff⁻¹ Qux`` on the free controls (zero rows for the clamped ones), and the
clamped entries of ``Qu`` zeroed before ``Vx`` and the expected improvement. It runs on feasible iterates
only (the algorithm uses ``"riccati"`` on infeasible ones): no gap terms.
"""

from __future__ import annotations

import numpy as np

from .boxqp import BOX_QPS, cholesky_solve
from .riccati import finite_below, node_blocks, q_terms, store, value_update


def box_riccati(deriv: dict, us: np.ndarray, u_lb: np.ndarray, u_ub: np.ndarray, limited: np.ndarray,
                k_prev: np.ndarray, preg: float, boxqp: str, out: dict) -> bool:
    """The box pass into ``out``; ``us, u_lb, u_ub, k_prev`` are (nu, T), ``limited`` (T,). ``k_prev`` is
    updated in place with the new ``k`` when the pass succeeds."""
    nu, T = us.shape
    ndx = deriv["Lx"].shape[0]
    d = node_blocks(deriv, T, ndx, nu)
    solve_qp = BOX_QPS[boxqp]
    Vx, Vxx = np.zeros((T + 1, ndx)), np.zeros((T + 1, ndx, ndx))
    K, k = np.zeros((T, nu, ndx)), np.zeros((T, nu))
    Qx, Qu, Qxx, Qxu, Quu = np.zeros((T, ndx)), np.zeros((T, nu)), np.zeros((T, ndx, ndx)), np.zeros((T, ndx, nu)), np.zeros((T, nu, nu))
    Vxx[T] = deriv["Lxx_T"] + preg * np.eye(ndx)
    Vx[T] = deriv["Lx_T"].ravel()
    for t in reversed(range(T)):
        Qx[t], Qu[t], Qxx[t], Qxu[t], Quu[t] = q_terms(d, t, Vx[t + 1], Vxx[t + 1], preg)
        try:
            if limited[t]:
                sol = solve_qp(Quu[t], Qu[t], u_lb[:, t] - us[:, t], u_ub[:, t] - us[:, t], k_prev[:, t])
                # the free block's inverse (for "crocoddyl": of its last iteration's free set)
                Quu_inv = np.zeros((nu, nu))
                Quu_inv[np.ix_(sol.free, sol.free)] = sol.Hff_inv
                K[t], k[t] = Quu_inv @ Qxu[t].T, -sol.x
                Qu[t, sol.clamped] = 0.0
            elif nu:
                Kk = cholesky_solve(np.linalg.cholesky(Quu[t]), np.column_stack([Qxu[t].T, Qu[t]]))
                K[t], k[t] = Kk[:, :ndx], Kk[:, ndx]
        except np.linalg.LinAlgError:
            return False
        Vx[t], Vxx[t] = value_update(Qx[t], Qu[t], Qxx[t], Qxu[t], K[t], k[t], preg)
        if not finite_below(Vx[t], Vxx[t]):
            return False
    Quuk = np.einsum("tij,tj->ti", Quu, k)
    store(out, Vx, Vxx, K, k, Qx, Qu, Qxx, Qxu, Quu,
          {"ok": 1.0, "dg_u": float(np.sum(Qu * k)), "dq_u": float(-np.sum(k * Quuk)), "dg_f": 0.0, "dq_f": 0.0})
    k_prev[:, :] = k.T
    return True
