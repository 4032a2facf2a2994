"""Random-start reaching OCPs on four arms of example-robot-data, crocas vs Crocoddyl 3.2.1.

Shared by ``tests/conformance/test_random_starts.py`` (a seeded subset) and
``benchmarks/robustness.py`` (the whole sweep). Each arm gets the same reaching OCP as
``crocas.models.reaching_problem`` — in crocas through its public API, in Crocoddyl through its own
models (``tests/arm_oracle.py``) — and starts drawn uniformly over the *whole* joint range (continuous
joints over [−π, π]), at rest, with the gravity-compensation warm start.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import crocoddyl
import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from arm_oracle import crocoddyl_reaching  # noqa: E402

from crocas import models, ocp  # noqa: E402


@dataclass(frozen=True)
class Arm:
    name: str
    frame: str
    target: tuple[float, float, float]
    locked: tuple[str, ...] = ()


ARMS = {
    "panda": Arm("panda", "panda_hand_tcp", (0.4, 0.2, 0.5), models.PANDA_LOCKED),
    "ur5": Arm("ur5", "tool0", (0.4, 0.2, 0.4)),
    "kinova": Arm("kinova", "j2s6s200_end_effector", (0.6, 0.2, 0.5)),
    "talos_arm": Arm("talos_arm", "gripper_left_fingertip_1_link", (0.3, 0.3, 0.2)),
}
T, DT, MAXITER = 100, 0.03, 200
SOLVERS = {"fddp": (ocp.SolverFDDP, crocoddyl.SolverFDDP), "ddp": (ocp.SolverDDP, crocoddyl.SolverDDP)}


def random_configuration(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    """Uniform over each joint's range: vector joints between their limits (±π when unbounded),
    continuous joints (cos θ, sin θ) with θ uniform in [−π, π]."""
    q = np.zeros(model.nq)
    for j in model.joints[1:]:
        iq = j.idx_q
        if j.nq == 2 and j.nv == 1:
            th = rng.uniform(-np.pi, np.pi)
            q[iq : iq + 2] = np.cos(th), np.sin(th)
        elif j.nq == j.nv == 1:
            lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
            lo, hi = (lo, hi) if np.isfinite(lo) and np.isfinite(hi) and hi - lo < 1e3 else (-np.pi, np.pi)
            q[iq] = rng.uniform(lo, hi)
        else:
            raise ValueError(f"random_configuration: joint type {j.shortname()} is not sampled here")
    return q


def starts(name: str, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` initial states ``(q, 0)`` of arm ``name`` (the same for a given seed)."""
    robot = robot_of(name)
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    return [np.concatenate([random_configuration(robot.model, rng), np.zeros(robot.nv)]) for _ in range(n)]


@lru_cache(maxsize=None)
def robot_of(name: str) -> models.Robot:
    return models.load(name, locked=list(ARMS[name].locked))


@lru_cache(maxsize=None)
def pair(name: str, solver: str, horizon: int = T, codegen: bool = True):
    """(crocas solver, Crocoddyl solver) on the same reaching OCP, built once per arm, solver, T."""
    arm, robot = ARMS[name], robot_of(name)
    problem = models.reaching_problem(robot, arm.frame, arm.target, T=horizon, dt=DT)
    cproblem = crocoddyl_reaching(robot, arm.frame, arm.target, problem.x0, horizon, DT, np.zeros(robot.nv))
    ours, theirs = SOLVERS[solver]
    return ours(problem, codegen=codegen), theirs(cproblem)


def crocoddyl_status(solver, converged: bool, maxiter: int) -> str:
    """Crocoddyl's bool in crocas' vocabulary: converged, max-iter (iter == maxiter), else reg-max."""
    if converged:
        return "CONVERGED"
    return "MAX_ITER" if solver.iter >= maxiter else "REG_MAX"


def absurd(cost: float, xs: np.ndarray, warm_cost: float) -> bool:
    """A result no user should receive as a solution: non-finite, or costlier than 1e6 × the warm start."""
    return not (np.isfinite(cost) and np.all(np.isfinite(xs))) or cost > 1e6 * max(warm_cost, 1e-12)


