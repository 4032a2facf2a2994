r"""The stagewise QP of the constrained SQP (:class:`~crocas.ocp.SolverCSQP`) by ADMM, in NumPy, node by node:
the readable oracle of the compiled backend's C (``compiled/stagewise_qp.c``). Same algorithm, option for
option, as mim-solvers 0.3's ``SolverCSQP::computeDirection`` (Jordana et al., T-RO 2025), which it is
tested against.

At an SQP iterate, with the node derivatives ``Fx, Fu, Lx, Lu, Lxx, Lxu, Luu``, the gaps ``fs`` and the
constraint rows ``g, Gx, Gu`` (bounds ``lb, ub``), the QP in the step ``(δx, δu)`` is::

    min  Σₜ ½[δx;δu]ᵀ[Lxx Lxu; Luxᵀ Luu][δx;δu] + Lxᵀδx + Luᵀδu  + ½δx_Tᵀ Lxx_T δx_T + Lx_Tᵀ δx_T
    s.t. δxₜ₊₁ = Fx δxₜ + Fu δuₜ + fsₜ₊₁,   δx₀ = 0,   lb − g ≤ Gx δx + Gu δu ≤ ub − g   (every node)

ADMM (OSQP's splitting, Stellato et al. 2020) with ``w = (δx, δu)``, ``z = G w`` projected on the box,
duals ``y``, one penalty ``ρᵢ`` per row (``rho_min`` for a free row, ``10³ρ`` for an equality, ``ρ`` for the
others), a proximal weight ``σ`` and over-relaxation ``α``. Each iteration is one Riccati sweep::

    w̃ = argmin  QP cost + ½σ‖w − w_prev‖² + ½‖G w − z + y/ρ‖²_ρ    s.t. the dynamics     (backward + forward)
    z_r = α G w̃ + (1 − α) z,   z = Π_[lb−g, ub−g](z_r + y/ρ),   y ← y + ρ(z_r − z),   w_prev = w̃

The sweep's Cholesky factors depend on ``ρ`` only: they are recomputed every ``rho_update_interval``
iterations, where the residuals are checked (``‖Gw − z‖∞ ≤ ε_abs + ε_rel·max(‖Gw‖, ‖z‖)``, ``‖Gᵀρ(z − z_prev)‖∞
≤ ε_abs + ε_rel·‖Gᵀy‖``) and ``ρ`` is rescaled by ``√(primal·dual_rel / (dual·primal_rel))`` when that changes it
by more than ``adaptive_rho_tolerance``. The first sweep starts from the QP without constraints
(``equality_qp_initial_guess``). Node 0's ``δx₀ = 0``: its rows act through ``Gu`` (mim-solvers drops
``Gx`` there as well: it multiplies zero).
"""

from __future__ import annotations

import numpy as np


class BackwardError(ArithmeticError):
    """A ``Quu`` of the sweep is not positive definite (Crocoddyl's ``backward_error``)."""


def row_penalties(lb: np.ndarray, ub: np.ndarray, rho: float, rho_min: float) -> np.ndarray:
    """mim-solvers' ``apply_rho_update``: ``rho_min`` for rows ``(-∞, ∞)``, ``10³ρ`` for equalities
    (``|lb − ub| ≤ 1e-6``), ``ρ`` otherwise."""
    out = np.full(lb.shape, rho, order="F")
    out[np.abs(lb - ub) <= 1e-6] = 1e3 * rho
    out[(lb == -np.inf) & (ub == np.inf)] = rho_min
    return out


