"""Crocoddyl's own legged-locomotion OCPs (``crocoddyl/utils/quadruped.py`` and ``biped.py`` from the
crocoddyl wheel, the problems of its ``quadrupedal_gaits_fwddyn.py`` / ``bipedal_gaits_fwddyn.py``
examples) built by crocas' gait builders: the same FDDP iterates from the same quasi-static warm start,
and solutions that keep the feet where the contact sequence says and the forces inside their cones."""

from __future__ import annotations

import os

import crocoddyl
import example_robot_data as erd
import numpy as np
import pinocchio as pin
import pytest
from crocoddyl.utils.biped import SimpleBipedGaitProblem
from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem

from crocas import models, ocp

ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
_robots: dict = {}
GAITS = ["walking", "trotting", "pacing", "bounding", "jumping", "biped_walking", "biped_jumping"]
#: The gaits checked on the compiled backend in ``make test`` — point contacts and touch-downs on a quadruped,
#: flight and landing — and all of them with ``CROCAS_CONFORMANCE=full`` (``make conformance``): a gait's
#: contact kernels take 30–100 s to compile on an empty cache. Every gait runs on the interpreted backend in
#: both; a 6D-contact node's compiled kernel is checked against the interpreted one in test_derivatives.py.
COMPILED_GAITS = GAITS if os.environ.get("CROCAS_CONFORMANCE") == "full" else ["walking", "jumping"]


def robot(name):
    if name not in _robots:
        _robots[name] = models.load(name)
    return _robots[name]


def both(case: str, inverse: bool = False):
    """(crocas Gait, Crocoddyl problem, x0) for one of Crocoddyl's example phases; ``inverse``: its
    ``*_gaits_invdyn.py`` examples' (``fwddyn=False``)."""
    if case.startswith("biped_"):
        m = erd.load("talos_legs").model
        x0 = np.concatenate([m.referenceConfigurations["half_sitting"], np.zeros(m.nv)])
        cg = SimpleBipedGaitProblem(m, "right_sole_link", "left_sole_link", fwddyn=not inverse)
        g = models.BipedGaits(robot("talos_legs"), "right_sole_link", "left_sole_link", inverse=inverse)
        if case == "biped_walking":
            return g.walking(x0, 0.6, 0.1, 0.03, 15, 4), cg.createWalkingProblem(x0, 0.6, 0.1, 0.03, 15, 4), x0
        return g.jumping(x0, 0.1, [0.0, 0.3, 0.0], 0.03, 9, 6), cg.createJumpingProblem(x0, 0.1, [0.0, 0.3, 0.0], 0.03, 9, 6), x0
    m = erd.load("anymal").model
    x0 = np.concatenate([m.referenceConfigurations["standing"], np.zeros(m.nv)])
    cg = SimpleQuadrupedalGaitProblem(m, *ANYMAL_FEET, fwddyn=not inverse)
    g = models.QuadrupedGaits(robot("anymal"), ANYMAL_FEET, inverse=inverse)
    if case == "walking":
        args = (x0, 0.25, 0.15, 1e-2, 25, 2)
        return g.walking(*args), cg.createWalkingProblem(*args), x0
    if case in ("trotting", "pacing", "bounding"):
        args = (x0, 0.15, 0.1, 1e-2, 25, 2 if case == "trotting" else 5)
        return getattr(g, case)(*args), getattr(cg, f"create{case.capitalize()}Problem")(*args), x0
    # each gets its own list: Crocoddyl's createJumpingProblem writes into the jumpLength it is given
    return (g.jumping(x0, 0.15, [0.0, 0.3, 0.0], 1e-2, 10, 20), cg.createJumpingProblem(x0, 0.15, [0.0, 0.3, 0.0], 1e-2, 10, 20), x0)


def same_warm_start(P, theirs, x0):
    """Crocoddyl's warm start (x0 everywhere, quasi-static controls) on both problems, checked equal, with the same
    cost: ``(xs, us, us_crocoddyl)``."""
    assert P.T == theirs.T
    xs = [x0] * (P.T + 1)
    us_c = theirs.quasiStatic([x0] * theirs.T)
    us = P.quasi_static([x0] * P.T)
    for a, b in zip(us, us_c):
        np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(P.calc(xs, us), theirs.calc(xs, us_c), rtol=1e-10)
    return xs, us, us_c


@pytest.mark.parametrize("case, codegen", [(g, True) for g in COMPILED_GAITS] + [(g, False) for g in GAITS],
                         ids=[f"compiled-{g}" for g in COMPILED_GAITS] + [f"interpreted-{g}" for g in GAITS])
