r"""An optimal control problem as a differentiable torch layer: run-time parameters (and ``x0``) in, the
optimal trajectory out, gradients through the solver by the adjoint of its sensitivities.

``OCPLayer(problem, ["reach.target", "w"])`` maps a batch of parameter values ``θ_b`` (and initial states)
to the solutions ``xs_b, us_b`` of the OCP at those values — each a DDP/FDDP solve, warm-started from the
same batch entry's previous solution — and its backward pass maps ``∂L/∂xs_b, ∂L/∂us_b`` to ``∂L/∂θ_b``
(and ``∂L/∂x0_b``) with one Riccati pass and one linear rollout per entry
(:meth:`crocas.ocp.Sensitivities.gradient`): exact derivatives of the solution map (the implicit function
theorem at the optimum, as differentiable MPC and Theseus' implicit mode do), not of the solver's iterations.
A solve that does not converge, or a solution whose sensitivities do not exist, raises
(:class:`~crocas.ocp.SensitivityError`): never a silently wrong gradient.

Batches are solved in-process, on ``workers`` forked processes (a pool started at the first call and kept:
each worker inherits the problem and its solver, nothing is rebuilt), or as Ray tasks (``executor=RayExecutor(...)``
and ``make_problem``: each Ray worker builds the problem from that recipe once and keeps it). Each task carries the
full parameter vector and ``x0``, so the workers see the driver's current values of the other parameters too.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import multiprocessing as mp
from typing import Callable, Sequence

import numpy as np
import torch

from .. import ocp
from ..ocp.validation import integer
from .executors import RayExecutor, dumps_casadi, loads_casadi

SOLVERS = {"ddp": ocp.SolverDDP, "fddp": ocp.SolverFDDP, "boxddp": ocp.SolverBoxDDP, "boxfddp": ocp.SolverBoxFDDP}

#: A forked worker's solver (set by the pool's initializer from what the worker inherited).
_WORKER: dict = {}


def _solve(solver, maxiter: int, ps: np.ndarray, x0: np.ndarray, warm) -> tuple:
    """One batch entry: set the parameters and x0, solve from ``warm = (xs, us, rollout)`` (``rollout``: start
    from the rollout of ``us`` instead, feasible), and return the solution with its (problem-less, picklable)
    sensitivities — or ``(None, message)`` when the solve did not converge (the layer decides: another start, or the
    error)."""
    problem = solver.problem
    problem.ps, problem.x0 = ps, x0
    xs, us, rollout = warm
    if rollout:   # box solvers: Crocoddyl's BoxFDDP rejects every step from an infeasible warm start at its optimum
        xs = problem.rollout(us)
    res = solver.solve(xs, us, maxiter=maxiter, is_feasible=rollout)
    if not res.converged:
        return None, (f"OCPLayer: the solve ended {res.status.name} after {res.iterations} iterations (cost "
                      f"{res.cost:.6g}): its solution map has no derivative to return; raise maxiter or improve the warm start")
    sens = solver.sensitivities()
    return np.asarray(res.xs), np.asarray(res.us), sens.__getstate__()


def _init_worker(solver) -> None:
    torch.set_num_threads(1)
    _WORKER["solver"] = solver


def _solve_inherited(task: tuple) -> tuple:
    return _solve(_WORKER["solver"], *task)


#: Per Ray worker process: recipe digest -> the solver built from it.
_RAY_SOLVERS: dict = {}


def _ray_solve(recipe: bytes, digest: str, task: tuple) -> tuple:
    """A Ray task: the worker's solver for this recipe (``make_problem`` pickled with CasADi's pickle context,
    the solver's class and options; built on first use), then :func:`_solve` of ``task = (maxiter, ps, x0, warm)``."""
    torch.set_num_threads(1)
    built = _RAY_SOLVERS.get(digest)
    if built is None:
        from ray import cloudpickle

        heavy, solver_name, options = cloudpickle.loads(recipe)
        make_problem = loads_casadi(heavy)
        _RAY_SOLVERS.clear()   # one layer's problem per worker at a time
        built = _RAY_SOLVERS[digest] = SOLVERS[solver_name](make_problem(), options=options)
    return _solve(built, *task)


