"""Crocoddyl's own example OCPs (shipped in the crocoddyl wheel), re-declared through crocas' public
API and compared iteration by iteration with Crocoddyl running the example file itself.

- ``arm_manipulation_fwddyn.py``: the kinova (three continuous joints) reaching a placement, FDDP.
- Floating-base robots (solo12, Talos legs) under free dynamics with floating-base actuation, short
  horizon, FDDP and DDP — crocas' manifold states (free-flyer) against Crocoddyl's own models.
- ``boxfddp_vs_boxddp.py``: ANYmal's jump with torque limits (contact and impulse dynamics,
  ``models.QuadrupedGaits(..., torque_limits=True)``), Box-FDDP and Box-DDP.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import runpy
import sys
from pathlib import Path

import casadi as ca
import crocoddyl
import numpy as np
import pinocchio as pin
import pytest

from crocas import models, ocp
from crocas.ocp.actions.lq import tangent_jacobian

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from oracle import crocoddyl_problem  # noqa: E402

EXAMPLES = Path(crocoddyl.__file__).resolve().parent / "examples"


def run_crocoddyl_example(name: str) -> dict:
    """Run ``crocoddyl/examples/<name>`` as Crocoddyl ships it (no display, no plot); its globals."""
    argv = sys.argv
    sys.argv = [name]
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            return runpy.run_path(str(EXAMPLES / name), run_name="crocoddyl_example")
    finally:
        sys.argv = argv


def crocoddyl_logged(solver, *solve_args) -> crocoddyl.CallbackLogger:
    """``solver.solve(*solve_args)`` with a logger as its only callback; the logger."""
    log = crocoddyl.CallbackLogger()
    solver.setCallbacks([log])
    solver.solve(*solve_args)
    return log


def crocoddyl_history(solver, *solve_args) -> list[float]:
    return list(crocoddyl_logged(solver, *solve_args).costs)


def kinova_problem(inverse: bool = False) -> ocp.ShootingProblem:
    """``arm_manipulation_fwddyn.py`` declared through crocas' public API; ``inverse``: ``arm_manipulation_invdyn.py``
    (the control the joint accelerations, the joint torques from RNEA regularised)."""
    robot = models.load("kinova")
    q0 = np.asarray(robot.model.referenceConfigurations["arm_up"], dtype=float)
    x0 = np.concatenate([q0, np.zeros(robot.nv)])
    dyn = models.FreeInvDynamics(robot) if inverse else models.FreeFwdDynamics(robot)
    goal = models.FramePlacement(robot, "j2s6s200_end_effector", pin.SE3(np.eye(3), np.array([0.6, 0.2, 0.5])))
    running = ocp.Costs().add("gripperPose", goal, 1.0)
    u_reg = models.JointEffort(dyn) if inverse else ocp.ControlResidual(robot.nv)
    running.add("xReg", ocp.StateResidual(dyn.state, x0), 1e-1).add("uReg", u_reg, 1e-1)
    terminal = ocp.Costs().add("gripperPose", goal, 1e3)
    return ocp.ShootingProblem(
        x0, [ocp.IntegratedActionModel(dyn, running, dt=1e-2, integrator="semi_implicit_euler")] * 100,
        ocp.IntegratedActionModel(dyn, terminal, dt=0.0),
    )


def roundoff_floor(problem: ocp.ShootingProblem, solver=ocp.SolverFDDP, maxiter: int = 100, **solve) -> tuple[float, float]:
    """How far crocas drifts from *itself* on this OCP when only the round-off changes: the same
    solver with compiled kernels (gcc -O3) and interpreted (CasADi's VM). Returns the largest
    relative difference of the per-iteration costs and the largest difference of the final iterates.
    On a sensitive OCP this is far above 1e-8, and no independent implementation can agree more
    closely than it; it must also show the same iteration count, which the caller checks."""
    runs = []
    for codegen in (True, False):
        log = ocp.CallbackLogger()
        res = solver(problem, callbacks=[log], codegen=codegen).solve(maxiter=maxiter, **solve)
        runs.append((res, np.array(log.costs)))
    (a, ca_), (b, cb) = runs
    assert a.iterations == b.iterations
    return float(np.max(np.abs(ca_ / cb - 1))), float(max(np.abs(a.xs - b.xs).max(), np.abs(a.us - b.us).max()))


def test_arm_manipulation_fwddyn_same_iterations_as_the_crocoddyl_example():
    """Crocoddyl running its own example file vs crocas' declaration: the same 72 FDDP iterations,
    the same optimum to 1e-8. The per-iteration costs agree to ~2e-6 after iteration 3, not 1e-8,
    because this OCP amplifies round-off: crocas compiled vs crocas interpreted differ by as much
    (``roundoff_floor``, measured here: 1.8e-6), so the bound is 10 × that floor. (Crocoddyl also
    carries Pinocchio's Jlog6 error on this example, see the next test.)"""
    problem = kinova_problem()
    floor, _ = roundoff_floor(problem)
    assert 1e-8 < floor < 1e-4                                   # the OCP really is that sensitive
    theirs = run_crocoddyl_example("arm_manipulation_fwddyn.py")["solver"]
    their_costs = crocoddyl_history(theirs)                      # solve() again, logged, same defaults
    log = ocp.CallbackLogger()
    res = ocp.SolverFDDP(problem, callbacks=[log], codegen=True).solve()   # Crocoddyl's defaults
    assert res.converged and theirs.isFeasible and res.iterations == theirs.iter == 72
    np.testing.assert_allclose(log.costs[:3], their_costs[:3], rtol=1e-8)   # before round-off has grown
    np.testing.assert_allclose(log.costs, their_costs, rtol=10 * floor)
    assert res.cost == pytest.approx(theirs.cost, rel=1e-8)
    np.testing.assert_allclose(res.xs[-1], np.array(theirs.xs[-1]), atol=1e-8)


def test_kinova_example_is_round_off_sensitive_in_crocoddyl_itself():
    """Crocoddyl against itself on ``arm_manipulation_fwddyn.py``: from its default warm start
    (``state.zero()`` everywhere, zero controls) with the controls moved by 1e-15, the same 72
    iterations and optimum, but per-iteration costs that differ by more than 1e-8 (measured:
    4e-8 to 1e-6 over seeds, from iteration 5–10 on) — the 1e-8 per-iteration criterion is below
    what the oracle reproduces of itself on this OCP."""
    theirs = run_crocoddyl_example("arm_manipulation_fwddyn.py")["solver"]
    problem = theirs.problem
    zero = problem.runningModels[0].state.zero()
    nu = problem.runningModels[0].nu

    def run(us):
        s = crocoddyl.SolverFDDP(problem)
        log = crocoddyl_logged(s, [zero.copy() for _ in range(problem.T + 1)], us, 100, False)
        return s, np.array(log.costs)

    ref, ref_costs = run([np.zeros(nu)] * problem.T)
    np.testing.assert_allclose(ref_costs, crocoddyl_history(crocoddyl.SolverFDDP(problem)), rtol=1e-14)   # = solve()
    spread = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        s, costs = run([1e-15 * rng.standard_normal(nu) for _ in range(problem.T)])
        assert s.iter == ref.iter == 72 and s.cost == pytest.approx(ref.cost, rel=1e-10)
        spread.append(float(np.max(np.abs(costs / ref_costs - 1))))
    assert max(spread) > 1e-8, spread


def test_pinocchio_jlog6_is_what_differs_on_the_kinova_example():
    """At the example's first node, the frame-placement residual's Jacobian: crocas' agrees with
    central finite differences of Crocoddyl's own residual to 1e-9, Crocoddyl's (Pinocchio's Jlog6)
    is 1e-6 away. If a Pinocchio release fixes Jlog6, this fails: then tighten the test above."""
    g = run_crocoddyl_example("arm_manipulation_fwddyn.py")
    cproblem = g["problem"]
    model = cproblem.runningModels[0]
    x, u = np.array(cproblem.x0), np.zeros(model.nu)
    cstate = crocoddyl.StateMultibody(g["robot_model"])

    def their_residual(xx):
        data = model.createData()
        model.calc(data, xx, u)
        model.calcDiff(data, xx, u)
        res = data.differential.costs.costs["gripperPose"].residual
        return np.array(res.r), np.array(res.Rx)

    r, Rx_theirs = their_residual(x)
    h, fd = 1e-6, np.zeros((6, cstate.ndx))
    for i in range(cstate.ndx):
        e = np.zeros(cstate.ndx)
        e[i] = h
        fd[:, i] = (their_residual(cstate.integrate(x, e))[0] - their_residual(cstate.integrate(x, -e))[0]) / (2 * h)
    problem = kinova_problem()
    goal = problem.running_models[0].differential.costs.items[0].residual
    X = ca.SX.sym("x", problem.nx)
    targets = [q.sym for q in goal.parameters]  # the placement target: run-time parameters at their defaults
    Rx_fn = ca.Function("Rx", [X, *targets], [tangent_jacobian(goal.expr(X, ca.SX(0, 1)), problem.state, X)])
    Rx_ours = np.asarray(Rx_fn(x, *[q.value for q in goal.parameters]))
    assert np.linalg.norm(r[3:]) < 1e-3                                  # a small rotation error
    assert np.abs(Rx_ours - fd).max() < 1e-9
    assert np.abs(Rx_theirs - fd).max() > 1e-7


def test_arm_manipulation_fwddyn_matches_crocoddyl_solver():
    """Crocoddyl's C++ FDDP on crocas' kinova models (manifold state: Crocoddyl's StateMultibody
    integrates and differences) vs crocas' FDDP: the same iterations and optimum, per-iteration
    costs within 10 × the OCP's round-off floor (above)."""
    problem = kinova_problem()
    floor, _ = roundoff_floor(problem)
    theirs = crocoddyl.SolverFDDP(crocoddyl_problem(problem))
    their_costs = crocoddyl_history(theirs)
    log = ocp.CallbackLogger()
    res = ocp.SolverFDDP(problem, callbacks=[log], codegen=True).solve()
    assert res.converged and theirs.isFeasible and res.iterations == theirs.iter
    np.testing.assert_allclose(log.costs, their_costs, rtol=max(1e-8, 10 * floor))
    assert res.cost == pytest.approx(theirs.cost, rel=1e-8)
    np.testing.assert_allclose(res.xs[-1], np.array(theirs.xs[-1]), atol=1e-8)


def _floating_base_pair(name: str, T: int = 10, dt: float = 0.01):
    """Free dynamics of a floating-base robot (no contacts: it falls) with state and control
    regularisation and a foot translation target, in crocas and in Crocoddyl's own models.
    (A translation target: Crocoddyl's placement residual carries Pinocchio's Jlog6 error, above.)"""
    robot = models.load(name)
    x0 = np.concatenate([robot.q0, np.zeros(robot.nv)])
    frame = FEET[name]
    target = np.array([0.2, 0.1, 0.0])
    weights = {"x": 1.0, "u": 1e-2, "foot": 10.0}

    dyn = models.FreeFwdDynamics(robot, actuation="floating_base")

    def costs(terminal):
        c = ocp.Costs().add("x", ocp.StateResidual(dyn.state, x0), weights["x"])
        c.add("foot", models.FrameTranslation(robot, frame, target), weights["foot"])
        if not terminal:
            c.add("u", ocp.ControlResidual(dyn.nu), weights["u"])
        return c
    problem = ocp.ShootingProblem(x0, [ocp.IntegratedActionModel(dyn, costs(False), dt=dt, integrator="semi_implicit_euler")] * T,
                                  ocp.IntegratedActionModel(dyn, costs(True), dt=0.0))

    state = crocoddyl.StateMultibody(robot.model)
    act = crocoddyl.ActuationModelFloatingBase(state)

    def ccosts(terminal):
        c = crocoddyl.CostModelSum(state, act.nu)
        c.addCost("x", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, x0, act.nu)), weights["x"])
        foot = crocoddyl.ResidualModelFrameTranslation(state, robot.model.getFrameId(frame), target, act.nu)
        c.addCost("foot", crocoddyl.CostModelResidual(state, foot), weights["foot"])
        if not terminal:
            c.addCost("u", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, act.nu)), weights["u"])
        return c

    def cmodel(terminal):
        return crocoddyl.IntegratedActionModelEuler(
            crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, ccosts(terminal)), 0.0 if terminal else dt)
    cproblem = crocoddyl.ShootingProblem(x0, [cmodel(False)] * T, cmodel(True))
    return problem, cproblem


