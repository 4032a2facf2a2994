"""ocp.SolverIntro (equality-constrained FDDP, Crocoddyl's SolverIntro) on problems with a closed-form answer and on
bad input; its iterates against Crocoddyl's are in tests/conformance/test_invdyn_examples.py."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp
from crocas.ocp.intermediates import resolve


def lq_with_equalities(T: int = 12) -> ocp.ShootingProblem:
    """A double integrator with two controls, an equality mixing state and control at node 4 and a control-only
    equality at node 8 (running nodes only): its KKT system is linear."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    dt = 0.1
    xn = ca.vertcat(x[0] + dt * x[1], x[1] + dt * (u[0] + 0.5 * u[1]))
    cost = 0.5 * ca.sumsqr(x - ca.DM([1.0, 0.0])) + 0.05 * ca.sumsqr(u) + 0.3 * x[0] * u[0]
    run = ocp.ActionModel(x, u, xn, cost=cost, name="intro_lq_run")
    mixed = ocp.Constraints().add("mixed", ocp.ExpressionResidual(x, u, x[1] + 0.5 * u[0]), 0.2, 0.2)
    pinned = ocp.Constraints().add("pinned", ocp.ExpressionResidual(x, u, u[0] - u[1]), -0.1, -0.1)
    runs = [run] * T
    runs[4] = ocp.ActionModel(x, u, xn, cost=cost, constraints=mixed, name="intro_lq_mixed")
    runs[8] = ocp.ActionModel(x, u, xn, cost=cost, constraints=pinned, name="intro_lq_pinned")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=5.0 * ca.sumsqr(x - ca.DM([1.0, 0.0])), name="intro_lq_term")
    return ocp.ShootingProblem(np.zeros(2), runs, term)


def lq_kkt_solution(T: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """The same LQ's optimum from its KKT system in NumPy: states (T+1, 2), controls (T, 2)."""
    nx, nu = 2, 2
    nz = (T + 1) * nx + T * nu
    xi = lambda t: slice(t * nx, (t + 1) * nx)  # noqa: E731
    ui = lambda t: slice((T + 1) * nx + t * nu, (T + 1) * nx + (t + 1) * nu)  # noqa: E731
    H, g = np.zeros((nz, nz)), np.zeros(nz)
    for t in range(T):
        H[xi(t), xi(t)] += np.eye(2)
        g[xi(t)] -= [1.0, 0.0]
        H[ui(t), ui(t)] += 0.1 * np.eye(2)
        H[xi(t).start, ui(t).start] += 0.3
        H[ui(t).start, xi(t).start] += 0.3
    H[xi(T), xi(T)] += 10.0 * np.eye(2)
    g[xi(T)] -= [10.0, 0.0]
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0, 0.0], [0.1, 0.05]])
    rows, rhs = [], []
    for i in range(2):   # x₀ = 0
        e = np.zeros(nz); e[xi(0).start + i] = 1.0; rows.append(e); rhs.append(0.0)
    for t in range(T):
        for i in range(2):
            e = np.zeros(nz)
            e[xi(t + 1).start + i] = 1.0
            e[xi(t)] -= A[i]
            e[ui(t)] -= B[i]
            rows.append(e); rhs.append(0.0)
    e = np.zeros(nz); e[xi(4).start + 1] = 1.0; e[ui(4).start] = 0.5; rows.append(e); rhs.append(0.2)
    e = np.zeros(nz); e[ui(8).start] = 1.0; e[ui(8).start + 1] = -1.0; rows.append(e); rhs.append(-0.1)
    C = np.array(rows)
    kkt = np.block([[H, C.T], [C, np.zeros((len(rows), len(rows)))]])
    z = np.linalg.solve(kkt, np.concatenate([-g, rhs]))[:nz]
    return z[: (T + 1) * nx].reshape(T + 1, nx), z[(T + 1) * nx :].reshape(T, nu)


