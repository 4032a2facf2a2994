r"""Where ∂PVP solves an iteration's OCPs: a local process pool (default) or Ray.

Both run :func:`solve_task` on every task ``(i, x0, xs0, us0)`` of an iteration and return one
result per task (any order; the loop sorts them by ``i``). The OCPs are solved by exactly the same
code from the same data whichever executor runs them — the initial states are drawn and the warm
starts predicted in the driver — so the dataset does not depend on the executor.

- :class:`LocalPool`: ``fork``-ed processes inheriting the solver the driver built for the
  iteration (nothing is rebuilt or re-compiled in the workers). A worker that dies (killed, out of
  memory) breaks the pool: the tasks not yet returned are submitted to a fresh pool, up to
  ``retries`` times.
- :class:`RayExecutor`: Ray tasks on a local cluster started for the run, or on an existing one
  (``address=``). Workers cannot inherit the driver's solver, so they rebuild it from the
  iteration's :class:`SolveJob` recipe (``make_problem`` pickled with CasADi's pickle context; the
  ready-made tasks pickle as their factory call) once per worker process and problem, and swap the
  value network's weights in as run-time parameters each iteration. Ray retries the tasks of a
  worker that dies (``max_retries``).

An executor is a context manager around :meth:`DPVP.run <crocas.learned_terminal.DPVP.run>` (Ray is
started on entry and shut down on exit if the executor started it).
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import multiprocessing as mp
import os
import warnings
from dataclasses import dataclass
from typing import Callable, Iterable

import casadi as ca
import numpy as np
import torch
from tqdm.auto import tqdm

from .. import ocp
from ..ocp.validation import integer
from .networks import ResidualValueNet
from .terminal import GaussNewtonTerminal

SOLVERS = {"ddp": ocp.SolverDDP, "fddp": ocp.SolverFDDP}

Task = tuple  # (i, x0, xs0 | None, us0 | None)


def dumps_casadi(obj, name: str, instead: str) -> bytes:
    """``obj`` (callables closing over CasADi expressions, models) pickled for Ray workers with CasADi's pickle
    context; a ValueError naming ``name`` and suggesting ``instead`` if it cannot be."""
    from ray import cloudpickle

    try:
        with ca.global_pickle_context():
            return cloudpickle.dumps(obj)
    except Exception as e:
        raise ValueError(f"{name}: the Ray executor ships it to its workers by pickling, which failed "
                         f"({type(e).__name__}: {e}); {instead} or make it picklable") from e


def loads_casadi(blob: bytes):
    """The inverse of :func:`dumps_casadi`, in a Ray worker."""
    from ray import cloudpickle

    with ca.global_unpickle_context():
        return cloudpickle.loads(blob)


@dataclass
class SolveJob:
    """What solving one iteration's OCPs needs.

    ``solver`` is the one the driver built (used in-process and by the forked local workers); the
    rest is the recipe a worker that cannot inherit it rebuilds it from: ``make_problem(x0,
    terminal)``, the ``x0`` it is built from, the value network (``value_kwargs`` of
    :class:`~.networks.ResidualValueNet` and its ``weights`` state dict; ``None`` at iteration 1: no
    terminal cost), the solver's name, options and ``maxiter``, and ``default_warm_start``; ``repeat``: the
    problem solved is ``make_problem(x0, None)``'s running models that many times (:func:`repeated_problem`,
    the long-horizon targets; only without a value network).
    """

    solver: ocp.SolverDDP
    make_problem: Callable
    x0: np.ndarray
    value_kwargs: dict | None
    weights: dict | None
    solver_name: str
    solver_options: ocp.SolverOptions
    maxiter: int
    default_warm_start: Callable | None
    repeat: int = 1

    def __post_init__(self):
        self.repeat = integer(self.repeat, "repeat", 1)
        if self.repeat != 1 and self.value_kwargs is not None:
            raise ValueError(f"repeat: the long-horizon OCP without terminal (repeat > 1) takes no value network, got repeat = "
                             f"{self.repeat} with value_kwargs {self.value_kwargs!r}")

    def problem_recipe(self) -> bytes:
        """``make_problem`` and ``default_warm_start`` pickled (CasADi expressions included): what a worker
        builds the problem from. The heavy part of the recipe (a closure over a robot's models can be
        hundreds of MB), the same for every iteration of a run: :class:`RayExecutor` pickles it once."""
        return dumps_casadi((self.make_problem, self.default_warm_start), "make_problem, default_warm_start",
                            "use the process pool (executor='process')")

    def recipe(self, problem_recipe: bytes, x0: np.ndarray) -> bytes:
        """Everything but the solver and the weights, pickled: ``problem_recipe`` (:meth:`problem_recipe`),
        the state the problem is built at (``x0``; each task sets its own), the value network's
        ``value_kwargs``, the solver's name, options and ``maxiter``."""
        from ray import cloudpickle

        return cloudpickle.dumps((problem_recipe, np.asarray(x0, dtype=float), self.value_kwargs, self.solver_name,
                                  self.solver_options, self.maxiter, self.repeat))