FEET = {"solo12": "FL_FOOT", "talos_legs": "left_sole_link"}
SOLVERS = {"fddp": (ocp.SolverFDDP, crocoddyl.SolverFDDP), "ddp": (ocp.SolverDDP, crocoddyl.SolverDDP)}


def compare_iterates(problem, solver: str, cproblem, maxiter: int = 50, last_control_atol: float | None = None):
    """Same iterations; per-iteration costs to 1e-8 (or 10 × the round-off floor when the OCP is
    more sensitive than that); iterates to 1e-8 (or 10 × the floor of the iterates); the last
    node's control to ``last_control_atol`` when given (see the Talos test)."""
    ours_cls, theirs_cls = SOLVERS[solver]
    floor_cost, floor_x = roundoff_floor(problem, ours_cls, maxiter)
    log = ocp.CallbackLogger()
    res = ours_cls(problem, callbacks=[log]).solve(maxiter=maxiter)
    theirs = theirs_cls(cproblem)
    their_costs = crocoddyl_history(theirs, [], [], maxiter)
    assert res.converged and theirs.isFeasible and res.iterations == theirs.iter
    np.testing.assert_allclose(log.costs, their_costs, rtol=max(1e-8, 10 * floor_cost))
    atol = max(1e-8, 10 * floor_x)
    np.testing.assert_allclose(res.xs, np.array(theirs.xs), atol=atol)
    their_us = np.array(theirs.us)
    last = len(their_us) - 1 if last_control_atol is not None else len(their_us)
    np.testing.assert_allclose(res.us[:last], their_us[:last], atol=atol)
    if last_control_atol is not None:
        np.testing.assert_allclose(res.us[last], their_us[last], atol=last_control_atol)


