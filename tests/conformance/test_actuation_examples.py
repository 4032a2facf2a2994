"""Crocoddyl's ``double_pendulum_fwddyn.py`` (one motor on the acrobot, a custom cost with its exact
Hessian) and ``quadrotor_fwddyn.py`` (hector driven by four thrusters) re-declared through crocas'
actuation models and compared iteration by iteration with Crocoddyl running the example file itself."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp

from csqp_oracle import crocas_quadrotor
from test_crocoddyl_examples import crocoddyl_history, run_crocoddyl_example


def double_pendulum_problem(inverse: bool = False) -> ocp.ShootingProblem:
    """``double_pendulum_fwddyn.py``: the first joint driven (``actLink=1``), the cost
    ``½ rᵀ W r`` on ``r = (sin θ, 1 − cos θ, θ̇)``, ``W = diag(1, 1, 1, 1, 0.1, 0.1)``, whose Hessian the
    example's ``CostModelDoublePendulum.calcDiff`` writes exactly (``diag(cos θ₁, cos θ₂, 0.1, 0.1)``,
    not Gauss-Newton's ``diag(1, 1, 0.1, 0.1)``): a ``ScalarCost``. ``inverse``: ``double_pendulum_invdyn.py`` —
    inverse dynamics (the second joint's torque an equality) and the motor's ``JointEffort`` as the control cost."""
    robot = models.load("double_pendulum")
    actuation = models.ActuationJoints(robot, ["joint1"])
    dyn = models.FreeInvDynamics(robot, actuation) if inverse else models.FreeFwdDynamics(robot, actuation=actuation)
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", dyn.nu)
    s, c = ca.sin(x[:2]), ca.cos(x[:2])
    r = ca.vertcat(s, 1 - c, x[2:])
    w = ca.DM([1.0, 1.0, 1.0, 1.0, 0.1, 0.1])
    pendulum = ocp.ScalarCost(x, u, 0.5 * ca.dot(w, r * r), name="xGoal")
    dt = 1e-2
    u_reg = models.JointEffort(dyn) if inverse else ocp.ControlResidual(1)
    running = ocp.Costs().add("uReg", u_reg, 1e-4 / dt).add("xGoal", pendulum, 1e-5 / dt)
    terminal = ocp.Costs().add("xGoal", pendulum, 100.0)
    return ocp.ShootingProblem(
        np.array([3.14, 0.0, 0.0, 0.0]),
        [ocp.IntegratedActionModel(dyn, running, dt=dt, integrator="semi_implicit_euler")] * 100,
        ocp.IntegratedActionModel(dyn, terminal, dt=dt),           # dt ignored on the terminal node, as Crocoddyl
    )


def quadrotor_problem() -> ocp.ShootingProblem:
    """``quadrotor_fwddyn.py``: hector's base driven by four thrusters (``ActuationThrusters``), the declaration the
    constrained-SQP oracle uses with a thrust box (``csqp_oracle.crocas_quadrotor``), without it."""
    return crocas_quadrotor(T=33, thrust=None)


@pytest.mark.parametrize("example,build", [("double_pendulum_fwddyn.py", double_pendulum_problem),
                                           ("quadrotor_fwddyn.py", quadrotor_problem)])
def test_actuation_example_matches_crocoddyl_iteration_by_iteration(example, build):
    g = run_crocoddyl_example(example)
    theirs = g["solver"]
    their_costs = crocoddyl_history(theirs)                      # solve() again, logged, same defaults
    problem = build()
    assert problem.nu == g["actuation"].nu
    log = ocp.CallbackLogger()
    res = ocp.SolverFDDP(problem, callbacks=[log]).solve()       # Crocoddyl's defaults
    assert res.iterations == theirs.iter
    assert res.converged == bool(theirs.isFeasible and theirs.stop < theirs.th_stop)
    np.testing.assert_allclose(log.costs, their_costs, rtol=1e-8)
    np.testing.assert_allclose(res.xs, np.array(theirs.xs), rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.us, np.array(theirs.us), rtol=0, atol=1e-8)


def test_thruster_matrix_is_crocoddyls():
    """The thrust-to-wrench matrix against Crocoddyl's ``ActuationModelFloatingBaseThrusters``,
    with tilted thrusters and an extra actuated joint layout (hector has none: checked on sizes)."""
    import crocoddyl
    import pinocchio as pin

    robot = models.load("hector")
    rng = np.random.default_rng(0)
    poses = [pin.SE3(pin.exp3(rng.normal(0, 0.4, 3)), rng.normal(0, 0.2, 3)) for _ in range(5)]
    dirs = ["cw", "ccw", "cw", "ccw", "ccw"]
    ours = models.ActuationThrusters(robot, [models.Thruster.at(M, 0.02 * (i + 1), d) for i, (M, d) in enumerate(zip(poses, dirs))])
    state = crocoddyl.StateMultibody(robot.model)
    kind = {"cw": crocoddyl.ThrusterType.CW, "ccw": crocoddyl.ThrusterType.CCW}
    theirs = crocoddyl.ActuationModelFloatingBaseThrusters(
        state, [crocoddyl.Thruster(M, 0.02 * (i + 1), kind[d]) for i, (M, d) in enumerate(zip(poses, dirs))])
    np.testing.assert_allclose(ours.W, np.asarray(theirs.Wthrust), rtol=0, atol=1e-14)
    assert ours.nu == theirs.nu == 5
