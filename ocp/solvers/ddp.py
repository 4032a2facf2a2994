"""Differential Dynamic Programming with Crocoddyl 3.2's semantics (``SolverDDP``): the algorithm only — the
phases run on a backend (:mod:`crocas.ocp.backend`), the step lengths come from a line search
(:mod:`~crocas.ocp.solvers.linesearch`)."""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from ..validation import integer, real
from ..actions.numeric import numeric_errors
from ..backend import Backend, make_backend, resolve_backend
from ..problem import ShootingProblem
from .base import SolveResult, SolverOptions, SolverStatus, WorkspaceViews, check_callbacks, solver_options, stacked_warm_start
from .linesearch import Trial


class SolverDDP(WorkspaceViews):
    r"""DDP on a :class:`~crocas.ocp.ShootingProblem`.

    Each iteration: node derivatives (one pass over the horizon), the Riccati backward pass (retried with
    more regularisation while some ``Quu`` is not positive definite), then a line search over step lengths
    (one rollout per trial). The phases run on :attr:`backend` (``SolverOptions.backend``: compiled C by
    default) in place on its workspace; the per-node lists (``xs, us, K, k, Vx, Vxx, fs, Qx, Qu, Qxx, Qxu,
    Quu``) are copies made on access.

    Attributes follow Crocoddyl: ``cost, stop, iter, preg, steplength, d`` (expected improvement
    ``[d₀, d₁]``, ``ΔV_exp(α) = α(d₀ + ½αd₁)``), ``dV, dVexp, ffeas, is_feasible``.
    """

    #: What this solver enforces: "control_limits" (box on u) and/or "path_constraints".
    ENFORCES: tuple[str, ...] = ()
    #: The backward-pass variants of the backend this solver uses (:data:`crocas.ocp.backend.VARIANTS`).
    BACKWARD: tuple[str, ...] = ("riccati",)
    #: The options dataclass this solver takes.
    OPTIONS: type = SolverOptions

    @classmethod
    def default_options(cls) -> SolverOptions:
        """This solver's defaults (Crocoddyl's, per solver)."""
        return SolverOptions()

    def __init__(self, problem: ShootingProblem, callbacks: Sequence = (), options: SolverOptions | None = None, **kwargs):
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        self.problem = problem
        self.options = solver_options(type(self).__name__, self.OPTIONS, self.default_options(), options, kwargs)
        self.callbacks = check_callbacks(callbacks)
        self._warn_unenforced()
        o = self.options
        name = resolve_backend(o.backend, o.codegen, problem)
        if o.nthreads > 1 and problem.has_callbacks:
            raise ValueError(f"nthreads: expected 1 for a problem with numeric (callback) action models (Python "
                             f"callbacks run under the interpreter lock), got {o.nthreads}")
        #: The phases of an iteration over the horizon (:class:`crocas.ocp.backend.Backend`).
        self.backend: Backend = make_backend(name, problem, clamp="control_limits" in self.ENFORCES, nthreads=o.nthreads,
                                             boxqp=o.boxqp, variants=self.BACKWARD)
        self._line_search = o.search()
        self.cost = self.stop = self.dV = self.dVexp = self.ffeas = 0.0
        self.cost_try = float("nan")
        self._accepted = False
        self.d = np.zeros(2)
        self.iter = 0
        self.preg = o.reg_min
        self.steplength = 1.0
        self.is_feasible = self.was_feasible = False
        self.status: SolverStatus | None = None

    @property
    def codegen(self) -> bool:
        """Whether the phases run from compiled C (``backend.name == "compiled"``)."""
        return self.backend.name == "compiled"

    def _warn_unenforced(self) -> None:
        models = self.problem.running_models + [self.problem.terminal_model]
        ignored = []
        if "control_limits" not in self.ENFORCES and any(m.has_control_limits for m in self.problem.running_models):
            ignored.append("control limits (u_bounds)")
        if "path_constraints" not in self.ENFORCES and any(m.ng for m in models):
            names = sorted({it.name for m in models for it in m.constraints.items})
            ignored.append(f"path constraints {names}")
        if ignored:
            warnings.warn(
                f"{type(self).__name__} does not enforce the {' and '.join(ignored)} of this problem: they are ignored "
                "(SolverBoxFDDP/SolverBoxDDP enforce control limits, SolverIpopt every constraint)",
                UserWarning, stacklevel=3,
            )

    # ---- NumPy views (xs, us: WorkspaceViews) -------------------------------------------------
    @property
    def fs(self) -> list[np.ndarray]:
        return list(np.asarray(self._ws.fs).T.copy())

    def _blocks(self, key: str, width: int, vectors: bool = False) -> list[np.ndarray]:
        """Split a stacked backward-pass output into per-node blocks of ``width`` columns."""
        back = self._ws.back
        if key not in back:
            raise AttributeError(f"{key} is available after the first backward pass")
        M = np.asarray(back[key])
        p = self.problem
        n = p.T + 1 if key in ("Vx", "Vxx") else p.T
        blocks = [M[:, i * width : (i + 1) * width].copy() for i in range(n)]
        if not p.uniform_nu:   # the stacked layout is padded: each node's own controls
            rows = key in ("K", "k", "Qu", "Quu")
            cols = key in ("Qxu", "Quu")
            blocks = [b[: p.nus[i]] if rows else b for i, b in enumerate(blocks)]
            blocks = [b[:, : p.nus[i]] if cols else b for i, b in enumerate(blocks)]
        return [b.reshape(-1) for b in blocks] if vectors else blocks

    Vx = property(lambda self: self._blocks("Vx", 1, True), doc="Value gradients, T+1 vectors (ndx,).")
    Vxx = property(lambda self: self._blocks("Vxx", self.problem.ndx), doc="Value Hessians, T+1 (ndx, ndx).")
    K = property(lambda self: self._blocks("K", self.problem.ndx), doc="Feedback gains, T matrices (nu, ndx).")
    k = property(lambda self: self._blocks("k", 1, True), doc="Feed-forward terms, T vectors (nu,).")
    Qx = property(lambda self: self._blocks("Qx", 1, True), doc="T vectors (ndx,).")
    Qu = property(lambda self: self._blocks("Qu", 1, True), doc="T vectors (nu,).")
    Qxx = property(lambda self: self._blocks("Qxx", self.problem.ndx), doc="T matrices (ndx, ndx).")
    Qxu = property(lambda self: self._blocks("Qxu", self.problem.nu), doc="T matrices (ndx, nu).")
    Quu = property(lambda self: self._blocks("Quu", self.problem.nu), doc="T matrices (nu, nu).")

    # ---- the iterate ----------------------------------------------------------------------------
    def set_candidate(self, xs=None, us=None, is_feasible: bool = False) -> None:
        """Set the iterate (Crocoddyl's ``setCandidate``) for the phase methods :meth:`calc_diff`,
        :meth:`backward_pass`, :meth:`forward_pass`: sequences or arrays of shapes (T+1, nx) and (T, nu),
        DMs stacked (nx, T+1), (nu, T), or None (``state.zero()`` everywhere, zero controls); copied and
        checked finite. ``is_feasible``: ``xs`` is the rollout of ``us`` from x0. (:meth:`solve` sets its
        warm start this way.)"""
        self.is_feasible = bool(is_feasible)
        X, U = stacked_warm_start(self.problem, xs, us)
        self._ws.set_iterate(X, U)

    # ---- phases (public like Crocoddyl's calcDiff / backwardPass / forwardPass) -----------------
    def calc_diff(self) -> bool:
        """Derivatives of every node at the current iterate and the gaps ``fs``; sets ``cost`` and
        ``ffeas``. Returns False if anything is not finite."""
        with numeric_errors(self.problem, self._ws.xs):
            ok = self.backend.derivatives()
        self.cost, self.ffeas = self._ws.cost, self._ws.ffeas
        return ok

    def _backward_variant(self) -> str:
        """Which backward pass this iteration runs (DDP: the Riccati recursion)."""
        return "riccati"

    def backward_pass(self) -> bool:
        """The backward pass at regularisation ``preg``. Returns False, and keeps the previous gains, when
        some ``Quu`` is not positive definite or a value is not finite."""
        return self.backend.backward(self._backward_variant(), self.preg, not self.is_feasible)

    def forward_pass(self, alpha: float) -> bool:
        """Roll out with step ``alpha``; sets ``cost_try`` and returns False if it is not finite."""
        with numeric_errors(self.problem):
            ok = self.backend.forward(alpha, self._rollout_from_x0(alpha), not self.is_feasible)
        self.cost_try, self._dv = self._ws.cost_try, self._ws.dv
        return ok

    def _increase_regularization(self) -> None:
        self.preg = min(self.preg * self.options.reg_incfactor, self.options.reg_max)

    def _decrease_regularization(self) -> None:
        self.preg = max(self.preg / self.options.reg_decfactor, self.options.reg_min)

    # ---- algorithm-specific hooks (DDP) ---------------------------------------------------------
    def _rollout_from_x0(self, alpha: float) -> bool:
        """DDP always rolls out the true dynamics from x0."""
        return True

    def _update_expected_improvement(self) -> None:
        b = self._ws.back
        self.d = np.array([b["dg_u"].item(), b["dq_u"].item()])

    def _expected_improvement(self) -> None:
        """DDP's expectation does not depend on the trial (computed once per iteration)."""

    def _accept(self, alpha: float) -> bool:
        o = self.options
        self.dVexp = alpha * (self.d[0] + 0.5 * alpha * self.d[1])
        return self.dVexp >= 0 and (abs(self.d[0]) < o.th_grad or not self.is_feasible or self.dV > o.th_acceptstep * self.dVexp)

    def _feasible_after_step(self, alpha: float) -> bool:
        return True

    def _trial(self, alpha: float) -> Trial:
        """One step of the line search: the rollout at ``alpha`` and the acceptance test (an accepted step
        becomes the iterate)."""
        self.steplength = alpha
        if not self.forward_pass(alpha):
            return Trial(False, float("nan"), self.d)
        self.dV = self.cost - self.cost_try
        self._expected_improvement()
        if not self._accept(alpha):
            return Trial(False, self.dV, self.d)
        self.was_feasible = self.is_feasible
        self.is_feasible = self._feasible_after_step(alpha)
        self._take_trial()
        self._accepted = True
        return Trial(True, self.dV, self.d)

    def _take_trial(self) -> None:
        """The accepted trial becomes the iterate (its arrays handed over, its cost the iterate's)."""
        self._ws.accept_trial()
        self.cost = self.cost_try

    # ---- main loop ------------------------------------------------------------------------------
    def solve(
        self,
        xs_init: Sequence[np.ndarray] | np.ndarray | None = None,
        us_init: Sequence[np.ndarray] | np.ndarray | None = None,
        maxiter: int = 100,
        is_feasible: bool = False,
        init_reg: float | None = None,
    ) -> SolveResult:
        """Solve from the warm start ``(xs_init, us_init)`` (defaults: ``state.zero()`` and zeros):
        sequences or arrays of shapes (T+1, nx) and (T, nu), or DMs already stacked (nx, T+1), (nu, T).

        ``is_feasible=True`` declares that ``xs_init`` is the rollout of ``us_init`` from x0.
        ``init_reg`` is the initial regularisation (``None`` or NaN: ``reg_min``, as Crocoddyl).
        Returns a :class:`SolveResult`; the solver's attributes hold the final iterate. With
        ``maxiter=0`` the result is the warm start with its own cost and gaps (``stop`` is NaN:
        no backward pass was made).

        A numeric model (or a callback) that raises inside the solve ends it with a
        :class:`~crocas.ocp.ModelEvaluationError` naming the model and the node; the solver
        stays usable for the next ``solve``.
        """
        maxiter = integer(maxiter, "maxiter", 0)
        o = self.options
        preg = o.reg_min if init_reg is None else real(init_reg, "init_reg")
        if np.isnan(preg):
            preg = o.reg_min
        if not (np.isfinite(preg) and 0 < preg <= o.reg_max):
            raise ValueError(f"init_reg: expected None, NaN or a number in (0, reg_max = {o.reg_max:g}], got {init_reg!r}")
        self.set_candidate(xs_init, us_init, is_feasible)
        return self._solve(maxiter, preg, is_feasible)

    def _solve(self, maxiter: int, preg: float, is_feasible: bool) -> SolveResult:
        """:meth:`solve` from the warm start already set (validated arguments)."""
        o = self.options
        self._start(preg, is_feasible)
        if maxiter == 0:
            return self._finish(SolverStatus.MAX_ITER if self.calc_diff() else SolverStatus.NON_FINITE)
        recalc = True
        while self.iter < maxiter:
            failed = self._compute_direction(recalc)
            if failed is not None:
                return self._finish(failed)
            self._update_expected_improvement()
            self._accepted = False
            self.steplength = self._line_search.search(self._trial)
            recalc = self._accepted
            if self.steplength > o.th_stepdec:
                self._decrease_regularization()
            if self.steplength <= o.th_stepinc:
                self._increase_regularization()
                if self.preg == o.reg_max:
                    return self._finish(SolverStatus.REG_MAX)
            self.stop = abs(self.d[0] + 0.5 * self.d[1])
            for cb in self.callbacks:
                cb(self)
            if self.was_feasible and self.stop < o.th_stop:
                return self._finish(SolverStatus.CONVERGED)
            self.iter += 1
        return self._finish(SolverStatus.MAX_ITER)

    def _start(self, preg: float, is_feasible: bool) -> None:
        """A solve's initial state (Crocoddyl's solve preamble): the regularisation, the feasibility of the warm
        start, no gains, no iterate statistics yet."""
        self.is_feasible = bool(is_feasible)
        self.preg = preg
        self.was_feasible = False
        self._ws.back = {}
        self.cost, self.stop, self.dV, self.dVexp, self.steplength = np.nan, np.nan, 0.0, 0.0, 1.0
        self.d = np.zeros(2)
        self.iter = 0
        self._accepted = False
        self._best = None  # (cost, xs, us, is_feasible, iteration) of the lowest-cost iterate visited

    def _compute_direction(self, recalc: bool) -> SolverStatus | None:
        """Crocoddyl's ``computeDirection``: the derivatives at the iterate (when ``recalc``: it changed) and a
        backward pass, retried with more regularisation while it fails. None, or why the solve must stop
        (``NON_FINITE`` derivatives, ``REG_MAX``)."""
        while True:
            if recalc and not self.calc_diff():
                return SolverStatus.NON_FINITE
            if recalc:
                self._remember()
            if self.backward_pass():
                return None
            recalc = False
            self._increase_regularization()
            if self.preg == self.options.reg_max:
                return SolverStatus.REG_MAX

    def sensitivities(self, **kwargs):
        """The sensitivities of the last solution to the problem's parameters and ``x0``, and the adjoint
        gradient of a loss of it (:class:`~crocas.ocp.sensitivities.Sensitivities`; keyword arguments go to
        it). Refused (:class:`~crocas.ocp.sensitivities.SensitivityError`) unless the solve converged; a box
        solver's active bounds stay fixed."""
        from ..sensitivities import Sensitivities

        return Sensitivities.of(self, **kwargs)

    #: A failed or unfinished solve whose last iterate costs more than this many times the best
    #: iterate it visited (at least this much in absolute terms: ``max(|best|, 1)``), or is not
    #: finite, has diverged: it returns the best one instead.
    DIVERGENCE_RATIO = 1e6

    def _remember(self) -> None:
        """Keep the current iterate if it is the cheapest visited (references: iterates are replaced, never written)."""
        if np.isfinite(self.cost) and (self._best is None or self.cost < self._best[0]):
            self._best = (self.cost, self._ws.xs, self._ws.us, self.is_feasible, self.iter)

    def _finish(self, status: SolverStatus) -> SolveResult:
        """The result. A solve that did not converge and whose last iterate diverged (cost above
        ``DIVERGENCE_RATIO`` × max(|best visited|, 1), or not finite) never hands the exploded trajectory
        back as its answer: the solver and the result hold the best iterate visited instead, and
        ``message`` says so (the status is unchanged, as Crocoddyl's)."""
        self.status = status
        message = ""
        best, ws = self._best, self._ws
        if status is not SolverStatus.CONVERGED and best is not None and \
                not (np.isfinite(self.cost) and self.cost <= self.DIVERGENCE_RATIO * max(abs(best[0]), 1.0)):
            message = (f"diverged: the last iterate's cost {self.cost:.3e} is over {self.DIVERGENCE_RATIO:.0e} x the best "
                       f"visited; returned the best iterate (iteration {best[4]}, cost {best[0]:.6g})")
            self.cost, ws.xs, ws.us, self.is_feasible = best[0], best[1], best[2], best[3]
        X, U, controls = ws.xs, ws.us, self.problem.controls   # never written: converted when read
        return SolveResult(
            status=status, iterations=self.iter, cost=self.cost, stop=self.stop,
            xs=lambda: X.T.copy(), us=lambda: controls(U), is_feasible=self.is_feasible,
            message=message,
        )