@pytest.mark.parametrize("solver", ["fddp", "ddp"])
@pytest.mark.parametrize("name", ["solo12", "talos_legs"])
def test_floating_base_free_dynamics_match_crocoddyl_models(name, solver):
    """Independent dynamics and residuals (Crocoddyl's own) on free-flyer states. On the Talos legs
    the last node's control agrees to 1e-7, not 1e-8: crocas' and Crocoddyl's Fx differ by 4e-10
    there (both within the 3.5e-9 of a finite difference of Crocoddyl's own dynamics; Crocoddyl's
    goes through Pinocchio's small-angle Jexp6/Jlog6, the base has turned by 3e-3 rad), and Quu⁻¹
    (smallest eigenvalue of Quu 1.2e-4: control weight 1e-2 × dt) amplifies it to 7e-8 in that
    control. Every state, every other control and every cost agree to 1e-8."""
    problem, cproblem = _floating_base_pair(name)
    compare_iterates(problem, solver, cproblem, last_control_atol=1e-7 if name == "talos_legs" else None)


@pytest.mark.parametrize("solver", ["fddp", "ddp"])
@pytest.mark.parametrize("name", ["solo12", "talos_legs"])
def test_floating_base_placement_ocp_matches_crocoddyl_solver(name, solver):
    """Crocoddyl's solvers on crocas' models with a foot *placement* target (free-flyer manifold
    state through the oracle wrapper): the solvers' Lie-group handling agrees to 1e-8."""
    robot = models.load(name)
    x0 = np.concatenate([robot.q0, np.zeros(robot.nv)])
    dyn = models.FreeFwdDynamics(robot, actuation="floating_base")
    foot = models.FramePlacement(robot, FEET[name], pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.3])), np.array([0.2, 0.1, 0.0])))

    def costs(terminal):
        c = ocp.Costs().add("x", ocp.StateResidual(dyn.state, x0), 1.0).add("foot", foot, 10.0)
        return c if terminal else c.add("u", ocp.ControlResidual(dyn.nu), 1e-2)
    problem = ocp.ShootingProblem(x0, [ocp.IntegratedActionModel(dyn, costs(False), dt=0.01, integrator="semi_implicit_euler")] * 10,
                                  ocp.IntegratedActionModel(dyn, costs(True), dt=0.0))
    compare_iterates(problem, solver, crocoddyl_problem(problem))