class StagewiseQP:
    """The ADMM state (kept between the QPs of one solve: the duals ``y`` warm-start the next QP, ``ρ``
    carries over) and :meth:`solve`. Stacked column-major arrays: ``dx, dxt`` (ndx, T+1), ``du, dut`` (nu, T),
    ``y, z`` (nc, T+1); after a solve ``Vx, Vxx, K, k`` hold the last sweep's (for the dynamics multipliers
    ``λₜ = Vxₜ + Vxxₜ δxₜ``)."""

    def __init__(self, T: int, ndx: int, nu: int, nc: int, options):
        self.T, self.ndx, self.nu, self.nc, self.o = T, ndx, nu, nc, options
        F = lambda r, c: np.zeros((r, c), order="F")  # noqa: E731
        self.dx, self.dxt, self.du, self.dut = F(ndx, T + 1), F(ndx, T + 1), F(nu, T), F(nu, T)
        self.y, self.z = F(nc, T + 1), F(nc, T + 1)
        self.rho_vec = F(nc, T + 1)
        self.rho = options.rho_sparse
        self.Vx, self.Vxx = F(ndx, T + 1), F(ndx, (T + 1) * ndx)
        self.K, self.k = F(nu, T * ndx), F(nu, T)
        self.iters = 0
        self.norm_primal = self.norm_dual = self.norm_primal_rel = self.norm_dual_rel = 0.0
        self._chol: list = [None] * T
        self._Qu = F(nu, T)
        self._Vxx_fs = F(ndx, T)

    def reset_rho(self, lb: np.ndarray, ub: np.ndarray) -> None:
        """``ρ`` back to ``rho_sparse`` (every row's penalty from it): the start of each solve."""
        self.rho = self.o.rho_sparse
        self.rho_vec[:] = row_penalties(lb, ub, self.rho, self.o.rho_min)

    def solve(self, d: dict, fs: np.ndarray, c: dict, lb: np.ndarray, ub: np.ndarray, preg: float, dreg: float) -> int:
        """The QP at the derivatives ``d``, gaps ``fs`` and rows ``c`` (``g, Gx, Gu``) with bounds ``lb, ub``;
        returns the ADMM iterations (``max_qp_iters + 1`` when it stopped without meeting its tolerances, as
        mim-solvers counts). Raises :class:`BackwardError` if a sweep's ``Quu`` is not positive definite."""
        o = self.o
        if o.reset_rho:
            self.reset_rho(lb, ub)
        self.z[:] = 0.0
        z_relaxed = np.zeros_like(self.z)
        if o.reset_y:
            self.y[:] = 0.0
        if o.equality_qp_initial_guess:
            self._sweep(d, fs, c, preg, dreg, constrained=False)
            self._rollout(d, fs, self.dx, self.du)
        lo, hi = lb - c["g"], ub - c["g"]
        it = 1
        while it <= o.max_qp_iters:
            if it % o.rho_update_interval == 1 or o.rho_update_interval == 1:
                self._sweep(d, fs, c, preg, dreg, constrained=True)
            else:
                self._sweep_vectors(d, fs, c)
            self._rollout(d, fs, self.dxt, self.dut)
            z_relaxed = self._update_duals(c, lo, hi, it, z_relaxed)
            self._update_rho(lb, ub, it)
            if it % o.rho_update_interval == 0:
                if abs(o.eps_rel) <= np.finfo(float).eps:
                    tol_p = tol_d = o.eps_abs
                else:
                    tol_p = o.eps_abs + o.eps_rel * self.norm_primal_rel
                    tol_d = o.eps_abs + o.eps_rel * self.norm_dual_rel
                if self.norm_primal <= tol_p and self.norm_dual <= tol_d:
                    break
            it += 1
        self.iters = it
        return it

    def kkt(self, d: dict, fs: np.ndarray, c: dict, lam: np.ndarray) -> float:
        r"""After :meth:`solve`: the dynamics multipliers ``λₜ = Vxₜ + Vxxₜ δxₜ`` into ``lam`` (ndx, T+1), and the
        largest of ``‖Lx + Fxᵀλ′ − λ + [t > 0] Gxᵀy‖∞``, ``‖Lu + Fuᵀλ′ + Guᵀy‖∞`` (terminal: ``Lx_T − λ_T + Gxᵀy``)
        and ``‖fs‖∞`` (mim-solvers' ``checkKKTConditions`` but the violation, which the caller adds)."""
        T, n, y = self.T, self.ndx, self.y
        for t in range(T + 1):
            lam[:, t] = self.Vx[:, t] + self.Vxx[:, t * n : (t + 1) * n] @ self.dxt[:, t]
        kkt = 0.0
        for t in range(T):
            Fx, Fu, Lx, Lu, *_ = self._node(d, t)
            Gx, Gu = self._G(c, t)
            rx = Lx + Fx.T @ lam[:, t + 1] - lam[:, t] + (Gx.T @ y[:, t] if t > 0 else 0.0)
            ru = Lu + Fu.T @ lam[:, t + 1] + Gu.T @ y[:, t]
            kkt = max(kkt, np.abs(rx).max(initial=0.0), np.abs(ru).max(initial=0.0))
        rx = d["Lx_T"][:, 0] - lam[:, T] + self._G(c, T)[0].T @ y[:, T]
        return max(kkt, np.abs(rx).max(initial=0.0), np.abs(fs).max(initial=0.0))

    # ---- one ADMM iteration -----------------------------------------------------------------------
    def _node(self, d, t):
        n, m = self.ndx, self.nu
        return (d["Fx"][:, t * n : (t + 1) * n], d["Fu"][:, t * m : (t + 1) * m], d["Lx"][:, t], d["Lu"][:, t],
                d["Lxx"][:, t * n : (t + 1) * n], d["Lxu"][:, t * m : (t + 1) * m], d["Luu"][:, t * m : (t + 1) * m])

    def _G(self, c, t):
        n, m = self.ndx, self.nu
        Gx = c["Gx"][:, t * n : (t + 1) * n]
        return (Gx, c["Gu"][:, t * m : (t + 1) * m]) if t < self.T else (Gx, None)

    def _sweep(self, d, fs, c, preg, dreg, constrained: bool) -> None:
        """The Riccati sweep with new factors (``constrained``: with the σ and ρ terms of the ADMM
        subproblem; else the QP without its rows)."""
        T, o, n = self.T, self.o, self.ndx
        s = o.sigma if constrained else 0.0
        Vx, Vxx = self.Vx, self.Vxx
        Vxx[:, T * n :] = d["Lxx_T"]
        Vx[:, T] = d["Lx_T"][:, 0]
        if constrained:
            Vxx[:, T * n :] += s * np.eye(n)
            Vx[:, T] -= s * self.dx[:, T]
            Gx, _ = self._G(c, T)
            r = self.rho_vec[:, T]
            Vxx[:, T * n :] += Gx.T @ (r[:, None] * Gx)
            Vx[:, T] += Gx.T @ (self.y[:, T] - r * self.z[:, T])
        Vxx[:, T * n :] += preg * np.eye(n)
        for t in range(T - 1, -1, -1):
            Fx, Fu, Lx, Lu, Lxx, Lxu, Luu = self._node(d, t)
            Vxx_p = Vxx[:, (t + 1) * n : (t + 2) * n]
            self._Vxx_fs[:, t] = Vxx_p @ fs[:, t + 1]
            vx = self._Vxx_fs[:, t] + Vx[:, t + 1]
            Qx, Qxx = Lx + Fx.T @ vx, Lxx + Fx.T @ Vxx_p @ Fx
            Qu, Quu, Qxu = Lu + Fu.T @ vx, Luu + Fu.T @ Vxx_p @ Fu, Lxu + Fx.T @ Vxx_p @ Fu
            if constrained:
                Gx, Gu = self._G(c, t)
                r = self.rho_vec[:, t]
                dual = self.y[:, t] - r * self.z[:, t]
                Qx, Qu = Qx - s * self.dx[:, t], Qu - s * self.du[:, t] + Gu.T @ dual
                Qxx, Quu = Qxx + s * np.eye(n), Quu + s * np.eye(self.nu) + Gu.T @ (r[:, None] * Gu)
                if t > 0:
                    Qx = Qx + Gx.T @ dual
                    Qxx = Qxx + Gx.T @ (r[:, None] * Gx)
                    Qxu = Qxu + Gx.T @ (r[:, None] * Gu)
            Quu = Quu + dreg * np.eye(self.nu)
            self._gains(t, Qxu, Qu, Quu)
            K = self.K[:, t * n : (t + 1) * n]
            Vx[:, t] = Qx - K.T @ Qu
            V = Qxx - Qxu @ K
            Vxx[:, t * n : (t + 1) * n] = 0.5 * (V + V.T) + preg * np.eye(n)
            if not np.isfinite(Vxx[:, t * n : (t + 1) * n]).all():
                raise BackwardError(f"Vxx of node {t} is not finite")

    def _gains(self, t, Qxu, Qu, Quu) -> None:
        n = self.ndx
        self._Qu[:, t] = Qu
        if self.nu == 0:
            return
        try:
            L = np.linalg.cholesky(Quu)
        except np.linalg.LinAlgError:
            raise BackwardError(f"Quu of node {t} is not positive definite") from None
        if not np.all(np.isfinite(L)):
            raise BackwardError(f"Quu of node {t} is not finite")
        self._chol[t] = L
        self.K[:, t * n : (t + 1) * n] = self._solve(t, Qxu.T)
        self.k[:, t] = self._solve(t, Qu)

    def _solve(self, t, b):
        L = self._chol[t]
        return np.linalg.solve(L.T, np.linalg.solve(L, b))

    def _sweep_vectors(self, d, fs, c) -> None:
        """The sweep on the factors already computed: only ``Vx, k`` change (new ``y, z``, proximal centre)."""
        T, o, n = self.T, self.o, self.ndx
        s, Vx = o.sigma, self.Vx
        Vx[:, T] = d["Lx_T"][:, 0] - s * self.dx[:, T]
        Gx, _ = self._G(c, T)
        Vx[:, T] += Gx.T @ (self.y[:, T] - self.rho_vec[:, T] * self.z[:, T])
        for t in range(T - 1, -1, -1):
            Fx, Fu, Lx, Lu, *_ = self._node(d, t)
            vx = self._Vxx_fs[:, t] + Vx[:, t + 1]
            Gx, Gu = self._G(c, t)
            dual = self.y[:, t] - self.rho_vec[:, t] * self.z[:, t]
            Qx = Lx - s * self.dx[:, t] + (Gx.T @ dual if t > 0 else 0.0) + Fx.T @ vx
            Qu = Lu - s * self.du[:, t] + Gu.T @ dual + Fu.T @ vx
            if self.nu:
                self.k[:, t] = self._solve(t, Qu)
            self._Qu[:, t] = Qu
            Vx[:, t] = Qx - self.K[:, t * n : (t + 1) * n].T @ Qu

    def _rollout(self, d, fs, dx, du) -> None:
        """``δu = −k − K δx``, ``δx′ = Fx δx + Fu δu + fs′`` from ``δx₀`` (0)."""
        n = self.ndx
        for t in range(self.T):
            Fx, Fu, *_ = self._node(d, t)
            du[:, t] = -self.k[:, t] - self.K[:, t * n : (t + 1) * n] @ dx[:, t]
            dx[:, t + 1] = fs[:, t + 1] + Fx @ dx[:, t] + Fu @ du[:, t]

    def _update_duals(self, c, lo, hi, it, z_relaxed) -> np.ndarray:
        o, T, n, m = self.o, self.T, self.ndx, self.nu
        check = it % o.rho_update_interval == 0
        pr = du_ = pr_rel = du_rel = np.float64(0.0)   # NumPy scalars: 0/0 is NaN (no rows), not an exception
        for t in range(T + 1):
            Gx, Gu = self._G(c, t)
            Gw = Gx @ self.dxt[:, t] + (Gu @ self.dut[:, t] if t < T else 0.0)
            z_prev = self.z[:, t].copy()
            zr = o.alpha * Gw + (1.0 - o.alpha) * self.z[:, t]
            r = self.rho_vec[:, t]
            z = np.minimum(np.maximum(zr + self.y[:, t] / r, lo[:, t]), hi[:, t])
            self.y[:, t] += r * (zr - z)
            self.z[:, t] = z
            z_relaxed[:, t] = zr
            if check and self.nc:
                dz = r * (z - z_prev)
                if o.update_rho_with_heuristic:
                    du_, du_rel = max(du_, np.abs(dz).max()), max(du_rel, np.abs(self.y[:, t]).max())
                else:
                    du_ = max(du_, np.abs(Gx.T @ dz).max() if n else 0.0)
                    du_rel = max(du_rel, np.abs(Gx.T @ self.y[:, t]).max() if n else 0.0)
                    if t < T and m:
                        du_ = max(du_, np.abs(Gu.T @ dz).max())
                        du_rel = max(du_rel, np.abs(Gu.T @ self.y[:, t]).max())
                pr = max(pr, np.abs(Gw - z).max())
                pr_rel = max(pr_rel, np.abs(Gw).max(), np.abs(z).max())
        self.dx[:] = self.dxt
        self.du[:] = self.dut
        if check:
            self.norm_primal, self.norm_dual, self.norm_primal_rel, self.norm_dual_rel = pr, du_, pr_rel, du_rel
        return z_relaxed

    def _update_rho(self, lb, ub, it) -> None:
        """mim-solvers' ``update_rho_vec``: the estimate clipped to ``[rho_min, rho_max]`` (a NaN one — no
        residuals yet, or 0/0 — changes nothing)."""
        o = self.o
        if it % o.rho_update_interval != 0:
            return
        num = np.float64(self.norm_primal) * np.float64(self.norm_dual_rel)
        den = np.float64(self.norm_dual) * np.float64(self.norm_primal_rel)
        with np.errstate(divide="ignore", invalid="ignore"):
            estimate = np.sqrt(num / den) * self.rho
        if np.isnan(estimate):
            return
        estimate = min(max(float(estimate), o.rho_min), o.rho_max)
        if estimate > self.rho * o.adaptive_rho_tolerance or estimate < self.rho / o.adaptive_rho_tolerance:
            self.rho = estimate
            self.rho_vec[:] = row_penalties(lb, ub, self.rho, o.rho_min)
