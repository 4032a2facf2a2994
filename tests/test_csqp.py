"""The constrained SQP (``ocp.SolverCSQP``) against independent references: mim-solvers 0.3's CSQP on the same OCPs
(iterate for iterate: SQP and ADMM iteration counts, KKT residuals, trajectories), IPOPT on the same transcription
(the optimum), the KKT system of an equality-constrained LQ solved in closed form (solution and every multiplier),
and its honest statuses on infeasible input."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from csqp_oracle import crocas_ur5, mim_solve, mim_ur5

from crocas import ocp


@pytest.mark.parametrize("torque_limit", [False, True], ids=["ee_box", "ee_box+torque_box"])
def test_csqp_reproduces_mim_solvers_iterate_for_iterate(torque_limit):
    """mim-solvers' own example (and the same with a torque box): after every number of iterations, the same
    status, SQP iterations, ADMM iterations of the last QP, KKT residual and iterate."""
    import csqp_oracle

    tau = csqp_oracle.TAU
    csqp_oracle.TAU = 60.0   # binds (|u| reaches it) and both solvers converge
    try:
        pm, pc = mim_ur5(torque_limit=torque_limit), crocas_ur5(torque_limit=torque_limit)
    finally:
        csqp_oracle.TAU = tau
    solver = ocp.SolverCSQP(pc, termination_tol=1e-4)
    assert solver.backend.name == "compiled"
    for maxiter in (1, 4, 9, 40):
        m = mim_solve(pm, maxiter, termination_tolerance=1e-4)   # a new mim-solvers solver: duals from zero
        solver.reset_duals()
        r = solver.solve(None, None, maxiter)
        assert (solver.iter, solver.qp_iters) == (m.iter, int(m.qp_iters)), maxiter
        assert r.converged == (m.KKT <= 1e-4)
        np.testing.assert_allclose(solver.KKT, m.KKT, rtol=1e-7)
        np.testing.assert_allclose(np.array(solver.xs), np.array(m.xs), atol=1e-9)
        np.testing.assert_allclose(np.array(solver.us), np.array(m.us), atol=1e-8)
        np.testing.assert_allclose(np.array(solver.lag_mul[1:]), np.array(m.lag_mul[1:]), atol=1e-7)
    assert r.converged and solver.iter == (25 if torque_limit else 11)
    # the box is active at the solution, and its multipliers say so: non-zero on active rows, zero on the others
    y, g = np.array(solver.multipliers[1:]), np.array([solver.constraints.outputs["g"][:3, t] for t in range(1, 41)])
    active = (np.abs(g - [1.0, 0.4, 0.4]) < 1e-3) | (np.abs(g + 1.0) < 1e-3)
    assert active.any() and np.abs(y[~active]).max() < 1e-6 and np.all(y[active & (g > 0)] >= -1e-9)
    if torque_limit:
        assert np.abs(np.array(solver.us)).max() == pytest.approx(60.0, abs=1e-5)
        assert np.abs(np.concatenate(solver.box_multipliers)).max() > 1e-3


def test_csqp_warm_starts_its_duals_across_solves_as_mim_solvers():
    """A second solve on the same solver starts its first QP from the first solve's multipliers (mim-solvers'
    semantics, what an MPC wants): from a perturbed warm start, both take the same path again."""
    import mim_solvers

    pm, pc = mim_ur5(), crocas_ur5()
    m = mim_solvers.SolverCSQP(pm)
    m.termination_tolerance = 1e-4
    s = ocp.SolverCSQP(pc, termination_tol=1e-4)
    rng = np.random.default_rng(3)
    xs0, us0 = [pm.x0] * 41, [np.zeros(6)] * 40
    m.solve(xs0, us0, 100)
    s.solve(xs0, us0, 100)
    us1 = [u + 0.3 * rng.standard_normal(6) for u in m.us]
    m.solve(list(m.xs), us1, 100)
    r = s.solve(s.xs, us1, 100)
    assert r.converged and (s.iter, s.qp_iters) == (m.iter, int(m.qp_iters))
    np.testing.assert_allclose(np.array(s.xs), np.array(m.xs), atol=1e-9)
    s.reset_duals()
    assert not np.any(np.concatenate(s.multipliers))


@pytest.mark.parametrize("backend", ["interpreted", "reference"])
def test_csqp_backends_give_the_compiled_iterates(backend):
    pc = crocas_ur5()
    a = ocp.SolverCSQP(pc, termination_tol=1e-4)
    b = ocp.SolverCSQP(pc, termination_tol=1e-4, backend=backend)
    for maxiter in (2, 5):
        ra, rb = a.solve(None, None, maxiter), b.solve(None, None, maxiter)
        assert (a.iter, a.qp_iters, ra.status) == (b.iter, b.qp_iters, rb.status)
        np.testing.assert_allclose(np.array(a.xs), np.array(b.xs), atol=1e-10)
        np.testing.assert_allclose(a.KKT, b.KKT, rtol=1e-8)


def test_csqp_reaches_the_optimum_ipopt_finds():
    """Tight tolerances: the cost to 1e-6 relative, the violation below 1e-6, the trajectory to IPOPT's."""
    pc = crocas_ur5()
    s = ocp.SolverCSQP(pc, termination_tol=1e-8, eps_abs=1e-10, eps_rel=0.0, max_qp_iters=20000)
    r = s.solve(None, None, 200)
    ip = ocp.SolverIpopt(pc, tol=1e-12, constr_viol_tol=1e-12)
    ri = ip.solve(r.xs, r.us)
    assert r.converged and ri.converged
    assert r.cost == pytest.approx(ri.cost, rel=1e-6)
    assert r.constraint_violation <= 1e-6 and ip.constraint_violation(r.xs, r.us) <= 1e-6
    np.testing.assert_allclose(r.xs, ri.xs, atol=1e-4)


