"""Model factory for the contract tests: every kind of model crocas builds, by name."""

from __future__ import annotations

import casadi as ca
import numpy as np

from crocas import models, ocp


def _raw_exact():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    xnext = ca.vertcat(x[0] + 0.1 * ca.sin(x[1]) * u[0], x[1] + 0.1 * x[0] ** 2)
    return ocp.ActionModel(x, u, next_state=xnext, cost=ca.exp(0.3 * x[0]) * u[0] ** 2 + x[1] ** 4 + x[0] * x[1] * u[0])


def _raw_residual():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    r = ca.vertcat(ca.sin(x[0]) * u[1], x[1] ** 2 - u[0], x[0] * x[1])
    return ocp.ActionModel(x, u, next_state=ca.vertcat(x[1], -x[0] + u[0] * u[1]), residual=r, weights=[1.0, 2.0, 0.5])


def _costs_model(activation):
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    res = ocp.ExpressionResidual(x, u, ca.vertcat(ca.sin(x[0]) + u[0], x[1] * x[2] - u[1], x[2] ** 2))
    costs = ocp.Costs().add("act", res, 0.7, activation).add("x", ocp.StateResidual(ocp.StateVector(3), [0.1, 0.2, 0.3]), 0.2)
    costs.add("u", ocp.ControlResidual(2, [0.5, -0.5]), 0.3)
    return ocp.ActionModel(x, u, next_state=x + 0.05 * ca.vertcat(u[0], u[1], ca.cos(x[0])), costs=costs)


def _integrated(integrator, dt=0.05):
    return ocp.IntegratedActionModel(models.PendulumDynamics(damping=0.1), _pendulum_costs(), dt=dt, integrator=integrator)


def _pendulum_costs():
    st = ocp.StateVector(2)
    return ocp.Costs().add("x", ocp.StateResidual(st, [np.pi, 0.0]), 1.0).add("u", ocp.ControlResidual(1), 0.1)


FACTORIES = {
    "unicycle": lambda: models.unicycle(),
    "unicycle_terminal": lambda: models.unicycle(terminal=True),
    "lqr": lambda: models.lqr(models.random_lqr(4, 2, np.random.default_rng(0))),
    "lqr_terminal": lambda: models.lqr(models.random_lqr(4, 2, np.random.default_rng(0)), terminal=True),
    "raw_exact_cost": _raw_exact,
    "raw_residual_weights": _raw_residual,
    "costs_quadratic": lambda: _costs_model(ocp.Quadratic()),
    "costs_weighted": lambda: _costs_model(ocp.WeightedQuadratic([1.0, 3.0, 0.5])),
    "costs_barrier": lambda: _costs_model(ocp.QuadraticBarrier([-0.2, -0.1, -0.05], [0.1, 0.2, 0.05])),
    "costs_smooth1norm": lambda: _costs_model(ocp.Smooth1Norm(eps=0.5)),
    "pendulum_euler": lambda: _integrated("euler"),
    "pendulum_rk2": lambda: _integrated("rk2"),
    "pendulum_rk3": lambda: _integrated("rk3"),
    "pendulum_rk4": lambda: _integrated("rk4"),
    "pendulum_terminal": lambda: _integrated("rk4", dt=0.0),
    "cartpole_rk4": lambda: models.cartpole_problem(T=2).running_models[0],
    "double_pendulum_rk4": lambda: models.nlink_swingup_problem(2, T=3, torque_limits=[25.0, 10.0]).running_models[-1],
    "quad_pendulum_euler": lambda: models.nlink_swingup_problem(4, T=3, integrator="euler").running_models[-1],
}


_SOLO_FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")


def _solo():
    robot = models.load("solo12")
    x0 = np.concatenate([robot.model.referenceConfigurations["standing"], np.zeros(robot.nv)])
    return robot, x0


def _solo_contact_node():
    """Three feet in contact (Baumgarte gains), a friction cone, force and state regularisation: a gait's support node."""
    robot, x0 = _solo()
    dyn = models.ContactFwdDynamics(robot, [models.Contact3D(robot, f, "local_world_aligned", gains=(0.0, 30.0)) for f in _SOLO_FEET[:3]])
    cone = models.FrictionCone(mu=0.7, nf=4)
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, x0), 1e-1).add("u", ocp.ControlResidual(dyn.nu), 1e-2)
    costs.add("cone", models.ContactFrictionCone(dyn, "FL_FOOT", cone), 10.0, ocp.QuadraticBarrier(cone.lb, cone.ub))
    costs.add("force", models.ContactForce(dyn, "HL_FOOT"), 1e-3)
    costs.add("swing", models.FrameTranslation(robot, "HR_FOOT", [0.2, -0.15, 0.05]), 1.0)
    return ocp.IntegratedActionModel(dyn, costs, dt=1e-2, integrator="semi_implicit_euler")


def _solo_impulse_node():
    """A touch-down of two feet: the impulse dynamics (nu = 0) with its CoM and impulse costs."""
    robot, x0 = _solo()
    dyn = models.ImpulseDynamics(robot, [models.Impulse3D(robot, f, "local_world_aligned") for f in _SOLO_FEET[:2]], r_coeff=0.0)
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, x0), 1e-1).add("com", models.ImpulseCoM(dyn), 1.0)
    costs.add("impulse", models.ContactForce(dyn, "FL_FOOT"), 1e-2)
    return models.ImpulseActionModel(dyn, costs)


def _talos_contact6d_node():
    """A biped's single support: the right sole in 6D contact with its wrench cone, the left foot placed
    in the air (SE(3) residual), state and control regularisation."""
    robot = models.load("talos_legs")
    x0 = np.concatenate([robot.model.referenceConfigurations["half_sitting"], np.zeros(robot.nv)])
    dyn = models.ContactFwdDynamics(robot, [models.Contact6D(robot, "right_sole_link", "local_world_aligned", (0.0, 30.0))])
    cone = models.WrenchCone(np.eye(3), 0.7, (0.1, 0.05))
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, x0), 1e-1).add("u", ocp.ControlResidual(dyn.nu), 1e-2)
    costs.add("cone", models.ContactWrenchCone(dyn, "right_sole_link", cone), 10.0, ocp.QuadraticBarrier(cone.lb, cone.ub))
    costs.add("swing", models.FramePlacement(robot, "left_sole_link", (np.eye(3), [0.1, 0.1, 0.05])), 1.0)
    return ocp.IntegratedActionModel(dyn, costs, dt=1e-2, integrator="semi_implicit_euler")


#: Models on a manifold (free-flyer states): point-contact, 6D-contact and impulse nodes.
MANIFOLD_FACTORIES = {
    "solo12_contact_semi_implicit_euler": _solo_contact_node,
    "solo12_impulse": _solo_impulse_node,
    "talos_legs_contact6d": _talos_contact6d_node,
}
