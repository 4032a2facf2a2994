r"""The ∂PVP loop (Parag & Mansard 2022, §3): solve OCPs, learn the value, extend the horizon.

Iteration 1 solves ``N`` OCPs of horizon ``T`` from sampled initial states with *no* terminal cost
(``make_problem(x0, None)``) and trains the value network ``V¹`` on ``(x0, cost, Vx[0])`` (Sobolev)
and the trajectory networks on ``(x0, xs[1:], us)``. Iteration ``n`` solves the OCPs with ``Vⁿ⁻¹`` as
Gauss-Newton terminal cost, warm-started from the trajectory networks, and retrains ``Vⁿ``; by
induction ``Vⁿ`` approximates the value of horizon ``n·T``. The trajectory networks are trained at
the first iteration and again at the last iteration of each :meth:`DPVP.run` (as in the paper;
``retrain_trajectory="every"`` retrains them every iteration).

Per iteration the loop records the mean/median solver iterations, the number of failed solves, the
Bellman residual ``mean|Vⁿ − Vⁿ⁻¹| / mean|Vⁿ|`` on fixed validation states, training losses and wall
times. OCPs are solved by an executor (:mod:`~crocas.learned_terminal.executors`: a ``fork``-ed process pool inheriting the
solver built once per iteration, so nothing is re-compiled — the default — or Ray tasks) with a tqdm
progress bar; either gives the same dataset. After solving, the
dataset is checkpointed (``data_NNN.pt``); after training, networks + history (``iter_NNN.pt``).
``run`` resumes from the last files found, so an interruption loses at most the OCPs in flight.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import os
import time
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .. import ocp
from ..ocp.validation import as_vector, integer, real
from . import checkpoint
from .executors import SOLVERS, Executor, SolveJob, make_executor, repeated_problem, run_tasks, weights_digest
from .networks import ResidualValueNet, TrajectoryNet
from .terminal import GaussNewtonTerminal
from .training import TrainOptions, fit_trajectory, sobolev_fit

log = logging.getLogger(__name__)


def _source_digest(*fns: Callable | None) -> str:
    """A digest of the code of the callables ``fns`` (their source text where Python finds it, else their
    compiled code and constants): what a checkpoint records of ``make_problem``, ``sample_x0`` and
    ``default_warm_start`` when no ``task_version`` is given."""
    h = hashlib.sha256()
    for fn in fns:
        if fn is None:
            h.update(b"<none>")
            continue
        try:
            h.update(inspect.getsource(fn).encode())
        except (OSError, TypeError):
            code = getattr(fn, "__code__", None) or getattr(getattr(fn, "__call__", None), "__code__", None)
            h.update(repr((getattr(fn, "__qualname__", type(fn).__qualname__),
                           code.co_code if code else b"", code.co_consts if code else ())).encode())
    return "source:" + h.hexdigest()[:16]


def _set_aside(path: Path, exc: Exception, then: str) -> None:
    damaged = path.with_suffix(path.suffix + ".damaged")
    path.replace(damaged)
    warnings.warn(f"{exc}; moved to {damaged.name}, {then}", RuntimeWarning, stacklevel=3)


class DPVP:
    r"""∂PVP on a family of OCPs ``make_problem(x0, terminal_model) -> ShootingProblem``.

    Parameters
    ----------
    make_problem : callable
        ``(x0, terminal) -> ShootingProblem`` of horizon ``horizon``; ``terminal`` is ``None`` (no
        terminal cost, iteration 1) or the learned terminal model to use. ``x0`` may only be the problem's
        initial state: one problem is built and re-used for every start (``problem.x0`` is reassigned), by
        the driver and by every executor's workers.
    sample_x0 : callable
        ``(rng: numpy.random.Generator, n) -> (n, nx)`` initial states.
    horizon, samples_per_iter : int
        ``T`` and ``N``.
    checkpoint_dir : path
        Where the versioned files go; an existing folder of the same task is resumed.
    task_name : str
        Stored in and checked against the checkpoints.
    task_version : str, optional
        What the checkpoints record of the three callables (``make_problem``, ``sample_x0``,
        ``default_warm_start``): by default a digest of their source code, so that resuming after
        editing them is refused; give a version tag of your own to decide when a change matters
        (the states ``sample_x0`` draws and the models ``make_problem`` builds are recorded either way).
    solver : "ddp" or "fddp"; maxiter; solver_options (``SolverOptions`` keywords, e.g. th_stop).
    default_warm_start : callable, optional
        ``problem -> (xs, us)`` for iteration 1 (default: ``x0`` everywhere, zero controls).
    value_net, state_net, control_net : dict
        Keyword arguments of :class:`ResidualValueNet` / :class:`TrajectoryNet` (sizes, activations).
    value_training, trajectory_training : TrainOptions
    retrain_trajectory : "start_end" (the paper: first and last iteration of a run) or "every".
    trajectory_data : "all" (the solutions of every iteration so far) or "last" (this iteration's).
    n_validation : int
        Fixed validation states (for the Bellman residual), drawn with ``sample_x0``.
    workers : int
        Processes solving OCPs (default: the machine's cores; 1 solves in-process), or the CPUs of
        the local Ray cluster started with ``executor="ray"``.
    executor : "process" (default), "ray" or an :class:`~.executors.Executor`
        Where the OCPs are solved: :class:`~.executors.LocalPool` or
        :class:`~.executors.RayExecutor` (``RayExecutor(address=...)`` for an existing cluster;
        needs ``pip install 'crocas[distributed]'``).
    torch_threads : int
        Threads torch trains with (default 1: these networks are small, and OpenMP threads that
        spin on a busy machine cost more than they give).
    seed : int
        Seeds the samples of every iteration (``rng([seed, n])``) and the training.
    augment : float
        Data augmentation from the states the OCPs reach (the ∂PVP paper's remedy for a value that does not extend
        the horizon): from iteration 2 on, this fraction of the ``N`` starts (rounded) are states reached by the
        previous iteration's solutions instead of ``sample_x0`` draws — there the previous value was used as the
        terminal cost, so there the next one must be right. Default 0 (none).
    augment_from : "terminal" or "trajectory"
        Which reached states: the solutions' final states ``x_T`` (default), or states at any node ``1..T``.
    augment_targets : "bellman" or "long"
        The value targets at the augmented starts. ``"bellman"`` (default): as every other start's, the OCP of
        horizon ``T`` with ``Vⁿ⁻¹`` as terminal, ``ℓ(T nodes) + Vⁿ⁻¹(x_T)`` — biased wherever ``Vⁿ⁻¹`` is, and the
        OCPs steer ``x_T`` to where it underestimates. ``"long"``: the long-horizon solution from those states, the
        OCP of horizon ``n·T`` without terminal cost (``make_problem(x, None)``'s running models ``n`` times), whose
        cost and ``Vx[0]`` are ``V(x, n·T)`` itself, what ``Vⁿ`` stands for (only converged solves count); the
        trajectory networks learn its first ``T`` nodes, and the next iteration's augmented starts are drawn from
        every solution of this one, these included (their node-``T`` states: states along long-horizon optima).
    refine : int
        On-policy refinement rounds per iteration (default 0): after fitting ``Vⁿ``, solve the iteration's OCPs from
        its sampler draws with ``Vⁿ`` itself as terminal, compute the long-horizon targets ``V(x_T, n·T)`` (as
        ``augment_targets="long"``) at the final states ``x_T`` they reach, add them to the dataset and fit ``Vⁿ``
        again from its weights; ``refine`` times. A network's errors are its own — each ``Vⁿ`` is a new network — and
        an OCP with it as terminal steers ``x_T`` to where it underestimates: these rounds put the data there. The
        history records, per round, the median of ``Vⁿ(x_T) / V(x_T, n·T)`` before the refit.
    """

    def __init__(
        self,
        make_problem: Callable[[np.ndarray, ocp.ActionModelAbstract | None], ocp.ShootingProblem],
        sample_x0: Callable[[np.random.Generator, int], np.ndarray],
        horizon: int,
        samples_per_iter: int,
        checkpoint_dir: str | os.PathLike,
        task_name: str = "task",
        task_version: str | None = None,
        solver: str = "fddp",
        maxiter: int = 200,
        solver_options: dict | None = None,
        default_warm_start: Callable | None = None,
        value_net: dict | None = None,
        state_net: dict | None = None,
        control_net: dict | None = None,
        value_training: TrainOptions | None = None,
        trajectory_training: TrainOptions | None = None,
        n_validation: int = 64,
        workers: int | None = None,
        seed: int = 0,
        retrain_trajectory: str = "start_end",
        trajectory_data: str = "all",
        progress: bool = True,
        torch_threads: int = 1,
        executor: str | Executor = "process",
        augment: float = 0.0,
        augment_from: str = "terminal",
        augment_targets: str = "bellman",
        refine: int = 0,
    ):
        horizon, samples_per_iter = integer(horizon, "horizon", 1), integer(samples_per_iter, "samples_per_iter", 2)
        maxiter, n_validation = integer(maxiter, "maxiter", 1), integer(n_validation, "n_validation", 1)
        if solver not in SOLVERS:
            raise ValueError(f"solver: expected one of {sorted(SOLVERS)}, got {solver!r}")
        if retrain_trajectory not in ("start_end", "every"):
            raise ValueError(f"retrain_trajectory: expected 'start_end' or 'every', got {retrain_trajectory!r}")
        if trajectory_data not in ("all", "last"):
            raise ValueError(f"trajectory_data: expected 'all' or 'last', got {trajectory_data!r}")
        self.trajectory_data = trajectory_data
        self.augment = real(augment, "augment")
        if not 0.0 <= self.augment < 1.0:
            raise ValueError(f"augment: expected the fraction in [0, 1) of each iteration's starts taken from the states the "
                             f"previous OCPs reached, got {augment!r}")
        if augment_from not in ("terminal", "trajectory"):
            raise ValueError(f"augment_from: expected 'terminal' or 'trajectory', got {augment_from!r}")
        self.augment_from = augment_from
        if augment_targets not in ("bellman", "long"):
            raise ValueError(f"augment_targets: expected 'bellman' (the T-node OCPs with the previous value as terminal) or "
                             f"'long' (the n·T-node OCPs without terminal), got {augment_targets!r}")
        if augment_targets == "long" and not self.augment:
            raise ValueError(f"augment_targets: 'long' gives the augmented starts their targets, it needs augment > 0, "
                             f"got augment={augment!r}")
        self.augment_targets = augment_targets
        self.refine = integer(refine, "refine", 0)
        if not callable(make_problem) or not callable(sample_x0):
            raise ValueError("make_problem, sample_x0: expected callables")
        self.make_problem, self.sample_x0 = make_problem, sample_x0
        self.T, self.N, self.seed = horizon, samples_per_iter, seed
        if int(round(self.augment * self.N)) >= self.N:
            raise ValueError(f"augment: expected a fraction that leaves at least one of the {self.N} starts to the sampler, "
                             f"got {augment!r} (round({augment!r} · {self.N}) = {int(round(self.augment * self.N))})")
        self.task_name, self.solver_name, self.maxiter = task_name, solver, maxiter
        if task_version is not None and not isinstance(task_version, str):
            raise ValueError(f"task_version: expected a string (a version tag of the task's callables) or None, got {task_version!r}")
        self.task_version = task_version
        self.solver_options = ocp.SolverOptions(**(solver_options or {}))
        self.default_warm_start = default_warm_start
        self.value_kwargs, self.state_kwargs, self.control_kwargs = dict(value_net or {}), dict(state_net or {}), dict(control_net or {})
        self.value_training = value_training or TrainOptions()
        self.trajectory_training = trajectory_training or TrainOptions(epochs=1000, patience=100)
        self.workers = max(1, os.cpu_count() or 1) if workers is None else integer(workers, "workers", 1)
        self.executor = make_executor(executor, self.workers)
        self.retrain_trajectory, self.progress = retrain_trajectory, progress
        self.torch_threads = int(torch_threads)
        self.folder = Path(checkpoint_dir)
        self.nx = None
        self.validation_x0 = self._samples(np.random.default_rng([seed, 10**6]), n_validation, "n_validation")
        try:
            probe = make_problem(self.validation_x0[0], None)
        except ValueError as e:
            raise ValueError(f"make_problem, sample_x0: building the OCP from a sampled x0 of shape "
                             f"{self.validation_x0[0].shape} failed: {e}") from e
        if not isinstance(probe, ocp.ShootingProblem):
            raise ValueError(f"make_problem: expected it to return an ocp.ShootingProblem, got {type(probe).__name__}")
        if probe.T != horizon:
            raise ValueError(f"make_problem: expected problems of horizon T = {horizon}, got T = {probe.T}")
        self.state, self.nx, self.nu = probe.state, probe.nx, probe.nu
        if self.validation_x0.shape[1] != self.nx:
            raise ValueError(f"sample_x0: expected states of size nx = {self.nx} (the problem's), "
                             f"got shape {self.validation_x0.shape}")
        self._header = checkpoint.header(task_name, self.nx, self.nu, horizon, self._fingerprint(probe))
        self.value_net: ResidualValueNet | None = None
        self.state_net: TrajectoryNet | None = None
        self.control_net: TrajectoryNet | None = None
        self.history: list[dict] = []
        self.iteration = 0
        #: (parametric learned terminal, solver) reused by every iteration from the second on
        self._learned: tuple[GaussNewtonTerminal, ocp.SolverDDP] | None = None
        #: (n, solver of the n·T-node OCP without terminal) of the last iteration that needed one
        self._long: tuple[int, ocp.SolverDDP] | None = None
        self._resume()

    # ---- public API ---------------------------------------------------------------------------
    def terminal(self) -> GaussNewtonTerminal | None:
        """The current learned terminal model (``None`` before the first iteration)."""
        return None if self.value_net is None else GaussNewtonTerminal(self.value_net, self.state)

    def value(self, X: np.ndarray) -> np.ndarray:
        """``Vⁿ(x)`` (M,) of the current network at states ``X`` (M, nx)."""
        if self.value_net is None:
            raise ValueError("value: no value network yet; call run() first")
        with torch.no_grad():
            return self.value_net(torch.as_tensor(np.atleast_2d(X), dtype=torch.float64)).numpy()

    def warm_start(self, x0: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """``(xs, us)`` predicted by the trajectory networks for ``x0`` (xs[0] = x0)."""
        xs, us = self._predict(np.atleast_2d(np.asarray(x0, dtype=float)))
        return list(xs[0]), list(us[0])

    def mpc(self, x0: np.ndarray, maxiter: int = 1, learned_terminal: bool = True, **options) -> ocp.MPC:
        """A receding-horizon controller (:class:`~crocas.ocp.MPC`) on this loop's OCP of horizon T
        from ``x0``: terminal = the learned value (Gauss-Newton; ``learned_terminal=False``: the OCP
        without terminal cost, for comparison), first warm start from the trajectory networks at
        ``x0``, then the shifted previous solution; ``maxiter`` iterations of this loop's solver per
        step (``options``: solver options, default the loop's)."""
        if self.value_net is None:
            raise ValueError("mpc: no value network yet; call run() first")
        x0 = as_vector(x0, "x0", size=self.nx)
        terminal = GaussNewtonTerminal(self.value_net, self.state) if learned_terminal else None
        problem = self.make_problem(x0, terminal)
        xs, us = self.warm_start(x0)
        opts = {**asdict(self.solver_options), **options}
        return ocp.MPC(problem, SOLVERS[self.solver_name], maxiter=maxiter, xs_init=xs, us_init=us, **opts)

    def networks_at(self, n: int) -> tuple[ResidualValueNet, TrajectoryNet, TrajectoryNet]:
        """The (value, state, control) networks after iteration ``n``, from its checkpoint."""
        files = checkpoint.iteration_files(self.folder, "iter")
        if n not in files:
            raise ValueError(f"n: expected a completed iteration in {sorted(files)}, got {n!r}")
        return self._load_networks(checkpoint.load(files[n], self._header))

    def run(self, iterations: int) -> list[dict]:
        """Run until ``iterations`` iterations are complete (resuming); returns the history."""
        iterations = integer(iterations, "iterations", 1)
        if self.iteration >= iterations:
            return self.history
        with self.executor:
            while self.iteration < iterations:
                n = self.iteration + 1
                data = self._data(n)
                self._train(n, data, last=n == iterations)
        return self.history

    # ---- internals ----------------------------------------------------------------------------
    def _samples(self, rng: np.random.Generator, n: int, what: str) -> np.ndarray:
        X = np.asarray(self.sample_x0(rng, n), dtype=float)
        nx = "nx" if self.nx is None else self.nx
        if X.ndim != 2 or X.shape[0] != n or (self.nx is not None and X.shape[1] != self.nx) or not np.all(np.isfinite(X)):
            raise ValueError(f"sample_x0: expected a finite array of shape ({n}, {nx}) for {what}, got shape {X.shape}"
                             f"{'' if np.all(np.isfinite(X)) else ' with non-finite entries'}")
        return X

    def _predict(self, X0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.state_net is None or self.control_net is None:
            raise ValueError("warm_start: no trajectory networks yet; call run() first")
        with torch.no_grad():
            t = torch.as_tensor(X0, dtype=torch.float64)
            X, U = self.state_net(t).numpy(), self.control_net(t).numpy()
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
            raise ValueError("warm_start: the trajectory networks predicted non-finite states or controls")
        xs = np.concatenate([X0[:, None, :], X], axis=1)
        return xs, U

    def _fingerprint(self, probe: ocp.ShootingProblem) -> dict[str, str]:
        """Every part of the task definition a checkpoint depends on, as strings (digests for models)."""
        h = hashlib.sha256()
        for m in probe.distinct_models:
            if isinstance(m, ocp.SymbolicActionModel):
                h.update(m.calc_fn.serialize().encode() + m.diff_fn.serialize().encode())
            else:
                h.update(f"{type(m).__module__}.{type(m).__qualname__}:{m.name}:{m.nx}:{m.nu}".encode())
        h.update(repr(probe.parameter_names).encode() + probe.ps.tobytes())   # targets, weights: not in the Functions
        dts = sorted({float(m.dt) for m in probe.running_models if hasattr(m, "dt")})
        # the start distribution by what it draws (the validation states and iteration 1's samples): another
        # sampler, or the same one over another range, would mix two datasets in one folder
        draws = hashlib.sha256(self.validation_x0.tobytes())
        draws.update(self._samples(np.random.default_rng([self.seed, 1]), self.N, "iteration 1").tobytes())
        return {
            "models": h.hexdigest()[:16], "sample_x0": draws.hexdigest()[:16],
            "callables": self.task_version if self.task_version is not None else _source_digest(
                self.make_problem, self.sample_x0, self.default_warm_start),
            "dt": repr(dts), "seed": repr(self.seed), "samples_per_iter": repr(self.N),
            "n_validation": repr(len(self.validation_x0)), "solver": f"{self.solver_name} maxiter={self.maxiter}",
            "solver_options": repr(asdict(self.solver_options)), "value_net": repr(sorted(self.value_kwargs.items())),
            "state_net": repr(sorted(self.state_kwargs.items())), "control_net": repr(sorted(self.control_kwargs.items())),
            "value_training": repr(asdict(self.value_training)), "trajectory_training": repr(asdict(self.trajectory_training)),
            "retrain_trajectory": self.retrain_trajectory, "trajectory_data": self.trajectory_data,
            # recorded when used (so the checkpoints of loops without augmentation stay those of earlier versions)
            **({"augment": f"{self.augment!r} from {self.augment_from}"
                           + ("" if self.augment_targets == "bellman" else f", {self.augment_targets} targets")} if self.augment else {}),
            **({"refine": f"{self.refine} rounds"} if self.refine else {}),
        }

    def _resume(self) -> None:
        """Resume from the newest readable ``iter_NNN.pt``; a damaged one is set aside (renamed
        ``*.damaged``) with a warning and the previous iteration is used (its work is redone)."""
        done = checkpoint.iteration_files(self.folder, "iter")
        for n in sorted(done, reverse=True):
            try:
                ck = checkpoint.load(done[n], self._header)
            except checkpoint.DamagedCheckpoint as exc:
                _set_aside(done[n], exc, f"falling back to iteration {n - 1}" if n > 1 else "starting afresh")
                continue
            self.value_net, self.state_net, self.control_net = self._load_networks(ck)
            self.history = list(ck["history"])
            self.iteration = n
            log.info("resumed %s at iteration %d from %s", self.task_name, n, done[n])
            return

    def _make_nets(self) -> tuple[ResidualValueNet, TrajectoryNet, TrajectoryNet]:
        return (ResidualValueNet(self.nx, **self.value_kwargs), TrajectoryNet(self.nx, self.T, self.nx, **self.state_kwargs),
                TrajectoryNet(self.nx, self.T, self.nu, **self.control_kwargs))

    def _load_networks(self, ck: dict) -> tuple[ResidualValueNet, TrajectoryNet, TrajectoryNet]:
        nets = self._make_nets()
        for net, key in zip(nets, ("value_net", "state_net", "control_net")):
            try:
                net.load_state_dict(ck[key])
            except RuntimeError as e:
                raise ValueError(f"checkpoint: {key} does not match this loop's network sizes ({e})") from None
        return nets

    def _data(self, n: int) -> dict:
        """The solved OCPs of iteration ``n`` (loaded if already checkpointed)."""
        path = self.folder / f"data_{n:03d}.pt"
        if path.exists():
            try:
                return checkpoint.load(path, self._header)["data"]
            except checkpoint.DamagedCheckpoint as exc:
                _set_aside(path, exc, "solving its OCPs again")
        x0s = self._starts(n)
        t0 = time.perf_counter()  # solve time includes building (and code-generating) the solver
        solver = self._iteration_solver(x0s[0])
        build_time = time.perf_counter() - t0
        k = self.long_targets(n)   # the last k starts: targets from the n·T-node OCPs without terminal
        tasks = self._tasks(x0s[:self.N - k])
        job = SolveJob(solver, self.make_problem, x0s[0], None if self.value_net is None else self.value_kwargs,
                       None if self.value_net is None else self.value_net.state_dict(), self.solver_name,
                       self.solver_options, self.maxiter, self.default_warm_start)
        results = run_tasks(self.executor, job, tasks, f"∂PVP iteration {n}: solving {len(tasks)} OCPs", self.progress)
        if k:
            results += self._long_targets(n, x0s[self.N - k:], first=self.N - k)
        solve_time = time.perf_counter() - t0
        results.sort(key=lambda r: r["index"])
        data = {
            "x0": torch.as_tensor(x0s),
            "ok": torch.as_tensor([r["ok"] for r in results]),
            "iterations": torch.as_tensor([r["iterations"] for r in results]),
            "cost": torch.as_tensor([r["cost"] for r in results], dtype=torch.float64),
            "Vx0": torch.as_tensor(np.stack([r["Vx0"] for r in results])),
            "xs": torch.as_tensor(np.stack([r["xs"] for r in results])),
            "us": torch.as_tensor(np.stack([r["us"] for r in results])),
            "status": [r["status"] for r in results],
            "solve_time": solve_time,
            "build_time": build_time,
        }
        checkpoint.save({**self._header, "iteration": n, "data": data}, path)
        return data

    def _tasks(self, x0s: np.ndarray) -> list[tuple]:
        """The executor's tasks ``(i, x0, xs0, us0)`` from ``x0s``: warm-started by the trajectory networks, or (iteration
        1, none yet) by the default warm start."""
        if self.state_net is None:
            return [(i, x0, None, None) for i, x0 in enumerate(x0s)]
        XS, US = self._predict(x0s)
        return [(i, x0, XS[i], US[i]) for i, x0 in enumerate(x0s)]

    def augmented(self, n: int) -> int:
        """How many of iteration ``n``'s starts are states reached by iteration ``n − 1``'s solutions."""
        return 0 if n < 2 else int(round(self.augment * self.N))

    def long_targets(self, n: int) -> int:
        """How many of iteration ``n``'s starts (the last ones) get their targets from the ``n·T``-node OCP without
        terminal (``augment_targets="long"``: the augmented starts)."""
        return self.augmented(n) if self.augment_targets == "long" else 0

    def _long_targets(self, n: int, X: np.ndarray, first: int = 0, what: str = "targets") -> list[dict]:
        """The OCPs of horizon ``n·T`` without terminal cost (``make_problem(x, None)``'s running models ``n`` times)
        from the states ``X``, solved by the executor (indices ``first, first + 1, …``): their cost and ``Vx[0]`` are
        ``V(x, n·T)`` (``ok`` only where FDDP converged); ``xs``, ``us`` cut to the first ``T`` nodes; in index order."""
        if self._long is None or self._long[0] != n:
            self._long = (n, SOLVERS[self.solver_name](repeated_problem(self.make_problem, X[0], n), options=self.solver_options))
        job = SolveJob(self._long[1], self.make_problem, X[0], None, None, self.solver_name, self.solver_options,
                       self.maxiter, self.default_warm_start, repeat=n)
        tasks = [(first + i, x, None, None) for i, x in enumerate(X)]
        out = run_tasks(self.executor, job, tasks, f"∂PVP iteration {n}: {len(X)} {what} over {n * self.T} nodes", self.progress)
        # a value target is the optimum's: an iterate stopped at maxiter (gaps possibly open) is not one
        return [{**r, "ok": r["ok"] and r["status"] == ocp.SolverStatus.CONVERGED.name,
                 "xs": r["xs"][:self.T + 1], "us": r["us"][:self.T]} for r in sorted(out, key=lambda r: r["index"])]

    def _refinement(self, n: int, r: int, value_net: ResidualValueNet, data: dict) -> dict:
        """Round ``r`` of iteration ``n``'s refinement (:attr:`refine`): the final states ``x_T`` of the OCPs with
        ``value_net`` as terminal from the iteration's sampler draws, ``value_net(x_T)`` and the long-horizon targets
        there (checkpointed as ``refine_NNN_R.pt`` with the digest of ``value_net``'s weights; loaded if present and made
        by the same weights, else solved again)."""
        path = self.folder / f"refine_{n:03d}_{r}.pt"
        digest = weights_digest(value_net.state_dict())
        if path.exists():
            try:
                saved = checkpoint.load(path, self._header)
                if saved.get("weights") == digest:
                    return saved["data"]
                log.info("%s: made by other weights than this run's V%d (round %d); solving its OCPs again", path, n, r)
            except checkpoint.DamagedCheckpoint as exc:
                _set_aside(path, exc, "solving its OCPs again")
        x0s = data["x0"][:self.N - self.augmented(n)].numpy()
        solver = self._iteration_solver(x0s[0], value_net)
        tasks = self._tasks(x0s)
        job = SolveJob(solver, self.make_problem, x0s[0], self.value_kwargs, value_net.state_dict(), self.solver_name,
                       self.solver_options, self.maxiter, self.default_warm_start)
        solved = run_tasks(self.executor, job, tasks, f"∂PVP iteration {n}, refinement {r}: solving {len(tasks)} OCPs with Vⁿ",
                           self.progress)
        reached = [res for res in solved if res["ok"]]
        reached.sort(key=lambda res: res["index"])
        xT = np.array([res["xs"][-1] for res in reached]).reshape(-1, self.nx)
        results = self._long_targets(n, xT, what=f"targets (refinement {r})") if len(xT) else []
        with torch.no_grad():
            V_hat = value_net(torch.as_tensor(xT)).numpy() if len(xT) else np.zeros(0)
        out = {"x0": torch.as_tensor(xT), "ok": torch.as_tensor([res["ok"] for res in results], dtype=torch.bool),
               "cost": torch.as_tensor([res["cost"] for res in results], dtype=torch.float64),
               "Vx0": torch.as_tensor(np.stack([res["Vx0"] for res in results]) if results else np.zeros((0, self.state.ndx))),
               "V_hat": torch.as_tensor(V_hat, dtype=torch.float64), "failed_short": len(solved) - len(reached)}
        checkpoint.save({**self._header, "iteration": n, "round": r, "weights": digest, "data": out}, path)
        return out

    def _starts(self, n: int) -> np.ndarray:
        """Iteration ``n``'s initial states: ``sample_x0`` draws, the last :meth:`augmented` of them replaced by states
        the previous iteration's (successful) solutions reached, drawn with ``rng([seed, n, 1])``."""
        x0s = self._samples(np.random.default_rng([self.seed, n]), self.N, f"iteration {n}")
        k = self.augmented(n)
        if k:
            prev = checkpoint.load(self.folder / f"data_{n - 1:03d}.pt", self._header)["data"]
            xs = prev["xs"][prev["ok"].bool()].numpy()
            rng = np.random.default_rng([self.seed, n, 1])
            which = rng.integers(0, len(xs), size=k)
            nodes = np.full(k, xs.shape[1] - 1) if self.augment_from == "terminal" else rng.integers(1, xs.shape[1], size=k)
            x0s[self.N - k:] = xs[which, nodes]
        return x0s

    def _iteration_solver(self, x0: np.ndarray, value_net: ResidualValueNet | None = None):
        """The solver of this iteration's OCPs, with ``value_net`` (default: the loop's) as terminal. Without a value
        network: a fresh one on
        ``make_problem(x0, None)``. With one, the terminal is a *parametric* GaussNewtonTerminal
        (weights as run-time parameters): the problem and solver are built once and each later
        iteration only loads the new weights (no rebuild, no recompilation with ``codegen=True``) —
        unless ``make_problem`` does not use the given terminal as the problem's terminal model,
        in which case they are rebuilt every iteration."""
        value_net = self.value_net if value_net is None else value_net
        if value_net is None:
            problem = self.make_problem(x0, None)
            return SOLVERS[self.solver_name](problem, options=self.solver_options)
        cached = self._learned
        if cached is None:
            terminal = GaussNewtonTerminal(value_net, self.state, parametric=True)
            problem = self.make_problem(x0, terminal)
            cached = (terminal, SOLVERS[self.solver_name](problem, options=self.solver_options))
            if problem.terminal_model is terminal:
                self._learned = cached
        terminal, solver = cached
        if solver.problem.terminal_model is terminal:   # otherwise built with these weights just now
            terminal.load_weights(solver.problem, value_net)
        return solver

    def _trajectory_dataset(self, n: int, data: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(x0, xs, us)`` of the solved OCPs the trajectory networks learn from: this iteration's
        (``trajectory_data="last"``) or those of iterations 1..n (``"all"``, default: the warm start
        generalises better from more solutions; all are near-optimal for horizon T — the long-horizon targets' the first
        T nodes of a longer optimum)."""
        parts = [data] if self.trajectory_data == "last" else [
            data if m == n else checkpoint.load(self.folder / f"data_{m:03d}.pt", self._header)["data"] for m in range(1, n + 1)]
        sel = [p["ok"].bool() for p in parts]
        return tuple(torch.cat([p[key][s] for p, s in zip(parts, sel)]) for key in ("x0", "xs", "us"))

    def _train(self, n: int, data: dict, last: bool) -> None:
        threads = torch.get_num_threads()
        torch.set_num_threads(self.torch_threads)
        try:
            self._train_networks(n, data, last)
        finally:
            torch.set_num_threads(threads)

    def _train_networks(self, n: int, data: dict, last: bool) -> None:
        ok = data["ok"].bool()
        if int(ok.sum()) < 2:
            raise RuntimeError(f"∂PVP iteration {n}: only {int(ok.sum())} of {len(ok)} OCPs solved ({set(data['status'])})")
        X0, V, dV = data["x0"][ok], data["cost"][ok], data["Vx0"][ok]
        t0 = time.perf_counter()
        torch.manual_seed(self.seed * 1000 + n)  # initial weights: reproducible across resumes
        value_net, state_net, control_net = self._make_nets()
        vopt = TrainOptions(**{**asdict(self.value_training), "seed": self.value_training.seed + n})
        vrep = sobolev_fit(value_net, X0, V, dV, vopt)
        cost_mean = float(V.mean())
        refined, refine_failed = [], []
        for r in range(1, self.refine + 1):
            extra = self._refinement(n, r, value_net, data)
            good = extra["ok"].bool()
            ratio = extra["V_hat"][good] / extra["cost"][good]
            refined.append(float(np.median(ratio.numpy())) if len(ratio) else None)
            refine_failed.append(int(extra["failed_short"]) + int((~good).sum()))
            if not bool(good.any()):
                warnings.warn(f"∂PVP iteration {n}, refinement round {r}: no long-horizon target (of {self.N - self.augmented(n)} "
                              f"OCPs with Vⁿ, {int(extra['failed_short'])} failed; of the rest none converged); Vⁿ not refitted",
                              RuntimeWarning, stacklevel=3)
                continue
            X0, V, dV = torch.cat([X0, extra["x0"][good]]), torch.cat([V, extra["cost"][good]]), torch.cat([dV, extra["Vx0"][good]])
            vrep = sobolev_fit(value_net, X0, V, dV, vopt, normalise=False)
        retrain = self.state_net is None or last or self.retrain_trajectory == "every"
        srep = crep = None
        if retrain:
            topt = TrainOptions(**{**asdict(self.trajectory_training), "seed": self.trajectory_training.seed + n})
            TX0, TXS, TUS = self._trajectory_dataset(n, data)
            srep = fit_trajectory(state_net, TX0, TXS[:, 1:], topt)
            crep = fit_trajectory(control_net, TX0, TUS, topt)
        else:
            state_net, control_net = self.state_net, self.control_net
        train_time = time.perf_counter() - t0
        with torch.no_grad():
            Xv = torch.as_tensor(self.validation_x0)
            v_new = value_net(Xv)
            bellman = None if self.value_net is None else float(
                (v_new - self.value_net(Xv)).abs().mean() / v_new.abs().mean().clamp(min=1e-12))
        its = data["iterations"][ok].double()
        self.history.append({
            "iteration": n,
            "ddp_iterations_mean": float(its.mean()),
            "ddp_iterations_median": float(its.median()),
            "failed": int((~ok).sum()),
            "augmented": self.augmented(n),
            "long_targets": self.long_targets(n),
            "refinement_ratios": refined,   # per round: median Vⁿ(x_T) / V(x_T, n·T) before the refit
            "refinement_failed": refine_failed,   # per round: OCPs with Vⁿ or long-horizon targets that failed
            "cost_mean": cost_mean,
            "bellman_residual": bellman,
            "value_train_loss": vrep.train_loss[vrep.best_epoch],
            "value_val_loss": vrep.best_val,
            "state_val_loss": srep.best_val if srep else None,  # None: not retrained this iteration
            "control_val_loss": crep.best_val if crep else None,
            "trajectory_retrained": bool(retrain),
            "solve_time": float(data["solve_time"]),
            "build_time": float(data.get("build_time", float("nan"))),   # part of solve_time
            "train_time": train_time,
        })
        self.value_net, self.state_net, self.control_net = value_net, state_net, control_net
        self.iteration = n
        checkpoint.save({
            **self._header, "iteration": n, "history": self.history, "value_net": value_net.state_dict(),
            "state_net": state_net.state_dict(), "control_net": control_net.state_dict(),
        }, self.folder / f"iter_{n:03d}.pt")
        log.info("∂PVP iteration %d: %s", n, self.history[-1])