def lq_with_equalities(T=12, backend=None):
    """A double integrator steered to a terminal state (equality rows at the terminal node), with an equality
    mixing state and control at node 4 and an inequality active at node 7: its KKT system is linear."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    dt = 0.1
    xn = ca.vertcat(x[0] + dt * x[1], x[1] + dt * u[0])
    cost = 0.5 * ca.sumsqr(x) + 0.05 * ca.sumsqr(u) + 0.3 * x[0] * u[0]
    run = ocp.ActionModel(x, u, xn, cost=cost, name="lq_eq_run")
    mixed = ocp.Constraints().add("mixed", ocp.ExpressionResidual(x, u, x[1] + 0.5 * u[0]), 0.2, 0.2)
    ineq = ocp.Constraints().add("cap", ocp.ExpressionResidual(x, u, x[1]), -np.inf, 0.15)
    run4 = ocp.ActionModel(x, u, xn, cost=cost, constraints=mixed, name="lq_eq_mixed")
    run7 = ocp.ActionModel(x, u, xn, cost=cost, constraints=ineq, name="lq_eq_cap")
    goal = ocp.Constraints().add("goal", ocp.StateResidual(ocp.StateVector(2)), [1.0, 0.0], [1.0, 0.0])
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=0.5 * ca.sumsqr(x), constraints=goal, name="lq_eq_term")
    runs = [run] * T
    runs[4], runs[7] = run4, run7
    return ocp.ShootingProblem(np.array([0.0, 0.0]), runs, term)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_csqp_solves_an_equality_constrained_lq_and_its_multipliers_are_the_kkt_systems(backend):
    """The KKT system of the LQ (with the cap active, as the solution shows) solved by NumPy: the solution,
    the dynamics multipliers λ₀…λ_T and the constraint multipliers, every one."""
    problem = lq_with_equalities()
    s = ocp.SolverCSQP(problem, termination_tol=1e-8, eps_abs=1e-12, eps_rel=0.0, max_qp_iters=50000, backend=backend)
    r = s.solve(None, None, 50)
    assert r.converged
    T, nx, nu = problem.T, 2, 1
    nz = (T + 1) * nx + T * nu
    xi = lambda t: slice(t * nx, (t + 1) * nx)  # noqa: E731
    ui = lambda t: (T + 1) * nx + t  # noqa: E731
    H, h = np.zeros((nz, nz)), np.zeros(nz)
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([0.0, 0.1])
    for t in range(T):
        H[xi(t), xi(t)] += np.eye(2)
        H[ui(t), ui(t)] += 0.1
        H[xi(t).start, ui(t)] += 0.3
        H[ui(t), xi(t).start] += 0.3
    H[xi(T), xi(T)] += np.eye(2)
    rows, rhs = [], []
    e = np.zeros(nz); e[xi(0)] = [1, 0]; rows.append(e); rhs.append(0.0)
    e = np.zeros(nz); e[xi(0)] = [0, 1]; rows.append(e); rhs.append(0.0)
    for t in range(T):   # x' - A x - B u = 0
        for i in range(2):
            e = np.zeros(nz)
            e[xi(t + 1).start + i] = 1.0
            e[xi(t)] -= A[i]
            e[ui(t)] -= B[i]
            rows.append(e), rhs.append(0.0)
    e = np.zeros(nz); e[xi(4).start + 1] = 1.0; e[ui(4)] = 0.5; rows.append(e); rhs.append(0.2)
    e = np.zeros(nz); e[xi(7).start + 1] = 1.0; rows.append(e); rhs.append(0.15)        # the cap, active
    e = np.zeros(nz); e[xi(T)] = [1, 0]; rows.append(e); rhs.append(1.0)
    e = np.zeros(nz); e[xi(T)] = [0, 1]; rows.append(e); rhs.append(0.0)
    C = np.array(rows)
    kkt = np.block([[H, C.T], [C, np.zeros((len(rows), len(rows)))]])
    sol = np.linalg.solve(kkt, np.concatenate([-h, rhs]))
    z, mult = sol[:nz], sol[nz:]
    np.testing.assert_allclose(np.array(s.xs).ravel(), z[: (T + 1) * nx], atol=1e-7)
    np.testing.assert_allclose(np.array(s.us).ravel(), z[(T + 1) * nx :], atol=1e-7)
    assert mult[-4] > 0, "the cap is active in the reference, as its multiplier's sign must confirm"
    # L = cost + Σ λₜ₊₁ᵀ(f − x′) + λ₀ᵀ(x0 − x₀) + yᵀc: the reference's dynamics multipliers are −λ, its rows' y
    lam_ref = np.concatenate([mult[:2], mult[2 : 2 + 2 * T]]).reshape(T + 1, 2)
    np.testing.assert_allclose(np.array(s.lag_mul), -lam_ref, atol=1e-6)
    y = s.multipliers
    np.testing.assert_allclose([y[4][0], y[7][0], *y[T]], mult[-4:], atol=1e-6)
    assert all(v.size == 0 for t, v in enumerate(y) if t not in (4, 7, T))


def test_csqp_refuses_x0_outside_a_state_constraint_of_node_0():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    cons = ocp.Constraints().add("x0_cap", ocp.StateResidual(ocp.StateVector(2)), [-1.0, -1.0], [0.5, 1.0])
    run = ocp.ActionModel(x, u, ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u[0]), cost=ca.sumsqr(u), constraints=cons,
                          name="csqp_x0_cap")
    problem = ocp.ShootingProblem(np.array([0.8, 0.0]), [run] * 5, ocp.ActionModel(x, ca.SX.sym("u", 0), x, name="csqp_x0_T"))
    r = ocp.SolverCSQP(problem).solve()
    assert r.status is ocp.SolverStatus.INFEASIBLE and "x0_cap" in r.message and r.iterations == 0


def test_csqp_never_reports_an_infeasible_constraint_set_as_converged():
    """x ≥ 1 and x ≤ 0 on one state (two rows, each well posed): the solve ends, not CONVERGED, and the result
    reports the violation."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    cons = (ocp.Constraints().add("up", ocp.ExpressionResidual(x, u, x), 1.0, np.inf)
            .add("down", ocp.ExpressionResidual(x, u, x), -np.inf, 0.0))
    run = ocp.ActionModel(x, u, x + 0.1 * u, cost=ca.sumsqr(u), name="csqp_contra")
    bad = ocp.ActionModel(x, u, x + 0.1 * u, cost=ca.sumsqr(u), constraints=cons, name="csqp_contra_bad")
    problem = ocp.ShootingProblem(np.array([0.5]), [run, run, bad, run], ocp.ActionModel(x, ca.SX.sym("u", 0), x, name="csqp_contra_T"))
    for backend in ("compiled", "reference"):
        r = ocp.SolverCSQP(problem, max_qp_iters=200, backend=backend).solve(maxiter=30)
        assert r.status is not ocp.SolverStatus.CONVERGED
        assert r.constraint_violation >= 0.25 - 1e-9 and not r.is_feasible


