"""Crocoddyl's control-bounded examples (shipped in the crocoddyl wheel) re-declared through crocas' public API and
compared iteration by iteration with Crocoddyl running the example file itself:

- ``quadrotor_ubound.py``: hector's thrusters boxed to [0.1, 5], Box-DDP (200 iterations at most);
- ``quadrupedal_walk_ubound.py``: ANYmal walking with its torque limits halved, Box-DDP;
- ``bipedal_walk_ubound.py``: Talos' legs walking four steps with halved torque limits, Box-FDDP (th_stop 1e-7),
  each phase from the previous one's final state.

The box solvers run Crocoddyl's ``BoxQP`` as written (``boxqp="crocoddyl"``), whose iterates they reproduce;
``humanoid_manipulation_ubound.py`` is in test_crocoddyl_examples.py (the full Talos: ``make conformance``).
"""

from __future__ import annotations

import crocoddyl
import numpy as np
import pytest

from crocas import models, ocp

from csqp_oracle import crocas_quadrotor
from test_crocoddyl_examples import crocoddyl_logged, run_crocoddyl_example
from test_gaits import ANYMAL_FEET


def halved_limits(name: str) -> models.Robot:
    """The robot with its effort limits halved, as the walking examples do to their Pinocchio model."""
    robot = models.load(name)
    robot.model.effortLimit = np.asarray(robot.model.effortLimit) * 0.5
    return robot


def test_quadrotor_ubound_iterates_as_crocoddyls_box_ddp():
    """From Crocoddyl's default warm start: 59 Box-DDP iterations, the costs of every iteration to 1e-10; the
    exact active-set QP (crocas' default) reaches a lower cost, 4 % below the one Crocoddyl's BoxQP stops at."""
    theirs = crocoddyl.SolverBoxDDP(run_crocoddyl_example("quadrotor_ubound.py")["solver"].problem)
    clog = crocoddyl_logged(theirs, [], [], 200)
    problem = crocas_quadrotor(T=33, thrust=(0.1, 5.0))
    log = ocp.CallbackLogger()
    res = ocp.SolverBoxDDP(problem, callbacks=[log], boxqp="crocoddyl").solve(maxiter=200)
    assert res.converged and res.iterations == theirs.iter == 59
    np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-10)
    np.testing.assert_allclose(res.us, np.array(theirs.us), rtol=0, atol=1e-9)
    assert np.all(res.us >= 0.1 - 1e-12) and np.all(res.us <= 5.0 + 1e-12)
    exact = ocp.SolverBoxDDP(problem).solve(maxiter=200)
    assert exact.converged and exact.cost < 0.97 * theirs.cost


def test_quadrupedal_walk_ubound_iterates_as_crocoddyls_box_ddp():
    """The example's solve (quasi-static warm start, init_reg 0.1): 12 iterations, costs to 1e-8, the torques inside
    the halved limits."""
    g = run_crocoddyl_example("quadrupedal_walk_ubound.py")
    x0, theirs = g["x0"], g["solver"]
    gait = models.QuadrupedGaits(halved_limits("anymal"), ANYMAL_FEET, torque_limits=True).walking(x0, 0.25, 0.25, 1e-2, 25, 2)
    problem = gait.problem
    assert problem.T == theirs.problem.T
    xs, us = [x0] * (problem.T + 1), problem.quasi_static([x0] * problem.T)
    s = crocoddyl.SolverBoxDDP(theirs.problem)
    clog = crocoddyl_logged(s, xs, theirs.problem.quasiStatic([x0] * problem.T), 100, False, 0.1)
    log = ocp.CallbackLogger()
    res = ocp.SolverBoxDDP(problem, callbacks=[log], boxqp="crocoddyl").solve(xs, us, maxiter=100, init_reg=0.1)
    assert res.converged and res.iterations == s.iter == theirs.iter == 12
    np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-8)
    assert res.cost == pytest.approx(theirs.cost, rel=1e-10)
    for m, u in zip(problem.running_models, res.us):
        assert np.all(u >= m.u_lb - 1e-9) and np.all(u <= m.u_ub + 1e-9)


def test_bipedal_walk_ubound_iterates_as_crocoddyls_box_fddp():
    """All four walking phases of the example, each from the previous phase's final state (Crocoddyl's own final
    states: the phases are compared one by one): the same iterations, costs to 1e-8, final states to 1e-8.
    Interpreted backend: the Talos legs' contact kernels take ~1 minute to compile."""
    theirs = run_crocoddyl_example("bipedal_walk_ubound.py")["solver"]
    gaits = models.BipedGaits(halved_limits("talos_legs"), "right_sole_link", "left_sole_link", torque_limits=True)
    for i, their in enumerate(theirs):
        x0 = their.problem.x0
        problem = gaits.walking(x0, 0.6, 0.1, 0.03, 35, 10).problem
        xs, us = [x0] * (problem.T + 1), problem.quasi_static([x0] * problem.T)
        s = crocoddyl.SolverBoxFDDP(their.problem)
        s.th_stop = 1e-7
        clog = crocoddyl_logged(s, xs, their.problem.quasiStatic([x0] * problem.T), 100, False, 0.1)
        log = ocp.CallbackLogger()
        res = ocp.SolverBoxFDDP(problem, callbacks=[log], boxqp="crocoddyl", th_stop=1e-7, codegen=False).solve(
            xs, us, maxiter=100, init_reg=0.1)
        assert res.converged and res.iterations == s.iter == their.iter, i
        np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-8)
        np.testing.assert_allclose(res.xs[-1], np.array(their.xs[-1]), rtol=0, atol=1e-8)