def test_gait_matches_crocoddyl_iterate_by_iterate(case, codegen):
    iterate_as_crocoddyl(case, codegen, inverse=False)


def iterate_as_crocoddyl(case: str, codegen: bool, inverse: bool):
    """The gait ``case`` by crocas and by Crocoddyl's builder from the same quasi-static warm start, FDDP (or
    SolverIntro when ``inverse``) on both: converged in the same iterations, per-iteration costs to 1e-6, the final
    cost to 1e-8, the contact sequence held (:func:`check_contact_sequence`). The solver."""
    gait, theirs, x0 = both(case, inverse=inverse)
    P = gait.problem
    xs, us, us_c = same_warm_start(P, theirs, x0)
    # the examples' th_stop: bipedal_gaits_invdyn.py's for every biped phase, bipedal_gaits_fwddyn.py's for the jump
    # (at 1e-9 both stop at 100 iterations there)
    th_stop = 1e-7 if case == "biped_jumping" or (inverse and case.startswith("biped")) else 1e-9
    cs = (crocoddyl.SolverIntro if inverse else crocoddyl.SolverFDDP)(theirs)
    cs.th_stop = th_stop
    clog = crocoddyl.CallbackLogger()
    cs.setCallbacks([clog])
    cs.solve(xs, us_c, 100, False)
    log = ocp.CallbackLogger()
    solver = (ocp.SolverIntro if inverse else ocp.SolverFDDP)(P, callbacks=[log], codegen=codegen, th_stop=th_stop)
    res = solver.solve(xs, us, maxiter=100)
    assert res.converged and res.iterations == cs.iter
    np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-6)
    np.testing.assert_allclose(res.cost, cs.cost, rtol=1e-8)
    check_contact_sequence(gait, res, np.array(cs.xs))
    return solver


#: The inverse-dynamics gaits checked compiled in ``make test`` (the walk: 5 support structures, ~90 s of kernels on
#: an empty cache); all of them with ``CROCAS_CONFORMANCE=full``; every one interpreted in both.
COMPILED_INVDYN_GAITS = GAITS if os.environ.get("CROCAS_CONFORMANCE") == "full" else ["walking"]


@pytest.mark.parametrize("case, codegen", [(g, True) for g in COMPILED_INVDYN_GAITS] + [(g, False) for g in GAITS],
                         ids=[f"compiled-{g}" for g in COMPILED_INVDYN_GAITS] + [f"interpreted-{g}" for g in GAITS])
def test_inverse_dynamics_gait_matches_crocoddyls_solver_intro(case, codegen):
    """``inverse=True`` (ContactInvDynamics support nodes; Crocoddyl's ``fwddyn=False``) against Crocoddyl's
    SolverIntro on the same builders: the same quasi-static warm start (accelerations zero, the forces of the
    feet in name order) and cost, the same iterations, per-iteration costs to 1e-6 (as the forward gaits), the
    final cost to 1e-8; the feet hold and the forces — controls now — stay in their cones, the unactuated torques
    and the contact accelerations (the equalities) vanish."""
    solver = iterate_as_crocoddyl(case, codegen, inverse=True)
    assert solver.hfeas < 1e-8


def test_support_nodes_with_and_without_com_tracking_share_one_model():
    """The jump's ground and flight nodes, CoM-tracked at some of them only, are one model per structure
    (one compiled kernel each) whose ``comTrack.weight`` is 1e6 where the CoM is tracked and 0 elsewhere."""
    gait, theirs, _ = both("jumping")
    P = gait.problem
    assert sorted(m.name for m in P.distinct_models) == ["impulse_4", "support_0", "support_4", "terminal_4"]
    weights = P.get_parameter("comTrack.weight").ravel()   # at every support node (not the touch-down)
    costs = lambda d: (d.differential.costs if hasattr(d, "differential") else d.costs).costs.todict()  # noqa: E731
    tracked = [t for t, d in enumerate(theirs.runningModels) if "comTrack" in costs(d)]
    support = [t for t in range(P.T) if not gait.impulses[t]]
    assert len(weights) == len(support) and [t for t, w in zip(support, weights) if w == 1e6] == tracked
    assert sorted(set(weights)) == [0.0, 1e6]