# ---- boxfddp_vs_boxddp.py: ANYmal's jump with torque limits ---------------------------------------------
ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")


@functools.lru_cache(maxsize=1)
def anymal_jump_problems() -> tuple[ocp.ShootingProblem, ocp.ShootingProblem]:
    """``boxfddp_vs_boxddp.py`` declared through crocas: ANYmal with its effort limits × 0.4 (the
    contact nodes' control box) and velocity limits × 0.5 (the state bounds), a 0.3 m jump of apex
    0.15 m, dt 0.01, 20 ground and 20 flying knots — twice, as the example builds it: Crocoddyl's
    ``createJumpingProblem`` writes into the ``jumpLength`` list it is given (``jumpLength[2] = −z``
    of the right-front foot), so the Box-DDP problem, built second from the same list, jumps to a
    height of −z (2 µm lower targets)."""
    robot = models.load("anymal")
    robot.model.effortLimit = robot.model.effortLimit * 0.4
    robot.model.velocityLimit = robot.model.velocityLimit * 0.5
    x0 = np.concatenate([robot.model.referenceConfigurations["standing"], np.zeros(robot.nv)])
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, x0[: robot.nq])
    rf_z = data.oMf[robot.model.getFrameId("RF_FOOT")].translation[2]
    gaits = models.QuadrupedGaits(robot, ANYMAL_FEET, torque_limits=True)
    first = gaits.jumping(x0, 0.15, [0.3, 0.0, 0.0], 1e-2, 20, 20).problem
    second = gaits.jumping(x0, 0.15, [0.3, 0.0, -rf_z], 1e-2, 20, 20).problem
    return first, second


