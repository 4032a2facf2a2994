"""The Panda reaching OCP of ``crocas.models.reaching_problem`` written directly in Crocoddyl."""

from __future__ import annotations

import crocoddyl
import numpy as np

from crocas import models


def crocoddyl_reaching(robot: models.Robot, frame: str, target, x0, T, dt, armature, weights=None, u_bounds=None):
    w = {"reach": 1.0, "x_reg": 1e-2, "u_grav": 1e-3, "x_lim": 10.0, "t_reach": 1e3, "t_x_reg": 1e-2}
    w.update(weights or {})
    state = crocoddyl.StateMultibody(robot.model)
    actuation = crocoddyl.ActuationModelFull(state)
    fid = robot.frame_id(frame)
    xref = np.concatenate([robot.q0, np.zeros(robot.nv)])
    lb, ub = models.StateMultibody(robot).limits()
    bounds = crocoddyl.ActivationBounds(lb, ub)

    def costs(terminal):
        c = crocoddyl.CostModelSum(state, actuation.nu)
        reach = crocoddyl.ResidualModelFrameTranslation(state, fid, np.asarray(target, float), actuation.nu)
        c.addCost("reach", crocoddyl.CostModelResidual(state, reach), w["t_reach" if terminal else "reach"])
        xreg = crocoddyl.ResidualModelState(state, xref, actuation.nu)
        c.addCost("x_reg", crocoddyl.CostModelResidual(state, xreg), w["t_x_reg" if terminal else "x_reg"])
        if not terminal:
            ugrav = crocoddyl.ResidualModelControlGrav(state, actuation.nu)
            c.addCost("u_grav", crocoddyl.CostModelResidual(state, ugrav), w["u_grav"])
        xlim = crocoddyl.ResidualModelState(state, state.zero(), actuation.nu)
        c.addCost("x_lim", crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelQuadraticBarrier(bounds), xlim), w["x_lim"])
        return c

    def dam(terminal):
        d = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(terminal))
        d.armature = np.asarray(armature, float)
        return d

    running = crocoddyl.IntegratedActionModelEuler(dam(False), dt)
    if u_bounds is not None:  # (Crocoddyl otherwise takes ± the URDF effort limits)
        running.u_lb, running.u_ub = np.asarray(u_bounds[0], float), np.asarray(u_bounds[1], float)
    terminal = crocoddyl.IntegratedActionModelEuler(dam(True), 0.0)
    return crocoddyl.ShootingProblem(np.asarray(x0, float), [running] * T, terminal)
