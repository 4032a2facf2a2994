"""Differential Dynamic Programming with Crocoddyl 3.2's semantics (``SolverDDP``)."""

from __future__ import annotations

import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

import casadi as ca
import numpy as np

from .._validation import integer, real
from ..actions import ActionModelAbstract
from ..actions.numeric import numeric_errors
from ..codegen import CFLAGS, CFLAGS_LIGHT, compile_batched, compile_object
from ..problem import ShootingProblem
from .base import SolveResult, SolverOptions, SolverStatus, check_callbacks, resolve_codegen
from .buffers import BufferedFunction
from .derivatives_c import CompiledDerivatives
from .kernels import DERIVATIVE_OUTPUTS, backward_function, derivatives_function, forward_function, state_functions
from .riccati_c import backward_external
from .rollout_c import forward_external, forward_steps

#: Share of a problem's nodes (running and terminal) at or below which a model's kernels are compiled
#: with ``codegen.CFLAGS_LIGHT`` (e.g. the touch-down nodes of a gait: 1 node in 108 each).
RARE_NODES = 0.05


def compiled_kernels(problem: ShootingProblem, clamp: bool = False,
                     nthreads: int = 1) -> tuple[CompiledDerivatives, ca.Function, ca.Function]:
    """The derivative pass, backward and forward kernels of ``problem`` from compiled C: each distinct node
    model's ``diff_fn`` (with a loop over any number of nodes, on ``nthreads`` OpenMP threads, writing
    into the stacked arrays: :mod:`~crocas.ocp.solvers.derivatives_c`), the hand-written backward pass
    (:mod:`~crocas.ocp.solvers.riccati_c`, per ``(ndx, nu)``) and the forward pass of
    :mod:`~crocas.ocp.solvers.rollout_c` (per set of models). No library depends on the horizon or on
    the order of the nodes: another T, or the same models rearranged, compiles nothing. Missing
    libraries compile concurrently, one gcc per core, the longest first: the models' derivative kernels
    and the objects of their rollout steps (each its own translation unit, so the forward pass of ten
    contact models is not one 28 s gcc run), then the forward pass is linked from those objects. A model at
    no more than ``RARE_NODES`` of the nodes (a touch-down, the terminal node) is compiled with
    ``CFLAGS_LIGHT``: it takes that share of the run time at most, and a third of the gcc time (a
    library already cached with the other flags is used as it is)."""
    nodes = list({id(n): n for n in [g.node for g in problem.groups] + [problem.terminal_model]}.values())
    # models whose derivative kernels are one graph (same code, other default parameters) compile it once
    same: dict[str, ActionModelAbstract] = {}
    kernel_of = {id(n): same.setdefault(n.diff_fn.serialize(), n) for n in nodes}
    uses = {id(n): 0 for n in same.values()}
    for g in problem.groups:
        uses[id(kernel_of[id(g.node)])] += g.size
    uses[id(kernel_of[id(problem.terminal_model)])] += 1
    steps, distinct, index = forward_steps(problem, clamp)
    step_uses = [0] * len(steps)   # a step serves every model of its structure; the last one is the terminal's
    for g in problem.groups:
        step_uses[index[id(g.node)]] += g.size
    step_uses[-1] += 1
    # (preferred flags, the other ones, whose cached library serves as well: a model compiled once is not
    # compiled again because another problem uses it at a larger or smaller share of its nodes)
    flags = lambda n_uses: (CFLAGS_LIGHT, [CFLAGS]) if n_uses <= RARE_NODES * (problem.T + 1) else (CFLAGS, [CFLAGS_LIGHT])  # noqa: E731
    jobs = [(n.diff_fn.n_instructions(), compile_batched, n.diff_fn, flags(uses[id(n)])) for n in same.values()]
    jobs += [(f.n_instructions(), compile_object, f, flags(u)) for f, u in zip(steps, step_uses)]
    jobs.sort(key=lambda job: -job[0])
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        done = [pool.submit(fn, arg, *fl) for _, fn, arg, fl in jobs]
        gaps = pool.submit(compile_batched, state_functions(problem.state)[1])
        back = pool.submit(backward_external, problem)
        built = {id(arg): job.result() for (_, _, arg, _), job in zip(jobs, done)}
        fwd = pool.submit(forward_external, problem, clamp, (steps, distinct, index), [built[id(f)] for f in steps])
        batched = {id(n): built[id(kernel_of[id(n)].diff_fn)] for n in nodes}
        kernel = lambda n, size: batched[id(n)](size, min(nthreads, size), raw=True)  # noqa: E731
        gap = lambda size: gaps.result()(size, raw=True)  # noqa: E731
        return CompiledDerivatives(problem, kernel, gap, nthreads), back.result(), fwd.result()