@functools.lru_cache(maxsize=1)
def box_example() -> dict:
    """The globals of ``boxfddp_vs_boxddp.py`` run as shipped (its problems, warm start and solvers)."""
    return run_crocoddyl_example("boxfddp_vs_boxddp.py")


def _perturbed(us, seed: int, eps: float = 1e-15) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [u * (1 + eps * rng.standard_normal(u.shape)) for u in us]


def test_boxfddp_vs_boxddp_example_same_problem():
    """The re-declared problems are the example's: the same control box at every node, the same
    quasi-static warm start, and the same cost at the warm start and along Crocoddyl's Box-FDDP
    solution (a trajectory through take-off, flight, touch-down and landing)."""
    g = box_example()
    ours = anymal_jump_problems()
    for problem, solver in zip(ours, (g["boxfddp"], g["boxddp"])):
        theirs = solver.problem
        assert problem.T == theirs.T == 80
        for t, (m, cm) in enumerate(zip(problem.running_models, theirs.runningModels)):
            assert m.nu == cm.nu, t
            if m.nu:
                np.testing.assert_array_equal(m.u_lb, cm.u_lb)
                np.testing.assert_array_equal(m.u_ub, cm.u_ub)
        us = problem.quasi_static([theirs.x0] * problem.T)
        for u, cu in zip(us, g["us"]):
            np.testing.assert_allclose(u, cu, atol=1e-9)
        for xs, us_ in ((g["xs"], g["us"]), (list(g["boxfddp"].xs), list(g["boxfddp"].us))):
            assert problem.calc(xs, us_) == pytest.approx(theirs.calc(xs, us_), rel=1e-11)


