r"""Equality-constrained FDDP with Crocoddyl 3.2's semantics (``SolverIntro``, Mastalli et al., "Inverse-dynamics
MPC via nullspace resolution", T-RO 2023)."""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from ..actions.numeric import numeric_errors
from ..backend import EQ_SOLVERS, make_constraint_pass
from ..backend.steps import state_functions
from .base import SolveResult, SolverOptions, SolverStatus
from .fddp import SolverFDDP


@dataclass
class IntroOptions(SolverOptions):
    """:class:`SolverOptions` plus ``SolverIntro``'s own (Crocoddyl's names and defaults).

    Attributes
    ----------
    eq_solver
        how each node's equality rows enter its gains: ``"lu_null"`` (default) and ``"qr_null"`` (in the null
        space of ``Hu``), ``"schur"`` (through the Schur complement ``Hu Quu⁻¹ Huᵀ``); see the backend's
        ``"intro"`` backward pass (:mod:`crocas.ocp.backend`).
    th_feas
        when ``|d₁| ≤ th_feas`` the regularisation increases (Crocoddyl's "switch to feasibility").
    rho
        in (0, 1): the merit penalty ``υ ≥ (d₀ + ½d₁) / ((1 − ρ) ‖h‖∞)`` (Nocedal–Wright's penalty update).
    zero_upsilon
        reset the penalty ``υ`` to 0 at every ``solve`` (default: it carries over, as Crocoddyl's).
    """

    eq_solver: str = "lu_null"
    th_feas: float = 1e-4
    rho: float = 0.3
    zero_upsilon: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.eq_solver not in EQ_SOLVERS:
            raise ValueError(f"eq_solver: expected one of {list(EQ_SOLVERS)}, got {self.eq_solver!r}")
        for name in ("th_feas", "rho"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not np.isfinite(v):
                raise ValueError(f"{name}: expected a finite number, got {v!r} ({type(v).__name__})")
            setattr(self, name, float(v))
        if self.th_feas < 0:
            raise ValueError(f"th_feas: expected a number >= 0, got {self.th_feas!r}")
        if not 0 < self.rho < 1:   # Crocoddyl allows 1, where the penalty update divides by 1 − ρ = 0
            raise ValueError(f"rho: expected a number in (0, 1) (the penalty update divides by 1 − rho), got {self.rho!r}")
        if not isinstance(self.zero_upsilon, (bool, np.bool_)):
            raise ValueError(f"zero_upsilon: expected True or False, got {self.zero_upsilon!r}")
        self.zero_upsilon = bool(self.zero_upsilon)


class SolverIntro(SolverFDDP):
    r"""FDDP that enforces every running node's **equality** constraints ``h(x, u) = 0`` (path constraints with
    ``lb == ub``, and the ``"tau"`` rows of :class:`~crocas.models.FreeInvDynamics`): Crocoddyl 3.2's ``SolverIntro``.

    Each backward pass solves, node by node, the step on the linearised rows ``h + Hx δx + Hu δu = 0``
    (``eq_solver``: null space or Schur complement, :mod:`crocas.ocp.backend.reference.intro`); the line search
    accepts on the merit ``Φ = V + υ‖h‖∞`` (``dΦ = dV + υ(‖h‖ − ‖h_try‖)`` against
    ``dΦ_exp = dV_exp + αυ(‖h‖ − ‖h_try‖)``; a step that raises ``Φ``'s model is taken while
    ``dV > th_acceptnegstep · dV_exp``), the penalty ``υ`` grows as ``max(υ, (d₀ + ½d₁)/((1 − ρ)‖h‖∞))`` from the
    second iteration on; ``stop = max(‖h‖∞, |d₀ + ½d₁|)``; converged when the iterate is dynamically feasible and
    ``stop < th_stop``. The regularisation also grows when ``|d₁| ≤ th_feas``, as Crocoddyl's.

    Attributes as :class:`SolverFDDP`'s plus ``hfeas`` (``‖h‖∞`` of the iterate), ``upsilon``, ``merit``.
    Refused at construction: inequality path constraints, control limits and terminal equality constraints,
    which ``SolverIntro`` does not enforce (``SolverCSQP`` does) — never ignored silently.
    """

    OPTIONS = IntroOptions
    ENFORCES = ("equality_constraints",)
    BACKWARD = ("intro",)

    @classmethod
    def default_options(cls) -> IntroOptions:
        return IntroOptions()

    def __init__(self, problem, callbacks=(), options: IntroOptions | None = None, **kwargs):
        self._refuse_unenforced(problem)
        super().__init__(problem, callbacks, options, **kwargs)
        #: any equality row on a running node? (without, the constraint kernels are never built: FDDP's gains)
        self._any_rows = any(m.ng for m in problem.running_models)
        if self._any_rows:
            self._rows = make_constraint_pass(self.backend.name, problem)
            real = self._rows.real
            self._eq_mask = np.asfortranarray(real)
            self._lb = np.where(real, self._rows.lb, 0.0)
            # h = g − lb at the iterate (in place, as Gx, Gu), at the last trial, and a scratch for |h|
            self._h, self._h_try, self._scratch = (np.zeros_like(self._lb, order="F") for _ in range(3))
        else:
            self._rows, self._eq_mask = None, np.zeros((1, problem.T + 1), dtype=bool, order="F")
        self._difference = state_functions(problem.state)[1].map(problem.T + 1)
        self.hfeas = self.hfeas_try = 0.0
        self.upsilon = 0.0
        self.merit = float("nan")

    @staticmethod
    def _refuse_unenforced(problem) -> None:
        from ..problem import ShootingProblem

        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        for t, m in enumerate(problem.running_models):
            if m.has_control_limits:
                raise ValueError(f"problem: node {t} ({m.name!r}) has control limits, which SolverIntro does not enforce "
                                 "(as Crocoddyl's); use SolverCSQP (or SolverBoxFDDP without equality constraints)")
            ineq = [it.name for it in m.constraints.items if not np.array_equal(it.lb, it.ub)]
            if ineq:
                raise ValueError(f"problem: node {t} ({m.name!r}) has inequality constraints {ineq}: SolverIntro enforces "
                                 "equalities (lb == ub) only; use SolverCSQP")
        term = problem.terminal_model
        if term.ng:
            raise ValueError(f"problem: the terminal node ({term.name!r}) has constraints "
                             f"{[it.name for it in term.constraints.items]}, which SolverIntro does not enforce (as "
                             "Crocoddyl's, whose backward pass starts from the terminal cost alone); use SolverCSQP")

    def _backward_variant(self) -> str:
        return "intro"

    def _warn_unenforced(self) -> None:
        """Nothing is ignored: what SolverIntro does not enforce was refused."""

    # ---- phases ---------------------------------------------------------------------------------
    def _equality_norm(self, h: np.ndarray) -> float:
        """``‖h‖∞`` over every node's rows at the last constraint evaluation (Crocoddyl's ``LInf`` feasibility norm),
        ``h = g − lb`` written into ``h`` (the padding rows are 0 in both ``g`` and ``lb``)."""
        np.subtract(self._rows.outputs["g"], self._lb, out=h)
        return float(np.abs(h, out=self._scratch).max(initial=0.0))

    def calc_diff(self) -> bool:
        """FDDP's derivatives and, at the same iterate, every node's equality rows ``h, Hx, Hu`` (``hfeas = ‖h‖∞``)."""
        ok = super().calc_diff()
        ws = self._ws
        if not self._any_rows:   # nothing to enforce (full actuation): FDDP's gains through the same variant
            ws.eq = {"rows": self._eq_mask, "method": self.options.eq_solver}
            self.hfeas = 0.0
            return ok
        with numeric_errors(self.problem, ws.xs):
            out = self._rows.call(ws.xs, ws.us)
        self.hfeas = self._equality_norm(self._h)
        ws.eq = {"h": self._h, "Hx": out["Gx"], "Hu": out["Gu"], "rows": self._eq_mask,
                 "method": self.options.eq_solver}
        return ok and bool(np.isfinite(self.hfeas))

    def _try_feasibility(self) -> float:
        if not self._any_rows:
            return 0.0
        ws = self._ws
        with numeric_errors(self.problem):
            self._rows.rows(ws.xs_try, ws.us_try)
        return self._equality_norm(self._h_try)

    def _dv_of_last_trial(self) -> float:
        """FDDP's ``dv`` of the last trial against the current iterate, gains and gaps (what Crocoddyl's
        ``expectedImprovement`` computes before the line search): 0 when that trial became the iterate."""
        ws = self._ws
        if self.is_feasible or self.iter == 0 or self._accepted:   # _accepted: the previous search's outcome
            return 0.0
        p = self.problem
        dx = np.asarray(self._difference(ws.xs_try, ws.xs))   # xs ⊖ xs_try, (ndx, T+1)
        Vxx = np.asarray(ws.back["Vxx"]).reshape(p.ndx, p.ndx, p.T + 1, order="F")
        return float(-np.einsum("it,ijt,jt->", np.asarray(ws.fs), Vxx, dx))

    # ---- the line search's acceptance test (Crocoddyl's SolverIntro::solve) ---------------------------
    def _accept(self, alpha: float) -> bool:
        o = self.options
        self.dVexp = alpha * (self.d[0] + 0.5 * alpha * self.d[1])
        if not np.isfinite(self.hfeas_try):
            return False
        dfeas = self.hfeas - self.hfeas_try
        dPhi = self.dV + self.upsilon * dfeas
        dPhiexp = self.dVexp + alpha * self.upsilon * dfeas
        if dPhiexp >= 0:
            return abs(self.d[0]) < o.th_grad or dPhi > o.th_acceptstep * dPhiexp
        return self.dV > o.th_acceptnegstep * self.dVexp

    def forward_pass(self, alpha: float) -> bool:
        """FDDP's rollout and, when it succeeds, the trial's ``‖h‖∞`` (``hfeas_try``: Crocoddyl's ``tryStep``)."""
        ok = super().forward_pass(alpha)
        if ok:
            self.hfeas_try = self._try_feasibility()
        return ok

    def _take_trial(self) -> None:
        super()._take_trial()
        self.hfeas = self.hfeas_try
        self.merit = self.cost + self.upsilon * self.hfeas

    # ---- main loop ------------------------------------------------------------------------------
    def _solve(self, maxiter: int, preg: float, is_feasible: bool) -> SolveResult:
        o = self.options
        self._start(preg, is_feasible)
        if o.zero_upsilon:
            self.upsilon = 0.0
        if maxiter == 0:
            return self._finish(SolverStatus.MAX_ITER if self.calc_diff() else SolverStatus.NON_FINITE)
        recalc = True
        while self.iter < maxiter:
            failed = self._compute_direction(recalc)
            if failed is not None:
                return self._finish(failed)
            self._update_expected_improvement()
            self._dv = self._dv_of_last_trial()
            self._expected_improvement()
            if self.hfeas != 0 and self.iter != 0:
                self.upsilon = max(self.upsilon, (self.d[0] + 0.5 * self.d[1]) / ((1 - o.rho) * self.hfeas))
            self._accepted = False
            self.steplength = self._line_search.search(self._trial)
            recalc = self._accepted
            self.stop = max(self.hfeas, abs(self.d[0] + 0.5 * self.d[1]))
            for cb in self.callbacks:
                cb(self)
            if self.steplength > o.th_stepdec and self.dV >= 0:
                self._decrease_regularization()
            if self.steplength <= o.th_stepinc or abs(self.d[1]) <= o.th_feas:
                if self.preg == o.reg_max:
                    return self._finish(SolverStatus.REG_MAX)
                self._increase_regularization()
            if self.is_feasible and self.stop < o.th_stop:
                return self._finish(SolverStatus.CONVERGED)
            self.iter += 1
        return self._finish(SolverStatus.MAX_ITER)

    def _finish(self, status: SolverStatus) -> SolveResult:
        res = super()._finish(status)
        res.constraint_violation = self.hfeas
        return res