@pytest.mark.parametrize("options, message", [
    ({"alpha": 2.5}, r"alpha: expected an over-relaxation in \(0, 2\), got 2.5"),
    ({"rho_min": 10.0}, r"rho_min, rho_sparse, rho_max: expected rho_min <= rho_sparse <= rho_max"),
    ({"sigma": float("nan")}, r"sigma: expected a finite number, got nan"),
    ({"max_qp_iters": 0}, r"max_qp_iters"),
    ({"eps_abs": 0.0, "eps_rel": 0.0}, r"eps_abs, eps_rel: expected at least one QP tolerance > 0"),
    ({"rho_update": 3}, r"rho_update: not an option of SolverCSQP"),
    ({"backend": "gpu"}, r"backend: expected 'compiled', 'interpreted', 'reference' or None, got 'gpu'"),
    ({"callbacks": [ocp.CallbackVerbose()]}, r"callbacks\[0\]: CallbackVerbose reads the DDP solvers' attributes"),
])
def test_csqp_refuses_bad_options_by_name(options, message):
    options = dict(options)
    callbacks = options.pop("callbacks", ())
    with pytest.raises(ValueError, match=message):
        ocp.SolverCSQP(lq_with_equalities(T=8), callbacks, **options)


def test_csqp_duals_move_on_with_the_nodes_in_mpc():
    """shift_duals(1): running node t takes node t+1's multipliers where both have the same rows; node 0 (no
    wall row there) and the last running and terminal nodes as documented; MPC calls it between steps."""
    pc = crocas_ur5(T=6)
    s = ocp.SolverCSQP(pc)
    y = s._qp.y
    y[:] = np.arange(y.size, dtype=float).reshape(y.shape, order="F")
    before = y.copy()
    s.shift_duals(1)
    np.testing.assert_array_equal(y[:, 0], 0.0)               # node 0 has no ee_bound row: nothing to take
    np.testing.assert_array_equal(y[:, 1:5], before[:, 2:6])
    np.testing.assert_array_equal(y[:, 5:], before[:, 5:])
    s.shift_duals(0.3)
    np.testing.assert_array_equal(y[:, 1:5], before[:, 2:6])  # a fraction below a half keeps them
    mpc = ocp.MPC(pc, s, maxiter=2)
    u = mpc.step(pc.x0)
    u2 = mpc.step(pc.x0)
    assert u.shape == u2.shape == (6,) and mpc.results[-1].status.name in ("CONVERGED", "MAX_ITER")


