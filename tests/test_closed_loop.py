"""Closed-loop MPC on a plant (``models.simulation.ClosedLoop``) and the receding-horizon quadruped gait
(``models.QuadrupedMPC``): the runner's policies and latency against closed-form LQ optima, its failure statuses,
the gait's re-planning, and the Solo12 trot in MuJoCo step for step against the same MPC written with Crocoddyl."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp
from crocas.models.simulation import ClosedLoop, MujocoPlant, fall_detector

from legged_oracle import CrocoddylLeggedMPC

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
import mpc_trot  # noqa: E402

DT = 0.01
SOLO_FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")


# ---- a double integrator whose plant is the OCP's own Euler step: MPC on it is an exact LQ ---------------------
def double_integrator(T: int) -> ocp.ShootingProblem:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    dyn = ocp.Dynamics(x, u, ca.vertcat(x[1], u))
    running = ocp.IntegratedActionModel(dyn, ocp.Costs().add("x", ocp.StateResidual(dyn.state), 1.0)
                                        .add("u", ocp.ControlResidual(1), 1.0), dt=DT, integrator="euler")
    terminal = ocp.IntegratedActionModel(dyn, ocp.Costs().add("x", ocp.StateResidual(dyn.state), 1.0), dt=0.0)
    return ocp.ShootingProblem(np.array([1.0, 0.0]), [running] * T, terminal)


class EulerPlant:
    """``x⁺ = x + dt (v, u)``: the double integrator stepped exactly as the OCP's nodes."""

    timestep = DT

    def __init__(self, x0):
        self.x, self.time = np.array(x0, dtype=float), 0.0

    def reset(self, x):
        self.x, self.time = np.array(x, dtype=float), 0.0

    def state(self):
        return self.x.copy()

    def step(self, u, n=1, external=None):
        for _ in range(n):
            self.x = self.x + DT * np.array([self.x[1], float(np.ravel(u)[0])])
            self.time += DT
        return self.state()


def optimum(x, T):
    """The first control of the T-node optimum from ``x``: the discrete Riccati recursion of the same LQ (Euler
    nodes, running costs times dt, weights 1)."""
    A, B = np.array([[1.0, DT], [0.0, 1.0]]), np.array([[0.0], [DT]])
    P = np.eye(2)
    for _ in range(T):
        K = np.linalg.solve(DT * np.eye(1) + B.T @ P @ B, B.T @ P @ A)
        P = DT * np.eye(2) + A.T @ P @ (A - B @ K)
    return -K @ np.asarray(x)


def exact_mpc(T):
    """One DDP iteration with a negligible regularisation: the exact LQ solution from any warm start."""
    return ocp.MPC(double_integrator(T), ocp.SolverDDP, maxiter=1, codegen=False, reg_min=1e-30)


