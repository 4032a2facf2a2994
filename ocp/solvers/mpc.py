r"""Receding-horizon control (MPC) with the DDP-family solvers.

At every control step: the measured state becomes ``x0``, the references of the nodes ahead are set
(:meth:`~crocas.ocp.ShootingProblem.set_parameter`), the previous solution shifted by one node is the
warm start, and the solver runs a bounded number of iterations. Nothing is rebuilt or recompiled from
one step to the next: the problem's compiled kernels take x0 and the parameters as data.
"""

from __future__ import annotations

import time
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from ..validation import as_vector, integer, real
from ..backend.buffers import BufferedFunction
from ..backend.steps import state_functions
from ..problem import ShootingProblem
from .base import SolveResult
from .csqp import SolverCSQP
from .ddp import SolverDDP
from .fddp import SolverFDDP

#: The solvers an MPC runs: the DDP family and the constrained SQP.
_SOLVERS = (SolverDDP, SolverCSQP)


class MPC:
    r"""A receding-horizon controller on ``problem``.

    ``step(x, parameters)`` returns the first control ``u₀`` of the new solution; ``feedback(x)``
    evaluates the Riccati policy ``u₀ − K₀ (x ⊖ xs₀)`` of the last solve at a state measured later
    (e.g. between two control steps). ``results`` and ``solve_times`` record every step.

    Parameters
    ----------
    problem : ShootingProblem
        The OCP solved at every step (its horizon is the preview horizon).
    solver : a DDP-family solver class or instance, or :class:`~crocas.ocp.SolverCSQP`
        Default :class:`~crocas.ocp.SolverFDDP`; a class is built on ``problem`` with ``options``. With the
        constrained SQP the constraint multipliers of the last solve warm-start the next one, moved on by the
        shift with the nodes (:meth:`~crocas.ocp.SolverCSQP.shift_duals`).
    maxiter : int
        Iteration budget per control step (Crocoddyl users typically take 1–10).
    xs_init, us_init : optional
        Warm start of the first step (default: the solver's, ``state.zero()`` and zero controls).
    shift : float
        How many nodes the warm start moves on per step: the control period over the nodes' time step
        (default 1: a step per node). A fraction (e.g. 0.1: control at 1 kHz on nodes of 10 ms)
        interpolates the previous solution between nodes, ``x_j ⊕ f·(x_{j+1} ⊖ x_j)`` and linearly for
        the controls; past the last node it holds the last one.

    Examples
    --------
    >>> mpc = MPC(problem, maxiter=2)                               # doctest: +SKIP
    >>> u = mpc.step(x_measured, {"reach.target": target_ahead})   # doctest: +SKIP
    """

    def __init__(
        self,
        problem: ShootingProblem,
        solver: type | SolverDDP = SolverFDDP,
        maxiter: int = 1,
        xs_init: Sequence[np.ndarray] | np.ndarray | None = None,
        us_init: Sequence[np.ndarray] | np.ndarray | None = None,
        shift: float = 1.0,
        **options: Any,
    ):
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        if not problem.uniform_nu:
            raise ValueError(f"problem: the MPC shifts the solution by one node, which needs the same nu at every node; "
                             f"got nus from {min(problem.nus)} to {problem.nu}")
        self.maxiter = integer(maxiter, "maxiter", 1)
        self.shift = real(shift, "shift")
        if not (np.isfinite(self.shift) and 0 < self.shift <= problem.T):
            raise ValueError(f"shift: expected a number of nodes in (0, T = {problem.T}] per step, got {shift!r}")
        if isinstance(solver, type) and issubclass(solver, _SOLVERS):
            self.solver = solver(problem, **options)
        elif isinstance(solver, _SOLVERS):
            if options:
                raise ValueError(f"options {sorted(options)}: only meaningful with a solver class, got a solver instance")
            if solver.problem is not problem:
                raise ValueError("solver: expected a solver built on this problem, got one built on another problem")
            self.solver = solver
        else:
            raise ValueError(f"solver: expected a DDP-family solver class or instance, or SolverCSQP (SolverFDDP, "
                             f"SolverBoxFDDP, SolverCSQP, ...), got {solver!r}")
        self.problem = problem
        self._xs = self._us = None   # the last solution (or the first warm start): (T+1, nx), (T, nu) arrays
        if xs_init is not None or us_init is not None:
            X, U = problem.stack(
                np.tile(problem.x0, (problem.T + 1, 1)) if xs_init is None else xs_init,
                np.zeros((problem.T, problem.nu)) if us_init is None else us_init,
            )
            self._xs, self._us = X.T, U.T
        self.results: list[SolveResult] = []
        self.solve_times: list[float] = []
        self._integrate, self._difference = state_functions(problem.state)
        self._reader = None if self.shift == 1.0 else self._interpolation(problem, self.shift)

    def step(self, x: Sequence[float] | np.ndarray, parameters: Mapping[str, Any] | None = None) -> np.ndarray:
        """One control step from the measured state ``x``: set ``x0`` and ``parameters`` (name →
        value, one for all nodes using it or one per such node; all are checked before any is applied),
        solve from the shifted previous solution for at most ``maxiter`` iterations (the solver's public
        :meth:`~crocas.ocp.SolverDDP.solve`), and return the first control ``u₀`` (nu,)."""
        p = self.problem
        x = as_vector(x, "x", size=p.nx)
        if parameters is not None:
            if not isinstance(parameters, Mapping):
                raise ValueError(f"parameters: expected a mapping name -> value, got {type(parameters).__name__}")
            p.set_parameters(parameters)   # all validated before any is applied
        p.x0 = x
        t0 = time.perf_counter()
        xs, us = self._warm_start()
        if self.results and isinstance(self.solver, SolverCSQP):
            self.solver.shift_duals(self.shift)
        res = self.solver.solve(xs, us, maxiter=self.maxiter)
        self.solve_times.append(time.perf_counter() - t0)
        self.results.append(res)
        self._xs, self._us = res.xs, res.us
        return self._us[0].copy()

    def _warm_start(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The previous solution shifted by one node (the last node repeated), starting at the new
        ``x0`` (the first step: the given warm start, starting at x0; or the solver's default)."""
        if self._xs is None:
            return None, None
        xs, us = self._xs.copy(), self._us.copy()
        if self.results and self.shift == 1.0:   # drop the first node, repeat the last
            xs[1:-1], us[:-1] = self._xs[2:], self._us[1:]
        elif self.results:
            xs, us = self._interpolated(self._xs, self._us)
        xs[0] = self.problem.x0
        return xs, us

    def _interpolation(self, problem: ShootingProblem, shift: float) -> BufferedFunction:
        """``(X (nx, T+1), U (nu, T)) -> (xs, us)``: the solution read ``shift`` nodes later, one CasADi Function
        (the node indices and fractions are constants of its graph) evaluated in place."""
        T, nx, nu = problem.T, problem.nx, problem.nu
        X, U = ca.SX.sym("X", nx, T + 1), ca.SX.sym("U", nu, T)
        cols_x, cols_u = [], []
        for i in range(T + 1):
            pos = min(i + shift, T)
            j, f = int(np.floor(pos)), pos - np.floor(pos)
            x = X[:, j]
            cols_x.append(x if f == 0 else self._integrate(x, f * self._difference(x, X[:, min(j + 1, T)])))
        for i in range(T):
            pos = min(i + shift, T - 1)
            j, f = int(np.floor(pos)), pos - np.floor(pos)
            cols_u.append(U[:, j] if f == 0 else U[:, j] + f * (U[:, min(j + 1, T - 1)] - U[:, j]))
        fn = ca.Function("mpc_shift", [X, U], [ca.densify(ca.horzcat(*cols_x)), ca.densify(ca.horzcat(*cols_u))],
                         ["X", "U"], ["xs", "us"])
        return BufferedFunction(fn)

    def _interpolated(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The solution ``(X, U)`` ((T+1, nx), (T, nu)) read ``shift`` nodes later (see the class docstring)."""
        ev = self._reader
        ev.inputs["X"][:], ev.inputs["U"][:] = X.T, U.T
        out = ev.call()
        return out["xs"].T.copy(), out["us"].T.copy()

    def feedback(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """``u₀ − K₀ (x ⊖ xs₀)``: the last solve's first control corrected by its Riccati gain for
        a state ``x`` measured after the solve."""
        if not self.results:
            raise RuntimeError("feedback: no step has been solved yet")
        x = as_vector(x, "x", size=self.problem.nx)
        res = self.results[-1]
        dx = np.asarray(self._difference(res.xs[0], x)).reshape(-1)
        return res.us[0] - self.solver.K[0] @ dx
