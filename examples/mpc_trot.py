"""A quadruped trots in MuJoCo under MPC: Solo12 (or ANYmal) walks forward, is pushed sideways, turns, and walks on.

The controller (``models.QuadrupedMPC``) is one receding-horizon OCP of ``horizon`` nodes of 10 ms: the KKT contact
dynamics of the four feet with each contact switched on or off by the gait clock, friction cones, swing-foot and
CoM tracking. At every 10 ms step FDDP runs one iteration from the previous solution, after the step's footholds,
swing trajectories, CoM targets and state reference were re-planned from the measured base and written as run-time
parameters: nothing is rebuilt or recompiled while it walks.

The plant is MuJoCo at 1 kHz (``models.simulation.MujocoPlant``: the robot's model written joint by joint, soft
foot-ground contacts, joint limits). Between two solves the joints get the plan's torque plus a PD towards the
plan (``models.simulation.ClosedLoop(policy="pd")``), clipped to the torque limit. ``--realtime`` makes each step's
measured compute time a latency of the loop and counts missed deadlines.

Run:  python examples/mpc_trot.py [--robot solo12|anymal] [--duration 12] [--push 3] [--turn 0.3] [--realtime]
                                  [--horizon 30] [--maxiter 1] [--no-viewer] [--no-plot]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from crocas import models, ocp


@dataclass(frozen=True)
class Scenario:
    """A robot's trot: the gait, the commands over time, the push and the low-level loop."""

    robot: str
    feet: tuple
    speed: float              # commanded forward speed [m/s]
    step_height: float        # [m]
    kp: float                 # joint PD around the plan [N m / rad]
    kd: float                 # [N m s / rad]
    torque_limit: float       # |τ| ≤ this [N m]
    push: float               # lateral force on the base [N] (a fraction of the weight, see main)
    swing: float = 0.2        # a pair's swing [s]
    double: float = 0.05      # four-foot support between swings [s]
    push_time: float = 4.0    # [s]
    push_duration: float = 0.5
    turn_start: float = 7.0   # the yaw-rate command's window [s]
    turn_end: float = 10.0
    turn: float = 0.3         # yaw rate [rad/s] in the window
    horizon: int = 30         # OCP nodes of 10 ms
    rate: float = 100.0       # solves per second
    maxiter: int = 1          # FDDP iterations per solve

    def command(self, t: float) -> tuple[tuple[float, float], float]:
        """The (forward, lateral) velocity and yaw-rate commands at time ``t``."""
        return (self.speed, 0.0), (self.turn if self.turn_start <= t < self.turn_end else 0.0)

    def push_force(self, t: float, nv: int) -> np.ndarray:
        """The push: a lateral force on the base (its y axis) during ``[push_time, push_time + push_duration)``."""
        f = np.zeros(nv)
        if self.push_time <= t < self.push_time + self.push_duration:
            f[1] = self.push
        return f


SCENARIOS = {
    "solo12": Scenario("solo12", ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"), speed=0.2, step_height=0.05, kp=3.0, kd=0.3,
                       torque_limit=6.0, push=3.0),
    "anymal": Scenario("anymal", ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"), speed=0.3, step_height=0.1, kp=30.0, kd=1.0,
                       torque_limit=40.0, push=60.0),
}


