"""Solver options, status and result types shared by the DDP family."""

from __future__ import annotations

import enum
import numbers
from dataclasses import dataclass, field

import numpy as np

from .linesearch import Backtracking, LineSearchAbstract, check_alphas


class SolverStatus(enum.Enum):
    """Why a solve stopped."""

    CONVERGED = "converged: feasible and the expected improvement is below th_stop"
    MAX_ITER = "maximum number of iterations reached"
    REG_MAX = "regularisation reached reg_max without finding a descent step"
    NON_FINITE = "non-finite cost or derivatives (NaN/inf) at the current iterate"
    INFEASIBLE = "the constraints cannot be satisfied (the NLP solver detected an infeasible problem)"
    FAILED = "the NLP solver stopped without a solution (see the result's message)"


def check_callbacks(callbacks) -> list:
    """``callbacks`` as a list of callables ``cb(solver)`` (a list or tuple of them)."""
    if callable(callbacks) or not isinstance(callbacks, (list, tuple)):
        raise ValueError(
            f"callbacks: expected a list of callables cb(solver), e.g. [ocp.CallbackVerbose()], got {type(callbacks).__name__}"
        )
    for i, cb in enumerate(callbacks):
        if not callable(cb):
            raise ValueError(f"callbacks[{i}]: expected a callable cb(solver), got {type(cb).__name__}")
    return list(callbacks)


class WorkspaceViews:
    """The iterate of a solver that runs on a backend's workspace (``self.backend``), as per-node NumPy copies."""

    @property
    def _ws(self):
        return self.backend.workspace

    @property
    def xs(self) -> list[np.ndarray]:
        """States, T+1 vectors (nx)."""
        return list(np.asarray(self._ws.xs).T.copy())

    @property
    def us(self) -> list[np.ndarray]:
        """Controls, T vectors (each node's own size)."""
        return list(self.problem.controls(np.asarray(self._ws.us)))


def solver_options(solver: str, kind: type, defaults, options, kwargs: dict):
    """A solver's options: ``options`` (an instance of the dataclass ``kind``) or ``defaults`` with the keyword options
    ``kwargs`` replaced (each name checked), never both; errors name ``solver``."""
    import dataclasses

    if options is not None and kwargs:
        raise ValueError(f"options, {sorted(kwargs)}: give either an options object or keyword options, not both")
    if options is not None and not isinstance(options, kind):
        raise ValueError(f"options: expected an ocp.{kind.__name__}, got {type(options).__name__}")
    names = [f.name for f in dataclasses.fields(kind)]
    unknown = sorted(set(kwargs) - set(names))
    if unknown:
        raise ValueError(f"{', '.join(unknown)}: not an option of {solver} (the options: {names})")
    return options if options is not None else dataclasses.replace(defaults, **kwargs)


