"""Constraints: box-constrained DDP/FDDP against Crocoddyl, IPOPT against FDDP/BoxFDDP, constraint
satisfaction, infeasibility, warnings and bad input."""

from __future__ import annotations

import warnings

import casadi as ca
import crocoddyl
import numpy as np
import pytest
from arm_oracle import crocoddyl_reaching
from scipy.optimize import minimize

from crocas import models, ocp
from crocas.ocp.backend.reference.boxqp import box_qp, box_qp_crocoddyl

U_LB, U_UB = np.array([-0.5, -0.6]), np.array([0.5, 0.6])
X0 = np.array([-1.0, -1.0, 1.0])


def unicycle(u_bounds=None, constraints=None, dt=0.1):
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    xnext = x + dt * ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1])
    return ocp.ActionModel(x, u, next_state=xnext, residual=ca.vertcat(10 * x, u), u_bounds=u_bounds, constraints=constraints)


def test_box_qp_matches_a_generic_bounded_minimiser():
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = int(rng.integers(1, 6))
        A = rng.standard_normal((n, n))
        H, q = A @ A.T + 0.1 * np.eye(n), 3 * rng.standard_normal(n)
        lb, ub = -rng.uniform(0.1, 1, n), rng.uniform(0.1, 1, n)
        sol = box_qp(H, q, lb, ub, np.zeros(n))
        ref = minimize(lambda z: 0.5 * z @ H @ z + q @ z, np.zeros(n), jac=lambda z: H @ z + q,
                       bounds=list(zip(lb, ub)), method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12})
        np.testing.assert_allclose(sol.x, ref.x, atol=1e-6)
        assert sorted(sol.free + sol.clamped) == list(range(n))
        # the active set is exact: clamped entries on a bound, free ones with zero gradient
        g = H @ sol.x + q
        assert np.all((sol.x[sol.clamped] == lb[sol.clamped]) | (sol.x[sol.clamped] == ub[sol.clamped]))
        np.testing.assert_allclose(g[sol.free], 0.0, atol=1e-9)
        np.testing.assert_allclose(sol.Hff_inv @ H[np.ix_(sol.free, sol.free)], np.eye(len(sol.free)), atol=1e-8)


def test_box_solvers_refuse_an_unknown_box_qp():
    problem = ocp.ShootingProblem(X0, [unicycle((U_LB, U_UB))] * 5, models.unicycle(terminal=True))
    with pytest.raises(ValueError, match=r"boxqp: expected one of \['active_set', 'crocoddyl'\], got 'tassa'"):
        ocp.SolverBoxFDDP(problem, boxqp="tassa")