def test_csqp_reproduces_mim_solvers_on_a_quadrotor_with_a_thrust_box():
    """Crocoddyl's quadrotor (hector, four thrusters; a free-flyer state: quaternions) with 0.1 ≤ u ≤ 5 over
    T = 200: crocas' control box as QP rows against mim-solvers' ConstraintModelResidual on the controls."""
    from csqp_oracle import THRUST, crocas_quadrotor, mim_quadrotor

    pm, pc = mim_quadrotor(), crocas_quadrotor()
    s = ocp.SolverCSQP(pc, termination_tol=1e-4)
    for maxiter in (1, 3, 100):
        m = mim_solve(pm, maxiter, termination_tolerance=1e-4)
        s.reset_duals()
        r = s.solve(None, None, maxiter)
        assert (s.iter, s.qp_iters) == (m.iter, int(m.qp_iters)), maxiter
        np.testing.assert_allclose(s.KKT, m.KKT, rtol=1e-6)
        np.testing.assert_allclose(np.array(s.xs), np.array(m.xs), atol=1e-8)
    assert r.converged and s.iter == 4
    us = np.array(s.us)
    assert us.max() == pytest.approx(THRUST[1], abs=1e-5) and us.min() >= THRUST[0] - 1e-6   # the upper bound binds
    yb = np.array(s.box_multipliers)                          # (T, 4): > 0 on the active upper bounds, 0 elsewhere
    active = us > THRUST[1] - 1e-6
    assert yb[active].min() > -1e-9 and yb[active].max() > 1e-5 and np.abs(yb[us < THRUST[1] - 1e-3]).max() < 1e-9