def test_boxfddp_vs_boxddp_example_box_fddp_iterates():
    """Box-FDDP, 50 iterations from the example's warm start (it stops at the iteration limit):
    crocas with ``boxqp="crocoddyl"`` (Crocoddyl 3.2's BoxQP, see ocp/solvers/boxqp.py) follows
    Crocoddyl iterate by iterate — the same step lengths every iteration, costs within 10 × the
    OCP's round-off floor, which is measured here on Crocoddyl itself: its own warm start
    perturbed by 1e-15 (relative) moves its per-iteration costs by up to ~4e-6 (1e-8 is out of
    anyone's reach on this OCP; agreement to 1e-8 holds for the first 12 iterations). With the
    default exact box QP the iterates part from iteration 37 — the first feasible iterate, where the
    box QPs start to matter and Crocoddyl's stops above the minimum of some node QPs."""
    g = box_example()
    theirs, xs, us = g["boxfddp"], g["xs"], g["us"]

    def crocoddyl_run(us_init):
        s = crocoddyl.SolverBoxFDDP(theirs.problem)
        s.th_stop = 1e-7
        log = crocoddyl_logged(s, xs, us_init, 50, False)
        return s, np.array(log.costs), np.array(log.steps)

    ref, ref_costs, ref_steps = crocoddyl_run(us)
    floor = max(float(np.max(np.abs(crocoddyl_run(_perturbed(us, seed))[1] / ref_costs - 1))) for seed in range(3))
    assert 1e-8 < floor < 1e-4
    problem, _ = anymal_jump_problems()
    runs = {}
    for boxqp in ("crocoddyl", "active_set"):
        log = ocp.CallbackLogger()
        res = ocp.SolverBoxFDDP(problem, callbacks=[log], th_stop=1e-7, boxqp=boxqp).solve(
            xs, problem.quasi_static([problem.x0] * problem.T), maxiter=50, is_feasible=False)
        runs[boxqp] = (res, np.array(log.costs), np.array(log.steps))
    res, costs, steps = runs["crocoddyl"]
    assert res.iterations == ref.iter == 50 and not res.converged
    np.testing.assert_array_equal(steps, ref_steps)
    np.testing.assert_allclose(costs[:12], ref_costs[:12], rtol=1e-8)
    np.testing.assert_allclose(costs, ref_costs, rtol=10 * floor)
    _, costs_exact, _ = runs["active_set"]
    np.testing.assert_allclose(costs_exact[:37], ref_costs[:37], rtol=10 * floor)   # the infeasible phase
    assert np.max(np.abs(costs_exact[37:] / ref_costs[37:] - 1)) > 1e-2


def test_boxfddp_vs_boxddp_example_box_ddp_is_chaotic():
    """Box-DDP on the example (30 iterations at most): from the infeasible warm start every step is
    rejected for four iterations (crocas agrees to 1e-8 on costs and stopping criteria), then both
    accept α = 1/32 — the only step length whose rollout does not blow up — and that rollout
    amplifies round-off by ~1e13: Crocoddyl itself, from its warm start perturbed by 1e-15, lands
    2–16 % away (8 seeds), so no implementation can be compared with it beyond that step."""
    g = box_example()
    theirs, xs, us = g["boxddp"], g["xs"], g["us"]

    def crocoddyl_run(us_init, n=5):
        s = crocoddyl.SolverBoxDDP(theirs.problem)
        s.th_stop = 1e-7
        log = crocoddyl_logged(s, xs, us_init, n, False)
        return np.array(log.costs), np.array(log.stops), np.array(log.steps)

    ref_costs, ref_stops, ref_steps = crocoddyl_run(us)
    spread = [abs(crocoddyl_run(_perturbed(us, seed))[0][4] / ref_costs[4] - 1) for seed in range(3)]
    assert min(spread) > 1e-3
    _, problem = anymal_jump_problems()
    log = ocp.CallbackLogger()
    ocp.SolverBoxDDP(problem, callbacks=[log], th_stop=1e-7, boxqp="crocoddyl").solve(
        xs, problem.quasi_static([problem.x0] * problem.T), maxiter=5, is_feasible=False)
    np.testing.assert_allclose(log.costs[:4], ref_costs[:4], rtol=1e-8)
    np.testing.assert_allclose(log.stops[:4], ref_stops[:4], rtol=1e-8)
    np.testing.assert_array_equal(log.steps, ref_steps)
    assert ref_steps[4] == 1 / 32 and ref_costs[4] > 100 * ref_costs[0]   # the exploding accepted step
    assert abs(log.costs[4] / ref_costs[4] - 1) < 1.0                     # same step, same order of magnitude


# ---- humanoid_taichi.py: the full Talos on one and two 6D feet, a barrier on the joint limits, Box-FDDP -----
FULL = os.environ.get("CROCAS_CONFORMANCE") == "full"


