"""Model predictive control: the Panda's end effector tracks a target moving on a circle and rejects a
push, with FDDP re-solving a 50-node reaching OCP at every 10 ms control step.

The OCP is built once (``models.reaching_problem``); at every step ``ocp.MPC`` sets the measured
state as x0 and the target of each node ahead (``reach.target``, one value per node: where the
target will be at that node's time), warm-starts from the previous solution shifted by one node and
runs a fixed number of FDDP iterations. Nothing is rebuilt or recompiled between steps.

The plant is simulated independently of the OCP's model, the control held for the 10 ms of a step: numeric
Pinocchio (``pin.aba``, the same armature, RK4 at 1 ms), or with ``--plant mujoco`` MuJoCo at 1 kHz (its own
integrator, joint limits enforced). At t = 2.5 s a push — an external joint-torque impulse — hits the shoulder
and elbow.

The loop is ``models.simulation.ClosedLoop``; ``--realtime`` makes each step's measured compute time its latency and
counts missed deadlines (``--rate 1000 --plant mujoco --realtime``: MPC at 1 kHz in real time).

Run:  python examples/mpc_reaching.py [--duration 6] [--maxiter 1] [--rate 100] [--plant pinocchio|mujoco] [--realtime]
                                      [--no-viewer] [--no-plot]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from crocas import models, ocp

FRAME = "panda_hand_tcp"


@dataclass(frozen=True)
class Scenario:
    """The tracking task shared by this example and ``benchmarks/mpc_vs_crocoddyl.py``."""

    horizon: int = 50                     # OCP nodes
    dt: float = 0.01                      # OCP node [s]
    control_dt: float | None = None       # control period [s] (None: one node, dt)
    plant_dt: float = 1e-3                # plant RK4 step [s]
    centre: tuple = (0.45, 0.0, 0.45)     # circle centre [m]
    radius: float = 0.12                  # [m], in the y-z plane
    period: float = 4.0                   # [s] per turn
    push_time: float = 2.5                # [s]
    push_duration: float = 0.05           # [s]
    push_torque: tuple = (0.0, 30.0, 0.0, 20.0, 0.0, 0.0, 0.0)   # [N m] during the push
    weights: tuple = (("reach", 100.0), ("t_reach", 1000.0))

    @property
    def control_period(self) -> float:
        """The control period [s]: a solve per period, the control held in between."""
        return self.dt if self.control_dt is None else self.control_dt

    def target(self, t: np.ndarray | float) -> np.ndarray:
        """Target position(s) at time(s) ``t``: shape (3,) or (len(t), 3)."""
        t = np.asarray(t, dtype=float)
        phase = 2 * np.pi * t / self.period
        c = np.asarray(self.centre)
        pts = c + self.radius * np.stack([np.zeros_like(phase), np.cos(phase), np.sin(phase)], axis=-1)
        return pts

    def targets_ahead(self, t: float) -> np.ndarray:
        """The target of every node of the OCP solved at time ``t`` (horizon + 1, 3)."""
        return self.target(t + self.dt * np.arange(self.horizon + 1))

    def external_torque(self, t: float) -> np.ndarray:
        return np.asarray(self.push_torque) if self.push_time <= t < self.push_time + self.push_duration else np.zeros(7)


def push_response(error: np.ndarray, t: np.ndarray, scenario: Scenario, threshold: float = 3e-3) -> dict:
    """How the tracking error ``error`` at the times ``t`` (the closed loop's log: one per solve, so not evenly spaced
    in real-time mode, where a missed deadline skips periods) answers the push: its peak in the half second from the
    push's start, and the recovery — the time from the push's end until the error is back under ``threshold`` [m]
    after that peak (``inf`` when it never is)."""
    error, t = np.asarray(error, dtype=float), np.asarray(t, dtype=float)
    if error.shape != t.shape:
        raise ValueError(f"error, t: expected arrays of one shape, got {error.shape} and {t.shape}")
    window = np.flatnonzero((t >= scenario.push_time) & (t < scenario.push_time + 0.5))
    if window.size == 0:
        return {"push_peak_mm": float("nan"), "recovery_s": float("nan")}
    peak = window[int(np.argmax(error[window]))]
    below = np.flatnonzero(error[peak:] < threshold)
    recovery = t[peak + below[0]] - scenario.push_time - scenario.push_duration if below.size else float("inf")
    return {"push_peak_mm": 1e3 * float(error[peak]), "recovery_s": max(0.0, float(recovery))}


def panda() -> models.Robot:
    return models.load("panda", locked=list(models.PANDA_LOCKED)).with_armature(models.PANDA_ARMATURE)


class Plant:
    """The simulated arm: ``q̈ = ABA(q, v, τ + τ_ext)`` by numeric Pinocchio, RK4 at ``plant_dt``, behind the plant
    interface ``models.simulation.ClosedLoop`` drives (``timestep``, ``time``, ``reset``, ``state``, ``step``)."""

    def __init__(self, robot: models.Robot, scenario: Scenario):
        self.model, self.data = robot.model, robot.model.createData()
        self.nq, self.scenario = robot.nq, scenario
        self.timestep = scenario.plant_dt
        self.reset(np.concatenate([robot.q0, np.zeros(robot.nv)]))

    def _f(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        q, v = x[: self.nq], x[self.nq :]
        return np.concatenate([v, pin.aba(self.model, self.data, q, v, tau)])

    def _rk4(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        h = self.timestep
        k1 = self._f(x, tau)
        k2 = self._f(x + 0.5 * h * k1, tau)
        k3 = self._f(x + 0.5 * h * k2, tau)
        k4 = self._f(x + h * k3, tau)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def reset(self, x: np.ndarray) -> None:
        self.x, self.time = np.array(x, dtype=float), 0.0

    def state(self) -> np.ndarray:
        return self.x.copy()

    def step(self, u: np.ndarray, n: int = 1, external: np.ndarray | None = None) -> np.ndarray:
        tau = np.asarray(u, dtype=float) + (0.0 if external is None else external)
        for _ in range(n):
            self.x = self._rk4(self.x, tau)
            self.time += self.timestep
        return self.state()


#: the simulators ``make_plant`` builds
PLANTS = ("mujoco", "pinocchio")


def make_plant(name: str, robot: models.Robot, scenario: Scenario):
    """``"pinocchio"``: :class:`Plant`; ``"mujoco"``: :class:`~crocas.models.simulation.MujocoPlant` (the robot's
    model written joint by joint, armature included, joint limits enforced) at the scenario's ``plant_dt``."""
    if name not in PLANTS:
        raise ValueError(f"plant: expected one of {sorted(PLANTS)}, got {name!r}")
    if name == "pinocchio":
        return Plant(robot, scenario)
    from crocas.models.simulation import MujocoPlant

    return MujocoPlant(robot, timestep=scenario.plant_dt)


