"""Solver options, status and result types shared by the DDP family."""

from __future__ import annotations

import enum
import numbers
import os
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np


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


@dataclass
class SolverOptions:
    """Hyper-parameters of DDP/FDDP; defaults are Crocoddyl 3.2's.

    Attributes:
        th_stop: stop when feasible and ``|d₀ + ½d₁| < th_stop`` (expected improvement).
        th_grad: an expected gradient ``d₀`` below this accepts any step.
        th_acceptstep: Armijo-like acceptance ``dV > th_acceptstep · dV_exp``.
        th_acceptnegstep: FDDP accepts a cost increase while closing gaps if
            ``dV > th_acceptnegstep · dV_exp`` (``dV_exp < 0``).
        th_stepdec: a step length above it decreases the regularisation.
        th_stepinc: a step length at or below it increases the regularisation.
        reg_incfactor, reg_decfactor: multiplicative regularisation updates.
        reg_min, reg_max: bounds of the regularisation ``μ`` (``Quu + μI``, ``Vxx + μI``).
        alphas: step lengths tried by the line search, in order (each in (0, 1]).
        codegen: compile the solver kernels to C (gcc) and cache the libraries on disk (one
            line on stderr while a kernel compiles the first time; the libraries depend on the
            node models only, not on T, x0 or parameter values). ``None`` (default): yes, unless
            the problem has numeric (callback) models or the environment sets ``CROCAS_CODEGEN=0``;
            ``False`` evaluates the kernels in CasADi's virtual machine (nothing to compile, 5–10×
            slower per iteration on a 7-DoF arm).
        nthreads: threads that evaluate the node derivatives (the nodes of each group split between
            them), like Crocoddyl's ``problem.nthreads``; the backward and forward passes are
            sequential by nature. Compiled: an OpenMP loop in each model's library (Panda, 2
            threads: derivatives 1.60 → 1.07 ms at T = 200, 0.34 → 0.22 ms at T = 50); interpreted:
            CasADi's threaded ``map``, which starts its threads at every call.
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
    codegen: bool | None = None
    nthreads: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.nthreads, bool) or not isinstance(self.nthreads, (int, np.integer)) or not 1 <= self.nthreads <= 256:
            raise ValueError(f"nthreads: expected an integer in [1, 256], got {self.nthreads!r}")
        self.nthreads = int(self.nthreads)
        if self.codegen is not None and not isinstance(self.codegen, (bool, np.bool_)):
            raise ValueError(f"codegen: expected True, False or None (compile unless the problem has callbacks), got {self.codegen!r}")
        if self.codegen is not None:
            self.codegen = bool(self.codegen)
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
        alphas = self.alphas
        if isinstance(alphas, (str, bytes)) or not isinstance(alphas, Iterable) or isinstance(alphas, np.ndarray) and alphas.ndim != 1:
            raise ValueError(f"alphas: expected a non-empty sequence of step lengths in (0, 1], e.g. (1.0, 0.5, 0.25), got {alphas!r}")
        alphas = list(alphas)
        bad = [a for a in alphas if isinstance(a, (bool, np.bool_)) or not isinstance(a, numbers.Real) or not 0 < a <= 1]
        if not alphas or bad:
            raise ValueError(f"alphas: expected a non-empty sequence of step lengths in (0, 1], got {self.alphas!r}")
        self.alphas = tuple(float(a) for a in alphas)


def resolve_codegen(codegen: bool | None, problem) -> bool:
    """Whether a solver of ``problem`` compiles its kernels: ``codegen`` if given (True is refused for
    a problem with numeric callback models, which cannot be code-generated), else True unless the
    problem has callbacks or ``$CROCAS_CODEGEN`` is ``0``."""
    if codegen is None:
        env = os.environ.get("CROCAS_CODEGEN", "1").strip().lower()
        if env not in ("0", "1", "false", "true", "no", "yes", ""):
            raise ValueError(f"CROCAS_CODEGEN: expected 0 or 1, got {env!r}")
        return env not in ("0", "false", "no") and not problem.has_callbacks
    if codegen and problem.has_callbacks:
        raise ValueError("codegen: expected False for a problem with numeric (callback) action models, got True")
    return bool(codegen)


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
