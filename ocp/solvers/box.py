"""Box-constrained DDP/FDDP (Crocoddyl 3.2's ``SolverBoxDDP`` / ``SolverBoxFDDP``)."""

from __future__ import annotations

import numpy as np

from .boxqp import BOX_QPS, cholesky_solve
from .buffers import BufferedFunction
from .ddp import SolverDDP
from .fddp import SolverFDDP
from .kernels import BLOWUP, DERIVATIVE_OUTPUTS
from .riccati_c import box_backward_external


def _blocks(M: np.ndarray, T: int, width: int) -> np.ndarray:
    """(rows, T·width) column blocks → (T, rows, width)."""
    return M.reshape(M.shape[0], T, width).transpose(1, 0, 2)


def _stack(A: np.ndarray) -> np.ndarray:
    """(T, rows, width) → (rows, T·width), column-major (inverse of :func:`_blocks`)."""
    T, rows, width = A.shape
    return np.asfortranarray(A.transpose(1, 0, 2).reshape(rows, T * width))


class _BoxBackwardPass:
    r"""Control limits ``u_lb ≤ u ≤ u_ub`` in the backward pass (Tassa et al. 2014, as Crocoddyl).

    While the trajectory is feasible, the gains of every node with limits come from the box QP
    ``min_δu ½δuᵀQuuδu + Quᵀδu`` s.t. ``u_lb − us ≤ δu ≤ u_ub − us`` (warm-started with the
    previous ``k``): ``k = −δu*``, ``K = Quu_ff⁻¹ Qux`` on the free controls (zero rows for the
    clamped ones), and the clamped entries of ``Qu`` are zeroed before ``Vx`` and the expected
    improvement. Infeasible iterates use the unconstrained gains. The rollout clamps the controls.

    ``boxqp``: ``"active_set"`` (default) solves each node QP exactly; ``"crocoddyl"`` runs
    Crocoddyl 3.2's ``BoxQP`` as written, which reproduces Crocoddyl's iterates but stops above the
    minimum of some QPs (:mod:`~crocas.ocp.solvers.boxqp`). With ``codegen=True`` the pass is one
    call of hand-written C (:mod:`~crocas.ocp.solvers.riccati_c`, the box QP included); interpreted,
    it runs node by node in NumPy.
    """

    ENFORCES = ("control_limits",)
    DEFAULTS = {"th_stop": 5e-5}

    def __init__(self, problem, *args, boxqp: str = "active_set", **kwargs):
        if boxqp not in BOX_QPS:
            raise ValueError(f"boxqp: expected one of {sorted(BOX_QPS)}, got {boxqp!r}")
        self.boxqp = boxqp
        super().__init__(problem, *args, **kwargs)
        T, nu = problem.T, problem.nu
        nodes = [g.node for g in problem.groups for _ in range(g.size)]   # padded to the stacked width
        self._limited = [m.has_control_limits for m in nodes]
        self._u_lb = np.array([m.u_lb for m in nodes]).reshape(T, nu)
        self._u_ub = np.array([m.u_ub for m in nodes]).reshape(T, nu)
        self._k_prev = np.zeros((T, nu))  # Crocoddyl keeps k between iterations and solves
        self._ev_box = BufferedFunction(box_backward_external(problem, boxqp)) if self.codegen else None
        if self._ev_box is not None:   # the box pass in place, like the unconstrained one (two output sets)
            ev = self._ev_box
            for name in DERIVATIVE_OUTPUTS:
                ev.bind(name, self._ev_diff.outputs[name])
            ev.inputs["u_lb"][:], ev.inputs["u_ub"][:] = self._u_lb.T, self._u_ub.T
            ev.inputs["limited"][:] = np.array(self._limited, dtype=float).reshape(1, T)
            self._box_sets = [ev.outputs, ev.allocate_outputs()]

    def backward_pass(self) -> bool:
        if not self.is_feasible or not any(self._limited):
            ok = super().backward_pass()
            if ok:
                self._k_prev = self._back["k"].T.copy()
            return ok
        return self._box_backward_pass()

    def _box_backward_pass(self) -> bool:
        if self._ev_box is not None:
            ev = self._ev_box
            ev.bind("us", self._us)
            ev.inputs["k_prev"][:] = self._k_prev.T
            ev.inputs["preg"][0, 0] = self.preg
            out = ev.call(into=self._spare(self._box_sets))
            if not out["ok"].item():
                return False
            self._back = out
            self._k_prev = out["k"].T.copy()
            return True
        p, preg = self.problem, self.preg
        T, ndx, nu = p.T, p.ndx, p.nu
        d = {k: np.asarray(v) for k, v in self._deriv.items()}
        Fx, Fu, Lxx, Lxu, Luu = (_blocks(d[n], T, w) for n, w in (("Fx", ndx), ("Fu", nu), ("Lxx", ndx), ("Lxu", nu), ("Luu", nu)))
        Lx, Lu = d["Lx"].T, d["Lu"].T
        us = self._us.T
        Vx, Vxx = np.zeros((T + 1, ndx)), np.zeros((T + 1, ndx, ndx))
        K, k, Quuk = np.zeros((T, nu, ndx)), np.zeros((T, nu)), np.zeros((T, nu))
        Qx, Qu, Qxx, Qxu, Quu = np.zeros((T, ndx)), np.zeros((T, nu)), np.zeros((T, ndx, ndx)), np.zeros((T, ndx, nu)), np.zeros((T, nu, nu))
        Vxx[T] = d["Lxx_T"] + preg * np.eye(ndx)
        Vx[T] = d["Lx_T"].ravel()
        I_nu, I_nx = np.eye(nu), np.eye(ndx)
        for t in reversed(range(T)):
            FxTV = Fx[t].T @ Vxx[t + 1]
            Qx[t] = Lx[t] + Fx[t].T @ Vx[t + 1]
            Qxx[t] = Lxx[t] + FxTV @ Fx[t]
            Qu[t] = Lu[t] + Fu[t].T @ Vx[t + 1]
            Quu[t] = Luu[t] + Fu[t].T @ Vxx[t + 1] @ Fu[t] + preg * I_nu
            Qxu[t] = Lxu[t] + FxTV @ Fu[t]
            try:
                if self._limited[t]:
                    sol = BOX_QPS[self.boxqp](Quu[t], Qu[t], self._u_lb[t] - us[t], self._u_ub[t] - us[t], self._k_prev[t])
                    # the free block's inverse (for "crocoddyl": of its last iteration's free set)
                    Quu_inv = np.zeros((nu, nu))
                    Quu_inv[np.ix_(sol.free, sol.free)] = sol.Hff_inv
                    K[t] = Quu_inv @ Qxu[t].T
                    k[t] = -sol.x
                    Qu[t, sol.clamped] = 0.0
                else:
                    Kk = cholesky_solve(np.linalg.cholesky(Quu[t]), np.column_stack([Qxu[t].T, Qu[t]]))
                    K[t], k[t] = Kk[:, :ndx], Kk[:, ndx]
            except np.linalg.LinAlgError:
                return False
            self._k_prev[t] = k[t]
            Quuk[t] = Quu[t] @ k[t]
            Vx[t] = Qx[t] - K[t].T @ Qu[t]
            V = Qxx[t] - Qxu[t] @ K[t]
            Vxx[t] = 0.5 * (V + V.T) + preg * I_nx
            if not (np.max(np.abs(Vx[t])) < BLOWUP and np.max(np.abs(Vxx[t])) < BLOWUP):   # NaN compares false
                return False
        F, scalar = np.asfortranarray, lambda v: np.full((1, 1), float(v))  # noqa: E731
        self._back = {
            "Vx": F(Vx.T), "Vxx": _stack(Vxx), "K": _stack(K), "k": F(k.T), "Qx": F(Qx.T),
            "Qu": F(Qu.T), "Qxx": _stack(Qxx), "Qxu": _stack(Qxu), "Quu": _stack(Quu), "Quuk": F(Quuk.T),
            "ok": scalar(1.0), "dg_u": scalar(np.sum(Qu * k)), "dq_u": scalar(-np.sum(k * Quuk)),
            "dg_f": scalar(0.0), "dq_f": scalar(0.0),
        }
        return True


class SolverBoxDDP(_BoxBackwardPass, SolverDDP):
    """DDP with control limits (Crocoddyl's ``SolverBoxDDP``); ``th_stop`` defaults to 5e-5."""


class SolverBoxFDDP(_BoxBackwardPass, SolverFDDP):
    """FDDP with control limits (Crocoddyl's ``SolverBoxFDDP``); ``th_stop`` defaults to 5e-5."""