def run(scenario: Scenario, duration: float, realtime: bool = False, progress: bool = True, controller=None):
    """The closed loop of ``scenario`` for ``duration`` seconds: ``(log, task, plant)``; ``log.info`` holds the CoM's
    lateral offset from the commanded path (``"offset"``) and the base's tilt [deg] (``"tilt"``) at every step.
    ``controller(task, xs, us)``: builds the MPC from the task and the first warm start (default: ``ocp.MPC`` with
    FDDP; ``benchmarks/mpc_closed_loop.py`` passes Crocoddyl's)."""
    from crocas.models.simulation import ClosedLoop, MujocoPlant, fall_detector

    robot = models.load(scenario.robot)
    task = models.QuadrupedMPC(robot, scenario.feet, dt=0.01, horizon=scenario.horizon, swing=scenario.swing, double=scenario.double,
                               step_height=scenario.step_height)
    plant = MujocoPlant(robot, timestep=1e-3, feet=scenario.feet)
    x0 = plant.state()
    xs, us = task.warm_start(x0)
    if controller is None:
        mpc = ocp.MPC(task.problem, ocp.SolverFDDP, maxiter=scenario.maxiter, xs_init=xs, us_init=us,
                      shift=1.0 / (scenario.rate * task.dt))
    else:
        mpc = controller(task, xs, us)

    def parameters(t, x):
        velocity, yaw_rate = scenario.command(t)
        task.command(velocity, yaw_rate)
        return task.parameters(t, x)

    def record(t, x):
        return {"offset": task.path_offset(x), "tilt": np.degrees(models.base_tilt(x[: robot.nq]))}

    loop = ClosedLoop(plant, mpc, scenario.rate, parameters, policy="pd", kp=scenario.kp, kd=scenario.kd,
                      torque_limit=scenario.torque_limit, realtime=realtime,
                      disturbance=lambda t: scenario.push_force(t, robot.nv),
                      terminate=fall_detector(0.5 * task.com_height), record=record)
    return loop.run(duration, progress=progress), task, plant


def metrics(log, scenario: Scenario) -> dict:
    """What the targets are about: walked distance, lateral drift before the push and at the end of the straight
    walk, the push's peak offset, the largest tilt, solve times and missed deadlines."""
    t, xy, off = log.t, log.xs[:, :2], log.info["offset"]
    before = t < scenario.push_time
    straight = t < scenario.turn_start
    after_push = straight & (t >= scenario.push_time + scenario.push_duration + 1.0)
    pushed = (t >= scenario.push_time) & straight
    return {
        "status": log.status, "message": log.message, "time": float(log.end_time),
        "distance_m": float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) if len(xy) > 1 else 0.0,
        "drift_before_push_m": float(np.max(np.abs(off[before]))) if before.any() else None,
        "drift_after_push_m": float(np.max(np.abs(off[after_push]))) if after_push.any() else None,
        "push_peak_m": float(np.max(np.abs(off[pushed]))) if pushed.any() else None,
        "tilt_max_deg": float(np.max(log.info["tilt"])) if len(t) else None,
        "solve_ms_median": 1e3 * float(np.median(log.solve_time)), "solve_ms_p99": 1e3 * float(np.percentile(log.solve_time, 99)),
        "compute_ms_median": 1e3 * float(np.median(log.compute_time)),
        "compute_ms_p99": 1e3 * float(np.percentile(log.compute_time, 99)),
        "missed_deadlines": int(log.missed.sum()), "saturated": float(log.saturated.mean()),
    }