def test_merged_phases_are_the_same_ocp():
    """The walk's 3-foot phases on the 4-foot model with a contact switched off, and its touch-downs on
    one model (``merge_phases``, the default): 3 node models instead of 10, and the same problem —
    the quasi-static warm start, the cost, and FDDP's iterates (to round-off) as one model per structure."""
    m = erd.load("anymal").model
    x0 = np.concatenate([m.referenceConfigurations["standing"], np.zeros(m.nv)])
    args = (x0, 0.25, 0.15, 1e-2, 25, 2)
    merged = models.QuadrupedGaits(robot("anymal"), ANYMAL_FEET).walking(*args).problem
    apart = models.QuadrupedGaits(robot("anymal"), ANYMAL_FEET, merge_phases=False).walking(*args).problem
    assert len(merged.distinct_models) == 3 and len(apart.distinct_models) == 10
    xs = [x0] * (merged.T + 1)
    us = merged.quasi_static(xs[:-1])
    for u, v in zip(us, apart.quasi_static(xs[:-1])):
        np.testing.assert_allclose(u, v, atol=1e-12)
    np.testing.assert_allclose(merged.calc(xs, us), apart.calc(xs, us), rtol=1e-13)
    logs = [ocp.CallbackLogger(), ocp.CallbackLogger()]
    # two declarations of one OCP on one backend (interpreted: the unmerged walk is 10 models to compile)
    a = ocp.SolverFDDP(merged, callbacks=[logs[0]], codegen=False).solve(xs, us, maxiter=100)
    b = ocp.SolverFDDP(apart, callbacks=[logs[1]], codegen=False).solve(xs, us, maxiter=100)
    assert a.converged and a.iterations == b.iterations
    np.testing.assert_allclose(logs[0].costs, logs[1].costs, rtol=1e-9)
    np.testing.assert_allclose(np.array(a.xs), np.array(b.xs), atol=1e-7)
    with pytest.raises(ValueError, match="merge_phases: expected True or False"):
        models.QuadrupedGaits(robot("anymal"), ANYMAL_FEET, merge_phases=1)
    gait = models.QuadrupedGaits(robot("anymal"), ANYMAL_FEET).walking(*args)
    with pytest.raises(ValueError, match=r"t: expected a running node in \[0, 108\), got 108"):
        gait.forces(108, x0, us[0])

def frame_positions(r: models.Robot, xs, frames):
    m, d = r.model, r.model.createData()
    out = {f: [] for f in frames}
    for x in xs:
        pin.framesForwardKinematics(m, d, x[: m.nq])
        for f in frames:
            out[f].append(d.oMf[m.getFrameId(f)].translation.copy())
    return {f: np.array(v) for f, v in out.items()}


def check_contact_sequence(gait: models.Gait, res, reference_xs: np.ndarray | None = None) -> None:
    """From the solution, not the cost: a foot in contact does not move while it stays in contact (by 5 mm at
    most, or by as much as the foot of ``reference_xs``, Crocoddyl's solution, drifts), and every contact force
    is inside its (linearised) cone up to the barrier's slack."""
    P = gait.problem
    r = P.running_models[0].state.robot
    feet = sorted({f for s in gait.supports for f in s})
    pos = frame_positions(r, res.xs, feet)
    ref = frame_positions(r, reference_xs, feet) if reference_xs is not None else None
    for f in feet:
        anchor = None
        for t, support in enumerate(gait.supports):
            in_contact = f in support and not gait.impulses[t]
            if in_contact:
                if anchor is None:
                    anchor, ref_anchor = pos[f][t], None if ref is None else ref[f][t]
                # the gaits stabilise contact velocities only (Baumgarte Kp = 0): a few mm of drift (a landing
                # biped's feet: 6 mm in Crocoddyl's solution too)
                bound = 5e-3 if ref is None else max(5e-3, float(np.linalg.norm(ref[f][t + 1] - ref_anchor)) + 1e-6)
                assert np.linalg.norm(pos[f][t + 1] - anchor) < bound, (f, t)
            else:
                anchor = None
    worst = 0.0
    for t, m in enumerate(P.running_models):
        if gait.impulses[t] or not gait.supports[t]:
            continue
        forces = gait.forces(t, res.xs[t], res.us[t])   # at the node's parameters: which contacts are on
        assert sorted(forces) == sorted(gait.supports[t])
        for f in gait.supports[t]:
            item = m.differential.costs[f"{f}_frictionCone" if f"{f}_frictionCone" in m.differential.costs else f"{f}_wrenchCone"]
            cone = item.residual.cone
            Af = cone.A @ forces[f]
            worst = max(worst, float(np.max(np.maximum(Af - cone.ub, cone.lb - Af))))   # includes the unilateral row
    weight = r.mass * 9.81
    print(f"worst cone violation {worst:.3g} N (or N m), {worst / weight:.2%} of the robot's weight")
    # the cones are soft (a quadratic barrier of weight 10, as in Crocoddyl's gaits): a small slack remains
    assert worst < 0.03 * weight, worst


