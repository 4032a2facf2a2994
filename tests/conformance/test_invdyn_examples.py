"""Crocoddyl's free inverse-dynamics examples (``arm_manipulation_invdyn.py``, ``double_pendulum_invdyn.py``,
``quadrotor_invdyn.py``, shipped in the crocoddyl wheel) re-declared through ``models.FreeInvDynamics`` and solved
by ``ocp.SolverIntro``, against Crocoddyl running the example file itself: node values and derivatives
(including the ``"tau"`` equality rows ``h, Hx, Hu``) at random states, and the solver's iterates for each of
its three equality strategies."""

from __future__ import annotations

import crocoddyl
import numpy as np
import pytest

from crocas import models, ocp

from csqp_oracle import crocas_quadrotor
from test_actuation_examples import double_pendulum_problem
from test_crocoddyl_examples import crocoddyl_logged, kinova_problem, roundoff_floor, run_crocoddyl_example

EQ = {"lu_null": "LuNull", "qr_null": "QrNull", "schur": "Schur"}


EXAMPLES = {
    "arm_manipulation_invdyn.py": lambda: kinova_problem(inverse=True),
    "double_pendulum_invdyn.py": lambda: double_pendulum_problem(inverse=True),
    "quadrotor_invdyn.py": lambda: crocas_quadrotor(T=33, thrust=None, inverse=True),
}


def their_solver(example: str, eq_solver: str = "lu_null") -> crocoddyl.SolverIntro:
    s = crocoddyl.SolverIntro(run_crocoddyl_example(example)["solver"].problem)
    s.eq_solver = getattr(crocoddyl.EqualitySolverType, EQ[eq_solver])
    return s


