"""The examples run end to end, converge, and write their plots."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from crocas import models

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod   # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name,args,png,target", [
    ("unicycle", ["--T", "60"], "unicycle.png", np.zeros(3)),
    ("cartpole_swingup", [], "cartpole.png", np.zeros(4)),
    ("arm_reaching", ["--T", "60", "--no-viewer"], "panda_reaching.png", None),
    ("arm_reaching", ["--robot", "talos_arm", "--no-viewer"], "talos_arm_reaching.png", None),
    ("arm_constrained", ["--T", "60", "--no-viewer"], "arm_constrained.png", None),
])
def test_example_runs_and_plots(tmp_path, capsys, name, args, png, target):
    res = load(name).main(args + ["--out", str(tmp_path)])
    if name == "arm_constrained":  # BoxFDDP (torque limits) then IPOPT (torque limits + obstacle)
        box, ipopt = res["box_fddp"], res["ipopt"]
        assert box.converged and ipopt.converged and ipopt.constraint_violation < 1e-7
        assert np.abs(ipopt.us[:, 1]).max() <= 8.0 + 1e-7
        out = capsys.readouterr().out
        ipopt_row = next(line for line in out.splitlines() if line.startswith("IPOPT"))
        assert float(ipopt_row.split()[-1]) >= -1e-6  # clearance column: outside the obstacle
        assert (tmp_path / png).stat().st_size > 10_000
        return
    assert res.converged
    if target is not None:
        assert np.abs(res.xs[-1] - target).max() < 0.05
    out = capsys.readouterr().out
    assert "CONVERGED" in out and "iter" in out
    if name == "arm_reaching":
        error = float(out.split("error ")[1].split(" m")[0])
        assert error < 1e-3
    assert (tmp_path / png).stat().st_size > 10_000


def test_moto_swingup_example_runs_and_plots(tmp_path):
    res = load("moto_swingup").main(["--rollouts", "40", "--M", "10", "--eval-every", "20", "--no-viewer",
                                     "--out", str(tmp_path)])
    assert [c[0] for c in res["curve"]] == [10, 30, 40] and np.all(np.isfinite(res["final_costs"]))
    assert res["ddp_cost"] < min(c[1] for c in res["curve"])  # the optimum is below what 40 rollouts learn
    assert (tmp_path / "moto_double_link_10.png").stat().st_size > 10_000
    paper = load("moto_swingup").main(["--rollouts", "20", "--M", "10", "--eval-every", "20", "--no-viewer", "--no-plot",
                                       "--protocol", "paper", "--out", str(tmp_path)])
    # the paper's task costs at most what the default one does at every state (no terminal cost, |wrap(e)| <= |e|)
    assert paper["task"] == "double_link_10_noterminal_wrapped" and paper["ddp_cost"] <= res["ddp_cost"]
    assert np.all(np.isfinite(paper["final_costs"]))


def test_dpvp_unicycle_example_learns_a_longer_horizon_value(tmp_path):
    res = load("dpvp_unicycle").main(["--iterations", "2", "--T", "3", "--samples", "120", "--grid", "5",
                                      "--out", str(tmp_path)])
    assert res["result"].converged
    assert res["error_learned"] < res["error_T"]  # V² ≈ V(x, 6) is closer to V(x, 1000) than V(x, 3)
    assert (tmp_path / "dpvp_unicycle.png").stat().st_size > 10_000


def test_dpvp_arm_example_runs(tmp_path, capsys):
    """The example's learned-terminal solves are true solutions of the learned OCP: feasible (the
    rollout of their controls), with the cost the OCP gives them, and converged like DDP alone."""
    from crocas import learned_terminal as lt

    res = load("dpvp_arm").main(["--iterations", "1", "--samples", "8", "--starts", "2", "--T", "30", "--no-viewer",
                                 "--out", str(tmp_path)])
    assert len(res["history"]) == 1 and res["history"][0]["failed"] == 0
    task = lt.panda_task(horizon=30)
    loop = task.loop(tmp_path / "ckpt", samples_per_iter=8)          # resumes the example's checkpoint
    assert loop.iteration == 1
    for its_ddp, its_learned, cost_ddp, cost_learned, r1 in res["rows"]:
        assert r1.converged and its_ddp > 0 and np.isfinite(cost_ddp)
        problem = task.make_problem(r1.xs[0], loop.terminal())
        np.testing.assert_allclose(problem.rollout(r1.us), r1.xs, atol=1e-8)
        assert problem.calc(r1.xs, r1.us) == pytest.approx(cost_learned, rel=1e-10)
    assert "mean iterations" in capsys.readouterr().out


@pytest.mark.parametrize("plant, rate", [("pinocchio", 100), ("mujoco", 100), ("mujoco", 1000)])
def test_mpc_reaching_example_tracks_the_circle_and_rejects_the_push(tmp_path, plant, rate):
    """3 s of closed-loop MPC (code-generated kernels) on either simulator — numeric Pinocchio, or MuJoCo (its
    own model of the arm, integrator and joint limits) — at 100 Hz, and at 1 kHz on nodes of 10 ms (the warm
    start moved on by a tenth of a node per step): after the initial transient the end effector follows the
    moving target within a few millimetres, the push at 2.5 s is rejected, every step's solve ends with a
    regular status, and the plot is written."""
    if plant == "mujoco":
        pytest.importorskip("mujoco")
    mod = load("mpc_reaching")
    res = mod.main(["--duration", "3.2", "--no-viewer", "--plant", plant, "--rate", str(rate), "--out", str(tmp_path)])
    err, dt = res["error"], res["period"]
    assert len(err) == round(3.2 * rate)
    assert err[0] > 0.1                                   # it starts ~19 cm from the target
    assert np.median(err[int(1.0 / dt):int(2.5 / dt)]) < 2e-3
    peak = err[int(2.5 / dt):int(3.0 / dt)].max()
    assert 5e-3 < peak < 0.05                             # the push shows, and is bounded
    assert err[-1] < 3e-3                                  # and is rejected
    t = res["log"].t
    np.testing.assert_allclose(t, dt * np.arange(len(err)), atol=1e-9)   # not in real time: one solve per period
    push = mod.push_response(err, t, mod.Scenario(control_dt=dt))
    assert push["recovery_s"] <= 0.5                      # back under 3 mm within half a second of the push's end
    back = int(round((2.55 + push["recovery_s"]) / dt))   # the step it is back at: the first under 3 mm after the peak
    assert err[back] < 3e-3 and err[back - 1] >= 3e-3
    assert set(res["statuses"]) <= {"CONVERGED", "MAX_ITER"}
    assert (tmp_path / "panda_mpc.png").stat().st_size > 10_000


def test_push_response_reads_the_peak_and_the_recovery_off_the_error():
    """``mpc_reaching.push_response`` on made-up errors (push from 2.5 to 2.55 s, 10 ms steps): the peak in the half
    second after the push starts, the recovery from the push's end to the first step under 3 mm after that peak,
    infinite when the error never comes back; read by the samples' times (a real-time log that skipped periods gives
    the same answer)."""
    mod = load("mpc_reaching")
    scenario = mod.Scenario()
    t = 0.01 * np.arange(600)
    err = np.full(600, 1e-3)
    err[253:262] = 8e-3
    err[256] = 12e-3                                       # the peak, at 2.56 s
    err[300] = 50e-3                                       # beyond the half-second window: not the push's
    push = mod.push_response(err, t, scenario)
    assert push["push_peak_mm"] == pytest.approx(12.0)
    assert push["recovery_s"] == pytest.approx(2.62 - 2.55)   # under 3 mm again at step 262
    # a real-time log: solves only every other period from 1 s on (missed deadlines), the same error in time
    keep = np.r_[np.arange(100), np.arange(100, 600, 2)]
    rt = mod.push_response(err[keep], t[keep], scenario)
    assert rt == pytest.approx(push)                      # read by time, not by index
    err[253:] = 8e-3
    assert mod.push_response(err, t, scenario)["recovery_s"] == float("inf")
    with pytest.raises(ValueError, match="error, t"):
        mod.push_response(err, t[:-1], scenario)


def test_quadruped_gaits_example_runs_the_phases_in_sequence(tmp_path, capsys):
    """Two phases, the second from the end of the first (feet moved on by the walk), both converge;
    the plot (CoM, feet heights, forces with the cone margin) is written."""
    res = load("quadruped_gaits").main(["--gaits", "trotting", "jumping", "--no-viewer", "--out", str(tmp_path)])
    first, second = res["results"]
    assert first.converged and second.converged
    np.testing.assert_array_equal(second.xs[0], first.xs[-1])
    assert second.xs[-1][1] - first.xs[0][1] > 0.2          # the jump moved the base 0.3 m sideways
    assert "trotting: CONVERGED" in capsys.readouterr().out
    assert (tmp_path / "anymal_gaits.png").stat().st_size > 10_000


def test_quadruped_gaits_example_under_inverse_dynamics(tmp_path, capsys):
    """``--inverse``: the trot and the jump as ``quadrupedal_gaits_invdyn.py`` solves them (SolverIntro, interpreted):
    both converge with the torques and contact accelerations (equalities) satisfied; the plot reads the forces
    from the controls."""
    res = load("quadruped_gaits").main(["--gaits", "trotting", "jumping", "--inverse", "--no-viewer", "--out", str(tmp_path)])
    first, second = res["results"]
    assert first.converged and second.converged and max(first.constraint_violation, second.constraint_violation) < 1e-8
    np.testing.assert_array_equal(second.xs[0], first.xs[-1])
    assert second.xs[-1][1] - first.xs[0][1] > 0.2
    assert isinstance(res["gaits"][0].problem.running_models[0].differential.dynamics, models.ContactInvDynamics)
    assert (tmp_path / "anymal_gaits.png").stat().st_size > 10_000


def test_biped_walk_example_walks_forward(tmp_path):
    res = load("biped_walk").main(["--cycles", "1", "--no-viewer", "--out", str(tmp_path)])
    (r,) = res["results"]
    assert r.converged and r.xs[-1][0] - r.xs[0][0] > 0.3     # the base moved forward
    assert (tmp_path / "talos_legs_walk.png").stat().st_size > 10_000


def test_ioc_reaching_example_recovers_the_hidden_target_and_weights(tmp_path):
    """Gradient descent through the OCP layer (adjoint sensitivities) recovers what made the noisy demonstrations:
    the issue's targets are 1 mm and 5 %."""
    res = load("ioc_reaching").main(["--demos", "6", "--out", str(tmp_path)])
    assert res["target_error_m"] <= 1e-3
    assert max(res["weight_errors"]) <= 0.05
    assert res["history"][-1]["loss"] < 1e-3 * res["history"][0]["loss"]
    assert (tmp_path / "ioc.png").stat().st_size > 10_000


def test_mpc_wall_example_keeps_the_end_effector_behind_the_wall(tmp_path):
    """2.5 s of constrained MPC (one CSQP iteration per 10 ms step): the target crosses the wall and comes back,
    the end effector stays behind it (to the plant/model mismatch: RK4 at 1 ms against the OCP's Euler nodes of
    10 ms) within the torque limits, while FDDP on the OCP without them goes through; regular statuses; a plot."""
    res = load("mpc_wall").main(["--duration", "2.5", "--no-viewer", "--out", str(tmp_path)])
    assert res["csqp"]["crossing_mm"] < 1.0 and res["fddp"]["crossing_mm"] > 30.0
    assert res["csqp"]["torque_excess"] < 1e-4 and res["fddp"]["max_torque_ratio"] > 1.5
    assert res["csqp"]["tracking_mm"] < 3.0
    assert set(res["statuses"]) <= {"CONVERGED", "MAX_ITER"}
    assert (tmp_path / "panda_mpc_wall.png").stat().st_size > 10_000