class SolverDDP:
    r"""DDP on a :class:`~crocas.ocp.ShootingProblem`.

    Each iteration: node derivatives (one batched call), the Riccati backward pass (one folded
    call, retried with more regularisation while some ``Quu`` is not positive definite), then a
    backtracking line search over ``alphas`` (one folded rollout per trial). Each call evaluates in
    place on persistent NumPy arrays (:mod:`~crocas.ocp.solvers.buffers`: nothing is converted or
    allocated per call); the per-node lists (``xs, us, K, k, Vx, Vxx, fs, Qx, Qu, Qxx, Qxu, Quu``)
    are copies made on access.

    Attributes follow Crocoddyl: ``cost, stop, iter, preg, steplength, d`` (expected improvement
    ``[d₀, d₁]``, ``ΔV_exp(α) = α(d₀ + ½αd₁)``), ``dV, dVexp, ffeas, is_feasible``.
    """

    #: What this solver enforces: "control_limits" (box on u) and/or "path_constraints".
    ENFORCES: tuple[str, ...] = ()
    #: Option defaults that differ from :class:`SolverOptions`' (Crocoddyl's per-solver defaults).
    DEFAULTS: dict = {}

    def __init__(self, problem: ShootingProblem, callbacks: Sequence = (), options: SolverOptions | None = None, **kwargs):
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        if options is not None and kwargs:
            raise ValueError(f"options, {sorted(kwargs)}: give either an options object or keyword options, not both")
        self.problem = problem
        self.options = options if options is not None else SolverOptions(**{**self.DEFAULTS, **kwargs})
        self.callbacks = check_callbacks(callbacks)
        self._warn_unenforced()
        #: Whether the kernels are compiled C (``options.codegen`` resolved, see :class:`SolverOptions`).
        self.codegen = resolve_codegen(self.options.codegen, problem)
        if self.options.nthreads > 1 and problem.has_callbacks:
            raise ValueError(f"nthreads: expected 1 for a problem with numeric (callback) action models (Python "
                             f"callbacks run under the interpreter lock), got {self.options.nthreads}")
        clamp = "control_limits" in self.ENFORCES
        # the phases, evaluated in place: the backward pass reads the derivative pass's output arrays
        # and writes into one of two output sets (a failed pass keeps the previous gains)
        if self.codegen:
            self._ev_diff, f_back, f_fwd = compiled_kernels(problem, clamp, self.options.nthreads)
        else:
            self._ev_diff = BufferedFunction(derivatives_function(problem, nthreads=self.options.nthreads))
            f_back, f_fwd = backward_function(problem), forward_function(problem, clamp)
        self._ev_back, self._ev_fwd = BufferedFunction(f_back), BufferedFunction(f_fwd)
        T, nx, nu = problem.T, problem.nx, problem.nu
        for name in DERIVATIVE_OUTPUTS:
            self._ev_back.bind(name, self._ev_diff.outputs[name])
        self._back_sets = [self._ev_back.outputs, self._ev_back.allocate_outputs()]
        # the iterate: column-major (nx, T+1) and (nu, T) arrays, replaced (never written) by each step
        self._xs, self._us = np.zeros((nx, T + 1), order="F"), np.zeros((nu, T), order="F")
        self._deriv: dict[str, np.ndarray] = {}
        self._back: dict[str, np.ndarray] = {}
        self._fs = np.zeros((problem.ndx, T + 1), order="F")
        self.cost = self.stop = self.dV = self.dVexp = self.ffeas = 0.0
        self.d = np.zeros(2)
        self.iter = 0
        self.preg = self.options.reg_min
        self.steplength = 1.0
        self.is_feasible = self.was_feasible = False
        self.status: SolverStatus | None = None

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

    # ---- NumPy views --------------------------------------------------------------------------
    @property
    def xs(self) -> list[np.ndarray]:
        return list(np.asarray(self._xs).T.copy())

    @property
    def us(self) -> list[np.ndarray]:
        """Controls, T vectors (each node's own size)."""
        return list(self.problem.controls(np.asarray(self._us)))

    @property
    def fs(self) -> list[np.ndarray]:
        return list(np.asarray(self._fs).T.copy())

    def _blocks(self, key: str, width: int, vectors: bool = False) -> list[np.ndarray]:
        """Split a stacked backward-pass output into per-node blocks of ``width`` columns."""
        if key not in self._back:
            raise AttributeError(f"{key} is available after the first backward pass")
        M = np.asarray(self._back[key])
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

    # ---- setup ----------------------------------------------------------------------------------
    def _set_candidate_arrays(self, xs, us) -> None:
        p = self.problem
        if isinstance(xs, ca.DM) and isinstance(us, ca.DM):   # stacked (nx, T+1), (nu, T)
            if xs.shape != (p.nx, p.T + 1) or us.shape != (p.nu, p.T):
                raise ValueError(f"xs_init, us_init: expected DMs of shapes {(p.nx, p.T + 1)} and {(p.nu, p.T)}, "
                                 f"got {xs.shape} and {us.shape}")
            X, U = np.asarray(xs), np.asarray(us)
        else:
            X = np.tile(p.state.zero(), (p.T + 1, 1)) if xs is None or len(xs) == 0 else xs
            U = np.zeros((p.T, p.nu)) if us is None or len(us) == 0 else us
            X, U = p.stack(X, U)
        self._set_stacked(X, U)

    def _set_stacked(self, X: np.ndarray, U: np.ndarray) -> None:
        """The warm start from stacked (nx, T+1) and (nu, T) arrays (copied)."""
        for name, arr in (("xs_init", X), ("us_init", U)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: expected finite values, got NaN or inf entries")
        self._xs, self._us = np.array(X, dtype=float, order="F"), np.array(U, dtype=float, order="F")

    # ---- phases (public like Crocoddyl's calcDiff / backwardPass / forwardPass) -----------------
    def calc_diff(self) -> bool:
        """Derivatives of every node at the current iterate and the gaps ``fs`` (one batched call);
        sets ``cost`` and ``ffeas``. Returns False if anything is not finite."""
        p, ev = self.problem, self._ev_diff
        ev.inputs["xs"][:], ev.inputs["us"][:], ev.inputs["x0"][:, 0], ev.inputs["ps"][:, 0] = self._xs, self._us, p.x0, p.ps_view
        with numeric_errors(p, self._xs):
            out = ev.call()
        self.cost, self.ffeas = out["cost"].item(), out["ffeas"].item()
        self._fs = out["fs"]
        self._deriv = {k: out[k] for k in DERIVATIVE_OUTPUTS}
        return bool(out["finite"].item())

    def _spare(self, sets: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Of two backward-pass output sets, the one the current gains (``_back``) are not in."""
        return sets[1] if self._back is sets[0] else sets[0]

    def backward_pass(self) -> bool:
        """The Riccati recursion at regularisation ``preg`` (one folded call). Returns False, and
        keeps the previous gains, when some ``Quu`` is not positive definite or a value is not finite."""
        ev = self._ev_back
        ev.bind("fs", self._fs)
        ev.inputs["preg"][0, 0], ev.inputs["infeas"][0, 0] = self.preg, 0.0 if self.is_feasible else 1.0
        back = ev.call(into=self._spare(self._back_sets))
        if not back["ok"].item():
            return False
        self._back = back
        return True

    def forward_pass(self, alpha: float) -> bool:
        """Roll out with step ``alpha``; sets ``cost_try`` and returns False if it is not finite."""
        c = 0.0 if self._rollout_from_x0(alpha) else 1.0
        infeas = 0.0 if self.is_feasible else 1.0
        b, p, ev = self._back, self.problem, self._ev_fwd
        for name, value in (("xs", self._xs), ("us", self._us), ("K", b["K"]), ("k", b["k"]), ("fs", self._fs),
                            ("Vxx", b["Vxx"]), ("x0", p.x0), ("ps", p.ps_view)):
            ev.bind(name, value)
        ev.inputs["alpha"][0, 0], ev.inputs["c"][0, 0], ev.inputs["infeas"][0, 0] = alpha, c, infeas
        with numeric_errors(p):
            out = ev.call()
        self._xs_try, self._us_try = out["xs_try"].copy(order="F"), out["us_try"].copy(order="F")
        self.cost_try, self._dv = out["cost"].item(), out["dv"].item()
        return bool(out["finite"].item())

    def _increase_regularization(self) -> None:
        self.preg = min(self.preg * self.options.reg_incfactor, self.options.reg_max)

    def _decrease_regularization(self) -> None:
        self.preg = max(self.preg / self.options.reg_decfactor, self.options.reg_min)

    # ---- algorithm-specific hooks (DDP) ---------------------------------------------------------
    def _rollout_from_x0(self, alpha: float) -> bool:
        """DDP always rolls out the true dynamics from x0."""
        return True

    def _update_expected_improvement(self) -> None:
        self.d = np.array([self._back["dg_u"].item(), self._back["dq_u"].item()])

    def _expected_improvement(self) -> None:
        """DDP's expectation does not depend on the trial (computed once per iteration)."""

    def _accept(self, alpha: float) -> bool:
        o = self.options
        self.dVexp = alpha * (self.d[0] + 0.5 * alpha * self.d[1])
        return self.dVexp >= 0 and (abs(self.d[0]) < o.th_grad or not self.is_feasible or self.dV > o.th_acceptstep * self.dVexp)

    def _feasible_after_step(self, alpha: float) -> bool:
        return True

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
        self._set_candidate_arrays(xs_init, us_init)
        return self._solve(maxiter, preg, is_feasible)

    def _solve(self, maxiter: int, preg: float, is_feasible: bool) -> SolveResult:
        """:meth:`solve` from the warm start already set (validated arguments)."""
        o = self.options
        self.is_feasible = bool(is_feasible)
        self.preg = preg
        self.was_feasible = False
        self._back = {}
        self.cost, self.stop, self.dV, self.dVexp, self.steplength = np.nan, np.nan, 0.0, 0.0, 1.0
        self.d = np.zeros(2)
        recalc = True
        self.iter = 0
        self._best = None  # (cost, xs, us, is_feasible, iteration) of the lowest-cost iterate visited
        if maxiter == 0:
            if not self.calc_diff():
                return self._finish(SolverStatus.NON_FINITE)
            return self._finish(SolverStatus.MAX_ITER)
        while self.iter < maxiter:
            while True:
                if recalc and not self.calc_diff():
                    return self._finish(SolverStatus.NON_FINITE)
                if recalc:
                    self._remember()
                if self.backward_pass():
                    break
                recalc = False
                self._increase_regularization()
                if self.preg == o.reg_max:
                    return self._finish(SolverStatus.REG_MAX)
            self._update_expected_improvement()
            recalc = False
            for alpha in o.alphas:
                self.steplength = alpha
                if not self.forward_pass(alpha):
                    continue
                self.dV = self.cost - self.cost_try
                self._expected_improvement()
                if self._accept(alpha):
                    self.was_feasible = self.is_feasible
                    self.is_feasible = self._feasible_after_step(alpha)
                    self._xs, self._us = self._xs_try, self._us_try
                    self.cost = self.cost_try
                    recalc = True
                    break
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

    #: A failed or unfinished solve whose last iterate costs more than this many times the best
    #: iterate it visited (at least this much in absolute terms: ``max(|best|, 1)``), or is not
    #: finite, has diverged: it returns the best one instead.
    DIVERGENCE_RATIO = 1e6

    def _remember(self) -> None:
        """Keep the current iterate if it is the cheapest visited (references: iterates are replaced, never written)."""
        if np.isfinite(self.cost) and (self._best is None or self.cost < self._best[0]):
            self._best = (self.cost, self._xs, self._us, self.is_feasible, self.iter)

    def _finish(self, status: SolverStatus) -> SolveResult:
        """The result. A solve that did not converge and whose last iterate diverged (cost above
        ``DIVERGENCE_RATIO`` × max(|best visited|, 1), or not finite) never hands the exploded trajectory
        back as its answer: the solver and the result hold the best iterate visited instead, and
        ``message`` says so (the status is unchanged, as Crocoddyl's)."""
        self.status = status
        message = ""
        best = self._best
        if status is not SolverStatus.CONVERGED and best is not None and \
                not (np.isfinite(self.cost) and self.cost <= self.DIVERGENCE_RATIO * max(abs(best[0]), 1.0)):
            message = (f"diverged: the last iterate's cost {self.cost:.3e} is over {self.DIVERGENCE_RATIO:.0e} x the best "
                       f"visited; returned the best iterate (iteration {best[4]}, cost {best[0]:.6g})")
            self.cost, self._xs, self._us, self.is_feasible = best[0], best[1], best[2], best[3]
        X, U, controls = self._xs, self._us, self.problem.controls   # never written: converted when read
        return SolveResult(
            status=status, iterations=self.iter, cost=self.cost, stop=self.stop,
            xs=lambda: X.T.copy(), us=lambda: controls(U), is_feasible=self.is_feasible,
            message=message,
        )