def test_hold_policy_applies_the_receding_horizon_optimum():
    """One DDP iteration per solve is exact on an LQ: every applied control is the T-node optimum from the state
    measured at that step, held for the period."""
    T = 12
    plant = EulerPlant([1.0, 0.0])
    mpc = exact_mpc(T)
    log = ClosedLoop(plant, mpc, 1.0 / DT).run(0.2, progress=False)
    assert log.ok and len(log.t) == 20
    for x, u in zip(log.xs, log.applied):
        np.testing.assert_allclose(u, optimum(x, T), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(log.t, DT * np.arange(20), atol=1e-12)


def test_riccati_policy_with_a_fixed_latency_is_the_optimum_of_the_node_it_acts_at():
    """With a latency of one plant step, a solve's policy takes over one node late: the applied control is then
    ``us₁ + K₁ (xs₁ ⊖ x)`` at the state measured then, which on an LQ is exactly the (T − 1)-node optimum from that
    state (the principle of optimality); in between, the previous plan acts at its third node."""
    T = 12
    plant = EulerPlant([1.0, 0.0])
    mpc = exact_mpc(T)
    seen = []
    original = plant.step

    def step(u, n=1, external=None):
        seen.append((plant.time, plant.state(), np.array(u, dtype=float)))
        return original(u, n, external)

    plant.step = step
    log = ClosedLoop(plant, mpc, 1.0 / (2 * DT), policy="riccati", latency=DT).run(0.2, progress=False)
    assert log.ok and len(log.t) == 10
    np.testing.assert_allclose(log.latency, [0.0] + [DT] * 9, atol=1e-12)
    assert not log.missed.any()
    for k, (t, x, u) in enumerate(seen):
        if k % 2 == 1:     # one step after a solve: that solve's policy, at its node 1
            np.testing.assert_allclose(u, optimum(x, T - 1), rtol=1e-12, atol=1e-14)
        elif k > 0:        # a solve's own step: the previous solve's policy at its node 2
            np.testing.assert_allclose(u, optimum(x, T - 2), rtol=1e-12, atol=1e-14)


def test_a_latency_of_one_period_applies_each_solve_one_period_late():
    """Latency = the control period: the plan computed at step i acts from step i + 1 (before solve i + 1 replaces
    it), with no missed deadline — the classic one-step delay."""
    mpc = exact_mpc(8)
    log = ClosedLoop(EulerPlant([1.0, 0.0]), mpc, 1.0 / DT, latency=DT).run(0.2, progress=False)
    assert log.ok and not log.missed.any() and len(log.t) == 20
    np.testing.assert_allclose(log.latency[1:], DT, atol=1e-12)
    np.testing.assert_array_equal(log.applied[1:], log.us[:-1])
    np.testing.assert_array_equal(log.applied[0], log.us[0])


def test_latency_beyond_the_period_misses_deadlines_and_skips_solves():
    """A latency of 2.5 periods: every solve after the first misses its deadline, takes over 3 plant steps late and
    the next solve waits for the period boundary after it (every third period); real time adds the measured compute
    time (a controller slowed by 25 ms misses every deadline of a 10 ms period)."""
    T = 8
    mpc = ocp.MPC(double_integrator(T), ocp.SolverDDP, maxiter=1, codegen=False)
    log = ClosedLoop(EulerPlant([1.0, 0.0]), mpc, 1.0 / DT, latency=2.5 * DT).run(0.3, progress=False)
    np.testing.assert_allclose(log.t, [0.0] + list(DT * np.arange(1, 30, 3)[:len(log.t) - 1]), atol=1e-12)
    assert log.missed.tolist() == [False] + [True] * (len(log.t) - 1)
    np.testing.assert_allclose(log.latency[1:], 3 * DT, atol=1e-12)

    slow = ocp.MPC(double_integrator(T), ocp.SolverDDP, maxiter=1, codegen=False)

    def parameters(t, x):
        time.sleep(0.025)
        return None

    log = ClosedLoop(EulerPlant([1.0, 0.0]), slow, 1.0 / DT, parameters=parameters, realtime=True).run(0.3, progress=False)
    assert log.compute_time.min() >= 0.025 and log.missed[1:].all() and log.summary()["missed_deadlines"] == len(log.t) - 1
    assert np.all(np.diff(log.t)[1:] >= 3 * DT - 1e-12)   # the first solve is made before the clock starts


def test_failures_end_the_run_with_their_status_never_an_exception():
    T = 8

    def loop(plant=None, **kw):
        mpc = ocp.MPC(double_integrator(T), ocp.SolverDDP, maxiter=1, codegen=False)
        return ClosedLoop(plant or EulerPlant([1.0, 0.0]), mpc, 1.0 / DT, **kw).run(0.2, progress=False)

    log = loop(terminate=lambda t, x: "too far" if t >= 0.05 else None)
    assert (log.status, log.message, len(log.t)) == ("fell", "too far", 5) and log.end_time == pytest.approx(0.05)

    def explode(t, x):
        if t >= 0.03:
            raise RuntimeError("boom")

    log = loop(parameters=explode)
    assert log.status == "controller" and "RuntimeError: boom at t = 0.030 s" in log.message and len(log.t) == 3

    class NaNPlant(EulerPlant):
        def step(self, u, n=1, external=None):
            super().step(u, n)
            if self.time > 0.045:
                self.x[0] = np.nan
            return self.state()

    log = loop(NaNPlant([1.0, 0.0]))
    assert log.status == "nonfinite" and "non-finite state at t = 0.050 s" in log.message
    assert not log.ok and log.summary()["status"] == "nonfinite"


def test_a_diverging_mujoco_simulation_is_reported():
    """MuJoCo resets a state whose accelerations blow up, silently; the runner reports it as ``"simulator"``."""
    robot = models.load("solo12")
    plant = MujocoPlant(robot, feet=SOLO_FEET)
    task = models.QuadrupedMPC(robot, SOLO_FEET, horizon=10)
    xs, us = task.warm_start(plant.state())
    mpc = ocp.MPC(task.problem, ocp.SolverFDDP, maxiter=1, xs_init=xs, us_init=us)

    def kick(t):
        f = np.zeros(robot.nv)
        f[2] = 1e30 if t >= 0.02 else 0.0
        return f

    log = ClosedLoop(plant, mpc, 100, task.parameters, disturbance=kick).run(0.1, progress=False)
    assert log.status == "simulator" and "divergent accelerations in the step from t = 0.020 s" in log.message


def test_bad_arguments_are_refused_by_name():
    mpc = ocp.MPC(double_integrator(5), ocp.SolverDDP, maxiter=1, codegen=False)
    plant = EulerPlant([1.0, 0.0])
    with pytest.raises(ValueError, match="rate: expected a control period 1/rate that is a whole number of plant steps"):
        ClosedLoop(plant, mpc, 30.0)
    with pytest.raises(ValueError, match="policy: expected one of"):
        ClosedLoop(plant, mpc, 100.0, policy="lqr")
    with pytest.raises(ValueError, match="mpc: expected an ocp.MPC"):
        ClosedLoop(plant, object(), 100.0)
    with pytest.raises(ValueError, match="plant: expected a simulator"):
        ClosedLoop(object(), mpc, 100.0)
    with pytest.raises(ValueError, match="torque_limit: expected None, a positive number or 1 positive numbers"):
        ClosedLoop(plant, mpc, 100.0, torque_limit=[1.0, 2.0])
    with pytest.raises(ValueError, match="latency: expected a fixed delay >= 0"):
        ClosedLoop(plant, mpc, 100.0, latency=-1.0)
    with pytest.raises(ValueError, match="terminate: expected a callable or None"):
        ClosedLoop(plant, mpc, 100.0, terminate=3)
    with pytest.raises(ValueError, match="policy: 'pd' drives the actuated joints"):
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
        dyn = ocp.Dynamics(x, u, u)
        m = ocp.IntegratedActionModel(dyn, ocp.Costs().add("u", ocp.ControlResidual(2), 1.0), dt=DT)
        ClosedLoop(plant, ocp.MPC(ocp.ShootingProblem(np.zeros(2), [m] * 3, m), maxiter=1, codegen=False), 100.0, policy="pd")


def test_torque_limit_clips_and_counts():
    mpc = ocp.MPC(double_integrator(8), ocp.SolverDDP, maxiter=1, codegen=False)
    log = ClosedLoop(EulerPlant([1.0, 0.0]), mpc, 1.0 / DT, torque_limit=0.065).run(0.1, progress=False)
    assert np.all(np.abs(log.applied) <= 0.065) and 0 < np.sum(np.abs(log.us) > 0.065) < len(log.us)
    np.testing.assert_array_equal(log.saturated, (np.abs(log.us) > 0.065).ravel().astype(float))


# ---- the receding-horizon gait -------------------------------------------------------------------------------
def test_gait_clock_alternates_the_pairs_after_standing():
    task = models.QuadrupedMPC(models.load("solo12"), SOLO_FEET, swing=0.2, double=0.05, start=0.5, horizon=5)
    assert task.stance(0.0) == SOLO_FEET and task.stance(0.49) == SOLO_FEET
    assert task.stance(0.55) == ("FR_FOOT", "HL_FOOT")       # trot: FL + HR swing first
    assert task.stance(0.72) == SOLO_FEET                     # four-foot support between the swings
    assert task.stance(0.80) == ("FL_FOOT", "HR_FOOT")
    assert task.stance(1.05) == ("FR_FOOT", "HL_FOOT")        # one cycle (0.5 s) later
    assert task.swing_interval("FL_FOOT", 0.6) == pytest.approx((0.5, 0.7))
    pace = models.QuadrupedMPC(models.load("solo12"), SOLO_FEET, gait="pace", horizon=5)
    assert pace.stance(0.6) == ("FR_FOOT", "HR_FOOT")
    with pytest.raises(ValueError, match="gait: expected one of"):
        models.QuadrupedMPC(models.load("solo12"), SOLO_FEET, gait="gallop")
    with pytest.raises(ValueError, match="swing: expected at least two nodes"):
        models.QuadrupedMPC(models.load("solo12"), SOLO_FEET, swing=0.01)
    with pytest.raises(ValueError, match="weights: unknown names"):
        models.QuadrupedMPC(models.load("solo12"), SOLO_FEET, weights={"foo": 1.0})


def test_replanning_footholds_swing_trajectories_and_the_path():
    """At a node in swing: the contact is off, its cone weight 0, the swing foot tracked towards Raibert's foothold
    (the hip at touch-down + half a stance of commanded motion + k (v − v_cmd)), at the step height half-way; the
    path moves with the command and is re-anchored along it, not across it."""
    robot = models.load("solo12")
    task = models.QuadrupedMPC(robot, SOLO_FEET, horizon=40, swing=0.2, double=0.05, start=0.5, step_height=0.05)
    task.command((0.2, 0.0))
    x = task.x_default.copy()
    p0 = task.parameters(0.0, x)   # standing: every contact on
    assert all(np.all(p0[f"{f}.active"] == 1.0) and np.all(p0[f"{f}_footTrack.weight"] == 0.0) for f in SOLO_FEET)
    x[robot.nq + 1] = 0.1          # the base moves left at 0.1 m/s (its frame is the world's here)
    p = task.parameters(0.3, x)
    k = np.flatnonzero(p["FL_FOOT.active"][:, 0] == 0.0)
    assert len(k) == 20 and k[0] == 20        # FL swings from 0.5 s to 0.7 s: nodes 20..39 of the step at 0.3 s
    assert np.all(p["FL_FOOT_frictionCone.weight"][k] == 0.0) and np.all(p["FL_FOOT_footTrack.weight"][k] == 1e6)
    stance = task.cycle - task.swing
    hip = x[:2] + 0.2 * np.array([1.0, 0.0]) * (0.7 - 0.5) + task.offsets["FL_FOOT"]   # the path moves from 0.5 s on
    foothold = hip + 0.5 * stance * np.array([0.2, 0.0]) + task.raibert_gain * (np.array([0.0, 0.1]) - [0.2, 0.0])
    np.testing.assert_allclose(p["FL_FOOT_footTrack.target"][k[-1], :2], foothold, atol=1e-12)
    assert p["FL_FOOT_footTrack.target"][k[-1], 2] == pytest.approx(task.foot_height["FL_FOOT"])
    mid = k[9]   # the node whose step ends half-way through the swing
    assert p["FL_FOOT_footTrack.target"][mid, 2] == pytest.approx(task.foot_height["FL_FOOT"] + 0.05)
    # the path: the CoM target moves at the commanded speed once walking, at the standing height
    com = p["comTrack.target"]
    np.testing.assert_allclose(np.diff(com[25:, 0]), 0.2 * DT, atol=1e-12)
    assert np.all(com[:, 2] == task.com_height)
    # a base displaced sideways and forwards: the forward lag is forgiven, the lateral offset is not
    y = x.copy()
    y[0] += 0.03
    y[1] += 0.02
    p = task.parameters(0.31, y)
    assert task.path_offset(y) == pytest.approx(0.02, abs=1e-9)
    assert p["comTrack.target"][0, 1] == pytest.approx(p0["comTrack.target"][0, 1])
    assert p["comTrack.target"][0, 0] == pytest.approx(models.QuadrupedMPC._feet_and_com(task, y)[1][0])
    with pytest.raises(ValueError, match="t: expected a time >= the previous call's"):
        task.parameters(0.2, y)


def test_a_turning_path_is_the_arc_of_its_commands():
    """With a yaw rate, the path ahead is the closed-form arc; it equals fine Euler integration of the command."""
    task = models.QuadrupedMPC(models.load("solo12"), SOLO_FEET, horizon=30, start=0.0)
    task.command((0.2, 0.05), 0.6)
    p = task.parameters(0.0, task.x_default)
    path, yaw = p["comTrack.target"][:, :2], 0.6 * DT * np.arange(31)
    pos, h = path[0].copy(), DT / 1000
    for i in range(30):
        for j in range(1000):
            psi = 0.6 * (i * DT + (j + 0.5) * h)
            c, s = np.cos(psi), np.sin(psi)
            pos += h * np.array([c * 0.2 - s * 0.05, s * 0.2 + c * 0.05])
        np.testing.assert_allclose(path[i + 1], pos, atol=1e-9)
    q = p["stateReg.xref"][:, 3:7]
    np.testing.assert_allclose(2 * np.arctan2(q[:, 2], q[:, 3]), yaw, atol=1e-12)


# ---- the trot in MuJoCo ------------------------------------------------------------------------------------
def trot_loop(controller: str, duration: float, scenario=mpc_trot.SCENARIOS["solo12"]):
    robot = models.load(scenario.robot)
    task = models.QuadrupedMPC(robot, scenario.feet, horizon=scenario.horizon, step_height=scenario.step_height)
    task.command((scenario.speed, 0.0))
    plant = MujocoPlant(robot, feet=scenario.feet)
    xs, us = task.warm_start(plant.state())
    if controller == "crocas":
        mpc = ocp.MPC(task.problem, ocp.SolverFDDP, maxiter=1, xs_init=xs, us_init=us)
    else:
        mpc = CrocoddylLeggedMPC(task, 1, xs, us)
    loop = ClosedLoop(plant, mpc, scenario.rate, task.parameters, policy="pd", kp=scenario.kp, kd=scenario.kd,
                      torque_limit=scenario.torque_limit, terminate=fall_detector(0.1))
    return loop.run(duration, progress=False)


def test_solo12_trot_closed_loop_equals_crocoddyl_step_for_step():
    """The same OCP, warm start and iteration budget in Crocoddyl (its contact statuses, cost statuses and references
    set node by node from the same re-planned parameters): the two MuJoCo closed loops stay together over 1 s of
    trotting — 1e-13 while standing, 1e-7 after the first lift-offs and touch-downs (the soft contacts' impacts amplify
    round-off) — and the first solve's controls agree to 1e-9."""
    a, b = trot_loop("crocas", 1.0), trot_loop("crocoddyl", 1.0)
    assert a.ok and b.ok and len(a.t) == len(b.t) == 100
    np.testing.assert_allclose(a.us[0], b.us[0], atol=1e-9)
    gap = np.abs(a.xs - b.xs).max(axis=1)
    assert gap[:20].max() < 1e-12            # standing: round-off
    assert gap.max() < 1e-6                  # the first lift-offs and touch-downs amplify it (measured 1e-7)
    assert np.abs(a.applied - b.applied).max() < 1e-6
    assert a.xs[-1, 0] > 0.05   # it is walking


def test_trot_example_walks_and_recovers_from_a_push(tmp_path):
    """``examples/mpc_trot.py`` on Solo12 (6 s): it walks ≥ 0.8 m without falling, keeps within 2 cm of the path
    before the push, is pushed 12 % of its weight sideways for 0.5 s, and is back within 2 cm a second later."""
    out = mpc_trot.main(["--duration", "6", "--no-viewer", "--out", str(tmp_path)])
    m = out["metrics"]
    assert m["status"] == "completed" and m["distance_m"] >= 0.8
    assert m["drift_before_push_m"] <= 0.02 and m["push_peak_m"] > m["drift_before_push_m"]
    assert m["push_peak_m"] <= 0.05 and m["drift_after_push_m"] <= 0.02 and m["tilt_max_deg"] <= 10
    assert out["png"].exists()