def solve_both(name: str, solver: str, x0: np.ndarray, maxiter: int = MAXITER, horizon: int = T) -> dict:
    """Solve from ``x0`` with both; statuses, iterations, costs and whether each result is absurd."""
    ours, theirs = pair(name, solver, horizon)
    ours.problem.x0 = x0
    theirs.problem.x0 = x0
    xs, us = models.gravity_compensation(ours.problem)
    warm_cost = ours.problem.calc(xs, us)
    res = ours.solve(xs, us, maxiter=maxiter)
    ok = theirs.solve(xs, us, maxiter, False)
    their_xs = np.array(theirs.xs)
    return {
        "robot": name, "solver": solver, "x0": x0.tolist(), "warm_cost": float(warm_cost),
        "crocas": {"status": res.status.name, "iterations": res.iterations, "cost": float(res.cost),
                   "absurd": absurd(res.cost, res.xs, warm_cost)},
        "crocoddyl": {"status": crocoddyl_status(theirs, ok, maxiter), "iterations": int(theirs.iter),
                      "cost": float(theirs.cost), "absurd": absurd(theirs.cost, their_xs, warm_cost)},
        "final_state_error": float(np.max(np.abs(res.xs[-1] - their_xs[-1]))),
    }


def classify(row: dict, rtol: float = 1e-6, tail_rtol: float = 1e-8) -> str:
    """How a start's two results compare:

    - ``"agree"``: the same status and, when both converged, the same iteration count and cost to
      ``rtol`` (a start where both fail is fine whatever their costs);
    - ``"tail"``: both converged to the same optimum (costs to ``tail_rtol``) but stopped after a
      different number of iterations — the stopping test ``|d₀ + ½d₁| < th_stop`` fell on the other
      side of th_stop in a slow convergence tail, where round-off (1e-16 relative in the iterate) decides;
    - ``"both_failed"``: neither converged, with different failure statuses;
    - ``"disagree"``: anything else (one converged and not the other, or different optima).
    """
    a, b = row["crocas"], row["crocoddyl"]
    if a["status"] != b["status"]:
        return "both_failed" if "CONVERGED" not in (a["status"], b["status"]) else "disagree"
    if a["status"] != "CONVERGED":
        return "agree"
    close = abs(a["cost"] - b["cost"]) <= rtol * max(abs(b["cost"]), 1e-12)
    if a["iterations"] == b["iterations"] and close:
        return "agree"
    if abs(a["cost"] - b["cost"]) <= tail_rtol * max(abs(b["cost"]), 1e-12):
        return "tail"
    return "disagree"


def roundoff_sensitive(row: dict, maxiter: int = MAXITER, horizon: int = T) -> bool:
    """True when crocas disagrees with *itself* on this start once only the round-off changes:
    interpreted instead of compiled kernels, or x0 moved by ±1e-12 (relative). A different status,
    iteration count or cost (beyond 1e-6) under such a change means the start's outcome is decided
    by round-off — e.g. DDP accepts its first step from an infeasible warm start unconditionally, as
    Crocoddyl does, and lands in a chaotic regime of cost 1e6–1e7 where differences of 1e-16 grow by
    ~10× per iteration — and a difference from Crocoddyl says nothing about either implementation."""
    name, solver, x0 = row["robot"], row["solver"], np.asarray(row["x0"])
    a = row["crocas"]
    rng = np.random.default_rng(0)
    variants = [(False, x0)] + [(True, x0 * (1 + 1e-12 * rng.choice([-1.0, 1.0], x0.size))) for _ in range(2)]
    for codegen, start in variants:
        ours = pair(name, solver, horizon, codegen=codegen)[0]
        ours.problem.x0 = start
        xs, us = models.gravity_compensation(ours.problem)
        res = ours.solve(xs, us, maxiter=maxiter)
        if (res.status.name, res.iterations) != (a["status"], a["iterations"]) or \
                abs(res.cost - a["cost"]) > 1e-6 * max(abs(a["cost"]), 1e-12):
            return True
    return False
