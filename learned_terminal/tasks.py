"""Ready-made ∂PVP tasks: the OCP family, the initial-state distribution and sensible loop settings.

Each task is a :class:`DPVPTask` whose ``make_problem(x0, terminal)`` and ``sample_x0(rng, n)`` plug
into :class:`~.loop.DPVP` (``task.loop(checkpoint_dir, ...)``). ``terminal=None`` is the OCP without a
terminal cost; ``reference_problem(x0, T)`` is the same running cost over another horizon with the
task's own terminal cost (zero for the classical systems), used to compute long-horizon values;
``hand_terminal`` is the hand-made terminal cost a user of the system would write without ∂PVP (the
classical examples' terminal weights; the Panda's reaching terminal), the baseline of the horizon study.
"""

from __future__ import annotations

import functools
import inspect
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from tqdm.auto import tqdm

from .. import models, ocp
from .loop import DPVP
from .terminal import zero_terminal


@dataclass
class DPVPTask:
    name: str
    horizon: int
    running: Callable[[int], list]  # T -> running models
    default_terminal: ocp.ActionModelAbstract
    sampler: Callable[[np.random.Generator, int], np.ndarray]
    default_warm_start: Callable | None = None
    loop_defaults: dict = field(default_factory=dict)
    #: constant controls whose rollouts warm-start :meth:`reference_values` (best one kept)
    reference_controls: tuple = ()
    #: the terminal cost written by hand for this system (``None``: the task has none)
    hand_terminal: ocp.ActionModelAbstract | None = None
    #: ``(factory, kwargs)`` that built this task: it pickles as that call (small, e.g. for Ray
    #: workers) instead of as its CasADi graphs
    recipe: tuple | None = field(default=None, repr=False, compare=False)

    def __reduce_ex__(self, protocol):
        if self.recipe is None:
            return super().__reduce_ex__(protocol)
        factory, kwargs = self.recipe
        return _call, (factory, kwargs)

    def make_problem(self, x0: np.ndarray, terminal: ocp.ActionModelAbstract | None) -> ocp.ShootingProblem:
        state = self.default_terminal.state
        return ocp.ShootingProblem(x0, self.running(self.horizon), zero_terminal(state) if terminal is None else terminal)

    def reference_problem(self, x0: np.ndarray, T: int, terminal: ocp.ActionModelAbstract | None = None) -> ocp.ShootingProblem:
        """Running cost over ``T`` nodes with ``terminal`` (default: the task's own terminal model)."""
        return ocp.ShootingProblem(x0, self.running(T), self.default_terminal if terminal is None else terminal)

    def reference_warm_starts(self, problem: ocp.ShootingProblem) -> list[tuple[list, list]]:
        """``(xs, us)`` warm starts of long-horizon solves from ``problem.x0``: rollouts of the
        ``reference_controls`` held constant, else :attr:`default_warm_start`'s guess, else the
        rollout of zero controls. A rollout that diverges (non-finite) is replaced by ``x0``
        repeated with the same controls (an infeasible start FDDP can close)."""
        if self.reference_controls:
            controls = [[np.asarray(u, dtype=float)] * problem.T for u in self.reference_controls]
        elif self.default_warm_start is not None:
            xs, us = self.default_warm_start(problem)
            return [([np.asarray(x, dtype=float) for x in xs], [np.asarray(u, dtype=float) for u in us])]
        else:
            controls = [[np.zeros(problem.nu)] * problem.T]
        out = []
        for us in controls:
            xs = problem.rollout(us)
            out.append((xs if np.all(np.isfinite(xs)) else [problem.x0.copy() for _ in range(problem.T + 1)], us))
        return out

    def best_solution(self, solver: ocp.SolverDDP, x0: np.ndarray, warm: Sequence[tuple] = (),
                      maxiter: int = 500) -> ocp.SolveResult | None:
        """The lowest-cost FDDP solution of ``solver``'s problem from ``x0`` over the
        :meth:`reference_warm_starts` and the extra ``(xs, us)`` in ``warm``; only converged or
        MAX_ITER solutions of finite cost count (``None`` if there is none)."""
        problem = solver.problem
        problem.x0 = x0
        best = None
        for xs, us in self.reference_warm_starts(problem) + list(warm):
            res = solver.solve(list(xs), list(us), maxiter=maxiter)
            if (res.status in (ocp.SolverStatus.CONVERGED, ocp.SolverStatus.MAX_ITER) and np.isfinite(res.cost)
                    and (best is None or res.cost < best.cost)):
                best = res
        return best

    def reference_values(self, X: np.ndarray, T: int, maxiter: int = 500, codegen: bool | None = None,
                         progress: bool = False) -> np.ndarray:
        """``V(x, T)`` (M,) by FDDP on :meth:`reference_problem` from each row of ``X`` — one
        solver, ``x0`` reassigned; :meth:`best_solution`'s cost (inf where none). ``codegen``: the
        solver's backend (``None``: the default, compiled)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        solver = ocp.SolverFDDP(self.reference_problem(X[0], T), codegen=codegen)
        out = []
        for x0 in tqdm(X, desc=f"V(x, T = {T})", disable=not progress, leave=False):
            best = self.best_solution(solver, x0, maxiter=maxiter)
            out.append(np.inf if best is None else best.cost)
        return np.array(out)

    def sample_x0(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.sampler(rng, n)

    def loop(self, checkpoint_dir, **kwargs) -> DPVP:
        """A :class:`DPVP` loop on this task (``kwargs`` override :attr:`loop_defaults`)."""
        opts = {"default_warm_start": self.default_warm_start, **self.loop_defaults, **kwargs}
        return DPVP(self.make_problem, self.sample_x0, self.horizon, checkpoint_dir=checkpoint_dir, task_name=self.name, **opts)


def _call(factory: Callable, kwargs: dict) -> DPVPTask:
    return factory(**kwargs)


def _recorded(factory: Callable[..., DPVPTask]) -> Callable[..., DPVPTask]:
    """Give the tasks ``factory`` builds their :attr:`DPVPTask.recipe` (the call, keywords bound)."""
    signature = inspect.signature(factory)

    @functools.wraps(factory)
    def build(*args, **kwargs) -> DPVPTask:
        bound = signature.bind(*args, **kwargs)
        task = factory(*args, **kwargs)
        task.recipe = (build, dict(bound.arguments))
        return task

    return build


def _box(low, high):
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    return lambda rng, n: rng.uniform(low, high, size=(n, low.size))


@_recorded
def unicycle_task(horizon: int = 30, dt: float = 0.1) -> DPVPTask:
    """Unicycle (Crocoddyl's ``ActionModelUnicycle`` costs), ``x0 ∈ [−2, 2]² × [−π/2, π/2]``."""
    run = models.unicycle(dt=dt)
    x = ocp.StateVector(3)
    # zero controls are a stationary point when the target lies straight sideways (no sliding):
    # reference values start from turning either way
    return DPVPTask("unicycle", horizon, lambda T: [run] * T, zero_terminal(x), _box([-2, -2, -np.pi / 2], [2, 2, np.pi / 2]),
                    loop_defaults={"samples_per_iter": 200}, reference_controls=((0.0, 0.3), (0.0, -0.3)),
                    hand_terminal=models.unicycle(dt=dt, terminal=True))


@_recorded
def pendulum_task(horizon: int = 50, dt: float = 0.05) -> DPVPTask:
    """Inverted pendulum swing-up (running costs of :func:`~crocas.models.pendulum_problem`),
    ``θ ∈ [π − 1.5, π + 1.5]``, ``θ̇ ∈ [−2, 2]`` (the upright half, where the value is smooth)."""
    ref = models.pendulum_problem(T=1, dt=dt)
    run = ref.running_models[0]
    return DPVPTask("pendulum", horizon, lambda T: [run] * T, zero_terminal(run.state),
                    _box([np.pi - 1.5, -2.0], [np.pi + 1.5, 2.0]), loop_defaults={"samples_per_iter": 200},
                    hand_terminal=ref.terminal_model)


@_recorded
def cartpole_task(horizon: int = 50, dt: float = 0.03) -> DPVPTask:
    """Cart-pole balancing/recovery (running costs of :func:`~crocas.models.cartpole_problem`),
    cart ``∈ [−0.5, 0.5]``, pole ``θ ∈ [−0.6, 0.6]`` around upright, velocities ``∈ [−0.5, 0.5]``."""
    ref = models.cartpole_problem(T=1, dt=dt)
    run = ref.running_models[0]
    return DPVPTask("cartpole", horizon, lambda T: [run] * T, zero_terminal(run.state),
                    _box([-0.5, -0.6, -0.5, -0.5], [0.5, 0.6, 0.5, 0.5]), loop_defaults={"samples_per_iter": 200},
                    hand_terminal=ref.terminal_model)


@_recorded
def panda_task(horizon: int = 100, dt: float = 0.03, target=(0.4, 0.2, 0.5), margin: float = 0.2,
               weights: dict | None = None, velocity: float = 0.5) -> DPVPTask:
    """Panda reaching (:func:`~crocas.models.reaching_problem`'s costs, armature
    :data:`~crocas.models.PANDA_ARMATURE`): ``q`` uniform within the joint limits shrunk by
    ``margin`` (a fraction of each range), ``v`` uniform in ``±velocity`` rad/s — the learned value
    is used at the horizon's end, where the arm moves, so it must be trained on moving states too;
    warm start of iteration 1: gravity compensation."""
    robot = models.load("panda", locked=models.PANDA_LOCKED)
    w = {"reach": 10.0, **(weights or {})}
    proto = models.reaching_problem(robot, "panda_hand_tcp", target, T=1, dt=dt, armature=models.PANDA_ARMATURE, weights=w)
    run, term = proto.running_models[0], proto.terminal_model
    lo, hi = robot.model.lowerPositionLimit.copy(), robot.model.upperPositionLimit.copy()
    span = hi - lo
    qlo, qhi = lo + margin * span, hi - margin * span

    def sample(rng: np.random.Generator, n: int) -> np.ndarray:
        return np.hstack([rng.uniform(qlo, qhi, size=(n, robot.nq)), rng.uniform(-velocity, velocity, size=(n, robot.nv))])

    # data generation code-generated by default: the learned terminal's weights are run-time parameters
    # and its network MX matrix products, so its kernels compile once per run (seconds) and solve ~10×
    # faster than interpreted (benchmarks/dpvp_throughput.py)
    return DPVPTask("panda_reach", horizon, lambda T: [run] * T, term, sample, models.gravity_compensation,
                    loop_defaults={"samples_per_iter": 150, "solver_options": {"codegen": True}}, hand_terminal=term)


TASKS = {"unicycle": unicycle_task, "pendulum": pendulum_task, "cartpole": cartpole_task, "panda": panda_task}