@pytest.mark.parametrize("eq_solver", ["lu_null", "qr_null", "schur"])
@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_intro_reaches_the_kkt_solution_of_an_equality_constrained_lq(eq_solver, backend):
    """From zero (infeasible: the rows are violated), the full step solves the LQ: the KKT system's solution to
    round-off, the rows satisfied, CONVERGED."""
    problem = lq_with_equalities()
    solver = ocp.SolverIntro(problem, eq_solver=eq_solver, backend=backend)
    res = solver.solve(maxiter=10)
    xs, us = lq_kkt_solution()
    assert res.converged
    np.testing.assert_allclose(res.xs, xs, atol=1e-9)
    np.testing.assert_allclose(res.us, us, atol=1e-9)
    assert solver.hfeas < 1e-12 and res.constraint_violation == solver.hfeas
    assert abs(res.us[8][0] - res.us[8][1] + 0.1) < 1e-12


def test_fddp_on_the_same_lq_ignores_the_rows_and_says_so():
    problem = lq_with_equalities()
    with pytest.warns(UserWarning, match=r"does not enforce the path constraints \['mixed', 'pinned'\]"):
        res = ocp.SolverFDDP(problem).solve(maxiter=10)
    assert abs(res.us[8][0] - res.us[8][1] + 0.1) > 1e-3    # the unconstrained optimum violates the row


def test_intro_refuses_what_it_does_not_enforce():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    xn = ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u[0])
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=ca.sumsqr(x), name="t")
    cap = ocp.Constraints().add("cap", ocp.ExpressionResidual(x, u, x[1]), -np.inf, 0.1)
    run = ocp.ActionModel(x, u, xn, cost=ca.sumsqr(u), constraints=cap, name="capped")
    with pytest.raises(ValueError, match=r"inequality constraints \['cap'\]: SolverIntro enforces equalities .* use SolverCSQP"):
        ocp.SolverIntro(ocp.ShootingProblem(np.zeros(2), [run] * 3, term))
    boxed = ocp.ActionModel(x, u, xn, cost=ca.sumsqr(u), u_bounds=(-1.0, 1.0), name="boxed")
    with pytest.raises(ValueError, match="control limits, which SolverIntro does not enforce"):
        ocp.SolverIntro(ocp.ShootingProblem(np.zeros(2), [boxed] * 3, term))
    goal = ocp.Constraints().add("goal", ocp.StateResidual(ocp.StateVector(2)), [1.0, 0.0], [1.0, 0.0])
    term_c = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=ca.sumsqr(x), constraints=goal, name="tc")
    free = ocp.ActionModel(x, u, xn, cost=ca.sumsqr(u), name="free")
    with pytest.raises(ValueError, match=r"terminal node \('tc'\) has constraints \['goal'\]"):
        ocp.SolverIntro(ocp.ShootingProblem(np.zeros(2), [free] * 3, term_c))
    problem = ocp.ShootingProblem(np.zeros(2), [free] * 3, term)
    with pytest.raises(ValueError, match=r"eq_solver: expected one of \['lu_null', 'qr_null', 'schur'\], got 'lu'"):
        ocp.SolverIntro(problem, eq_solver="lu")
    with pytest.raises(ValueError, match=r"rho: expected a number in \(0, 1\)"):
        ocp.SolverIntro(problem, rho=1.0)
    with pytest.raises(ValueError, match="th_feas: expected a number >= 0"):
        ocp.SolverIntro(problem, th_feas=-1.0)
    with pytest.raises(ValueError, match="boxqp_x: not an option of SolverIntro"):
        ocp.SolverIntro(problem, boxqp_x=1)
    with pytest.raises(ValueError, match="options: expected an ocp.IntroOptions, got SolverOptions"):
        ocp.SolverIntro(problem, options=ocp.SolverOptions())