def repeated_problem(make_problem: Callable, x0: np.ndarray, repeat: int) -> ocp.ShootingProblem:
    """The OCP of ``repeat`` times the horizon of ``make_problem(x0, None)`` without terminal cost: its running models
    ``repeat`` times, its terminal (none) once — the horizon ``n·T`` value ``Vⁿ`` stands for; the run-time parameter
    values ``make_problem`` set are kept node by node."""
    repeat = integer(repeat, "repeat", 1)
    base = make_problem(x0, None)
    if repeat == 1:
        return base
    long = ocp.ShootingProblem(base.x0, list(base.running_models) * repeat, base.terminal_model)
    ps, running = base.ps, sum(m.nparam for m in base.running_models)
    long.ps = np.concatenate([np.tile(ps[:running], repeat), ps[running:]])
    return long


def solve_task(solver: ocp.SolverDDP, maxiter: int, default_warm_start: Callable | None, task: Task) -> dict:
    """Solve the OCP of ``task = (i, x0, xs0, us0)`` with ``solver`` (``xs0 = None``: the default
    warm start, ``x0`` everywhere and zero controls if there is none); the value gradient
    ``Vx[0]`` is recomputed at the returned iterate (one more derivative + backward pass)."""
    i, x0, xs0, us0 = task
    problem = solver.problem
    problem.x0 = x0
    if xs0 is None:
        xs0, us0 = default_warm_start(problem) if default_warm_start is not None else ([x0] * (problem.T + 1), np.zeros((problem.T, problem.nu)))
        xs0, us0 = np.asarray(xs0, dtype=float), np.asarray(us0, dtype=float)
        xs0[0] = x0
    res = solver.solve(list(xs0), list(us0), maxiter=maxiter)
    ok = res.status in (ocp.SolverStatus.CONVERGED, ocp.SolverStatus.MAX_ITER) and np.isfinite(res.cost)
    Vx0 = np.full(problem.ndx, np.nan)
    if ok:
        ok = solver.calc_diff() and solver.backward_pass()
        Vx0 = np.asarray(solver.Vx[0], dtype=float).copy() if ok else Vx0
        ok = ok and bool(np.all(np.isfinite(Vx0)))
    return {"index": i, "ok": bool(ok), "status": res.status.name, "iterations": res.iterations, "cost": float(res.cost),
            "Vx0": Vx0, "xs": np.asarray(res.xs), "us": np.asarray(res.us)}


