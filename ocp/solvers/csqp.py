r"""A constrained SQP with stagewise ADMM QPs (``SolverCSQP``): the algorithm of mim-solvers 0.3's ``SolverCSQP``
(Jordana et al., "Structure-Exploiting SQP for MPC", T-RO 2025) over crocas' action models, option for option,
its QPs on a backend (:mod:`crocas.ocp.backend.reference.stagewise_qp`, the compiled C beside it)."""

from __future__ import annotations

import numbers
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..actions.numeric import numeric_errors
from ..backend.steps import state_functions
from ..backend import BackwardError, make_backend, make_constraint_pass, make_stagewise_qp, resolve_backend
from ..problem import ShootingProblem
from ..validation import integer, real
from .base import SolveResult, SolverStatus, WorkspaceViews, check_callbacks, solver_options, stacked_warm_start
from .linesearch import check_alphas


@dataclass
class CSQPOptions:
    """Every setting of :class:`SolverCSQP`; the defaults and names are mim-solvers 0.3's.

    Attributes
    ----------
    termination_tol
        stop when the KKT residual (see :class:`SolverCSQP`) is at or below it.
    max_qp_iters
        ADMM iterations per QP.
    eps_abs, eps_rel
        the QP's absolute and relative tolerances on its primal and dual residuals.
    rho_sparse
        the initial ADMM penalty ``ρ`` (each solve starts from it).
    rho_min, rho_max
        bounds of the adapted ``ρ`` (``rho_min`` is also the penalty of rows bounded on neither side).
    rho_update_interval
        every this many ADMM iterations: new factors, the residuals checked, ``ρ`` adapted.
    adaptive_rho_tolerance
        ``ρ`` changes when the estimate differs from it by more than this factor.
    sigma
        the proximal weight ``σ`` of the ADMM subproblem.
    alpha
        ADMM over-relaxation, in (0, 2).
    equality_qp_initial_guess
        start each QP's ADMM from the QP without its constraint rows.
    reset_y, reset_rho
        zero the duals / reset ``ρ`` at every QP (else the duals warm-start the next QP and ``ρ`` carries over).
    update_rho_with_heuristic
        OSQP's residuals in the row space (else mim-solvers' default: projected by ``Gᵀ``).
    use_filter_line_search
        the filter line search (accept a step that lowers the cost, the gaps or the violation against the
        last ``filter_size`` iterates); else the merit function ``cost + μ_dyn·‖gaps‖₁ + μ_con·‖violation‖₁``
        (``mu_dynamic`` or ``mu_constraint`` < 0: ``lag_mul_inf_norm_coef · ‖(λ, y)‖∞`` as both weights).
    filter_size, mu_dynamic, mu_constraint, lag_mul_inf_norm_coef
        of the line search, as above.
    alphas
        step lengths tried, in order.
    remove_reg
        no regularisation (``preg = dreg = 0``); a QP whose ``Quu`` is not positive definite then ends the
        solve (status ``REG_MAX``).
    reg_min, reg_max, reg_incfactor, reg_decfactor
        Crocoddyl's regularisation of the sweeps (``Quu + μI``, ``Vxx + μI``; more after a failed
        factorisation, less after an accepted step).
    backend
        ``"compiled"``, ``"interpreted"``, ``"reference"`` or None, as :class:`~crocas.ocp.SolverOptions`.
    nthreads
        threads of the node derivatives.
    """

    termination_tol: float = 1e-6
    max_qp_iters: int = 1000
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    rho_sparse: float = 1e-1
    rho_min: float = 1e-6
    rho_max: float = 1e3
    rho_update_interval: int = 25
    adaptive_rho_tolerance: float = 5.0
    sigma: float = 1e-6
    alpha: float = 1.6
    equality_qp_initial_guess: bool = True
    reset_y: bool = False
    reset_rho: bool = False
    update_rho_with_heuristic: bool = False
    use_filter_line_search: bool = True
    filter_size: int = 1
    mu_dynamic: float = 10.0
    mu_constraint: float = 10.0
    lag_mul_inf_norm_coef: float = 10.0
    alphas: tuple[float, ...] = field(default_factory=lambda: tuple(2.0**-n for n in range(10)))
    remove_reg: bool = False
    reg_min: float = 1e-9
    reg_max: float = 1e9
    reg_incfactor: float = 10.0
    reg_decfactor: float = 10.0
    backend: str | None = None
    nthreads: int = 1

    def __post_init__(self) -> None:
        positive = ("termination_tol", "rho_sparse", "rho_min", "rho_max", "adaptive_rho_tolerance", "reg_min", "reg_max",
                    "reg_incfactor", "reg_decfactor")
        for name in positive + ("eps_abs", "eps_rel", "sigma", "alpha", "mu_dynamic", "mu_constraint", "lag_mul_inf_norm_coef"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not np.isfinite(v):
                raise ValueError(f"{name}: expected a finite number, got {v!r} ({type(v).__name__})")
            if name in positive and not v > 0:
                raise ValueError(f"{name}: expected a number > 0, got {v!r}")
            setattr(self, name, float(v))
        for name in ("eps_abs", "eps_rel", "sigma", "lag_mul_inf_norm_coef"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected a number >= 0, got {getattr(self, name)!r}")
        if not 0 < self.alpha < 2:
            raise ValueError(f"alpha: expected an over-relaxation in (0, 2), got {self.alpha!r}")
        if self.eps_abs == 0 and self.eps_rel == 0:
            raise ValueError("eps_abs, eps_rel: expected at least one QP tolerance > 0, got both 0")
        if self.rho_min > self.rho_max or not self.rho_min <= self.rho_sparse <= self.rho_max:
            raise ValueError(f"rho_min, rho_sparse, rho_max: expected rho_min <= rho_sparse <= rho_max, got "
                             f"{self.rho_min}, {self.rho_sparse}, {self.rho_max}")
        if self.adaptive_rho_tolerance < 1:
            raise ValueError(f"adaptive_rho_tolerance: expected a factor >= 1, got {self.adaptive_rho_tolerance!r}")
        if self.reg_min > self.reg_max:
            raise ValueError(f"reg_min, reg_max: expected reg_min <= reg_max, got {self.reg_min} > {self.reg_max}")
        if self.reg_incfactor <= 1 or self.reg_decfactor <= 1:
            raise ValueError(f"reg_incfactor, reg_decfactor: expected factors > 1, got {self.reg_incfactor}, {self.reg_decfactor}")
        self.max_qp_iters = integer(self.max_qp_iters, "max_qp_iters", 1, 10**7)
        self.rho_update_interval = integer(self.rho_update_interval, "rho_update_interval", 1, 10**7)
        self.filter_size = integer(self.filter_size, "filter_size", 1, 10**4)
        self.nthreads = integer(self.nthreads, "nthreads", 1, 256)
        for name in ("equality_qp_initial_guess", "reset_y", "reset_rho", "update_rho_with_heuristic", "use_filter_line_search",
                     "remove_reg"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")
            setattr(self, name, bool(getattr(self, name)))
        if self.backend is not None and self.backend not in ("compiled", "interpreted", "reference"):
            raise ValueError(f"backend: expected 'compiled', 'interpreted', 'reference' or None, got {self.backend!r}")
        self.alphas = check_alphas(self.alphas)


def _column_maps(problem):
    """``(X, D) -> X ⊕ D`` and ``(X, Y) -> Y ⊖ X``, column by column over T + 1 columns (sums and differences on
    vector states)."""
    if problem.state.is_vector:
        return np.add, lambda X, Y: Y - X
    integrate, difference = (f.map(problem.T + 1) for f in state_functions(problem.state))
    return (lambda X, D: np.asarray(integrate(X, D), order="F")), (lambda X, Y: np.asarray(difference(X, Y)))


class SolverCSQP(WorkspaceViews):
    r"""Multiple-shooting SQP for a :class:`~crocas.ocp.ShootingProblem` whose models declare path constraints
    ``g_lb ≤ g(x, u) ≤ g_ub`` (equalities as ``lb = ub``; on running and terminal nodes) and control boxes
    ``u_lb ≤ u ≤ u_ub``: every one of them is enforced.

    Each iteration: the node derivatives and constraint rows at the iterate (:mod:`crocas.ocp.backend.constraints`),
    the stagewise QP in ``(δx, δu)`` by ADMM whose iterations are Riccati sweeps
    (:mod:`crocas.ocp.backend.reference.stagewise_qp`), the KKT residual, then a line search on
    ``xₜ ⊕ αδxₜ, uₜ + αδuₜ`` (the filter, or the merit function). It stops when

    ``KKT = max(‖∇ₓL‖∞, ‖∇ᵤL‖∞, ‖fs‖∞, ‖violation‖₁) ≤ termination_tol``,

    ``L = Σ ℓₜ + λₜ₊₁ᵀ(fₜ ⊖ xₜ₊₁) + yₜᵀ cₜ`` (the multipliers of the QP: ``λₜ = Vxₜ + Vxxₜ δxₜ`` of the dynamics,
    ``y`` of the rows). Iterates, ADMM iteration counts and statuses are mim-solvers 0.3's (``iter`` counts
    accepted steps; it is tested against it). What differs, and why:

    - **multipliers**: ``lag_mul`` (T+1, ndx) — ``λ₀`` is the multiplier of ``x₀ = x0`` — and ``y`` per node
      for every row of every node, running, node 0 and terminal, split into the path constraints
      (``multipliers``) and the control box (``box_multipliers``);
    - **node 0**: rows of node 0 that depend on the state only are fixed by ``x0``; if ``x0`` violates one,
      the solve ends at once with status ``INFEASIBLE`` instead of iterating on a QP it cannot satisfy;
    - **control boxes** are rows of the QP like the path constraints (mim-solvers needs them declared as
      constraint residuals).

    Attributes: ``xs, us, cost, iter, KKT, qp_iters`` (of the last QP), ``gap_norm``, ``constraint_norm`` (1-norms),
    ``merit``, ``preg``, ``steplength``, ``status``.
    """

    def __init__(self, problem: ShootingProblem, callbacks: Sequence = (), options: CSQPOptions | None = None, **kwargs):
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        self.problem = problem
        self.options = o = solver_options("SolverCSQP", CSQPOptions, CSQPOptions(), options, kwargs)
        self.callbacks = check_callbacks(callbacks)
        from ..callbacks import CallbackLogger, CallbackVerbose

        for i, cb in enumerate(self.callbacks):
            if isinstance(cb, (CallbackVerbose, CallbackLogger)):
                raise ValueError(f"callbacks[{i}]: {type(cb).__name__} reads the DDP solvers' attributes (d, dV, ...); "
                                 f"for SolverCSQP use ocp.CallbackVerboseCSQP() or a callable cb(solver)")
        name = resolve_backend(o.backend, None, problem)
        self.backend = make_backend(name, problem, nthreads=o.nthreads)
        #: the constraint rows of every node (:mod:`crocas.ocp.backend.constraints`)
        self.constraints = make_constraint_pass(name, problem)
        self._qp = make_stagewise_qp(name, problem, self.constraints.nc, o)
        self._integrate, self._difference = _column_maps(problem)
        self.cost = self.KKT = self.merit = self.gap_norm = self.constraint_norm = float("nan")
        self.iter, self.qp_iters, self.preg, self.steplength = 0, 0, o.reg_min, 1.0
        self.status: SolverStatus | None = None

    @property
    def rho(self) -> float:
        """The ADMM penalty ``ρ`` (after the last QP)."""
        return self._qp.rho

    # ---- results (xs, us: WorkspaceViews) --------------------------------------------------------
    @property
    def lag_mul(self) -> list[np.ndarray]:
        """The dynamics multipliers ``λ₀ … λ_T`` (ndx each) of ``L = Σℓ + λ₀ᵀ(x0 ⊖ x₀) + Σλₜ₊₁ᵀ(fₜ ⊖ xₜ₊₁) + Σyᵀc``:
        ``λ₀ = Lx₀ + Fx₀ᵀλ₁ + Gx₀ᵀy₀`` is the initial condition's (the derivative of the optimal cost with respect
        to x0). mim-solvers' ``lag_mul[0]`` leaves out node 0's rows, ``Gx₀ᵀy₀``; the KKT test uses its value."""
        lam = self._lag_mul.copy()
        n = self.problem.ndx
        lam[:, 0] += self.constraints.outputs["Gx"][:, :n].T @ self._qp.y[:, 0]
        return list(lam.T)

    def _rows(self, t: int) -> tuple[int, int]:
        m = self.problem.running_models[t] if t < self.problem.T else self.problem.terminal_model
        return m.ng, int(self.constraints.real[:, t].sum())

    @property
    def multipliers(self) -> list[np.ndarray]:
        """Per node (T+1), the multipliers of its path constraints (``ng``): > 0 where an upper bound is
        active, < 0 where a lower one is, 0 where none is (the convention of ``L = … + yᵀc``)."""
        return [self._qp.y[: self._rows(t)[0], t].copy() for t in range(self.problem.T + 1)]

    @property
    def box_multipliers(self) -> list[np.ndarray]:
        """Per running node, the multipliers of its bounded controls (the rows after its path constraints)."""
        return [self._qp.y[slice(*self._rows(t)), t].copy() for t in range(self.problem.T)]

    def reset_duals(self) -> None:
        """Zero the constraint multipliers (and the QP's remembered step): the next solve starts cold."""
        qp = self._qp
        qp.y[:], qp.dx[:], qp.du[:] = 0.0, 0.0, 0.0

    def shift_duals(self, nodes: float) -> None:
        """Move the constraint multipliers on by ``nodes`` (an MPC step: rounded to whole nodes; a fraction
        below ½ keeps them in place): running node ``t`` takes node ``t + nodes``'s where both have the same
        rows (bounds), else 0; the last running nodes and the terminal node keep theirs."""
        n = int(np.floor(float(nodes) + 0.5))
        if n <= 0:
            return
        y, c, T = self._qp.y, self.constraints, self.problem.T
        if n >= T:
            return
        same = np.all((c.lb[:, : T - n] == c.lb[:, n:T]) & (c.ub[:, : T - n] == c.ub[:, n:T]), axis=0)
        y[:, : T - n] = np.where(same, y[:, n:T], 0.0)

    @property
    def K(self) -> list[np.ndarray]:
        """The feedback gains of the last QP's sweep (T matrices (nu, ndx); the ADMM subproblem's, σ and ρ
        terms included): ``u ≈ us₀ − K₀ (x ⊖ xs₀)`` near the solution."""
        n = self.problem.ndx
        return [self._qp.K[:, t * n : (t + 1) * n].copy() for t in range(self.problem.T)]

    # ---- the algorithm --------------------------------------------------------------------------
    def _evaluate(self) -> bool:
        """Derivatives, gaps and rows at the workspace's iterate; cost, gap and violation norms (mim-solvers'
        ``calc``: 1-norms of the gaps after node 0 and of the violations)."""
        ws = self._ws
        with numeric_errors(self.problem, ws.xs):
            ok = self.backend.derivatives()
            rows = self.constraints.call(ws.xs, ws.us)
        self.cost = ws.cost
        self.gap_norm = float(np.abs(ws.fs[:, 1:]).sum())
        self.constraint_norm = self.constraints.violation()[0]
        return ok and bool(np.isfinite(rows["g"]).all() and np.isfinite(rows["Gx"]).all() and np.isfinite(rows["Gu"]).all())

    def _direction(self) -> bool:
        """The QP at the current iterate, with more regularisation while a sweep fails; False at ``reg_max``."""
        o, ws, c = self.options, self._ws, self.constraints
        while True:
            try:
                self.qp_iters = self._qp.solve(ws.deriv, ws.fs, c.outputs, c.lb, c.ub, self.preg, self.preg)
                return True
            except BackwardError:
                if o.remove_reg:
                    return False
                # from init_reg = 0 the first increase goes to reg_min (mim-solvers would stay at 0 for ever)
                self.preg = min(max(self.preg * o.reg_incfactor, o.reg_min), o.reg_max)
                if self.preg >= o.reg_max:
                    return False

    def _kkt(self) -> None:
        """``λ`` and the KKT residual of the last QP (mim-solvers' ``checkKKTConditions``)."""
        ws, c = self._ws, self.constraints
        self.KKT = max(self._qp.kkt(ws.deriv, ws.fs, c.outputs, self._lag_mul), self.constraint_norm)

    def _merit(self, cost: float, gaps: float, violation: float) -> float:
        o = self.options
        if o.mu_dynamic < 0 or o.mu_constraint < 0:
            return cost + o.lag_mul_inf_norm_coef * self._lag_inf * (gaps + violation)
        return cost + o.mu_dynamic * gaps + o.mu_constraint * violation

    def _x0_violations(self) -> list[str]:
        """Node 0's rows that ``x0`` fixes (no structural dependence on ``u``) and violates: their names."""
        c, rows = self.constraints, self.constraints.outputs
        m0 = self.problem.running_models[0]
        if not m0.ng:
            return []
        sp = m0.constraint_diff_fn.sparsity_out("Gu")
        state_only = np.ones(m0.ng, bool)
        state_only[np.unique(np.asarray(sp.row(), dtype=int))] = False
        g = rows["g"][: m0.ng, 0]
        bad = state_only & ((g < c.lb[: m0.ng, 0] - self.options.termination_tol) |
                            (g > c.ub[: m0.ng, 0] + self.options.termination_tol))
        if not bad.any():
            return []
        names, start = [], 0
        for item in m0.constraints.items:
            stop = start + item.residual.nr
            if bad[start:stop].any():
                names.append(item.name)
            start = stop
        return names

    def solve(self, xs_init=None, us_init=None, maxiter: int = 100, is_feasible: bool = False,
              init_reg: float | None = None) -> SolveResult:
        """Solve from the warm start ``(xs_init, us_init)`` (as :meth:`~crocas.ocp.SolverDDP.solve`; ``xs[0]`` is
        set to ``x0``; ``is_feasible`` is accepted and ignored, as mim-solvers does). ``init_reg``: the initial
        regularisation (default ``reg_min``). The constraint multipliers ``y`` of the previous solve warm-start
        this one's first QP, as mim-solvers' (:meth:`reset_duals` zeroes them; :class:`~crocas.ocp.MPC`
        shifts them with the nodes); ``ρ`` starts again from ``rho_sparse``."""
        maxiter = integer(maxiter, "maxiter", 0)
        o, p, ws, qp, c = self.options, self.problem, self._ws, self._qp, self.constraints
        preg = o.reg_min if init_reg is None else real(init_reg, "init_reg")
        if np.isnan(preg):
            preg = o.reg_min
        if not (np.isfinite(preg) and 0 <= preg <= o.reg_max):
            raise ValueError(f"init_reg: expected None, NaN or a number in [0, reg_max = {o.reg_max:g}], got {init_reg!r}")
        X, U = stacked_warm_start(p, xs_init, us_init)
        X[:, 0] = p.x0
        ws.set_iterate(X, U)
        self.preg = 0.0 if o.remove_reg else preg
        self.iter, self.qp_iters, self.steplength, self.KKT = 0, 0, 1.0, float("inf")
        self._lag_mul = np.zeros((p.ndx, p.T + 1), order="F")
        qp.reset_rho(c.lb, c.ub)   # the duals y (and the QP's last step) carry over from the previous solve, as mim-solvers'
        qp.dxt[:] = 0.0
        filt = deque(maxlen=o.filter_size)
        if not self._evaluate():
            return self._finish(SolverStatus.NON_FINITE)
        bad = self._x0_violations()
        if bad:
            return self._finish(SolverStatus.INFEASIBLE, f"x0 violates node 0's state constraints {bad}")
        if maxiter == 0:
            return self._finish(SolverStatus.MAX_ITER)
        for self.iter in range(maxiter):
            # the iterate's derivatives and rows: evaluated before the loop, then by the accepted trial
            if not self._direction():
                return self._finish(SolverStatus.REG_MAX, "no positive-definite Quu in the QP's sweep up to reg_max")
            self._kkt()
            if o.mu_dynamic < 0 or o.mu_constraint < 0:
                self._lag_inf = max(np.abs(self._lag_mul).max(initial=0.0), np.abs(qp.y).max(initial=0.0))
            self.merit = self._merit(self.cost, self.gap_norm, self.constraint_norm)
            for cb in self.callbacks:
                cb(self)
            if self.KKT <= o.termination_tol:
                return self._finish(SolverStatus.CONVERGED)
            filt.append((self.cost, self.gap_norm, self.constraint_norm))
            if not self._line_search(filt, values_only=self.iter == maxiter - 1):
                return self._finish(SolverStatus.FAILED, "no step length was accepted by the line search")
            if not o.remove_reg:   # after every accepted step, as mim-solvers (its th_stepdec test reads a step
                # length CSQP never updates, so its increase branch never runs)
                self.preg = max(self.preg / o.reg_decfactor, o.reg_min)
        self.iter = maxiter
        return self._finish(SolverStatus.MAX_ITER)

    def _line_search(self, filt: deque, values_only: bool = False) -> bool:
        """Try ``α`` in ``alphas``; the accepted trial becomes the iterate with its derivatives and rows
        already evaluated (the next iteration's) — only its values (cost, gaps, rows) when ``values_only`` (the
        last iteration: no QP follows, as mim-solvers' ``tryStep``); False, iterate and evaluation restored, if
        none is."""
        o, ws, qp = self.options, self._ws, self._qp
        X, U = ws.xs, ws.us
        integrate = self._integrate
        count = min(o.filter_size, self.iter + 1)
        for alpha in o.alphas:
            Xt = integrate(X, alpha * qp.dx)
            Xt[:, 0] = X[:, 0]
            ws.set_iterate(Xt, U + alpha * qp.du)
            if values_only:
                if not self._evaluate_values():
                    continue
            elif not self._evaluate():
                continue
            if not np.isfinite(self.cost) or abs(self.cost) >= 1e30:
                continue
            self.steplength = alpha
            if o.use_filter_line_search:
                recent = list(filt)[-count:]
                worse = any(c0 <= self.cost and g0 <= self.gap_norm and v0 <= self.constraint_norm for c0, g0, v0 in recent)
                if not worse:
                    return True
            elif self.merit > self._merit(self.cost, self.gap_norm, self.constraint_norm):
                return True
        ws.set_iterate(X, U)
        self._evaluate()
        return False

    def _evaluate_values(self) -> bool:
        """Cost, gaps ``fs`` and rows at the workspace's iterate, without derivatives (the derivative arrays keep the
        previous iterate's: nothing reads them before the next :meth:`_evaluate`)."""
        ws, c = self._ws, self.constraints
        with numeric_errors(self.problem, ws.xs):
            cost = c.values(ws.xs, ws.us)
        fs = ws.fs
        fs[:] = self._difference(ws.xs, c.xnext)
        ws.cost = self.cost = cost
        ws.ffeas = float(np.abs(fs).max(initial=0.0))
        self.gap_norm = float(np.abs(fs[:, 1:]).sum())
        self.constraint_norm = c.violation()[0]
        return bool(np.isfinite(cost) and np.isfinite(fs).all() and np.isfinite(c.outputs["g"]).all())

    def _finish(self, status: SolverStatus, message: str = "") -> SolveResult:
        self.status = status
        p, ws = self.problem, self._ws
        X, U = ws.xs, ws.us
        viol = max(float(np.abs(ws.fs).max(initial=0.0)), self.constraints.violation()[1])
        return SolveResult(status=status, iterations=self.iter, cost=self.cost, stop=self.KKT, xs=lambda: X.T.copy(),
                           us=lambda: p.controls(U), is_feasible=viol <= self.options.termination_tol, message=message,
                           constraint_violation=viol)
