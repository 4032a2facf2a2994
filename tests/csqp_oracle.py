"""Constrained OCPs declared twice — for mim-solvers' CSQP (on Crocoddyl's models) and for crocas — the oracle of
``ocp.SolverCSQP``: mim-solvers' ``examples/ur5.py`` problem (T = 40, dt = 0.05, the end effector kept in the box
[-1, -1, -1]–[1, 0.4, 0.4] from node 1 on, the terminal node included) and the same with a torque box on every
running node (node 0 included)."""

from __future__ import annotations

import crocoddyl  # noqa: F401 (loads the Boost libraries mim_solvers links against: import it first)
import mim_solvers
import numpy as np

from crocas import models, ocp

EE_LB, EE_UB = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 0.4, 0.4])
TARGET = np.array([0.4, 0.4, 0.4])
#: The torque box of the ``torque_limit`` variant (N·m; binds on the shoulder joints while reaching).
TAU = 15.0


def mim_ur5(T: int = 40, dt: float = 5e-2, torque_limit: bool = False) -> crocoddyl.ShootingProblem:
    """mim-solvers' ``examples/ur5.py`` problem as it writes it (one thread)."""
    robot = models.load("ur5")
    state = crocoddyl.StateMultibody(robot.model)
    act = crocoddyl.ActuationModelFull(state)
    fid = robot.model.getFrameId("tool0")
    x0 = np.zeros(state.nx)
    runs = []
    for t in range(T + 1):
        c = crocoddyl.CostModelSum(state)
        c.addCost("stateReg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, x0)), 1e-1)
        c.addCost("ctrlRegGrav", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControlGrav(state)), 1e-4)
        reach = crocoddyl.ResidualModelFrameTranslation(state, fid, TARGET)
        c.addCost("translation", crocoddyl.CostModelResidual(state, reach), 4.0 if t != T else 40.0)
        cons = crocoddyl.ConstraintModelManager(state, act.nu)
        if t != 0:
            ee = crocoddyl.ResidualModelFrameTranslation(state, fid, np.zeros(3))
            cons.addConstraint("ee_bound", crocoddyl.ConstraintModelResidual(state, ee, EE_LB, EE_UB))
        if torque_limit and t != T:
            u = crocoddyl.ResidualModelControl(state, act.nu)
            cons.addConstraint("torque", crocoddyl.ConstraintModelResidual(state, u, -TAU * np.ones(act.nu), TAU * np.ones(act.nu)))
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, c, cons)
        runs.append(crocoddyl.IntegratedActionModelEuler(dam, dt))
    problem = crocoddyl.ShootingProblem(x0, runs[:-1], runs[-1])
    problem.nthreads = 1
    return problem


def crocas_ur5(T: int = 40, dt: float = 5e-2, torque_limit: bool = False) -> ocp.ShootingProblem:
    """The same OCP in crocas: the box as path constraints of nodes 1…T, the torque limit as control boxes."""
    robot = models.load("ur5")
    dyn = models.FreeFwdDynamics(robot)
    x0 = np.zeros(robot.nq + robot.nv)

    def costs(terminal: bool) -> ocp.Costs:
        c = ocp.Costs()
        c.add("stateReg", ocp.StateResidual(dyn.state, x0), 1e-1)
        c.add("ctrlRegGrav", models.ControlGravity(robot), 1e-4)   # at the terminal node (u = 0): -g(q), as Crocoddyl's
        c.add("translation", models.FrameTranslation(robot, "tool0", TARGET), 40.0 if terminal else 4.0)
        return c

    box = ocp.Constraints().add("ee_bound", models.FrameTranslation(robot, "tool0", np.zeros(3)), EE_LB, EE_UB)
    u_bounds = (-TAU * np.ones(robot.nv), TAU * np.ones(robot.nv)) if torque_limit else None
    kw = dict(dt=dt, integrator="semi_implicit_euler", u_bounds=u_bounds)
    first = ocp.IntegratedActionModel(dyn, costs(False), name="ur5_csqp_first", **kw)
    run = ocp.IntegratedActionModel(dyn, costs(False), constraints=box, name="ur5_csqp", **kw)
    term = ocp.IntegratedActionModel(dyn, costs(True), dt=0.0, constraints=box, name="ur5_csqp_terminal")
    return ocp.ShootingProblem(x0, [first] + [run] * (T - 1), term)


def mim_solve(problem: crocoddyl.ShootingProblem, maxiter: int, **options) -> mim_solvers.SolverCSQP:
    """mim-solvers' CSQP from ``(x0, …, x0), (0, …, 0)`` with ``options`` (its attribute names)."""
    s = mim_solvers.SolverCSQP(problem)
    for k, v in options.items():
        setattr(s, k, v)
    nu = problem.runningModels[0].nu
    s.solve([problem.x0] * (problem.T + 1), [np.zeros(nu)] * problem.T, maxiter)
    return s