@pytest.mark.parametrize("example", sorted(EXAMPLES))
def test_invdyn_nodes_match_crocoddyl_at_random_states(example):
    """The running node of each example against Crocoddyl's at random states over the joint ranges and random
    accelerations: transition, cost and every derivative, and the equality rows (the unactuated torques of the
    double pendulum's passive joint and of the quadrotor's base x/y forces) with their Jacobians."""
    theirs = run_crocoddyl_example(example)["solver"].problem
    node_c = theirs.runningModels[0]
    node = EXAMPLES[example]().running_models[0]
    assert node.ng == node_c.nh and node.nu == node_c.nu
    np.testing.assert_array_equal(node.g_lb, 0.0)
    np.testing.assert_array_equal(node.g_ub, 0.0)
    state, rng = node_c.state, np.random.default_rng(3)
    for _ in range(4):
        x, u = np.asarray(state.rand()), 3.0 * rng.standard_normal(node.nu)
        dc = node_c.createData()
        node_c.calc(dc, x, u)
        node_c.calcDiff(dc, x, u)
        o = node.diff_fn(x=x, u=u, p=node.p_default)
        np.testing.assert_allclose(np.asarray(o["xnext"]).ravel(), dc.xnext, rtol=0, atol=1e-12)
        assert float(o["cost"]) == pytest.approx(dc.cost, rel=1e-12, abs=1e-14)
        for ours, name in (("Fx", "Fx"), ("Fu", "Fu"), ("Lx", "Lx"), ("Lu", "Lu"), ("Lxx", "Lxx"), ("Lxu", "Lxu"), ("Luu", "Luu")):
            ref = getattr(dc, name)
            np.testing.assert_allclose(np.asarray(o[ours]).reshape(ref.shape), ref, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(ref).max()))
        if node.ng:
            g = node.constraint_diff_fn(x=x, u=u, p=node.p_default)
            np.testing.assert_allclose(np.asarray(g["g"]).ravel(), dc.h, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(np.asarray(g["Gx"]).reshape(node.ng, -1), dc.Hx.reshape(node.ng, -1), rtol=1e-11, atol=1e-11)
            np.testing.assert_allclose(np.asarray(g["Gu"]).reshape(node.ng, -1), dc.Hu.reshape(node.ng, -1), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("example", sorted(EXAMPLES))
def test_invdyn_example_iterates_as_crocoddyls_solver_intro(example):
    """Crocoddyl's defaults (``solve()``: 100 iterations at most, th_stop 1e-9, LuNull): the same iterations and
    status, the costs and stopping criteria of every iteration, the final iterate — to 1e-9, or to three times
    crocas' own round-off floor on the OCP where that is larger (compiled C against the interpreted backend's
    NumPy pass, :func:`roundoff_floor`). The arm and the double pendulum end at the iteration limit in both
    (their stop stalls at ~2e-8 / ~7e-6 above th_stop). The double pendulum is the round-off-sensitive one:
    its reduced Hessians are ill-conditioned, the C and NumPy gains differ by ~1e-8 at an iterate, and
    Crocoddyl's own three equality strategies spread by 4e-9 in cost over the run."""
    theirs = their_solver(example)
    clog = crocoddyl_logged(theirs)
    problem = EXAMPLES[example]()
    floor_cost, floor_x = roundoff_floor(problem, ocp.SolverIntro)
    log = ocp.CallbackLogger()
    solver = ocp.SolverIntro(problem, callbacks=[log])
    res = solver.solve()
    assert res.iterations == theirs.iter
    assert res.converged == bool(theirs.isFeasible and theirs.stop < theirs.th_stop)
    np.testing.assert_allclose(log.costs, clog.costs, rtol=max(1e-9, 3 * floor_cost))
    np.testing.assert_allclose(log.stops, clog.stops, rtol=max(1e-6, 30 * floor_cost), atol=1e-11)
    np.testing.assert_allclose(res.xs, np.array(theirs.xs), rtol=0, atol=max(1e-9, 3 * floor_x))
    assert solver.hfeas == pytest.approx(theirs.hfeas, rel=max(1e-4, 30 * floor_cost), abs=1e-12)


@pytest.mark.parametrize("eq_solver", ["qr_null", "schur"])
def test_equality_strategies_iterate_as_crocoddyls(eq_solver):
    """The quadrotor (two equality rows per node) with Crocoddyl's QrNull and Schur: 48 iterations each, the
    same histories and solution (the three strategies compute one step, their round-off differs)."""
    example = "quadrotor_invdyn.py"
    theirs = their_solver(example, eq_solver)
    clog = crocoddyl_logged(theirs)
    log = ocp.CallbackLogger()
    res = ocp.SolverIntro(EXAMPLES[example](), callbacks=[log], eq_solver=eq_solver).solve()
    assert res.converged and res.iterations == theirs.iter == 48
    np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-10)
    np.testing.assert_allclose(res.us, np.array(theirs.us), rtol=0, atol=1e-9)


@pytest.mark.parametrize("backend", ["interpreted", "reference"])
def test_intro_backends_give_the_compiled_iterates(backend):
    problem = EXAMPLES["quadrotor_invdyn.py"]()
    a = ocp.SolverIntro(problem).solve(maxiter=12)
    b = ocp.SolverIntro(problem, backend=backend).solve(maxiter=12)
    assert (a.iterations, a.status) == (b.iterations, b.status)
    np.testing.assert_allclose(b.xs, a.xs, rtol=0, atol=1e-10)
    assert b.cost == pytest.approx(a.cost, rel=1e-11)


def test_quadrotor_invdyn_solution_flies_under_forward_dynamics():
    """Independent of Crocoddyl: the converged accelerations' thrusts ``u_τ = M_τ RNEA(q, v, a)`` applied to the
    *forward* dynamics (ABA, the same semi-implicit Euler) reproduce the trajectory — the equality rows (base
    forces x/y = 0) make the inverse-dynamics solution one the thrusters can fly — and are what
    ``JointEffort(dynamics)`` reads."""
    problem = EXAMPLES["quadrotor_invdyn.py"]()
    solver = ocp.SolverIntro(problem, th_stop=1e-12)
    res = solver.solve(maxiter=200)
    assert res.converged and res.constraint_violation < 1e-9
    dyn = problem.running_models[0].differential.dynamics
    r = dyn.robot
    fwd = models.FreeFwdDynamics(r, actuation=dyn.actuation)
    step = ocp.IntegratedActionModel(fwd, ocp.Costs(), dt=3e-2, integrator="semi_implicit_euler")
    for t in range(problem.T):
        q, v = res.xs[t][: r.nq], res.xs[t][r.nq :]
        tau = np.asarray(r.rnea(q, v, res.us[t])).ravel()
        thrust = dyn.torque_map @ tau
        np.testing.assert_allclose(dyn.actuation.W @ thrust, tau, atol=1e-8)   # τ is in the thrusters' range
        x_next = np.asarray(step.calc_fn(x=res.xs[t], u=thrust, p=step.p_default)["xnext"]).ravel()
        np.testing.assert_allclose(x_next, res.xs[t + 1], atol=1e-9)


# ---- the legged examples: bipedal_gaits_invdyn.py and quadrupedal_gaits_invdyn.py (ContactInvDynamics) ---------------
ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
GAIT_EXAMPLES = {   # each example's phases (builder method, arguments after x0) and its th_stop
    "quadrupedal_gaits_invdyn.py": ([("walking", (0.25, 0.15, 1e-2, 25, 2)), ("trotting", (0.15, 0.1, 1e-2, 25, 2)),
                                     ("pacing", (0.15, 0.1, 1e-2, 25, 5)), ("bounding", (0.15, 0.1, 1e-2, 25, 5)),
                                     ("jumping", (0.15, [0.0, 0.3, 0.0], 1e-2, 10, 20))], 1e-9),
    "bipedal_gaits_invdyn.py": ([("walking", (0.6, 0.1, 0.03, 15, 4)), ("jumping", (0.1, [0.0, 0.3, 0.0], 0.03, 9, 6)),
                                 ("walking", (0.6, 0.1, 0.03, 15, 2))], 1e-7),
}


@pytest.mark.parametrize("example", sorted(GAIT_EXAMPLES))
def test_gait_invdyn_example_phases_iterate_as_crocoddyls(example):
    """Every phase of the example as it runs from the wheel (each from the previous phase's final state: here
    Crocoddyl's, so that the phases are compared one by one) against crocas' gait builder with ``inverse=True``
    (ContactInvDynamics support nodes; one builder across the phases, as the example's): the same
    quasi-static warm start and cost, the same SolverIntro iterations, the final cost to 1e-9, final states to 1e-7,
    and the costs of every iteration to 1e-7, or to three times the oracle's own floor where that is larger (how
    far Crocoddyl's QrNull and Schur strategies drift from its LuNull on the phase: 3e-8 on the pace). Measured:
    2.7e-8 at most (the trot's third iteration; the stopping criteria agree to 1e-12 after the first and the
    deviation grows with the OCP's amplification to 2.7e-8, then shrinks to 1e-12 at the solution). crocas'
    interpreted and reference backends agree with each other to 1e-13 there, and Crocoddyl against itself (its
    warm start moved by 1e-15, or its other strategies) to 3e-9: the rest is the difference between CasADi's AD
    and Pinocchio's analytic derivatives of the contact terms, amplified. Interpreted backend (the compiled
    walking gait is in test_gaits.py)."""
    phases, th_stop = GAIT_EXAMPLES[example]
    theirs = run_crocoddyl_example(example)["solver"]
    assert len(theirs) == len(phases)
    if example.startswith("quadrupedal"):
        builder = models.QuadrupedGaits(models.load("anymal"), ANYMAL_FEET, inverse=True)
    else:
        builder = models.BipedGaits(models.load("talos_legs"), "right_sole_link", "left_sole_link", inverse=True)
    for i, (their, (method, args)) in enumerate(zip(theirs, phases)):
        x0 = np.asarray(their.problem.x0)
        problem = getattr(builder, method)(x0, *args).problem
        assert problem.T == their.problem.T, (i, method)
        xs, us = [x0] * (problem.T + 1), problem.quasi_static([x0] * problem.T)
        us_c = their.problem.quasiStatic([x0] * problem.T)
        assert problem.calc(xs, us) == pytest.approx(their.problem.calc(xs, us_c), rel=1e-10)
        runs = {}
        for eq in ("lu_null", "qr_null", "schur"):
            s = crocoddyl.SolverIntro(their.problem)
            s.th_stop, s.eq_solver = th_stop, getattr(crocoddyl.EqualitySolverType, EQ[eq])
            runs[eq] = (s, np.array(crocoddyl_logged(s, xs, us_c, 100, False).costs))
        s, ref = runs["lu_null"]
        floor = max(float(np.max(np.abs(c / ref - 1))) for _, c in runs.values())
        log = ocp.CallbackLogger()
        res = ocp.SolverIntro(problem, callbacks=[log], th_stop=th_stop, codegen=False).solve(xs, us, maxiter=100)
        assert res.iterations == s.iter == their.iter and res.converged == bool(s.isFeasible and s.stop < th_stop), (i, method)
        np.testing.assert_allclose(log.costs, ref, rtol=max(1e-7, 3 * floor), err_msg=f"phase {i} ({method}), floor {floor:.1e}")
        assert res.cost == pytest.approx(s.cost, rel=1e-9), (i, method)
        np.testing.assert_allclose(res.xs[-1], np.array(s.xs[-1]), rtol=0, atol=1e-7)


def test_contact_invdyn_node_matches_crocoddyl_at_random_states():
    """A three-foot support node of the quadruped gait (ContactInvDynamics, point feet with Kd = 50, friction
    cones on the forces in u, JointEffort on the torques) against Crocoddyl's ``createSwingFootModel`` with
    ``fwddyn=False``: every output and the 15 equality rows (six unactuated base torques, three 3D contact
    accelerations) with their Jacobians, at random states and controls. The forces follow the feet's name order
    (Crocoddyl's ``ContactModelMultiple``); crocas' rows put ``"tau"`` first (Crocoddyl's sorts by name)."""
    from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem
    import example_robot_data as erd

    m = erd.load("anymal").model
    ids = [m.getFrameId(f) for f in ANYMAL_FEET[:3]]
    node_c = SimpleQuadrupedalGaitProblem(m, *ANYMAL_FEET, fwddyn=False).createSwingFootModel(1e-2, ids)
    builder = models.QuadrupedGaits(models.load("anymal"), ANYMAL_FEET, inverse=True)
    node = builder._support_model(1e-2, tuple(sorted(ANYMAL_FEET[:3])), False, ())
    dyn = node.differential.dynamics
    assert isinstance(dyn, models.ContactInvDynamics) and node.nu == node_c.nu == m.nv + 9 and node.ng == node_c.nh == 15
    names = [it.name for it in node.constraints.items]
    assert names == ["tau", "LF_FOOT_acc", "LH_FOOT_acc", "RF_FOOT_acc"]
    rows = np.r_[6:15, 0:6]          # Crocoddyl's rows (LF, LH, RF accelerations, then tau) in crocas' order
    state, rng = node_c.state, np.random.default_rng(5)
    for _ in range(3):
        x, u = np.asarray(state.rand()), 3.0 * rng.standard_normal(node.nu)
        x[m.nq :] *= 0.3
        dc = node_c.createData()
        node_c.calc(dc, x, u)
        node_c.calcDiff(dc, x, u)
        o = node.diff_fn(x=x, u=u, p=node.p_default)
        assert float(o["cost"]) == pytest.approx(dc.cost, rel=1e-12)
        for name in ("xnext", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
            ref = getattr(dc, name)
            np.testing.assert_allclose(np.asarray(o[name]).reshape(ref.shape), ref, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(ref).max()))
        g = node.constraint_diff_fn(x=x, u=u, p=node.p_default)
        np.testing.assert_allclose(np.asarray(g["g"]).ravel()[rows], dc.h, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(np.asarray(g["Gx"])[rows], dc.Hx, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(np.asarray(g["Gu"])[rows], dc.Hu, rtol=1e-12, atol=1e-12)
    x0 = np.concatenate([m.referenceConfigurations["standing"], np.zeros(m.nv)])
    np.testing.assert_allclose(node.quasi_static(x0), node_c.quasiStatic(node_c.createData(), x0), atol=1e-11)
    forces = dyn.forces(x0, node.quasi_static(x0))
    assert sum(f[2] for f in forces.values()) == pytest.approx(9.81 * sum(i.mass for i in m.inertias), rel=1e-9)


def test_quadrotor_invdyn_solution_is_a_kkt_point_for_ipopt():
    """An independent solver of the same equality-constrained NLP holds SolverIntro's converged solution as a local
    optimum: IPOPT on the multiple-shooting transcription (exact Hessian, the ``"tau"`` rows as equality
    constraints, the quaternions' unit norms), warm-started there, stays: the same cost to 1e-8 relative, the rows
    and the manifold satisfied, the same trajectory to 1e-5 (the regularisation weights are 1e-6: states that far
    apart cost the same to 1e-12); from the default warm start it reaches the same optimum (20 iterations).
    Without the unit-norm rows IPOPT left the manifold here — quaternion norms from 4e-6 to 1e4 — and reported a
    38 % cheaper "optimum" after 877 iterations. fatrop (whose stages want the dynamics in coordinates) is refused
    on a manifold state."""
    problem = EXAMPLES["quadrotor_invdyn.py"]()
    intro = ocp.SolverIntro(problem, th_stop=1e-12).solve(maxiter=200)
    assert intro.converged
    ipopt = ocp.SolverIpopt(problem, tol=1e-12, constr_viol_tol=1e-12)
    ri = ipopt.solve(intro.xs, intro.us)
    assert ri.converged and ipopt.constraint_violation(ri.xs, ri.us) < 1e-10
    assert ri.cost == pytest.approx(intro.cost, rel=1e-8)
    np.testing.assert_allclose(ri.xs, intro.xs, atol=1e-5)
    np.testing.assert_allclose([np.linalg.norm(x[3:7]) for x in ri.xs], 1.0, atol=1e-10)
    cold = ocp.SolverIpopt(problem, tol=1e-10, constr_viol_tol=1e-10).solve()   # from the default warm start too
    assert cold.converged and cold.cost == pytest.approx(intro.cost, rel=1e-9)
    with pytest.raises(ValueError, match="'fatrop' needs a vector state"):
        ocp.SolverIpopt(problem, solver="fatrop")