def mpc_problem(robot: models.Robot, scenario: Scenario) -> ocp.ShootingProblem:
    """The reaching OCP re-solved at every step (armature already in ``robot``)."""
    return models.reaching_problem(robot, FRAME, scenario.target(0.0), T=scenario.horizon, dt=scenario.dt,
                                   weights=dict(scenario.weights))


def closed_loop(mpc, plant, robot: models.Robot, scenario: Scenario, steps: int, realtime: bool = False,
                progress: bool = True) -> dict:
    """``steps`` control steps of ``mpc`` (an ``ocp.MPC`` or any ``models.simulation.Controller``) on ``plant`` through
    ``models.simulation.ClosedLoop``, from ``mpc.problem.x0``: the targets ahead as ``"reach.target"`` at every solve,
    the scenario's push as a disturbance; states, controls, end-effector positions, targets and tracking errors at
    each measurement, solve and compute times, iterations, statuses, the runner's log."""
    from crocas.models.simulation import ClosedLoop

    ee = robot.frame_placement(FRAME)

    def record(t: float, x: np.ndarray) -> dict:
        p, target = np.asarray(ee(x[: robot.nq])[0]).ravel(), scenario.target(t)
        return {"ee": p, "target": target, "error": float(np.linalg.norm(p - target))}

    loop = ClosedLoop(plant, mpc, 1.0 / scenario.control_period, lambda t, x: {"reach.target": scenario.targets_ahead(t)},
                      realtime=realtime, disturbance=scenario.external_torque, record=record)
    log = loop.run(steps * scenario.control_period, x0=mpc.problem.x0.copy(), progress=progress)
    return {"xs": np.vstack([log.xs, log.end_state]), "us": log.us, "ee": log.info["ee"], "targets": log.info["target"],
            "error": log.info["error"], "solve_time": log.solve_time, "compute_time": log.compute_time,
            "iterations": log.iterations, "statuses": log.statuses, "robot": robot, "period": scenario.control_period,
            "log": log}


def run(steps: int, maxiter: int = 1, scenario: Scenario = Scenario(), codegen: bool = True, progress: bool = True,
        plant: str = "pinocchio", realtime: bool = False) -> dict:
    """Closed-loop MPC for ``steps`` control steps on ``plant`` (``"pinocchio"``: RK4 on numeric ABA; ``"mujoco"``:
    MuJoCo) through :func:`closed_loop` (``realtime``: the measured compute time as latency, deadlines counted)."""
    robot = panda()
    sim = make_plant(plant, robot, scenario)
    problem = mpc_problem(robot, scenario)
    xs0, us0 = models.gravity_compensation(problem)
    mpc = ocp.MPC(problem, ocp.SolverFDDP, maxiter=maxiter, xs_init=xs0, us_init=us0, codegen=codegen,
                  shift=scenario.control_period / scenario.dt)
    return closed_loop(mpc, sim, robot, scenario, steps, realtime, progress)