class Executor:
    """Solves the tasks of a :class:`SolveJob`; a context manager around a run."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def map(self, job: SolveJob, tasks: list[Task], bar: tqdm) -> list[dict]:
        raise NotImplementedError


# ---- local process pool ------------------------------------------------------------------------
#: What a forked worker inherits: the current job.
_INHERITED: dict = {}


def _solve_inherited(task: Task) -> dict:
    job = _INHERITED["job"]
    return solve_task(job.solver, job.maxiter, job.default_warm_start, task)


def _init_worker() -> None:
    torch.set_num_threads(1)


class LocalPool(Executor):
    """``workers`` forked processes (1: solve in-process); ``retries``: fresh pools after a worker died."""

    def __init__(self, workers: int | None = None, retries: int = 3):
        self.workers = max(1, os.cpu_count() or 1) if workers is None else integer(workers, "workers", 1)
        self.retries = integer(retries, "retries", 0)

    def map(self, job: SolveJob, tasks: list[Task], bar: tqdm) -> list[dict]:
        if self.workers == 1:
            out = []
            for t in tasks:
                out.append(solve_task(job.solver, job.maxiter, job.default_warm_start, t))
                bar.update()
            return out
        pending = {t[0]: t for t in tasks}
        out: list[dict] = []
        broken = 0
        _INHERITED["job"] = job
        try:
            while pending:
                try:
                    with cf.ProcessPoolExecutor(min(self.workers, len(pending)), mp_context=mp.get_context("fork"),
                                                initializer=_init_worker) as pool:
                        for fut in cf.as_completed([pool.submit(_solve_inherited, t) for t in pending.values()]):
                            r = fut.result()
                            out.append(r)
                            pending.pop(r["index"])
                            bar.update()
                except cf.process.BrokenProcessPool as e:
                    broken += 1
                    if broken > self.retries:
                        raise RuntimeError(f"∂PVP: a worker process died {broken} times in this iteration "
                                           f"({len(pending)} OCPs unsolved; retries = {self.retries})") from e
                    warnings.warn(f"∂PVP: a worker process died ({e}); solving the {len(pending)} OCPs not yet "
                                  "returned in a fresh pool", RuntimeWarning, stacklevel=2)
        finally:
            _INHERITED.clear()
        return out


# ---- Ray ---------------------------------------------------------------------------------------
@dataclass
class _Built:
    """A Ray worker's solver rebuilt from a recipe, and the digest of the weights it holds."""

    solver: ocp.SolverDDP
    terminal: object | None          # the parametric GaussNewtonTerminal (None: no terminal cost)
    value_kwargs: dict | None
    maxiter: int
    default_warm_start: Callable | None
    loaded: str | None = None


#: Per Ray worker process: recipe digest -> _Built
_BUILT: dict[str, _Built] = {}


def weights_digest(weights: dict | None) -> str | None:
    """A digest of a state dict's tensors (``None`` for none): which network's weights a result was made with."""
    if weights is None:
        return None
    h = hashlib.sha256()
    for key in sorted(weights):
        h.update(key.encode() + weights[key].detach().cpu().double().numpy().tobytes())
    return h.hexdigest()


def _build(recipe: bytes, weights: dict | None, wdigest: str | None) -> _Built:
    from ray import cloudpickle

    heavy, x0, value_kwargs, solver_name, options, maxiter, repeat = cloudpickle.loads(recipe)
    make_problem, default_ws = loads_casadi(heavy)
    terminal = None
    if value_kwargs is None:
        problem = repeated_problem(make_problem, x0, repeat)
    else:
        state = make_problem(x0, None).state
        terminal = GaussNewtonTerminal(_value_net(state.nx, value_kwargs, weights), state, parametric=True)
        problem = make_problem(x0, terminal)
    built = _Built(SOLVERS[solver_name](problem, options=options), terminal, value_kwargs, maxiter, default_ws, wdigest)
    if terminal is not None and problem.terminal_model is not terminal:
        built.terminal = None   # weights baked in at construction: rebuilt when they change
    return built


def _value_net(nx: int, value_kwargs: dict, weights: dict):
    net = ResidualValueNet(nx, **value_kwargs)
    net.load_state_dict(weights)
    return net


def _ray_solve(recipe: bytes, recipe_digest: str, weights: dict | None, wdigest: str | None, task: Task) -> dict:
    """A Ray task: the worker's cached solver for this recipe (built on first use), this iteration's
    weights swapped in as parameters (once per iteration), then :func:`solve_task`."""
    torch.set_num_threads(1)
    built = _BUILT.get(recipe_digest)
    if built is None or (built.terminal is None and built.loaded != wdigest):
        _BUILT.pop(recipe_digest, None)
        while len(_BUILT) >= 2:   # two problems per worker process at a time (an iteration's OCPs and its long ones):
            _BUILT.pop(next(iter(_BUILT)))   # the least recently used goes
        built = _build(recipe, weights, wdigest)
    _BUILT[recipe_digest] = _BUILT.pop(recipe_digest, built)   # now the most recently used
    if built.loaded != wdigest:
        built.terminal.load_weights(built.solver.problem, _value_net(built.solver.problem.nx, built.value_kwargs, weights))
        built.loaded = wdigest
    return solve_task(built.solver, built.maxiter, built.default_warm_start, task)


