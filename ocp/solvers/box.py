"""Box-constrained DDP/FDDP (Crocoddyl 3.2's ``SolverBoxDDP`` / ``SolverBoxFDDP``)."""

from __future__ import annotations

import numpy as np

from .base import SolverOptions
from .ddp import SolverDDP
from .fddp import SolverFDDP


class _BoxBackwardPass:
    r"""Control limits ``u_lb ≤ u ≤ u_ub`` in the backward pass (Tassa et al. 2014, as Crocoddyl).

    While the trajectory is feasible, the gains of every node with limits come from the box QP
    ``min_δu ½δuᵀQuuδu + Quᵀδu`` s.t. ``u_lb − us ≤ δu ≤ u_ub − us`` (warm-started with the previous
    ``k``): ``k = −δu*``, ``K = Quu_ff⁻¹ Qux`` on the free controls (zero rows for the clamped ones), and the
    clamped entries of ``Qu`` are zeroed before ``Vx`` and the expected improvement — the backend's
    ``"box"`` backward pass. Infeasible iterates use the unconstrained gains (``"riccati"``). The rollout
    clamps the controls.

    ``SolverOptions.boxqp``: ``"active_set"`` (default) solves each node QP exactly; ``"crocoddyl"`` runs
    Crocoddyl 3.2's ``BoxQP`` as written, which reproduces Crocoddyl's iterates but stops above the
    minimum of some QPs (:mod:`crocas.ocp.backend.reference.boxqp`).
    """

    ENFORCES = ("control_limits",)
    BACKWARD = ("riccati", "box")

    @classmethod
    def default_options(cls) -> SolverOptions:
        """Crocoddyl's box solvers stop at ``th_stop = 5e-5``."""
        return SolverOptions(th_stop=5e-5)

    def __init__(self, problem, *args, **kwargs):
        super().__init__(problem, *args, **kwargs)
        self._any_limited = bool(np.any(self.backend.limits()[2]))

    def _backward_variant(self) -> str:
        return "box" if self.is_feasible and self._any_limited else "riccati"


class SolverBoxDDP(_BoxBackwardPass, SolverDDP):
    """DDP with control limits (Crocoddyl's ``SolverBoxDDP``); ``th_stop`` defaults to 5e-5."""


class SolverBoxFDDP(_BoxBackwardPass, SolverFDDP):
    """FDDP with control limits (Crocoddyl's ``SolverBoxFDDP``); ``th_stop`` defaults to 5e-5."""