def plot(out: Path, res: dict, scenario: Scenario) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = res["log"].t   # the solves' times (real-time mode: missed deadlines skip periods)
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(t, 1e3 * res["error"])
    ax[0].axvspan(scenario.push_time, scenario.push_time + scenario.push_duration, color="tab:red", alpha=0.3, label="push")
    ax[0].set_ylabel("tracking error [mm]")
    ax[0].legend()
    for k, name in enumerate("xyz"):
        ax[1].plot(t, res["ee"][:, k], label=f"ee {name}")
        ax[1].plot(t, res["targets"][:, k], "--", color=f"C{k}", alpha=0.6)
    ax[1].set_ylabel("position [m] (dashed: target)")
    ax[1].legend(ncol=3)
    ax[2].plot(t, 1e3 * res["solve_time"])
    ax[2].set_ylabel("solve time [ms]")
    ax[2].set_xlabel("time [s]")
    fig.suptitle(f"Panda MPC at {1 / scenario.control_period:.0f} Hz: FDDP, T = {scenario.horizon}, dt = {scenario.dt} s")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=6.0, help="simulated time [s]")
    parser.add_argument("--maxiter", type=int, default=1, help="FDDP iterations per control step")
    parser.add_argument("--out", type=Path, default=Path("out/mpc"), help="folder for the plot")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--no-viewer", action="store_true", help="do not start meshcat (headless runs)")
    parser.add_argument("--loops", type=int, default=2, help="how many times the viewer replays the motion")
    parser.add_argument("--rate", type=float, default=100.0,
                        help="MPC rate [Hz]: a solve every control period (the nodes stay 10 ms; faster rates move the "
                             "warm start on by a fraction of a node)")
    parser.add_argument("--realtime", action="store_true",
                        help="the measured compute time of each step as the loop's latency; missed deadlines counted")
    parser.add_argument("--plant", choices=sorted(PLANTS), default="pinocchio",
                        help="the simulator: numeric Pinocchio (RK4 on ABA) or MuJoCo (pip install 'crocas[simulation]')")
    args = parser.parse_args(argv)
    if not (np.isfinite(args.rate) and 1.0 / Scenario.dt <= args.rate <= 1.0 / Scenario.plant_dt):
        parser.error(f"--rate: expected a control rate between {1 / Scenario.dt:.0f} and {1 / Scenario.plant_dt:.0f} Hz")
    scenario = Scenario(control_dt=1.0 / args.rate)
    dt = scenario.control_period
    steps = int(round(args.duration / dt))
    res = run(steps, args.maxiter, scenario, plant=args.plant, realtime=args.realtime)
    err, t = res["error"], res["log"].t   # one per solve (real-time mode: missed deadlines skip periods)
    settled = err[t >= 1.0]   # after the first second (the initial transient)
    after_push = err[t >= scenario.push_time + 0.5]
    st = 1e3 * res["solve_time"]
    push = push_response(err, t, scenario)
    print(f"{steps} steps of {dt * 1e3:g} ms, FDDP x{args.maxiter} per step: tracking error after 1 s "
          f"median {1e3 * np.median(settled):.1f} mm, max {1e3 * settled.max():.1f} mm (push at {scenario.push_time} s: "
          f"peak {push['push_peak_mm']:.1f} mm, back under 3 mm {push['recovery_s']:.2f} s after it, median "
          f"{1e3 * np.median(after_push):.1f} mm from 0.5 s on); solve time median {np.median(st):.2f} ms, p99 {np.percentile(st, 99):.2f} ms")
    log = res["log"]
    ct = 1e3 * log.compute_time
    print(f"control step (targets + solve) median {np.median(ct):.2f} ms, p99 {np.percentile(ct, 99):.2f} ms; "
          + (f"real time: {int(log.missed.sum())} of {len(ct)} deadlines of {1e3 * dt:g} ms missed" if args.realtime
             else f"{int(np.sum(log.compute_time > dt))} steps above the {1e3 * dt:g} ms period (not in real-time mode)"))
    failed = [s for s in res["statuses"] if s not in ("CONVERGED", "MAX_ITER")]
    if failed:
        print(f"warning: {len(failed)} steps ended {sorted(set(failed))}")
    if not args.no_plot:
        print(f"plot: {plot(args.out / 'panda_mpc.png', res, scenario)}")
    if not args.no_viewer:
        with models.Viewer(res["robot"]) as viewer:
            print(f"meshcat: open {viewer.url} (served on 127.0.0.1 only)")
            viewer.add_path("target_circle", scenario.target(np.linspace(0, scenario.period, 100)), color=0xE03020)
            viewer.add_path("end_effector", res["ee"], color=0x2060D0)
            viewer.add_marker("target", res["targets"][0])
            for _ in range(args.loops):
                viewer.play(res["xs"][:-1], scenario.control_period, markers={"target": res["targets"]})
    return res


if __name__ == "__main__":
    sys.exit(0 if main() is not None else 1)