def test_csqp_prints_a_crocoddyl_like_table_when_verbose():
    import io

    out = io.StringIO()
    s = ocp.SolverCSQP(lq_with_equalities(T=8), [ocp.CallbackVerboseCSQP(stream=out)], termination_tol=1e-6,
                       eps_abs=1e-10, eps_rel=0.0)
    r = s.solve(maxiter=20)
    lines = out.getvalue().splitlines()
    assert lines[0] == ocp.CallbackVerboseCSQP.HEADER
    rows = [ln.split() for ln in lines if not ln.startswith("iter")]
    assert len(rows) == r.iterations + 1 and [int(row[0]) for row in rows] == list(range(r.iterations + 1))
    assert float(rows[-1][5]) == pytest.approx(s.KKT, rel=1e-5) and int(rows[-1][7]) == s.qp_iters


def random_constrained_problem(seed: int) -> ocp.ShootingProblem:
    """A small nonlinear OCP with random constraint rows: state bounds (some ±inf), a nonlinear mixed row, an
    equality on some nodes, control boxes, terminal rows, nodes of different models (one with fewer controls: a
    padded node) and a node without rows."""
    rng = np.random.default_rng(seed)
    nx, nu = int(rng.integers(2, 5)), int(rng.integers(1, 4))
    A, B = 0.3 * rng.standard_normal((nx, nx)), rng.standard_normal((nx, nu))
    x0 = 0.3 * rng.standard_normal(nx)

    def model(kind: str, m: int):
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", m)
        xn = x + 0.1 * (ca.mtimes(A, x) + ca.mtimes(B[:, :m], u) + 0.2 * ca.sin(x))
        cons = ocp.Constraints()
        if kind in ("bounds", "both"):
            lb = np.where(rng.random(nx) < 0.3, -np.inf, -0.5 - rng.random(nx))
            ub = np.where(rng.random(nx) < 0.3, np.inf, 0.3 + rng.random(nx))
            cons.add("x_box", ocp.StateResidual(ocp.StateVector(nx)), np.minimum(lb, x0 - 0.1), np.maximum(ub, x0 + 0.1))
        if kind in ("mixed", "both"):
            cons.add("mixed", ocp.ExpressionResidual(x, u, ca.sin(x[0]) + 0.5 * u[0] * x[-1] + u[0]), -0.2, 0.25)
        if kind == "equality":
            cons.add("eq", ocp.ExpressionResidual(x, u, x[0] + 0.3 * u[0]), 0.05, 0.05)
        ub = np.where(rng.random(m) < 0.3, np.inf, 0.4 + rng.random(m))
        goal = rng.standard_normal(nx)
        return ocp.ActionModel(x, u, xn, residual=ca.vertcat(3 * (x - goal), u), u_bounds=(-ub, ub),
                               constraints=cons if len(cons) else None, name=f"rnd{seed}_{kind}_{m}")

    kinds = [model(k, nu) for k in ("bounds", "mixed", "both", "none")] + [model("equality", max(1, nu - 1))]
    T = int(rng.integers(6, 12))
    runs = [kinds[int(rng.integers(0, len(kinds)))] for _ in range(T)]
    runs[0] = kinds[3]   # node 0 without state rows (x0 is fixed)
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", 0)
    tcons = ocp.Constraints().add("x_T", ocp.ExpressionResidual(x, u, x[:1]), -0.1, 0.1)
    term = ocp.ActionModel(x, u, x, residual=5 * x, constraints=tcons, name=f"rnd{seed}_T")
    return ocp.ShootingProblem(x0, runs, term)