def test_a_cone_violating_warm_start_ends_inside_the_cones():
    """Warm-start the walk with controls that pull the feet sideways (forces far outside the cones):
    FDDP must still end with every force inside its cone. (The walk: its kernels are compiled for the
    iterate-by-iterate test already.)"""
    gait, _, x0 = both("walking")
    P = gait.problem
    rng = np.random.default_rng(0)
    us = [u + 40.0 * rng.standard_normal(u.size) for u in P.quasi_static([x0] * P.T)]
    first = P.running_models[0]
    forces = gait.forces(0, x0, us[0])
    cone = first.differential.costs[f"{ANYMAL_FEET[0]}_frictionCone"].residual.cone
    violation = max(float(np.max(cone.A @ forces[f] - cone.ub)) for f in ANYMAL_FEET)
    assert violation > 20.0   # the warm start is far outside
    res = ocp.SolverFDDP(P).solve([x0] * (P.T + 1), us, maxiter=200)
    assert res.converged
    check_contact_sequence(gait, res)


def test_gait_builders_check_their_arguments():
    with pytest.raises(ValueError, match="inverse: expected True or False, got 1"):
        models.QuadrupedGaits(robot("anymal"), ANYMAL_FEET, inverse=1)
    with pytest.raises(ValueError, match="torque_limits: under inverse dynamics"):
        models.QuadrupedGaits(robot("anymal"), ANYMAL_FEET, inverse=True, torque_limits=True)
    r = robot("anymal")
    with pytest.raises(ValueError, match="feet: expected the four feet"):
        models.QuadrupedGaits(r, ANYMAL_FEET[:3])
    with pytest.raises(ValueError, match="frame: no frame called 'LF_FOT'"):
        models.QuadrupedGaits(r, ("LF_FOT",) + ANYMAL_FEET[1:])
    g = models.QuadrupedGaits(r, ANYMAL_FEET)
    x0 = np.concatenate([r.model.referenceConfigurations["standing"], np.zeros(r.nv)])
    with pytest.raises(ValueError, match="step_knots: expected an integer >= 2"):
        g.walking(x0, 0.25, 0.15, 1e-2, 0, 2)
    with pytest.raises(ValueError, match="dt: expected a finite number > 0"):
        g.trotting(x0, 0.25, 0.15, -1.0, 25, 2)
    with pytest.raises(ValueError, match="jump_length: expected 3 finite numbers"):
        g.jumping(x0, 0.1, [0.0, 0.3], 1e-2, 10, 20)
    with pytest.raises(ValueError, match="robot: a gait needs a floating base"):
        models.QuadrupedGaits(models.load("panda"), ANYMAL_FEET)
    with pytest.raises(ValueError, match="torque_limits: expected True or False, got 'yes'"):
        models.QuadrupedGaits(r, ANYMAL_FEET, torque_limits="yes")


def test_torque_limits_are_the_effort_limits_and_only_box_solvers_enforce_them():
    """``torque_limits=True``: every contact node's control box is ±effortLimit of the actuated
    joints (as Crocoddyl's contact dynamics), touch-down nodes have no controls; FDDP says it
    ignores them; a robot without finite positive limits is refused by name."""
    r = models.load("anymal")
    x0 = np.concatenate([r.model.referenceConfigurations["standing"], np.zeros(r.nv)])
    gait = models.QuadrupedGaits(r, ANYMAL_FEET, torque_limits=True).jumping(x0, 0.15, [0.3, 0.0, 0.0], 1e-2, 3, 3)
    lim = np.asarray(r.model.effortLimit)[6:]
    for m, impulse in zip(gait.problem.running_models, gait.impulses):
        if impulse:
            assert m.nu == 0
        else:
            np.testing.assert_array_equal(m.u_ub, lim)
            np.testing.assert_array_equal(m.u_lb, -lim)
    with pytest.warns(UserWarning, match="does not enforce the control limits"):
        ocp.SolverFDDP(gait.problem)
    r.model.effortLimit = np.zeros(r.nv)
    with pytest.raises(ValueError, match="torque_limits: robot 'anymal' has non-positive effortLimit entries"):
        models.QuadrupedGaits(r, ANYMAL_FEET, torque_limits=True).jumping(x0, 0.15, [0.3, 0.0, 0.0], 1e-2, 3, 3)