def hard_box_qps(count: int, seed: int = 0):
    """Box QPs with Hessian eigenvalues over five decades, large gradients and 40 % of the upper
    bounds at the origin (the warm start): the family on which Crocoddyl 3.2's BoxQP cycles."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(2, 13))
        Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
        H = Q @ np.diag(10.0 ** rng.uniform(-1, 4, n)) @ Q.T
        lb, ub = -rng.uniform(0, 60, n), rng.uniform(0, 60, n)
        ub[rng.random(n) < 0.4] = 0.0
        yield H, 100 * rng.standard_normal(n), lb, ub


def test_box_qp_variants_on_hard_qps():
    """``box_qp_crocoddyl`` is Crocoddyl 3.2's ``BoxQP`` (the wheel's, called here): the same x, free
    and clamped sets and Hff_inv on every QP. On some of these QPs that solver stops above the
    minimum (it cycles between two active sets); the default active-set solver reaches the minimum
    on all of them (checked against L-BFGS-B started from its answer; crocas' earlier projected
    Newton stopped above it on 7 of these 150)."""
    above = 0
    for H, q, lb, ub in hard_box_qps(150):
        n = q.size
        theirs = crocoddyl.BoxQP(n, 100, 0.1, 1e-5, 0.0).solve(H, q, lb, ub, np.zeros(n))
        replica = box_qp_crocoddyl(H, q, lb, ub, np.zeros(n))
        np.testing.assert_allclose(replica.x, np.array(theirs.x), atol=1e-9 * max(1.0, np.abs(replica.x).max()))
        assert replica.free == list(theirs.free_idx) and replica.clamped == list(theirs.clamped_idx)
        np.testing.assert_allclose(replica.Hff_inv, np.array(theirs.Hff_inv), rtol=1e-9, atol=1e-12)
        ours = box_qp(H, q, lb, ub, np.zeros(n))
        f = lambda z: 0.5 * z @ H @ z + q @ z  # noqa: E731
        ref = minimize(f, np.clip(ours.x, lb, ub), jac=lambda z: H @ z + q, bounds=list(zip(lb, ub)), method="L-BFGS-B",
                       options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 10000})
        assert f(ours.x) <= ref.fun + 1e-9 * max(1.0, abs(ref.fun))
        above += f(replica.x) > ref.fun + 1e-6 * max(1.0, abs(ref.fun))
    assert above >= 2, above


@pytest.mark.parametrize("ours_cls,theirs_cls", [(ocp.SolverBoxFDDP, crocoddyl.SolverBoxFDDP), (ocp.SolverBoxDDP, crocoddyl.SolverBoxDDP)])
@pytest.mark.parametrize("warm", ["default", "feasible_rollout"])
@pytest.mark.parametrize("codegen", [False, True])   # NumPy box pass / the C one
def test_box_solvers_match_crocoddyl_on_the_unicycle(ours_cls, theirs_cls, warm, codegen):
    T = 50
    problem = ocp.ShootingProblem(X0, [unicycle((U_LB, U_UB))] * T, models.unicycle(terminal=True))
    cm = crocoddyl.ActionModelUnicycle()
    cm.u_lb, cm.u_ub = U_LB, U_UB
    cproblem = crocoddyl.ShootingProblem(X0, [cm] * T, crocoddyl.ActionModelUnicycle())
    xs = us = None
    if warm == "feasible_rollout":
        us = [np.zeros(2)] * T
        xs = problem.rollout(us)
    feasible = warm == "feasible_rollout"
    for maxiter in (10, 200):  # bit-for-bit early; round-off grows in the slow tail (th_stop = 5e-5)
        ours, theirs = ours_cls(problem, codegen=codegen), theirs_cls(cproblem)
        res = ours.solve(xs, us, maxiter=maxiter, is_feasible=feasible)
        theirs.solve([] if xs is None else xs, [] if us is None else us, maxiter, feasible)
        assert res.iterations == theirs.iter
        assert res.cost == pytest.approx(theirs.cost, rel=1e-9)
        np.testing.assert_allclose(res.us, np.array(theirs.us), atol=1e-12 if maxiter == 10 else 1e-4)
    assert res.converged
    assert np.all(res.us >= U_LB - 1e-12) and np.all(res.us <= U_UB + 1e-12)
    assert np.any(np.isclose(res.us, U_UB)) or np.any(np.isclose(res.us, U_LB))  # limits are active


@pytest.mark.parametrize("ours_cls,theirs_cls", [(ocp.SolverBoxFDDP, crocoddyl.SolverBoxFDDP), (ocp.SolverBoxDDP, crocoddyl.SolverBoxDDP)])
@pytest.mark.parametrize("codegen", [False, True])
@pytest.mark.parametrize("u_grav", [0.1, 1e-3])
def test_box_solvers_match_crocoddyl_on_the_panda_with_torque_limits(ours_cls, theirs_cls, codegen, u_grav):
    """Torque limit 8 N·m on joint 2 (active), torque regularisation 0.1 and the default 1e-3 (Quu's
    smallest eigenvalue ~4e-5: ill-conditioned node QPs). ``boxqp="crocoddyl"`` reproduces Crocoddyl
    to 1e-9 on both. The default exact box QP does too with 0.1; with 1e-3 Crocoddyl's BoxQP stops
    at a free gradient of 1e-5, which this conditioning turns into control errors of ~0.1, so on one
    start of three the exact QP ends elsewhere — same iterations, a 2e-5 lower cost — and it is
    never worse. (crocas' earlier projected-Newton QP stopped above the minimum and reported
    convergence early: T = 200, 21 iterations at cost 0.107 where Crocoddyl takes 49 to 0.078,
    benchmarks/ipopt_vs_fddp.py; it was blamed on round-off at the time.)"""
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    lim = np.array([87.0, 8.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    rng = np.random.default_rng(0)
    weights, T = {"u_grav": u_grav}, 60
    active = []
    for _ in range(3):
        x0 = np.concatenate([robot.q0 + rng.uniform(-0.4, 0.4, 7), np.zeros(7)])
        p = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], x0=x0, T=T, armature=models.PANDA_ARMATURE,
                                    weights=weights, u_bounds=(-lim, lim))
        cp = crocoddyl_reaching(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], x0, T, 0.03, models.PANDA_ARMATURE, weights, (-lim, lim))
        xs, us = models.gravity_compensation(p)
        theirs = theirs_cls(cp)
        assert theirs.solve(xs, us, 200, True)
        for boxqp in ("crocoddyl", "active_set"):
            res = ours_cls(p, codegen=codegen, boxqp=boxqp).solve(xs, us, maxiter=200, is_feasible=True)
            assert res.converged and res.iterations == theirs.iter
            assert np.all(np.abs(res.us) <= lim + 1e-12)
            if boxqp == "crocoddyl" or u_grav == 0.1:
                assert res.cost == pytest.approx(theirs.cost, rel=1e-9)
                np.testing.assert_allclose(res.us, np.array(theirs.us), atol=1e-8)
            else:
                assert res.cost <= theirs.cost * (1 + 1e-9)
        active.append(np.isclose(np.abs(res.us[:, 1]).max(), 8.0))
    assert sum(active) >= 2  # the limit binds on most starts


def test_unconstrained_ipopt_reaches_the_fddp_optimum_on_the_unicycle():
    problem = ocp.ShootingProblem(X0, [models.unicycle()] * 50, models.unicycle(terminal=True))
    fddp = ocp.SolverFDDP(problem, th_stop=1e-12).solve(maxiter=200)
    res = ocp.SolverIpopt(problem).solve()
    assert res.converged and res.message == "Solve_Succeeded"
    assert res.cost == pytest.approx(fddp.cost, rel=1e-6)
    np.testing.assert_allclose(res.us, fddp.us, atol=1e-5)
    assert res.constraint_violation < 1e-8


def test_unconstrained_ipopt_reaches_the_fddp_optimum_on_the_panda():
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    p = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=30, armature=models.PANDA_ARMATURE)
    xs, us = models.gravity_compensation(p)
    fddp = ocp.SolverFDDP(p, th_stop=1e-12).solve(xs, us, maxiter=200, is_feasible=True)
    res = ocp.SolverIpopt(p).solve(xs, us)
    assert res.converged
    assert res.cost == pytest.approx(fddp.cost, rel=1e-6)


def test_ipopt_with_control_bounds_reaches_the_box_fddp_cost():
    problem = ocp.ShootingProblem(X0, [unicycle((U_LB, U_UB))] * 50, models.unicycle(terminal=True))
    box = ocp.SolverBoxFDDP(problem).solve(maxiter=500)
    res = ocp.SolverIpopt(problem).solve()
    assert res.converged and box.converged
    assert res.cost == pytest.approx(box.cost, rel=1e-6)
    assert np.all(res.us >= U_LB - 1e-8) and np.all(res.us <= U_UB + 1e-8)


def test_ipopt_satisfies_path_constraints():
    """Unicycle around a disc obstacle (‖p − c‖² ≥ r²) placed on the bounded-control path, with a
    heading limit and control bounds."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    boxed = ocp.ShootingProblem(X0, [unicycle((U_LB, U_UB))] * 60, models.unicycle(terminal=True))
    c, r = ocp.SolverBoxFDDP(boxed).solve(maxiter=300).xs[15, :2], 0.1
    cons = ocp.Constraints()
    cons.add("obstacle", ocp.ExpressionResidual(x, u, (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2), r**2, np.inf)
    cons.add("heading", ocp.StateResidual(ocp.StateVector(3)), [-np.inf, -np.inf, -1.2], [np.inf, np.inf, 1.2])
    problem = ocp.ShootingProblem(X0, [unicycle((U_LB, U_UB), cons)] * 60, models.unicycle(terminal=True))
    res = ocp.SolverIpopt(problem).solve()
    assert res.converged and res.constraint_violation < 1e-7
    assert np.min(np.linalg.norm(res.xs[:, :2] - c, axis=1)) >= r - 1e-7
    assert np.all(np.abs(res.xs[:, 2]) <= 1.2 + 1e-7)
    assert np.all(res.us >= U_LB - 1e-8) and np.all(res.us <= U_UB + 1e-8)
    np.testing.assert_allclose(res.xs[0], X0, atol=1e-10)
    np.testing.assert_allclose(problem.rollout(res.us)[-1], res.xs[-1], atol=1e-6)  # dynamics hold


def test_infeasible_problem_returns_an_infeasible_status():
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    cons = ocp.Constraints().add("no_forward", ocp.ExpressionResidual(x, u, u[0]), -np.inf, 0.0)
    model = unicycle(([1.0, -1.0], [2.0, 1.0]), cons)  # u0 >= 1 and u0 <= 0
    res = ocp.SolverIpopt(ocp.ShootingProblem(X0, [model] * 10, models.unicycle(terminal=True))).solve()
    assert res.status is ocp.SolverStatus.INFEASIBLE and not res.converged
    assert res.message == "Infeasible_Problem_Detected"


def test_ddp_and_fddp_warn_about_constraints_they_ignore():
    cons = ocp.Constraints().add("h", ocp.StateResidual(ocp.StateVector(3)), -1.0, 1.0)
    problem = ocp.ShootingProblem(X0, [unicycle((U_LB, U_UB), cons)] * 5, models.unicycle(terminal=True))
    for cls in (ocp.SolverDDP, ocp.SolverFDDP):
        with pytest.warns(UserWarning, match=r"does not enforce the control limits \(u_bounds\) and path constraints \['h'\]"):
            cls(problem)
    with pytest.warns(UserWarning, match=r"SolverBoxFDDP does not enforce the path constraints \['h'\]"):
        ocp.SolverBoxFDDP(problem)
    plain = ocp.ShootingProblem(X0, [models.unicycle()] * 5, models.unicycle(terminal=True))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ocp.SolverFDDP(plain)
        ocp.SolverIpopt(plain)


def test_bad_constraint_declarations():
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    with pytest.raises(ValueError, match=r"u_bounds lower bound: expected a vector of size 2, got size 3"):
        unicycle(([0.0, 0.0, 0.0], [1.0, 1.0]))
    with pytest.raises(ValueError, match=r"u_bounds: expected lower bound <= upper bound, got lb > ub at indices \[1\]"):
        unicycle(([0.0, 2.0], [1.0, 1.0]))
    with pytest.raises(ValueError, match=r"u_bounds: expected a pair \(lb, ub\)"):
        unicycle([0.0, 1.0, 2.0])
    z = ca.SX.sym("z")
    with pytest.raises(ValueError, match=r"residual: expression depends on symbols other than .*z"):
        ocp.ExpressionResidual(x, u, x[0] * z)
    with pytest.raises(ValueError, match=r"constraint 'c' lower bound: expected a vector of size 3, got size 2"):
        ocp.Constraints().add("c", ocp.StateResidual(ocp.StateVector(3)), [0.0, 0.0], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"constraint 'c': expected lower bound <= upper bound"):
        ocp.Constraints().add("c", ocp.ControlResidual(2), [1.0, 0.0], [0.0, 1.0])
    cons = ocp.Constraints().add("c", ocp.StateResidual(ocp.StateVector(4)), -1.0, 1.0)
    with pytest.raises(ValueError, match=r"constraint 'c': its residual expects nx = 4, the model has 3"):
        unicycle(constraints=cons)


def test_fatrop_option_reaches_the_same_optima():
    if not ca.has_nlpsol("fatrop"):
        pytest.fail("this CasADi build has no fatrop plugin (casadi 3.8.2 wheels ship it)")
    problem = ocp.ShootingProblem(X0, [models.unicycle()] * 50, models.unicycle(terminal=True))
    fddp = ocp.SolverFDDP(problem, th_stop=1e-12).solve(maxiter=200)
    res = ocp.SolverIpopt(problem, solver="fatrop").solve()
    assert res.converged and res.cost == pytest.approx(fddp.cost, rel=1e-6)
    bounded = ocp.ShootingProblem(X0, [unicycle((U_LB, U_UB))] * 50, models.unicycle(terminal=True))
    ip, fa = ocp.SolverIpopt(bounded).solve(), ocp.SolverIpopt(bounded, solver="fatrop").solve()
    assert fa.converged and fa.cost == pytest.approx(ip.cost, rel=1e-6)
    assert fa.constraint_violation < 1e-7


def test_ipopt_enforces_state_limits_from_the_robot_model():
    """Panda reaching with the model's position limits and velocity limits (scaled to 0.1 so
    that they bind) as hard constraints on x = (q, v)."""
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    state = models.StateMultibody(robot)
    lb, ub = state.limits()
    lb[7:], ub[7:] = 0.1 * lb[7:], 0.1 * ub[7:]
    cons = ocp.Constraints().add("x_limits", ocp.StateResidual(state), lb, ub)
    p = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=30, armature=models.PANDA_ARMATURE,
                                constraints=cons)
    xs, us = models.gravity_compensation(p)
    with pytest.warns(UserWarning, match="path constraints"):
        free = ocp.SolverFDDP(p).solve(xs, us, maxiter=200, is_feasible=True)
    assert np.any(np.abs(free.xs[:, 7:]) > 0.1 * robot.model.velocityLimit + 1e-3)  # would be violated
    res = ocp.SolverIpopt(p).solve(xs, us)
    assert res.converged and res.constraint_violation < 1e-7
    assert np.all(res.xs[:, :7] >= lb[:7] - 1e-7) and np.all(res.xs[:, :7] <= ub[:7] + 1e-7)
    assert np.all(np.abs(res.xs[:, 7:]) <= 0.1 * robot.model.velocityLimit + 1e-7)


