"""Reaching tasks for torque-controlled arms (the Panda of example-robot-data, talos_arm, …)."""

from __future__ import annotations

import difflib
from typing import Sequence

import numpy as np

from ... import ocp
from ...ocp.validation import positive
from ..multibody.dynamics import FreeFwdDynamics
from ..multibody.residuals import ControlGravity, FrameTranslation
from ..multibody.robot import Robot

PANDA_LOCKED = ("panda_finger_joint1", "panda_finger_joint2")
PANDA_ARMATURE = (0.1,) * 6 + (0.01,)
#: Cost weights of :func:`reaching_costs` (``t_*``: the terminal node's).
DEFAULT_WEIGHTS = {"reach": 1.0, "x_reg": 1e-2, "u_grav": 1e-3, "x_lim": 10.0, "t_reach": 1e3, "t_x_reg": 1e-2}


def reaching_costs(
    dynamics: FreeFwdDynamics, frame: str, target: Sequence[float], terminal: bool,
    weights: dict[str, float | ocp.Parameter] | None = None,
) -> ocp.Costs:
    r"""The costs of a reaching node: end-effector translation, state regularisation around
    ``(q0, 0)``, torque minus gravity (running nodes), and a quadratic barrier on the state limits.

    Default weights: running ``reach 1, x_reg 1e-2, u_grav 1e-3, x_lim 10``; terminal
    ``reach 1e3, x_reg 1e-2, x_lim 10`` (override any through ``weights``, by a number or a scalar
    :class:`~crocas.ocp.Parameter` to change it at run time; ``t_reach`` and ``t_x_reg`` are the
    terminal ones). The target is the run-time parameter ``"reach.target"``, the regularisation
    reference ``"x_reg.xref"``.
    """
    w = dict(DEFAULT_WEIGHTS)
    if weights is not None:
        if not isinstance(weights, dict):
            raise ValueError(f"weights: expected a dict {{name: weight}}, got {type(weights).__name__}")
        for key, value in weights.items():
            if key not in w:
                close = difflib.get_close_matches(str(key), list(w), n=2)
                raise ValueError(f"weights: no weight called {key!r}, expected one of {sorted(w)}"
                                 + (f"; did you mean {close}?" if close else ""))
            w[key] = value if isinstance(value, ocp.Parameter) else positive(value, f"weights[{key!r}]", strict=False)
    robot, state = dynamics.robot, dynamics.state
    xref = np.concatenate([robot.q0, np.zeros(robot.nv)])
    lb, ub = state.limits()
    costs = ocp.Costs()
    costs.add("reach", FrameTranslation(robot, frame, target), w["t_reach" if terminal else "reach"])
    costs.add("x_reg", ocp.StateResidual(state, xref), w["t_x_reg" if terminal else "x_reg"])
    if not terminal:
        costs.add("u_grav", ControlGravity(robot), w["u_grav"])
    costs.add("x_lim", ocp.StateResidual(state), w["x_lim"], ocp.QuadraticBarrier(lb, ub))
    return costs


def reaching_problem(
    robot: Robot, frame: str, target: Sequence[float], x0: Sequence[float] | np.ndarray | None = None,
    T: int = 200, dt: float = 0.03, integrator: str = "semi_implicit_euler",
    armature: Sequence[float] | None = None, weights: dict[str, float] | None = None,
    u_bounds: tuple | None = None, constraints: ocp.Constraints | None = None,
) -> ocp.ShootingProblem:
    """Reach ``target`` with ``frame`` in ``T`` nodes of ``dt`` from ``x0`` (default ``(q0, 0)``).

    ``u_bounds`` (torque limits) go on the running nodes, ``constraints`` (path constraints) on
    every node including the terminal one.
    """
    dyn = FreeFwdDynamics(robot, armature=armature)
    running = ocp.IntegratedActionModel(dyn, reaching_costs(dyn, frame, target, False, weights), dt=dt,
                                        integrator=integrator, name=f"{robot.name}_reach",
                                        u_bounds=u_bounds, constraints=constraints)
    terminal = ocp.IntegratedActionModel(dyn, reaching_costs(dyn, frame, target, True, weights), dt=0.0,
                                         name=f"{robot.name}_reach_terminal", constraints=constraints)
    x0 = np.concatenate([dyn.robot.q0, np.zeros(robot.nv)]) if x0 is None else x0
    return ocp.ShootingProblem(x0, [running] * T, terminal)


def gravity_compensation(problem: ocp.ShootingProblem) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Warm start holding x0: ``xs = [x0]·(T+1)``, ``us = [g(q0)]·T`` (feasible when v0 = 0)."""
    dyn = problem.running_models[0].differential.dynamics
    q0 = problem.x0[: dyn.robot.nq]
    g = np.asarray(dyn.robot.gravity(q0), dtype=float).ravel()
    return [problem.x0.copy() for _ in range(problem.T + 1)], [g.copy() for _ in range(problem.T)]