def talos_whole_body(gains: tuple[float, float], u_box: bool = True):
    """What ``humanoid_taichi.py`` and ``humanoid_manipulation.py`` share, declared through crocas' public API: the
    full Talos (nv = 38) standing at ``half_sitting``, 6D feet (Baumgarte ``gains``), contact dynamics on both feet
    and on the right one, and the cost sums (the left gripper to (0.4, 0, 1.2), a weighted state regularisation, a
    control regularisation on running nodes, a barrier on the joint limits, optionally the left foot to a placement)
    and running nodes of dt = 0.05 (semi-implicit Euler; a control box ±effortLimit when ``u_box``). The barrier
    bounds ``x ⊖ x0`` by the *absolute* joint limits, as the examples do, so that at the warm start ``x = x0`` eight
    joints whose limit is 0 sit exactly on a bound at every node. Returns ``(x0, both, right, costs, node)``."""
    robot = models.load("talos")
    m = robot.model
    q0 = np.asarray(m.referenceConfigurations["half_sitting"], dtype=float)
    x0 = np.concatenate([q0, np.zeros(m.nv)])
    big = sys.float_info.max
    xlb = np.concatenate([-big * np.ones(6), m.lowerPositionLimit[7:], -big * np.ones(m.nv)])
    xub = np.concatenate([big * np.ones(6), m.upperPositionLimit[7:], big * np.ones(m.nv)])

    def foot(frame):
        return models.Contact6D(robot, frame, "local", gains=gains, name=frame + "_contact")

    both = models.ContactFwdDynamics(robot, [foot("left_sole_link"), foot("right_sole_link")])
    right = models.ContactFwdDynamics(robot, [foot("right_sole_link")])
    nv = m.nv
    hand = models.FramePlacement(robot, "gripper_left_joint", pin.SE3(np.eye(3), np.array([0.4, 0.0, 1.2])))
    hand_w = ocp.WeightedQuadratic(np.array([1.0] * 3 + [1e-4] * 3) ** 2)
    x_w = ocp.WeightedQuadratic(np.array([0.0] * 3 + [10.0] * 3 + [0.01] * (nv - 6) + [10.0] * nv) ** 2)
    xT_w = ocp.WeightedQuadratic(np.array([0.0] * 3 + [10.0] * 3 + [0.01] * (nv - 6) + [100.0] * nv) ** 2)
    foot_w = ocp.WeightedQuadratic(np.array([1.0, 1.0, 0.1] + [1.0] * 3) ** 2)
    box = (-m.effortLimit[6:], m.effortLimit[6:]) if u_box else None

    def costs(dyn, foot_target=None, terminal=False):
        c = ocp.Costs().add("gripperPose", hand, 1e2, hand_w)
        if foot_target is not None:
            c.add("footPose", models.FramePlacement(robot, "left_sole_link", pin.SE3(np.eye(3), np.array(foot_target))), 1e1, foot_w)
        c.add("stateReg", ocp.StateResidual(dyn.state, x0), 1e-3, xT_w if terminal else x_w)
        if not terminal:
            c.add("ctrlReg", ocp.ControlResidual(dyn.nu), 1e-4)
        return c.add("limitCost", ocp.StateResidual(dyn.state, x0), 1e3, ocp.QuadraticBarrier(xlb, xub))

    def node(dyn, foot_target=None):
        return ocp.IntegratedActionModel(dyn, costs(dyn, foot_target), dt=5e-2, integrator="semi_implicit_euler", u_bounds=box)

    return x0, both, right, costs, node


def taichi_problem() -> ocp.ShootingProblem:
    """``humanoid_taichi.py``: 40 nodes on both feet reaching with the left gripper, then 40 + 40 on the right foot
    lifting the left one to two placements; feet gains (0, 40); control box ±effortLimit (Crocoddyl's contact
    dynamics take it from the robot)."""
    x0, both, right, costs, node = talos_whole_body(gains=(0.0, 40.0))
    T = 40
    running = [node(both)] * T + [node(right, [0.0, 0.4, 0.0])] * T + [node(right, [0.3, 0.15, 0.35])] * T
    return ocp.ShootingProblem(x0, running, ocp.IntegratedActionModel(right, costs(right, terminal=True), dt=0.0))