def test_box_fddp_matches_crocoddyl_on_the_benchmark_torque_limit_case():
    """benchmarks/ipopt_vs_fddp.py's constrained case (Panda, T = 200, default weights, |τ₂| ≤ 8 N·m,
    from gravity compensation): the same 49 iterations and cost as Crocoddyl's BoxFDDP. With crocas'
    earlier projected-Newton box QP this solve reported CONVERGED after 21 iterations at 0.107
    (Crocoddyl: 0.078): some node QPs returned their warm start, k = 0, read as a zero expected
    improvement."""
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    lim = np.array([87.0, 8.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    p = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=200, armature=models.PANDA_ARMATURE,
                                u_bounds=(-lim, lim))
    cp = crocoddyl_reaching(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], p.x0, 200, 0.03, models.PANDA_ARMATURE, None, (-lim, lim))
    xs, us = models.gravity_compensation(p)
    theirs = crocoddyl.SolverBoxFDDP(cp)
    assert theirs.solve(xs, us, 300, True)
    res = ocp.SolverBoxFDDP(p).solve(xs, us, maxiter=300, is_feasible=True)
    assert res.converged and res.iterations == theirs.iter
    assert res.cost == pytest.approx(theirs.cost, rel=1e-8)


def test_fatrop_takes_path_constraints_that_do_not_involve_the_controls():
    """State bounds and an obstacle on the position only: fatrop's structure detection split such a stage
    in two and refused the NLP ("specified structure of A does not correspond"); the structure is now given."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    cons = ocp.Constraints().add("heading", ocp.StateResidual(ocp.StateVector(3)), [-np.inf, -np.inf, -1.2], [np.inf, np.inf, 1.2])
    cons.add("obstacle", ocp.ExpressionResidual(x, u, ca.sumsqr(x[:2] - np.array([-0.5, -0.5]))), 0.09, np.inf)
    step = x + 0.1 * ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1])
    model = ocp.ActionModel(x, u, next_state=step, residual=ca.vertcat(x, u), u_bounds=([-1, -1], [1, 1]), constraints=cons)
    problem = ocp.ShootingProblem([-1.0, -1.0, 0.5], [model] * 40, ocp.ActionModel(x, ca.SX.sym("u", 0), next_state=x, residual=10 * x))
    ip, fa = ocp.SolverIpopt(problem).solve(), ocp.SolverIpopt(problem, solver="fatrop").solve()
    assert ip.converged and fa.converged
    assert fa.cost == pytest.approx(ip.cost, rel=1e-6) and fa.constraint_violation < 1e-7
