"""Feasibility-driven DDP with Crocoddyl 3.2's semantics (``SolverFDDP``)."""

from __future__ import annotations

import numpy as np

from .ddp import SolverDDP


class SolverFDDP(SolverDDP):
    r"""FDDP (Mastalli et al., 2020): DDP that accepts infeasible warm starts and closes the gaps
    ``fs`` gradually.

    The rollout starts from ``x₀ ⊕ (α−1) fs₀`` and shifts every node by ``(α−1) fsₜ`` while the
    trajectory is infeasible (a full step α = 1 closes all gaps). The expected improvement adds
    the gap terms ``dg = Σ Quᵀk − Vxᵀfs``, ``dq = Σ −kᵀQuuk + fsᵀVxx fs`` and, per trial,
    ``dv = −Σ fsᵀVxx (xs ⊖ x̂)``: ``d = [dg + dv, dq − 2dv]``. A step that increases the cost
    is accepted while reducing the gaps (infeasible iterate) if ``dV > th_acceptnegstep · ΔV_exp``.
    """

    def _rollout_from_x0(self, alpha: float) -> bool:
        return self.is_feasible or alpha == 1.0

    def _update_expected_improvement(self) -> None:
        b = self.backend.workspace.back
        infeas = 0.0 if self.is_feasible else 1.0
        self._dg = b["dg_u"].item() + infeas * b["dg_f"].item()
        self._dq = b["dq_u"].item() + infeas * b["dq_f"].item()

    def _expected_improvement(self) -> None:
        self.d = np.array([self._dg + self._dv, self._dq - 2.0 * self._dv])

    def _accept(self, alpha: float) -> bool:
        o = self.options
        self.dVexp = alpha * (self.d[0] + 0.5 * alpha * self.d[1])
        if self.dVexp >= 0:
            # |d₀| as Crocoddyl: a hugely negative d₀ (a step that explodes the cost) is no small gradient
            return abs(self.d[0]) < o.th_grad or self.dV > o.th_acceptstep * self.dVexp
        # a cost increase is accepted only while it closes gaps (never on a feasible iterate)
        return not self.is_feasible and self.dV > o.th_acceptnegstep * self.dVexp

    def _feasible_after_step(self, alpha: float) -> bool:
        return self.was_feasible or alpha == 1.0
