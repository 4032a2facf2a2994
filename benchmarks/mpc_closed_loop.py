"""Legged MPC in MuJoCo, crocas vs Crocoddyl, side by side in one run.

The scenario of ``examples/mpc_trot.py`` (Solo12 and ANYmal trot 12 s in MuJoCo at 1 kHz: forward, a lateral push
at 4 s, a turn from 7 to 10 s), driven through the same ``models.simulation.ClosedLoop`` by two controllers that solve
the same OCP (``models.QuadrupedMPC``: same horizon, one FDDP iteration per 10 ms step, the previous solution shifted
by one node as warm start, the same re-planned parameters): crocas' ``ocp.MPC`` and the same MPC written with
Crocoddyl's API (``tests/legged_oracle.py``: one running model per node, contact and cost statuses and references set
node by node). Solves are instantaneous in simulated time, so both loops see the same states (their gap is reported);
each step's compute time is measured (a step above the 10 ms period would miss its deadline in real time).

Reported per robot and controller: solve time (median / p99; medians over the repeats), the control step's compute
time (re-planning + parameters + solve), the walked distance, the CoM's offset from the path at the push's peak and a
second after it, the largest tilt, falls; the solve-time ratio crocas / Crocoddyl.

Then one more crocas run per robot in real-time mode (``--realtime`` of the example: each step's measured compute time is
the loop's latency; missed deadlines counted; ``--no-realtime`` skips it).

Run:  python benchmarks/mpc_closed_loop.py [--robots solo12 anymal] [--duration 12] [--repeats 3] [--no-realtime]
                                           [--out benchmarks/results]
Writes mpc_closed_loop.json and mpc_closed_loop.png and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import crocoddyl
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "examples"))
from legged_oracle import CrocoddylLeggedMPC  # noqa: E402
from mpc_trot import SCENARIOS, metrics, run  # noqa: E402

CONTROLLERS = {"crocas": None, "crocoddyl": lambda task, xs, us: CrocoddylLeggedMPC(task, 1, xs, us)}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", nargs="+", choices=sorted(SCENARIOS), default=["solo12", "anymal"])
    parser.add_argument("--duration", type=float, default=12.0, help="simulated time per run [s]")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    parser.add_argument("--no-realtime", dest="realtime", action="store_false",
                        help="skip the extra crocas run in real-time mode (its compute time as latency, deadlines counted)")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.duration > 0:
        parser.error("--repeats >= 1 and --duration > 0 expected")
    rows, traces = [], {}
    for robot in args.robots:
        scenario = SCENARIOS[robot]
        runs: dict[str, list] = {"crocas": [], "crocoddyl": []}
        for rep in range(args.repeats):
            for name in (("crocas", "crocoddyl") if rep % 2 == 0 else ("crocoddyl", "crocas")):   # alternate the order
                log, _, _ = run(scenario, args.duration, progress=False, controller=CONTROLLERS[name])
                runs[name].append((log, metrics(log, scenario)))
                m = runs[name][-1][1]
                print(f"{robot} repeat {rep + 1}/{args.repeats} {name:9s}: {m['status']}, walked {m['distance_m']:.2f} m, "
                      f"solve median {m['solve_ms_median']:.2f} ms", flush=True)
        row = {"robot": robot, "horizon": scenario.horizon, "duration_s": args.duration, "push_N": scenario.push,
               "rate_Hz": scenario.rate}
        for name, results in runs.items():
            med = lambda key: float(np.median([m[key] for _, m in results]))  # noqa: E731
            last = results[-1][1]
            over = [float(np.mean(log.compute_time > log.period)) for log, _ in results]
            row[name] = {"solve_ms_median": med("solve_ms_median"), "solve_ms_p99": med("solve_ms_p99"),
                         "compute_ms_median": med("compute_ms_median"), "compute_ms_p99": med("compute_ms_p99"),
                         "steps_over_period": float(np.median(over)),
                         **{k: last[k] for k in ("status", "time", "distance_m", "push_peak_m", "drift_after_push_m",
                                                 "drift_before_push_m", "tilt_max_deg")}}
        if args.realtime:   # crocas alone with its measured compute time as the loop's latency
            log, _, _ = run(scenario, args.duration, realtime=True, progress=False)
            m = metrics(log, scenario)
            row["crocas_realtime"] = {k: m[k] for k in ("status", "time", "distance_m", "drift_after_push_m", "push_peak_m",
                                                        "tilt_max_deg", "solve_ms_median", "solve_ms_p99", "compute_ms_p99",
                                                        "missed_deadlines")}
            row["crocas_realtime"]["deadlines"] = int(len(log.missed))
            print(f"{robot} crocas in real time: {m['status']}, walked {m['distance_m']:.2f} m, solve p99 "
                  f"{m['solve_ms_p99']:.2f} ms, {m['missed_deadlines']} of {len(log.missed)} deadlines missed", flush=True)
        a, b = runs["crocas"][-1][0], runs["crocoddyl"][-1][0]
        n = min(len(a.xs), len(b.xs))
        row["closed_loop_gap_m"] = float(np.max(np.linalg.norm(a.xs[:n, :3] - b.xs[:n, :3], axis=1)))
        row["ratio_solve_median"] = row["crocas"]["solve_ms_median"] / row["crocoddyl"]["solve_ms_median"]
        row["ratio_solve_p99"] = row["crocas"]["solve_ms_p99"] / row["crocoddyl"]["solve_ms_p99"]
        rows.append(row)
        traces[robot] = (a, b)

    print()
    print(f"Trotting MPC in MuJoCo, {args.duration:.0f} s, FDDP x1 per 10 ms step, {args.repeats} repeats (medians), one thread each")
    head = f"{'robot':8s}{'controller':11s}{'solve med':>10s}{'p99':>8s}{'step med':>10s}{'p99':>8s}{'walked':>8s}" \
           f"{'push peak':>10s}{'after':>8s}{'tilt':>7s}  status"
    print(head)
    cm = lambda v, width: f"{'—':>{width}s}  " if v is None else f"{100 * v:{width}.1f}cm"  # noqa: E731  (no push before the end)
    for r in rows:
        for name in ("crocas", "crocoddyl"):
            c = r[name]
            print(f"{r['robot']:8s}{name:11s}{c['solve_ms_median']:10.2f}{c['solve_ms_p99']:8.2f}{c['compute_ms_median']:10.2f}"
                  f"{c['compute_ms_p99']:8.2f}{c['distance_m']:7.2f}m{cm(c['push_peak_m'], 8)}{cm(c['drift_after_push_m'], 6)}"
                  f"{c['tilt_max_deg']:6.1f}°  {c['status']}")
        print(f"{'':19s}solve ratio crocas / Crocoddyl: median {r['ratio_solve_median']:.2f}, p99 {r['ratio_solve_p99']:.2f}; "
              f"the two closed loops' bases at most {r['closed_loop_gap_m']:.1e} m apart")

    result = {"benchmark": "mpc_closed_loop", "repeats": args.repeats, "rows": rows, "machine": platform.platform(),
              "python": platform.python_version(), "crocoddyl": crocoddyl.__version__}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "mpc_closed_loop.json").write_text(json.dumps(result, indent=2))
    plot(args.out / "mpc_closed_loop.png", traces)
    print(f"wrote {args.out / 'mpc_closed_loop'}.json and .png")
    return result


def plot(path: Path, traces: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(len(traces), 2, figsize=(12, 3.6 * len(traces)), squeeze=False)
    for i, (robot, logs) in enumerate(traces.items()):
        for log, name, style in zip(logs, ("crocas", "Crocoddyl"), ("-", "--")):
            ax[i, 0].plot(log.xs[:, 0], log.xs[:, 1], style, label=name)
            ax[i, 1].plot(log.t, 1e3 * log.solve_time, style, lw=0.7, label=name)
        ax[i, 0].set_aspect("equal", adjustable="datalim")
        ax[i, 0].set_title(f"{robot}: base path (top view) [m]")
        ax[i, 1].axhline(10.0, color="k", ls=":", label="10 ms period")
        ax[i, 1].set_title(f"{robot}: solve time [ms]")
        ax[i, 1].set_xlabel("time [s]")
        for a in ax[i]:
            a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