@pytest.mark.parametrize("seed", range(6))
def test_csqp_compiled_and_reference_backends_agree_on_random_constrained_problems(seed):
    """The C QP and the NumPy one, on random shapes (padded controls, nodes without rows, equalities, boxes, terminal
    rows): the same statuses, iterations, ADMM iterations, iterates and multipliers where they converge. Some random
    constraint sets are infeasible (seeds 2 and 3): then neither backend says CONVERGED, the violation is reported,
    and IPOPT on the same transcription finds the problem infeasible too (the iterates of QPs stopped at
    max_qp_iters are round-off-sensitive: only the outcome is compared)."""
    problem = random_constrained_problem(seed)
    runs = {b: ocp.SolverCSQP(problem, backend=b, termination_tol=1e-6, eps_abs=1e-8, eps_rel=1e-8, max_qp_iters=4000)
            for b in ("compiled", "reference")}
    res = {b: s.solve(maxiter=40) for b, s in runs.items()}
    a, b = runs["compiled"], runs["reference"]
    assert res["compiled"].status == res["reference"].status
    if not res["compiled"].converged:
        for r in res.values():
            assert r.constraint_violation > 1e-3 and not r.is_feasible
        assert ocp.SolverIpopt(problem).solve().status is ocp.SolverStatus.INFEASIBLE
        assert seed in (2, 3)
        return
    assert (a.iter, a.qp_iters) == (b.iter, b.qp_iters)
    np.testing.assert_allclose(res["compiled"].xs, res["reference"].xs, atol=1e-8)
    np.testing.assert_allclose(np.concatenate(a.multipliers), np.concatenate(b.multipliers), atol=1e-6)
    np.testing.assert_allclose(np.concatenate(a.box_multipliers), np.concatenate(b.box_multipliers), atol=1e-6)
    np.testing.assert_allclose(np.array(a.lag_mul), np.array(b.lag_mul), atol=1e-6)
    assert res["compiled"].constraint_violation <= 1e-6


def test_csqp_initial_multiplier_is_the_derivative_of_the_optimal_cost_with_respect_to_x0():
    """λ₀ with a node-0 row that depends on the state (mim-solvers' lag_mul[0] leaves its Gx₀ᵀy₀ out): central
    differences of the optimal cost in x0."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    xn = ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u[0])
    cost = 0.5 * ca.sumsqr(x - np.array([1.0, 0.0])) + 0.05 * ca.sumsqr(u)
    mixed = ocp.Constraints().add("mixed", ocp.ExpressionResidual(x, u, x[0] + 0.5 * u[0]), 0.2, 0.2)
    first = ocp.ActionModel(x, u, xn, cost=cost, constraints=mixed, name="csqp_l0_first")
    run = ocp.ActionModel(x, u, xn, cost=cost, name="csqp_l0_run")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=5 * ca.sumsqr(x - np.array([1.0, 0.0])), name="csqp_l0_T")
    problem = ocp.ShootingProblem(np.array([0.1, -0.2]), [first] + [run] * 9, term)
    s = ocp.SolverCSQP(problem, termination_tol=1e-10, eps_abs=1e-12, eps_rel=0.0, max_qp_iters=20000)
    assert s.solve(maxiter=50).converged and abs(s.multipliers[0][0]) > 1e-2   # the row is active (an equality)
    lam0, x0, h = s.lag_mul[0].copy(), problem.x0.copy(), 1e-5
    fd = []
    for i in range(2):
        costs = []
        for sign in (1, -1):
            problem.x0 = x0 + sign * h * np.eye(2)[i]
            s.reset_duals()
            costs.append(s.solve(maxiter=50).cost)
        fd.append((costs[0] - costs[1]) / (2 * h))
    np.testing.assert_allclose(lam0, fd, atol=1e-6)


def test_csqp_terminal_control_boxes_are_not_rows():
    """A running model with a box that excludes u = 0, reused as the terminal model (evaluated at u = 0): the box
    is a row of the running nodes only."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    run = ocp.ActionModel(x, u, x + 0.1 * u, residual=ca.vertcat(x - 1.0, 0.1 * u), u_bounds=([0.5], [2.0]), name="csqp_tbox")
    problem = ocp.ShootingProblem(np.array([0.0]), [run] * 10, run)
    s = ocp.SolverCSQP(problem)
    r = s.solve(maxiter=50)
    assert r.converged and np.all(np.array(r.us) >= 0.5 - 1e-6) and len(s.multipliers[-1]) == 0
    assert not s.constraints.real[:, -1].any()


