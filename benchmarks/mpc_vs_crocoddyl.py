"""Closed-loop MPC on the Panda, crocas vs Crocoddyl, side by side in one run.

The scenario of ``examples/mpc_reaching.py``: the end effector tracks a target moving on a circle and a
push hits the arm at t = 2.5 s; the plant is numeric Pinocchio (RK4 at 1 ms), the controller re-solves
a 50-node reaching OCP (dt = 10 ms) every 10 ms with the same FDDP iteration budget per step, warm-started
from the previous solution shifted by one node. crocas updates the target of every node through
``problem.set_parameter`` (via ``ocp.MPC``); Crocoddyl through its own API (one running model per node,
``costs.costs["reach"].cost.residual.reference = ...``), both behind the controller interface of
``models.simulation.ClosedLoop``, which runs the loop (the control held between solves).

Reported per controller: the time of a whole control step (references + warm start + solve: measured
state in, control out) and of the solve alone — median and p99 over the steps, medians over the
repeats — their ratio crocas / Crocoddyl, and the closed-loop tracking error of both (and how far
apart the two closed loops end up).

``--rate 1000`` runs both at 1 kHz on the same 10 ms nodes, each warm start the previous solution moved on by a tenth
of a node (interpolated).

``--realtime`` adds one crocas run in real-time mode (each step's measured compute time as the loop's latency: missed
deadlines counted, the solve times and tracking of that run).

Run:  python benchmarks/mpc_vs_crocoddyl.py [--steps 1000] [--maxiter 1] [--repeats 3] [--plant pinocchio|mujoco] [--rate 100]
                                            [--realtime] [--out benchmarks/results]
Writes mpc_vs_crocoddyl.json and mpc_vs_crocoddyl.png (``--plant mujoco``: the same loop on MuJoCo,
mpc_vs_crocoddyl_mujoco.*; ``--rate 1000``: ``_1000hz``) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import crocoddyl
import numpy as np

from crocas import models, ocp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "examples"))
from arm_oracle import CrocoddylMPC  # noqa: E402
from mpc_reaching import FRAME, PLANTS, Scenario, closed_loop, make_plant, mpc_problem, panda, push_response  # noqa: E402


def controllers(robot, scenario: Scenario, maxiter: int, nthreads: int, name: str):
    """The MPC ``name`` ("crocas": ``ocp.MPC`` on FDDP, compiled; "crocoddyl": :class:`CrocoddylMPC`) of the reaching
    OCP, both warm-started from the same gravity-compensating guess and moving on by the same (fractional) shift."""
    problem = mpc_problem(robot, scenario)
    xs0, us0 = models.gravity_compensation(problem)
    if name == "crocas":
        return ocp.MPC(problem, ocp.SolverFDDP, maxiter=maxiter, xs_init=xs0, us_init=us0, codegen=True, nthreads=nthreads,
                       shift=scenario.control_period / scenario.dt)
    return CrocoddylMPC(models.load("panda", locked=list(models.PANDA_LOCKED)), FRAME, scenario, maxiter, problem, xs0, us0,
                        np.asarray(robot.model.armature), nthreads=nthreads)


def run_one(controller, plant, robot, scenario: Scenario, steps: int) -> dict:
    """One closed loop (``mpc_reaching.closed_loop``: ``models.simulation.ClosedLoop``, the control held between
    solves): the control step's time (re-planning + warm start + solve, measured state in, control out), the
    solve's, the tracking errors and end-effector path, the iterations."""
    res = closed_loop(controller, plant, robot, scenario, steps, progress=False)
    if res["log"].status != "completed":
        raise RuntimeError(f"the closed loop ended {res['log'].status}: {res['log'].message}")
    return {"step_time": res["compute_time"], "solve_time": res["solve_time"], "error": res["error"], "ee": res["ee"],
            "iterations": res["iterations"], "t": res["log"].t}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--maxiter", type=int, default=1, help="FDDP iterations per control step (both)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1,
                        help="threads of both for the node derivatives (crocas nthreads, Crocoddyl problem.nthreads, "
                             "whose PyPI wheel defaults to 2)")
    parser.add_argument("--plant", choices=sorted(PLANTS), default="pinocchio",
                        help="the simulator both controllers run on: numeric Pinocchio (RK4 on ABA) or MuJoCo")
    parser.add_argument("--rate", type=float, default=100.0,
                        help="MPC rate [Hz] on the same 10 ms nodes (1000: the warm start moves on by a tenth of a node, "
                             "interpolated, for both)")
    parser.add_argument("--realtime", action="store_true",
                        help="then one more crocas run in real-time mode (its compute time as the loop's latency, missed "
                             "deadlines counted)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error("--threads >= 1 expected")
    if args.steps < 10 or args.repeats < 1 or args.maxiter < 1:
        parser.error("--steps >= 10, --repeats >= 1 and --maxiter >= 1 expected")
    if not (np.isfinite(args.rate) and 1.0 / Scenario.dt <= args.rate <= 1.0 / Scenario.plant_dt):
        parser.error(f"--rate: expected a rate between {1 / Scenario.dt:.0f} and {1 / Scenario.plant_dt:.0f} Hz")
    scenario, robot = Scenario(control_dt=1.0 / args.rate), panda()
    plant = make_plant(args.plant, robot, scenario)
    runs: dict[str, list[dict]] = {"crocas": [], "crocoddyl": []}
    for rep in range(args.repeats):
        for name in (("crocas", "crocoddyl") if rep % 2 == 0 else ("crocoddyl", "crocas")):   # alternate the order
            ctrl = controllers(robot, scenario, args.maxiter, args.threads, name)
            runs[name].append(run_one(ctrl, plant, robot, scenario, args.steps))
            r = runs[name][-1]
            print(f"repeat {rep + 1}/{args.repeats} {name:9s}: step median {1e3 * np.median(r['step_time']):.3f} ms, "
                  f"tracking error median {1e3 * np.median(r['error']):.2f} mm", flush=True)

    def stat(name: str, key: str, q: float) -> float:
        return float(np.median([np.percentile(r[key], q) for r in runs[name]]))

    settle = min(int(1.0 / scenario.control_period), args.steps // 2)   # the initial transient is left out of the error stats
    pushed = args.steps * scenario.control_period > scenario.push_time + 0.5   # the run covers the push's half second
    summary = {}
    for name in runs:
        last = runs[name][-1]
        summary[name] = {
            "step_ms_median": 1e3 * stat(name, "step_time", 50), "step_ms_p99": 1e3 * stat(name, "step_time", 99),
            "solve_ms_median": 1e3 * stat(name, "solve_time", 50), "solve_ms_p99": 1e3 * stat(name, "solve_time", 99),
            "error_mm_median_after_1s": 1e3 * float(np.median(last["error"][settle:])),
            "error_mm_max_after_1s": 1e3 * float(np.max(last["error"][settle:])),
            "error_mm_rms": 1e3 * float(np.sqrt(np.mean(last["error"] ** 2))),
            "iterations_per_step": float(np.mean(last["iterations"])),
            **(push_response(last["error"], last["t"], scenario) if pushed else {}),
        }
    realtime = None
    if args.realtime:   # crocas alone, its measured compute time as the loop's latency
        res = closed_loop(controllers(robot, scenario, args.maxiter, args.threads, "crocas"), plant, robot, scenario,
                          args.steps, realtime=True, progress=False)
        log = res["log"]
        realtime = {"status": log.status, "steps": int(len(log.missed)), "missed_deadlines": int(log.missed.sum()),
                    "solve_ms_median": 1e3 * float(np.median(res["solve_time"])),
                    "solve_ms_p99": 1e3 * float(np.percentile(res["solve_time"], 99)),
                    "step_ms_p99": 1e3 * float(np.percentile(res["compute_time"], 99)),
                    "error_mm_median_after_1s": 1e3 * float(np.median(res["error"][log.t >= settle * scenario.control_period])),
                    **(push_response(res["error"], log.t, scenario) if pushed else {})}
    a, b = summary["crocas"], summary["crocoddyl"]
    ratios = {k: a[k] / b[k] for k in ("step_ms_median", "step_ms_p99", "solve_ms_median", "solve_ms_p99")}
    gap = float(np.max(np.linalg.norm(runs["crocas"][-1]["ee"] - runs["crocoddyl"][-1]["ee"], axis=1)))
    print()
    print(f"Panda MPC, {args.steps} steps of {scenario.control_period * 1e3:g} ms (nodes of {scenario.dt * 1e3:g} ms), "
          f"T = {scenario.horizon}, FDDP x{args.maxiter} per step, "
          f"{args.repeats} repeats (medians), {args.threads} thread(s) each")
    print(f"{'':24s}{'crocas':>12s}{'Crocoddyl':>12s}{'ratio':>9s}")
    for k, label in (("step_ms_median", "step time median [ms]"), ("step_ms_p99", "step time p99 [ms]"),
                     ("solve_ms_median", "solve time median [ms]"), ("solve_ms_p99", "solve time p99 [ms]")):
        print(f"{label:24s}{a[k]:12.3f}{b[k]:12.3f}{ratios[k]:9.2f}")
    for k, label in (("error_mm_median_after_1s", "error median >1 s [mm]"), ("error_mm_max_after_1s", "error max >1 s [mm]"),
                     ("error_mm_rms", "error rms [mm]"), ("push_peak_mm", "push peak [mm]"),
                     ("recovery_s", "< 3 mm after push [s]")):
        if k in a:
            print(f"{label:24s}{a[k]:12.3f}{b[k]:12.3f}")
    print(f"largest distance between the two closed-loop end-effector paths: {1e3 * gap:.2e} mm")
    if realtime:
        print(f"crocas in real time: {realtime['status']}, solve p99 {realtime['solve_ms_p99']:.3f} ms, "
              f"{realtime['missed_deadlines']} of {realtime['steps']} deadlines of {1e3 * scenario.control_period:g} ms missed")

    result = {
        "benchmark": "mpc_vs_crocoddyl", "plant": args.plant, "steps": args.steps, "maxiter": args.maxiter, "repeats": args.repeats,
        "horizon": scenario.horizon, "dt": scenario.dt, "rate": args.rate, "threads": args.threads, "summary": summary, "ratio_crocas_over_crocoddyl": ratios,
        "closed_loop_gap_mm": 1e3 * gap, **({"crocas_realtime": realtime} if realtime else {}), "machine": platform.platform(), "python": platform.python_version(),
        "crocoddyl": crocoddyl.__version__,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    stem = ("mpc_vs_crocoddyl" + ("" if args.threads == 1 else f"_threads{args.threads}")
            + ("" if args.plant == "pinocchio" else f"_{args.plant}") + ("" if args.rate == 100.0 else f"_{args.rate:g}hz"))
    (args.out / f"{stem}.json").write_text(json.dumps(result, indent=2))
    plot(args.out / f"{stem}.png", runs, scenario, args)
    print(f"wrote {args.out / stem}.json and .png")
    return result


def plot(path: Path, runs: dict, scenario: Scenario, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    t = scenario.control_period * np.arange(args.steps)
    for name, style in (("crocas", "-"), ("crocoddyl", "--")):
        r = runs[name][-1]
        ax[0].plot(t, 1e3 * r["error"], style, label=name)
        ax[1].plot(t, 1e3 * r["step_time"], style, label=name, alpha=0.8)
    ax[0].set_ylabel("tracking error [mm]")
    ax[0].set_yscale("log")
    ax[1].set_ylabel("control step time [ms]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.axvspan(scenario.push_time, scenario.push_time + scenario.push_duration, color="tab:red", alpha=0.3)
        a.legend()
    fig.suptitle(f"Panda MPC (T = {scenario.horizon}, FDDP x{args.maxiter}/step): crocas vs Crocoddyl")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