def test_inverse_dynamics_refuse_torque_readers_and_nonlinear_actuation():
    """Under inverse dynamics the control is the acceleration: a residual that reads it as torques
    (``JointEffort(actuation)``, ``ControlGravity``) would cost accelerations silently — refused, pointing to
    ``JointEffort(dynamics)``; an actuation whose τ is not ``B u`` with a constant B is refused."""
    robot = models.load("double_pendulum")
    dyn = models.FreeInvDynamics(robot)
    with pytest.raises(ValueError, match=r"reads the control as actuation.*JointEffort\(dynamics\)"):
        ocp.IntegratedActionModel(dyn, ocp.Costs().add("u", models.JointEffort(models.ActuationFull(robot)), 1.0))
    with pytest.raises(ValueError, match="reads the control as actuation"):
        ocp.IntegratedActionModel(dyn, ocp.Costs().add("g", models.ControlGravity(robot), 1.0))
    x2, u2 = ca.SX.sym("x", 4), ca.SX.sym("u", 2)   # generic dynamics: their author says what the control is
    generic = ocp.Dynamics(x2, u2, ca.vertcat(x2[2:], u2))
    ocp.IntegratedActionModel(generic, ocp.Costs().add("u", models.JointEffort(models.ActuationFull(robot)), 1.0))
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 1)
    nonlinear = models.ActuationExpression(robot, x, u, ca.vertcat(ca.sin(u), 0))
    with pytest.raises(ValueError, match="actuation: inverse dynamics need τ = B u with a constant B"):
        models.FreeInvDynamics(robot, nonlinear)
    # the torques JointEffort(dynamics) reads are RNEA's, mapped to the motor: here joint 1's
    passive = models.FreeInvDynamics(robot, models.ActuationJoints(robot, ["joint1"]))
    assert passive.unactuated.tolist() == [1]
    node = ocp.IntegratedActionModel(passive, ocp.Costs().add("u", models.JointEffort(passive), 2.0), dt=0.01)
    xv, a = np.array([0.3, -0.2, 0.1, 0.4]), np.array([0.5, -1.0])
    tau = np.asarray(robot.rnea(xv[:2], xv[2:], a)).ravel()
    assert float(node.calc_fn(x=xv, u=a, p=node.p_default)["cost"]) == pytest.approx(0.01 * 2.0 * 0.5 * tau[0] ** 2, rel=1e-12)
    assert float(node.constraint_fn(x=xv, u=a, p=node.p_default)["g"]) == pytest.approx(tau[1], rel=1e-12)
    assert node.as_terminal().ng == 0                      # Crocoddyl's "tau" is not a terminal constraint
    taken = ocp.Constraints().add("tau", ocp.ControlResidual(2), 0.0, 0.0)
    with pytest.raises(ValueError, match="'tau' is already the name of a constraint the node's dynamics declare"):
        ocp.IntegratedActionModel(passive, ocp.Costs(), dt=0.01, constraints=taken)


def test_intro_verbose_prints_an_iteration_table(capsys):
    problem = lq_with_equalities()
    ocp.SolverIntro(problem, callbacks=[ocp.CallbackVerbose()]).solve(maxiter=3)
    out = capsys.readouterr().out
    assert "iter" in out and len([ln for ln in out.splitlines() if ln.strip()[:1].isdigit()]) >= 1