def test_csqp_without_any_constraint_solves_like_ddp_on_every_backend():
    for backend in ("compiled", "interpreted", "reference"):
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
        run = ocp.ActionModel(x, u, ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * u[0]), residual=ca.vertcat(x, u), name="csqp_free")
        problem = ocp.ShootingProblem(np.array([1.0, 0.0]), [run] * 10, ocp.ActionModel(x, ca.SX.sym("u", 0), x, residual=x, name="csqp_free_T"))
        r = ocp.SolverCSQP(problem, backend=backend).solve()
        ref = ocp.SolverDDP(problem, backend=backend).solve()
        assert r.converged and r.cost == pytest.approx(ref.cost, rel=1e-8)
        np.testing.assert_allclose(r.xs, ref.xs, atol=1e-6)


def test_csqp_state_rows_of_node_0_are_found_by_structure_not_by_value():
    """A node-0 row in u alone whose Jacobian is zero at the warm start (u² ≥ 0.25 from u = 0) is not a state row:
    no INFEASIBLE from x0."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    cons = ocp.Constraints().add("usq", ocp.ExpressionResidual(x, u, u[0] ** 2), 0.25, np.inf)
    first = ocp.ActionModel(x, u, x + 0.1 * u, residual=ca.vertcat(x, u), constraints=cons, name="csqp_usq")
    run = ocp.ActionModel(x, u, x + 0.1 * u, residual=ca.vertcat(x, u), name="csqp_usq_run")
    problem = ocp.ShootingProblem(np.array([0.3]), [first] + [run] * 5, ocp.ActionModel(x, ca.SX.sym("u", 0), x, name="csqp_usq_T"))
    r = ocp.SolverCSQP(problem).solve(maxiter=30)
    assert r.status is not ocp.SolverStatus.INFEASIBLE


def test_csqp_init_reg_zero_ends_and_options_changed_later_are_used():
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    run = ocp.ActionModel(x, u, x + 0.1 * u, cost=x[0] ** 2 - u[0] ** 2, name="csqp_concave")   # Quu < 0: regularised
    problem = ocp.ShootingProblem(np.array([0.3]), [run] * 5, ocp.ActionModel(x, ca.SX.sym("u", 0), x, name="csqp_concave_T"))
    r = ocp.SolverCSQP(problem).solve(maxiter=5, init_reg=0.0)        # used to loop for ever at preg = 0
    assert r.status is not ocp.SolverStatus.CONVERGED
    pc = crocas_ur5()
    for backend in ("compiled", "reference"):
        s = ocp.SolverCSQP(pc, backend=backend)
        s.options.max_qp_iters = 30
        s.solve(maxiter=1)
        assert s.qp_iters == 31, backend