def humanoid_manipulation_problem(ubound: bool) -> ocp.ShootingProblem:
    """``humanoid_manipulation.py`` (FDDP) and ``humanoid_manipulation_ubound.py`` (Box-FDDP, ``ubound``): 60 nodes on
    both feet (gains (0, 0)) reaching with the left gripper."""
    x0, both, _, costs, node = talos_whole_body(gains=(0.0, 0.0), u_box=ubound)
    return ocp.ShootingProblem(x0, [node(both)] * 60, ocp.IntegratedActionModel(both, costs(both, terminal=True), dt=0.0))


@pytest.mark.skipif(not FULL, reason="the full Talos' contact kernels take minutes to compile: make conformance")
def test_humanoid_taichi_example_iterates(codegen):
    """Crocoddyl running ``humanoid_taichi.py`` as shipped (Box-FDDP, th_stop 1e-7, init_reg 1e-9, 500
    iterations at most, quasi-static warm start) vs crocas' declaration on both backends: the same
    iterations and per-iteration costs. (With a barrier whose Hessian was ¼ on a bound, crocas took 66
    iterations where Crocoddyl takes 82.)"""
    theirs = run_crocoddyl_example("humanoid_taichi.py")["solver"]
    problem = taichi_problem()
    assert problem.T == theirs.problem.T == 120
    x0 = problem.x0
    xs, us = [x0] * (problem.T + 1), problem.quasi_static([x0] * problem.T)
    np.testing.assert_allclose(np.array(us), np.array(theirs.problem.quasiStatic([x0] * problem.T)), atol=1e-8)
    assert problem.calc(xs, us) == pytest.approx(theirs.problem.calc(xs, us), rel=1e-10)
    their = crocoddyl.SolverBoxFDDP(theirs.problem)
    their.th_stop = 1e-7
    clog = crocoddyl_logged(their, xs, us, 500, False, 1e-9)
    log = ocp.CallbackLogger()
    res = ocp.SolverBoxFDDP(problem, callbacks=[log], codegen=codegen, th_stop=1e-7).solve(xs, us, maxiter=500, init_reg=1e-9)
    assert res.converged and their.isFeasible and res.iterations == their.iter
    np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-6)
    assert res.cost == pytest.approx(their.cost, rel=1e-8)


@pytest.mark.skipif(not FULL, reason="the full Talos' contact kernels take minutes to compile: make conformance")
@pytest.mark.parametrize("example", ["humanoid_manipulation.py", "humanoid_manipulation_ubound.py"])
def test_humanoid_manipulation_examples_iterate(example, codegen):
    """Crocoddyl running the example as shipped (FDDP with init_reg 0.1, or Box-FDDP with init_reg 1e-9, 500
    iterations at most, quasi-static warm start) vs crocas' declaration: the same iterations and per-iteration
    costs (Box-FDDP with Crocoddyl's BoxQP, whose iterates it reproduces)."""
    ubound = example.endswith("_ubound.py")
    theirs = run_crocoddyl_example(example)["solver"]
    problem = humanoid_manipulation_problem(ubound)
    assert problem.T == theirs.problem.T == 60
    x0 = problem.x0
    xs, us = [x0] * (problem.T + 1), problem.quasi_static([x0] * problem.T)
    np.testing.assert_allclose(np.array(us), np.array(theirs.problem.quasiStatic([x0] * problem.T)), atol=1e-8)
    assert problem.calc(xs, us) == pytest.approx(theirs.problem.calc(xs, us), rel=1e-10)
    init_reg = 1e-9 if ubound else 0.1
    their = (crocoddyl.SolverBoxFDDP if ubound else crocoddyl.SolverFDDP)(theirs.problem)
    clog = crocoddyl_logged(their, xs, us, 500, False, init_reg)
    log = ocp.CallbackLogger()
    solver = ocp.SolverBoxFDDP(problem, callbacks=[log], codegen=codegen, boxqp="crocoddyl") if ubound else \
        ocp.SolverFDDP(problem, callbacks=[log], codegen=codegen)
    res = solver.solve(xs, us, maxiter=500, init_reg=init_reg)
    assert res.converged == bool(their.isFeasible and their.stop < their.th_stop) and res.iterations == their.iter
    np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-6)
    assert res.cost == pytest.approx(their.cost, rel=1e-8)