def test_dependent_rows_take_the_rank_revealing_pass():
    """Two copies of one equality row (``Hu`` of rank 1 with 2 rows): the null-space strategies solve the LQ (the
    compiled C reports the rank deficiency and the backend runs the NumPy pass, whose decompositions reveal the
    rank); the Schur complement is singular there — never a converged wrong answer."""
    problem = lq_with_equalities()
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    twice = ocp.Constraints().add("a", ocp.ExpressionResidual(x, u, u[0] - u[1]), -0.1, -0.1)
    twice.add("b", ocp.ExpressionResidual(x, u, 2.0 * (u[0] - u[1])), -0.2, -0.2)
    node = problem.running_models[8]
    runs = list(problem.running_models)
    runs[8] = ocp.ActionModel(x, u, ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * (u[0] + 0.5 * u[1])),
                              cost=0.5 * ca.sumsqr(x - ca.DM([1.0, 0.0])) + 0.05 * ca.sumsqr(u) + 0.3 * x[0] * u[0],
                              constraints=twice, name="intro_lq_twice")
    assert node.ng == 1 and runs[8].ng == 2
    dependent = ocp.ShootingProblem(problem.x0, runs, problem.terminal_model)
    xs, us = lq_kkt_solution()
    for eq_solver in ("lu_null", "qr_null"):
        for backend in ("compiled", "reference"):
            res = ocp.SolverIntro(dependent, eq_solver=eq_solver, backend=backend).solve(maxiter=10)
            assert res.converged, (eq_solver, backend)
            np.testing.assert_allclose(res.us, us, atol=1e-9)
    res = ocp.SolverIntro(dependent, eq_solver="schur").solve(maxiter=10)
    assert not res.converged or np.allclose(res.us, us, atol=1e-9)


def test_contradictory_equalities_never_end_converged():
    """``u₀ − u₁ = −0.1`` and ``u₀ − u₁ = +0.3`` at one node: no control satisfies both. The rank-revealing pass
    takes the least-squares compromise; ‖h‖∞ stays 0.2, so the stopping test (which includes it) is never met."""
    problem = lq_with_equalities()
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    clash = ocp.Constraints().add("a", ocp.ExpressionResidual(x, u, u[0] - u[1]), -0.1, -0.1)
    clash.add("b", ocp.ExpressionResidual(x, u, u[0] - u[1]), 0.3, 0.3)
    runs = list(problem.running_models)
    runs[8] = ocp.ActionModel(x, u, ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * (u[0] + 0.5 * u[1])), cost=ca.sumsqr(u),
                              constraints=clash, name="intro_lq_clash")
    solver = ocp.SolverIntro(ocp.ShootingProblem(problem.x0, runs, problem.terminal_model))
    res = solver.solve(maxiter=30)
    assert not res.converged and res.constraint_violation == pytest.approx(0.2, rel=1e-9)
    assert res.stop >= 0.2


def test_inverse_dynamics_armature_is_the_forward_dynamics_inverse():
    """Independent of Crocoddyl: with an armature, the inverse dynamics' torques ``τ = RNEA(q, v, a)`` (armature
    included) fed to the forward dynamics with the same armature (ABA) give back ``a`` — at random states — and
    the passive joint's row of the ``"tau"`` constraint is that τ's."""
    robot = models.load("double_pendulum")
    inv = models.FreeInvDynamics(robot, models.ActuationJoints(robot, ["joint1"]), armature=[0.3, 0.2])
    fwd = models.FreeFwdDynamics(robot, armature=[0.3, 0.2])
    np.testing.assert_array_equal(inv.armature, [0.3, 0.2])
    node = ocp.IntegratedActionModel(inv, ocp.Costs(), dt=0.01)
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    tau_fn = ca.Function("tau", [x, u], resolve([inv.tau(x, u)]))
    rng = np.random.default_rng(2)
    for _ in range(3):
        xv, a = rng.uniform(-1, 1, 4), rng.uniform(-2, 2, 2)
        tau = np.asarray(tau_fn(xv, a)).ravel()
        back = np.asarray(fwd.robot.aba(xv[:2], xv[2:], tau)).ravel()
        np.testing.assert_allclose(back, a, rtol=1e-12, atol=1e-12)
        assert float(node.constraint_fn(x=xv, u=a, p=node.p_default)["g"]) == pytest.approx(tau[1], rel=1e-12)
    with pytest.raises(ValueError, match="armature"):
        models.FreeInvDynamics(robot, armature=[0.3])
