"""The receding-horizon quadruped gait of ``models.QuadrupedMPC`` written with Crocoddyl's own API, and an MPC over
it that takes the same per-step parameters (the dict ``QuadrupedMPC.parameters(t, x)`` returns) and applies them node
by node: ``changeContactStatus`` for the contacts, ``changeCostStatus`` / ``weight`` for the cones and swing feet,
``residual.reference`` for the targets. Used as the oracle of the closed-loop tests and by
``benchmarks/mpc_closed_loop.py``."""

from __future__ import annotations

import time

import crocoddyl
import numpy as np
import pinocchio as pin

from crocas import models, ocp


def crocoddyl_problem(task: models.QuadrupedMPC, x0: np.ndarray, nthreads: int = 1) -> crocoddyl.ShootingProblem:
    """One running model per node (Crocoddyl sets contact statuses and references per model object), the costs and
    weights of ``task`` (see ``models/tasks/locomotion_mpc.py``)."""
    robot, w = task.robot, task.weights
    state = crocoddyl.StateMultibody(robot.model)
    actuation = crocoddyl.ActuationModelFloatingBase(state)
    nu = actuation.nu
    state_weights = task._state_weights()

    def state_costs(costs: crocoddyl.CostModelSum, nu: int) -> None:
        com = crocoddyl.ResidualModelCoMPosition(state, np.zeros(3), nu)
        costs.addCost("comTrack", crocoddyl.CostModelResidual(state, com), w["com"])
        reg = crocoddyl.ResidualModelState(state, task.x_default, nu)
        costs.addCost("stateReg", crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(state_weights), reg),
                      w["state"])

    def running() -> crocoddyl.IntegratedActionModelEuler:
        contacts = crocoddyl.ContactModelMultiple(state, nu)
        costs = crocoddyl.CostModelSum(state, nu)
        state_costs(costs, nu)
        for f in task.feet:
            fid = robot.model.getFrameId(f)
            contacts.addContact(f, crocoddyl.ContactModel3D(state, fid, np.zeros(3), pin.LOCAL_WORLD_ALIGNED, nu, np.array([0.0, 50.0])))
            cone = crocoddyl.FrictionCone(np.eye(3), task.mu, 4, False)
            activation = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(cone.lb, cone.ub))
            costs.addCost(f"{f}_frictionCone", crocoddyl.CostModelResidual(
                state, activation, crocoddyl.ResidualModelContactFrictionCone(state, fid, cone, nu)), w["cone"])
            costs.addCost(f"{f}_footTrack", crocoddyl.CostModelResidual(
                state, crocoddyl.ResidualModelFrameTranslation(state, fid, np.zeros(3), nu)), w["swing"])
        costs.addCost("ctrlReg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), w["control"])
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contacts, costs, 0.0, True)
        return crocoddyl.IntegratedActionModelEuler(dam, task.dt)

    terminal_costs = crocoddyl.CostModelSum(state, nu)
    state_costs(terminal_costs, nu)
    terminal = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, terminal_costs), 0.0)
    problem = crocoddyl.ShootingProblem(x0, [running() for _ in range(task.horizon)], terminal)
    problem.nthreads = nthreads
    return problem


class CrocoddylLeggedMPC:
    """:class:`~crocas.models.simulation.ClosedLoop`'s controller interface over Crocoddyl's FDDP on
    :func:`crocoddyl_problem`: ``step(x, parameters)`` applies the parameters to every node, sets ``x0``, warm-starts
    from the previous solution shifted by one node (the last repeated; the first step from ``xs_init, us_init``) and
    runs ``maxiter`` iterations, as ``ocp.MPC`` does."""

    def __init__(self, task: models.QuadrupedMPC, maxiter: int, xs_init, us_init, nthreads: int = 1):
        self.task, self.maxiter = task, maxiter
        self.problem = task.problem   # the crocas declaration of the same OCP (sizes, state, node dt for the runner)
        self.croc = crocoddyl_problem(task, np.asarray(xs_init[0]), nthreads)
        self.solver = crocoddyl.SolverFDDP(self.croc)
        self._xs, self._us = [np.array(v) for v in xs_init], [np.array(v) for v in us_init]
        self.results: list[ocp.SolveResult] = []
        self.solve_times: list[float] = []
        self._nodes = [m.differential for m in self.croc.runningModels]

    def _apply(self, parameters: dict) -> None:
        T = self.task.horizon
        for k, dam in enumerate(self._nodes):
            costs = dam.costs
            costs.costs["comTrack"].cost.residual.reference = parameters["comTrack.target"][k]
            costs.costs["stateReg"].cost.residual.reference = parameters["stateReg.xref"][k]
            for f in self.task.feet:
                on = bool(parameters[f"{f}.active"][k, 0])
                dam.contacts.changeContactStatus(f, on)
                costs.changeCostStatus(f"{f}_frictionCone", on)
                weight = float(parameters[f"{f}_footTrack.weight"][k, 0])
                costs.changeCostStatus(f"{f}_footTrack", weight > 0)
                if weight > 0:
                    costs.costs[f"{f}_footTrack"].weight = weight
                    costs.costs[f"{f}_footTrack"].cost.residual.reference = parameters[f"{f}_footTrack.target"][k]
        terminal = self.croc.terminalModel.differential.costs
        terminal.costs["comTrack"].cost.residual.reference = parameters["comTrack.target"][T]
        terminal.costs["stateReg"].cost.residual.reference = parameters["stateReg.xref"][T]

    def step(self, x: np.ndarray, parameters: dict | None = None) -> np.ndarray:
        if parameters is not None:
            self._apply(parameters)
        x = np.asarray(x, dtype=float)
        self.croc.x0 = x
        if self.results:
            xs, us = list(self.solver.xs[1:]) + [self.solver.xs[-1]], list(self.solver.us[1:]) + [self.solver.us[-1]]
        else:
            xs, us = list(self._xs), list(self._us)
        xs[0] = x
        t0 = time.perf_counter()
        converged = self.solver.solve(xs, us, self.maxiter, False)
        self.solve_times.append(time.perf_counter() - t0)
        status = ocp.SolverStatus.CONVERGED if converged else ocp.SolverStatus.MAX_ITER
        self.results.append(ocp.SolveResult(status, int(self.solver.iter), float(self.solver.cost), float(self.solver.stop),
                                            np.array(self.solver.xs), np.array(self.solver.us), bool(self.solver.isFeasible)))
        return np.array(self.solver.us[0])