def plot(out: Path, log, scenario: Scenario, task) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    t = log.t
    ax[0, 0].plot(log.xs[:, 0], log.xs[:, 1])
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    ax[0, 0].set_xlabel("x [m]"), ax[0, 0].set_ylabel("y [m]"), ax[0, 0].set_title("base path (top view)")
    ax[0, 1].plot(t, 1e2 * log.info["offset"])
    ax[0, 1].axvspan(scenario.push_time, scenario.push_time + scenario.push_duration, color="tab:red", alpha=0.3, label="push")
    ax[0, 1].axvspan(scenario.turn_start, scenario.turn_end, color="tab:green", alpha=0.15, label="turn")
    ax[0, 1].set_ylabel("CoM offset from the path [cm]"), ax[0, 1].legend()
    for f, F in log.forces.items():
        ax[1, 0].plot(t, F[:, 2], lw=0.8, label=f)
    ax[1, 0].set_ylabel("vertical contact force (MuJoCo) [N]"), ax[1, 0].set_xlabel("time [s]"), ax[1, 0].legend(ncol=2)
    ax[1, 1].plot(t, 1e3 * log.compute_time, lw=0.8, label="control step (re-plan + solve)")
    ax[1, 1].plot(t, 1e3 * log.solve_time, lw=0.8, label="solve")
    ax[1, 1].axhline(1e3 * log.period, color="k", ls="--", label="deadline")
    ax[1, 1].set_ylabel("[ms]"), ax[1, 1].set_xlabel("time [s]"), ax[1, 1].legend()
    fig.suptitle(f"{scenario.robot} trot in MuJoCo: FDDP x{scenario.maxiter} per {1e3 / scenario.rate:.0f} ms, "
                 f"T = {scenario.horizon} — {log.status}")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def replay(robot: models.Robot, log, plant, loops: int = 1) -> None:
    """The run in meshcat: the robot, each foot's contact force (MuJoCo's) as an arrow, the base's path."""
    import pinocchio as pin

    feet, m = list(log.forces), robot.model
    data = m.createData()
    positions = {f: [] for f in feet}
    for x in log.xs:
        pin.framesForwardKinematics(m, data, x[: m.nq])
        for f in feet:
            positions[f].append(data.oMf[m.getFrameId(f)].translation.copy())
    with models.Viewer(robot) as viewer:
        print(f"meshcat: open {viewer.url} (served on 127.0.0.1 only)")
        for f in feet:
            viewer.add_arrow(f, scale=0.25 / (robot.mass * 9.81))   # the whole weight on one foot: a quarter of a metre
        viewer.add_path("base", np.column_stack([log.xs[:, :2], np.full(len(log.xs), 0.01)]))
        viewer.frame_robot(log.xs[0][: robot.nq], distance=3.0)
        for _ in range(loops):
            viewer.play(log.xs, log.period, arrows={f: (np.array(positions[f]), log.forces[f]) for f in feet})


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", choices=sorted(SCENARIOS), default="solo12")
    parser.add_argument("--duration", type=float, default=12.0, help="simulated time [s]")
    parser.add_argument("--push", type=float, default=None, help="the lateral push [N] (default: the robot's scenario's)")
    parser.add_argument("--turn", type=float, default=None, help="yaw rate [rad/s] between 7 and 10 s (0: straight)")
    parser.add_argument("--horizon", type=int, default=None, help="OCP nodes of 10 ms (default 30)")
    parser.add_argument("--maxiter", type=int, default=None, help="FDDP iterations per solve (default 1)")
    parser.add_argument("--realtime", action="store_true", help="the measured compute time as latency; count missed deadlines")
    parser.add_argument("--out", type=Path, default=Path("out/trot"), help="folder for the plot")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--no-viewer", action="store_true", help="do not start meshcat (headless runs)")
    args = parser.parse_args(argv)
    scenario = SCENARIOS[args.robot]
    changes = {k: v for k, v in (("push", args.push), ("turn", args.turn), ("horizon", args.horizon),
                                 ("maxiter", args.maxiter)) if v is not None}
    scenario = replace(scenario, **changes)
    if not (np.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration: expected a positive time [s], got {args.duration}")
    log, task, plant = run(scenario, args.duration, realtime=args.realtime)
    m = metrics(log, scenario)
    weight = task.robot.mass * float(np.linalg.norm(task.robot.model.gravity.linear))
    print(f"{scenario.robot}: {m['status']} after {m['time']:.2f} s {m['message']}")
    print(f"  walked {m['distance_m']:.2f} m; CoM offset from the path: before the push {100 * (m['drift_before_push_m'] or 0):.1f} cm, "
          f"push peak {100 * (m['push_peak_m'] or 0):.1f} cm ({scenario.push:.0f} N = {100 * scenario.push / weight:.0f} % of "
          f"the weight for {scenario.push_duration} s), 1 s after it {100 * (m['drift_after_push_m'] or 0):.1f} cm; "
          f"tilt max {m['tilt_max_deg']:.1f} deg")
    print(f"  solve median {m['solve_ms_median']:.2f} ms, p99 {m['solve_ms_p99']:.2f} ms; control step median "
          f"{m['compute_ms_median']:.2f} ms, p99 {m['compute_ms_p99']:.2f} ms; missed deadlines {m['missed_deadlines']}"
          f"{'' if args.realtime else ' (not in real-time mode)'}; torque clipped on {100 * m['saturated']:.1f} % of the plant steps")
    out = {"log": log, "metrics": m, "scenario": scenario}
    if not args.no_plot:
        out["png"] = plot(args.out / f"{scenario.robot}_trot.png", log, scenario, task)
        print(f"plot: {out['png']}")
    if not args.no_viewer:
        replay(task.robot, log, plant)
    return out


if __name__ == "__main__":
    main()