def stacked_warm_start(problem, xs, us) -> tuple[np.ndarray, np.ndarray]:
    """A warm start as the stacked ``(nx, T+1)``, ``(nu, T)`` arrays: sequences or arrays of shapes (T+1, nx)
    and (T, nu), DMs already stacked, or None (``state.zero()`` everywhere, zero controls); checked finite."""
    import casadi as ca

    p = problem
    if isinstance(xs, ca.DM) and isinstance(us, ca.DM):   # stacked (nx, T+1), (nu, T)
        if xs.shape != (p.nx, p.T + 1) or us.shape != (p.nu, p.T):
            raise ValueError(f"xs_init, us_init: expected DMs of shapes {(p.nx, p.T + 1)} and {(p.nu, p.T)}, "
                             f"got {xs.shape} and {us.shape}")
        X, U = np.asarray(xs), np.asarray(us)
    else:
        X = np.tile(p.state.zero(), (p.T + 1, 1)) if xs is None or len(xs) == 0 else xs
        U = np.zeros((p.T, p.nu)) if us is None or len(us) == 0 else us
        X, U = p.stack(X, U)
    for name, arr in (("xs_init", X), ("us_init", U)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: expected finite values, got NaN or inf entries")
    return X, U


#: Box-QP solvers of the box solvers' ``"box"`` backward pass (``SolverOptions.boxqp``).
BOX_QP_NAMES = ("active_set", "crocoddyl")


@dataclass
class SolverOptions:
    """Every setting of a DDP-family solver; defaults are Crocoddyl 3.2's (the box solvers' ``th_stop`` is
    theirs, see :meth:`SolverDDP.default_options`).

    Attributes
    ----------
    th_stop
        stop when feasible and ``|d₀ + ½d₁| < th_stop`` (expected improvement).
    th_grad
        an expected gradient ``d₀`` below this accepts any step.
    th_acceptstep
        Armijo-like acceptance ``dV > th_acceptstep · dV_exp``.
    th_acceptnegstep
        FDDP accepts a cost increase while closing gaps if
        ``dV > th_acceptnegstep · dV_exp`` (``dV_exp < 0``).
    th_stepdec
        a step length above it decreases the regularisation.
    th_stepinc
        a step length at or below it increases the regularisation.
    reg_incfactor, reg_decfactor
        multiplicative regularisation updates.
    reg_min, reg_max
        bounds of the regularisation ``μ`` (``Quu + μI``, ``Vxx + μI``).
    alphas
        step lengths of the default line search (:class:`~crocas.ocp.solvers.linesearch.Backtracking`),
        in order (each in (0, 1]).
    line_search
        the step-length search (a :class:`~crocas.ocp.solvers.linesearch.LineSearchAbstract`);
        ``None``: ``Backtracking(alphas)``, Crocoddyl's.
    backend
        where the phases run (:mod:`crocas.ocp.backend`): ``"compiled"`` (C generated from the node
        models and cached on disk: one line on stderr while a library compiles the first time; the
        libraries depend on the node models only, not on T, x0 or parameter values), ``"interpreted"``
        (CasADi's virtual machine: nothing to compile, several times slower) or ``"reference"`` (NumPy,
        node by node: slow, for checking). ``None`` (default): compiled, unless the problem has numeric
        (callback) models or the environment sets ``CROCAS_CODEGEN=0``.
    codegen
        shorthand for ``backend``: True is ``"compiled"``, False ``"interpreted"``.
    boxqp
        the box solvers' node QP, ``"active_set"`` (exact, default) or ``"crocoddyl"`` (Crocoddyl 3.2's
        ``BoxQP`` as written, to reproduce its iterates).
    nthreads
        threads that evaluate the node derivatives (the nodes of each group split between
        them), like Crocoddyl's ``problem.nthreads``; the backward and forward passes are
        sequential by nature. Compiled: an OpenMP loop in each model's library; interpreted:
        CasADi's threaded ``map``.
    """

    th_stop: float = 1e-9
    th_grad: float = 1e-12
    th_acceptstep: float = 0.1
    th_acceptnegstep: float = 2.0
    th_stepdec: float = 0.5
    th_stepinc: float = 0.01
    reg_incfactor: float = 10.0
    reg_decfactor: float = 10.0
    reg_min: float = 1e-9
    reg_max: float = 1e9
    alphas: tuple[float, ...] = field(default_factory=lambda: tuple(2.0**-n for n in range(10)))
    line_search: object | None = None
    backend: str | None = None
    codegen: bool | None = None
    boxqp: str = "active_set"
    nthreads: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.nthreads, bool) or not isinstance(self.nthreads, (int, np.integer)) or not 1 <= self.nthreads <= 256:
            raise ValueError(f"nthreads: expected an integer in [1, 256], got {self.nthreads!r}")
        self.nthreads = int(self.nthreads)
        if self.codegen is not None and not isinstance(self.codegen, (bool, np.bool_)):
            raise ValueError(f"codegen: expected True, False or None (compile unless the problem has callbacks), got {self.codegen!r}")
        if self.codegen is not None:
            self.codegen = bool(self.codegen)
        if self.backend is not None and self.backend not in ("compiled", "interpreted", "reference"):
            raise ValueError(f"backend: expected 'compiled', 'interpreted', 'reference' or None, got {self.backend!r}")
        if self.backend is not None and self.codegen is not None and (self.backend == "compiled") != self.codegen:
            raise ValueError(f"backend, codegen: expected one of them, or two that agree; got backend={self.backend!r}, "
                             f"codegen={self.codegen!r}")
        if self.boxqp not in BOX_QP_NAMES:
            raise ValueError(f"boxqp: expected one of {list(BOX_QP_NAMES)}, got {self.boxqp!r}")
        if self.line_search is not None and not isinstance(self.line_search, LineSearchAbstract):
            raise ValueError(f"line_search: expected None or an ocp.LineSearchAbstract (e.g. ocp.Backtracking(alphas), "
                             f"ocp.Interpolation()), got {type(self.line_search).__name__}")
        # every number as a Python float (NumPy scalars accepted; bools, strings, NaN refused by name)
        positive = ("th_stop", "th_grad", "reg_incfactor", "reg_decfactor", "reg_min", "reg_max")
        for name in positive + ("th_acceptstep", "th_acceptnegstep", "th_stepdec", "th_stepinc"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not np.isfinite(v) or \
                    (name in positive and not v > 0):
                bound = " > 0" if name in positive else ""
                raise ValueError(f"{name}: expected a finite number{bound}, got {v!r} ({type(v).__name__})")
            setattr(self, name, float(v))
        if not 0 < self.th_acceptstep <= 1:
            raise ValueError(f"th_acceptstep: expected a number in (0, 1], got {self.th_acceptstep!r}")
        if not self.th_acceptnegstep >= 0:
            raise ValueError(f"th_acceptnegstep: expected a number >= 0, got {self.th_acceptnegstep!r}")
        for name in ("th_stepdec", "th_stepinc"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name}: expected a step-length threshold in [0, 1], got {getattr(self, name)!r}")
        if self.reg_min > self.reg_max:
            raise ValueError(f"reg_min, reg_max: expected reg_min <= reg_max, got {self.reg_min} > {self.reg_max}")
        if self.reg_incfactor <= 1 or self.reg_decfactor <= 1:
            raise ValueError(
                f"reg_incfactor, reg_decfactor: expected factors > 1, got {self.reg_incfactor}, {self.reg_decfactor}"
            )
        self.alphas = check_alphas(self.alphas)

    def search(self):
        """The line search of these options: ``line_search``, or ``Backtracking(alphas)``."""
        return self.line_search if self.line_search is not None else Backtracking(self.alphas)


class SolveResult:
    """What ``solve()`` returns: the status and the final iterate.

    ``xs`` has shape (T+1, nx), ``us`` (T, nu). ``converged`` is ``status is CONVERGED``.
    ``message`` carries the NLP solver's own status text; ``constraint_violation`` is the largest
    violation of the dynamics, bounds and path constraints (computed where a solver enforces them).
    ``xs``/``us`` may be given as zero-argument callables: they are then converted when first read
    (an MPC step that only needs ``u₀`` never pays for the whole trajectory).
    """

    __slots__ = ("status", "iterations", "cost", "stop", "_xs", "_us", "is_feasible", "message", "constraint_violation")

    def __init__(self, status: SolverStatus, iterations: int, cost: float, stop: float, xs, us, is_feasible: bool,
                 message: str = "", constraint_violation: float = 0.0):
        self.status, self.iterations, self.cost, self.stop = status, iterations, cost, stop
        self._xs, self._us = xs, us
        self.is_feasible, self.message, self.constraint_violation = is_feasible, message, constraint_violation

    @property
    def xs(self) -> np.ndarray:
        if callable(self._xs):
            self._xs = self._xs()
        return self._xs

    @property
    def us(self) -> np.ndarray:
        if callable(self._us):
            self._us = self._us()
        return self._us

    @property
    def converged(self) -> bool:
        return self.status is SolverStatus.CONVERGED

    def __bool__(self) -> bool:
        return self.converged

    def __reduce__(self):   # pickles with its arrays (the lazy conversions are closures)
        return (SolveResult, (self.status, self.iterations, self.cost, self.stop, self.xs, self.us, self.is_feasible,
                              self.message, self.constraint_violation))

    def __repr__(self) -> str:
        return (f"SolveResult(status={self.status}, iterations={self.iterations}, cost={self.cost!r}, stop={self.stop!r}, "
                f"is_feasible={self.is_feasible}, message={self.message!r}, xs.shape={self.xs.shape}, "
                + (f"us.shape={self.us.shape})" if isinstance(self.us, np.ndarray) else f"us=[{len(self.us)} controls of sizes "
                   f"{sorted({np.size(u) for u in self.us})}])"))