class RayExecutor(Executor):
    """Ray tasks, one CPU each. ``address``: an existing cluster (``"auto"``, ``"ray://host:port"``);
    ``None`` starts a local one with ``num_cpus`` CPUs (default: the machine's) for the run, shut down
    after it. ``max_retries``: re-executions of a task whose worker died. ``init_kwargs`` go to
    ``ray.init``."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None, max_retries: int = 3,
                 init_kwargs: dict | None = None):
        try:
            import ray  # noqa: F401
        except ImportError as e:
            raise ValueError("executor: the Ray executor needs ray; pip install 'crocas[distributed]'") from e
        if address is not None and not isinstance(address, str):
            raise ValueError(f"address: expected a Ray cluster address (str) or None, got {address!r}")
        self.address = address
        self.num_cpus = None if num_cpus is None else integer(num_cpus, "num_cpus", 1)
        self.max_retries = integer(max_retries, "max_retries", 0)
        self.init_kwargs = dict(init_kwargs or {})
        self._started = False
        # for the run (cleared when the cluster is left): the pickled problem recipe per (make_problem,
        # default_warm_start) — the callables are held, so their ids are not reused — with the state it is
        # built at (the run's first), and the object-store reference of each recipe put
        self._problems: dict[tuple[int, int], tuple] = {}
        self._refs: dict[str, object] = {}

    def __enter__(self) -> "RayExecutor":
        import ray

        if not ray.is_initialized():
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            kwargs = {"log_to_driver": False, **self.init_kwargs}
            if self.address is None:   # a new local cluster (connecting to one refuses these)
                kwargs = {"include_dashboard": False, "num_cpus": self.num_cpus, **kwargs}
            # "local": always a new instance — with address=None Ray would try the last cluster
            # started on this machine (/tmp/ray/ray_current_cluster), even a dead one
            ray.init(address="local" if self.address is None else self.address, **kwargs)
            self._started = True
        return self

    def __exit__(self, *exc) -> None:
        import ray

        self._problems.clear()
        self._refs.clear()
        if self._started:
            ray.shutdown()
            self._started = False

    def _recipe(self, job: SolveJob) -> tuple[bytes, str]:
        """``job``'s recipe and its digest, its problem part pickled once per run: every iteration of a
        run gives the same recipe (but for the value network's presence), so a worker keeps the solver it
        built and only swaps the weights."""
        key = (id(job.make_problem), id(job.default_warm_start))
        hit = self._problems.get(key)
        if hit is None:
            hit = self._problems[key] = (job.make_problem, job.default_warm_start, job.problem_recipe(),
                                         np.array(job.x0, dtype=float))
        recipe = job.recipe(hit[2], hit[3])
        return recipe, hashlib.sha256(recipe).hexdigest()

    def map(self, job: SolveJob, tasks: list[Task], bar: tqdm) -> list[dict]:
        import ray

        if not ray.is_initialized():
            with self:
                return self.map(job, tasks, bar)
        recipe, digest = self._recipe(job)
        weights = None if job.weights is None else {k: v.detach().cpu().clone() for k, v in job.weights.items()}
        if digest not in self._refs:
            self._refs[digest] = ray.put(recipe)
        recipe_ref, weights_ref = self._refs[digest], ray.put(weights)
        remote = ray.remote(num_cpus=1, max_retries=self.max_retries)(_ray_solve)
        futures = [remote.remote(recipe_ref, digest, weights_ref, weights_digest(weights), t) for t in tasks]
        out = []
        try:
            while futures:
                done, futures = ray.wait(futures, num_returns=1)
                out.extend(ray.get(done))
                bar.update(len(done))
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayTaskError) as e:
            for f in futures:
                ray.cancel(f, force=True)
            raise RuntimeError(f"∂PVP: solving on Ray failed ({type(e).__name__}; a task whose worker died is "
                               f"retried {self.max_retries} times): {e}") from e
        return out


def make_executor(executor: str | Executor, workers: int | None) -> Executor:
    """``"process"`` (a :class:`LocalPool` of ``workers``), ``"ray"`` (a local :class:`RayExecutor`
    with ``workers`` CPUs) or an :class:`Executor`."""
    if isinstance(executor, Executor):
        return executor
    if executor == "process":
        return LocalPool(workers)
    if executor == "ray":
        return RayExecutor(num_cpus=workers)
    raise ValueError(f"executor: expected 'process', 'ray' or an Executor (LocalPool, RayExecutor), got {executor!r}")


def run_tasks(executor: Executor, job: SolveJob, tasks: Iterable[Task], desc: str, progress: bool) -> list[dict]:
    """All results of ``tasks`` under a tqdm bar."""
    tasks = list(tasks)
    with tqdm(total=len(tasks), desc=desc, disable=not progress, leave=False) as bar:
        return executor.map(job, tasks, bar)