class OCPLayer(torch.nn.Module):
    r"""``problem``'s solution as a function of the run-time parameters ``parameters`` (names) and ``x0``.

    ``layer(*values, x0=None)``: one tensor per name of ``parameters``, of shape ``(B, *shape)`` (a batch of
    values, one per OCP; the value is set at every node that holds the parameter), and optionally ``x0`` of
    shape ``(B, nx)`` (default: the problem's ``x0`` for all). Returns ``xs (B, T+1, nx)`` and ``us (B, T, nu)``
    (float64; every node with the same ``nu``), differentiable with respect to every input that requires grad.

    Parameters
    ----------
    problem
        the OCP (its other parameters keep their current values).
    parameters
        the names of the parameters the layer takes, in the order of its inputs.
    solver
        ``"fddp"`` (default), ``"ddp"``, ``"boxfddp"`` or ``"boxddp"`` (a box solver's active bounds stay fixed
        in the backward pass).
    solver_options
        an :class:`~crocas.ocp.SolverOptions` (default: the solver's own with ``th_stop = 1e-16``: sensitivities
        need a converged solution).
    maxiter
        iterations per solve.
    warm_start
        ``warm_start(problem) -> (xs, us)`` for a batch entry's first solve (default: ``x0`` everywhere and
        zero controls); later calls warm-start each entry from its previous solution.
    workers
        solve the batch on this many forked processes (1: in-process).
    executor
        a :class:`~crocas.learned_terminal.RayExecutor` to solve the batch as Ray tasks instead (it needs
        ``make_problem``); entered (a local cluster started) at the first call, left by :meth:`close`.
    make_problem
        ``make_problem() -> ShootingProblem``: the recipe Ray workers build ``problem`` from (the same OCP:
        same models, sizes and parameters), pickled once.
    """

    def __init__(self, problem: ocp.ShootingProblem, parameters: Sequence[str], solver: str = "fddp",
                 solver_options: ocp.SolverOptions | None = None, maxiter: int = 200,
                 warm_start: Callable | None = None, workers: int = 1, executor: RayExecutor | None = None,
                 make_problem: Callable | None = None):
        super().__init__()
        if not isinstance(problem, ocp.ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        if isinstance(parameters, str) or not all(isinstance(n, str) for n in parameters):
            raise ValueError(f"parameters: expected a sequence of parameter names, got {parameters!r}")
        self.names = tuple(parameters)
        for name in self.names:
            q, _ = problem._parameter_nodes(name, None)   # unknown names refused, with the problem's names
            if q.allowed is not None:
                raise ValueError(f"parameters: {name!r} is a discrete parameter (values {list(q.allowed)}): the solution "
                                 "has no gradient with respect to it; expected continuous parameters")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"parameters: expected distinct names, got {list(self.names)}")
        if not problem.uniform_nu:
            raise ValueError(f"problem: expected every running node to have the same nu, got nus {sorted(set(problem.nus))}")
        if solver not in SOLVERS:
            raise ValueError(f"solver: expected one of {sorted(SOLVERS)}, got {solver!r}")
        if solver_options is None:
            import dataclasses

            solver_options = dataclasses.replace(SOLVERS[solver].default_options(), th_stop=1e-16)
        if warm_start is not None and not callable(warm_start):
            raise ValueError(f"warm_start: expected None or a callable warm_start(problem) -> (xs, us), got {warm_start!r}")
        self.problem = problem
        self.solver = SOLVERS[solver](problem, options=solver_options)
        self.maxiter = integer(maxiter, "maxiter", 1)
        self.workers = integer(workers, "workers", 1)
        self.warm_start = warm_start
        if executor is not None and not isinstance(executor, RayExecutor):
            raise ValueError(f"executor: expected None (in-process or forked workers) or a RayExecutor, got {executor!r}")
        if executor is not None and not callable(make_problem):
            raise ValueError("make_problem: a Ray executor needs make_problem() -> ShootingProblem, the recipe its workers "
                             f"build the problem from; got {make_problem!r}")
        self.executor, self.make_problem = executor, make_problem
        self._solver_name = solver
        self._recipe: tuple | None = None
        self._warm: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._pool: cf.ProcessPoolExecutor | None = None

    def _batch(self, values: Sequence[torch.Tensor], x0: torch.Tensor | None) -> tuple[int, list[np.ndarray], np.ndarray]:
        p = self.problem
        if len(values) != len(self.names):
            raise ValueError(f"values: expected {len(self.names)} tensors ({list(self.names)}), got {len(values)}")
        for name, v in zip(self.names, values):
            if not isinstance(v, torch.Tensor):
                raise ValueError(f"{name}: expected a torch.Tensor of shape (B, ...), got {type(v).__name__}")
        if x0 is not None and not isinstance(x0, torch.Tensor):
            raise ValueError(f"x0: expected None or a torch.Tensor of shape (B, nx), got {type(x0).__name__}")
        sizes = {v.shape[0] for v in values if v.ndim > 0}
        if x0 is not None:
            sizes.add(x0.shape[0] if isinstance(x0, torch.Tensor) and x0.ndim == 2 else -1)
        if len(sizes) != 1 or -1 in sizes:
            raise ValueError(f"values, x0: expected tensors with one leading batch dimension B, got shapes "
                             f"{[tuple(getattr(v, 'shape', ())) for v in values]}" + (f" and x0 {tuple(x0.shape)}" if x0 is not None else ""))
        B = sizes.pop()
        base = p.ps
        ps = np.tile(base, (B, 1))
        for name, v in zip(self.names, values):
            q = p._params[name]
            arr = v.detach().to(torch.float64).cpu().numpy()
            if arr.shape != (B,) + ((q.size,) if q.shape[1] == 1 else q.shape):
                raise ValueError(f"{name}: expected a tensor of shape {(B,) + ((q.size,) if q.shape[1] == 1 else q.shape)}, "
                                 f"got {tuple(arr.shape)}")
            for b in range(B):   # finite, and a switch's values only: named by the input and the batch entry
                q.check_value(arr[b], f"{name}[{b}]")
            flat = arr.reshape(B, -1) if q.shape[1] == 1 else arr.transpose(0, 2, 1).reshape(B, -1)
            for index in p._index[name]:
                ps[:, index] = flat
        if x0 is None:
            X0 = np.tile(p.x0, (B, 1))
        else:
            X0 = x0.detach().to(torch.float64).cpu().numpy()
            if X0.shape != (B, p.nx) or not np.all(np.isfinite(X0)):
                raise ValueError(f"x0: expected finite values of shape {(B, p.nx)}, got {tuple(X0.shape)}")
        return B, list(ps), X0

    def _warm_start(self, b: int, x0: np.ndarray) -> tuple:
        p = self.problem
        box = "control_limits" in self.solver.ENFORCES
        if b in self._warm:
            xs, us = self._warm[b]
            return list(xs), list(us), box
        if self.warm_start is not None:   # at this entry's x0 (solve_batch restores the problem's afterwards)
            p.x0 = x0
            xs, us = self.warm_start(p)
            return list(np.asarray(xs, dtype=float)), list(np.asarray(us, dtype=float)), False
        return [x0] * (p.T + 1), [np.zeros(p.nu)] * p.T, False

    def reset_warm_starts(self) -> None:
        """Forget the previous solutions: the next call starts every entry from ``warm_start``."""
        self._warm.clear()

    def solve_batch(self, ps: list[np.ndarray], X0: np.ndarray) -> list[tuple]:
        """Solve every entry ``(ps[b], X0[b])``; returns ``(xs, us, Sensitivities)`` per entry (the problem's own
        parameters and ``x0`` are restored afterwards)."""
        p = self.problem
        saved_ps, saved_x0 = p.ps, p.x0
        try:
            tasks = [(self.maxiter, ps[b], X0[b], self._warm_start(b, X0[b])) for b in range(len(ps))]
            if self.executor is not None:
                out = self._ray_map(tasks)
            elif self.workers == 1 or len(tasks) == 1:
                out = [_solve(self.solver, *t) for t in tasks]
            else:
                if self._pool is None:   # forked: each worker inherits the solver (passed, not pickled)
                    self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=mp.get_context("fork"),
                                                        initializer=_init_worker, initargs=(self.solver,))
                out = list(self._pool.map(_solve_inherited, tasks))
            for b, o in enumerate(out):
                if o[0] is None and b in self._warm:
                    # from the previous call's solution, FDDP may end REG_MAX at the round-off floor of a nearby
                    # optimum (every step rejected): once more from the cold start, in this process
                    del self._warm[b]
                    out[b] = _solve(self.solver, self.maxiter, ps[b], X0[b], self._warm_start(b, X0[b]))
                if out[b][0] is None:
                    raise ocp.SensitivityError(out[b][1])
        finally:
            p.ps, p.x0 = saved_ps, saved_x0
        results = []
        for b, (xs, us, state) in enumerate(out):
            sens = ocp.Sensitivities.__new__(ocp.Sensitivities)
            sens.__dict__.update(state)
            results.append((xs, us, sens.attach(p)))
            self._warm[b] = (xs, us)
        return results

    def _ray_map(self, tasks: list[tuple]) -> list[tuple]:
        import ray

        if not ray.is_initialized():
            self.executor.__enter__()
        if self._recipe is None:   # make_problem pickled once, put in the object store once
            from ray import cloudpickle

            heavy = dumps_casadi(self.make_problem, "make_problem", "use workers= (forked processes)")
            recipe = cloudpickle.dumps((heavy, self._solver_name, self.solver.options))
            self._recipe = (ray.put(recipe), hashlib.sha256(recipe).hexdigest())
        remote = ray.remote(num_cpus=1, max_retries=self.executor.max_retries)(_ray_solve)
        return ray.get([remote.remote(*self._recipe, t) for t in tasks])

    def forward(self, *values: torch.Tensor, x0: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        x0_in = torch.zeros(0, dtype=torch.float64) if x0 is None else x0
        return _OCPFunction.apply(self, x0 is not None, x0_in, *values)

    def close(self) -> None:
        """Shut the worker pool down (started at the first batched call with ``workers > 1``) and leave the Ray
        cluster (if the executor started one)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self.executor is not None and self._recipe is not None:
            self._recipe = None
            self.executor.__exit__(None, None, None)

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class _OCPFunction(torch.autograd.Function):
    """``(x0, *values) -> (xs, us)`` by solving; backward by :meth:`~crocas.ocp.Sensitivities.gradient`."""

    @staticmethod
    def forward(ctx, layer: OCPLayer, has_x0: bool, x0: torch.Tensor, *values: torch.Tensor):
        B, ps, X0 = layer._batch(values, x0 if has_x0 else None)
        results = layer.solve_batch(ps, X0)
        ctx.layer, ctx.has_x0, ctx.sens = layer, has_x0, [r[2] for r in results]
        ctx.meta = [(v.dtype, v.device) for v in values] + [(x0.dtype, x0.device)]
        xs = torch.from_numpy(np.stack([r[0] for r in results]))
        us = torch.from_numpy(np.stack([r[1] for r in results]))
        return xs, us

    @staticmethod
    def backward(ctx, grad_xs: torch.Tensor, grad_us: torch.Tensor):
        layer = ctx.layer
        p = layer.problem
        gx = grad_xs.detach().to(torch.float64).cpu().numpy()
        gu = grad_us.detach().to(torch.float64).cpu().numpy()
        grads = [s.gradient(gx[b], gu[b]) for b, s in enumerate(ctx.sens)]
        out = []
        for (dtype, device), name in zip(ctx.meta[:-1], layer.names):
            q = p._params[name]
            g = np.stack([np.asarray(G[name]).reshape(q.size) if q.shape[1] == 1 else G[name] for G in grads])
            out.append(torch.from_numpy(g).to(dtype=dtype, device=device))
        dtype, device = ctx.meta[-1]
        gx0 = torch.from_numpy(np.stack([G["x0"] for G in grads])).to(dtype=dtype, device=device) if ctx.has_x0 else None
        return (None, None, gx0, *out)
