"""Panda reaching, crocas vs Crocoddyl, side by side in one run.

T = 200, dt = 0.03, FDDP from a gravity-compensation warm start, on random initial configurations
(q0 + U(−0.4, 0.4) rad). For each start both solvers run the same OCP (crocas' models vs Crocoddyl's
DifferentialActionModelFreeFwdDynamics with armature and the same costs): iterations, final cost,
median time per iteration, and per-phase medians (derivatives over the horizon, backward pass,
forward pass). Also the one-off costs: code generation + gcc of the solver kernels for this OCP
(into an empty cache) and the bridge build time recorded when it was compiled.

Run:  python benchmarks/arm_vs_crocoddyl.py [--starts 20] [--repeats 5] [--out benchmarks/results]
Writes arm_vs_crocoddyl.json and arm_vs_crocoddyl.png and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import crocoddyl
import numpy as np

from crocas import models, ocp
from crocas.models.multibody import bridge

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from arm_oracle import crocoddyl_reaching  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_time  # noqa: E402

TARGET, FRAME, T, DT = (0.4, 0.2, 0.5), "panda_hand_tcp", 200, 0.03


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1,
                        help="threads of both for the node derivatives (crocas nthreads, Crocoddyl problem.nthreads, "
                             "whose PyPI wheel defaults to 2)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error("--threads >= 1 expected")
    args.out.mkdir(parents=True, exist_ok=True)

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    rng = np.random.default_rng(args.seed)
    starts = [np.concatenate([robot.q0 + rng.uniform(-0.4, 0.4, robot.nq), np.zeros(robot.nv)]) for _ in range(args.starts)]

    # one-off: code generation + compilation of the three solver kernels, into an empty cache
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["CROCAS_CODEGEN_CACHE"] = tmp
        problem = models.reaching_problem(robot, FRAME, TARGET, x0=starts[0], T=T, dt=DT, armature=models.PANDA_ARMATURE)
        t0 = time.perf_counter()
        ocp.SolverFDDP(problem, codegen=True)
        codegen_s = time.perf_counter() - t0
        del os.environ["CROCAS_CODEGEN_CACHE"]
    build_file = bridge.executable_path().parent / "build.json"
    bridge_build = json.loads(build_file.read_text()) if build_file.exists() else None

    rows = []
    for i, x0 in enumerate(starts):
        p = models.reaching_problem(robot, FRAME, TARGET, x0=x0, T=T, dt=DT, armature=models.PANDA_ARMATURE)
        ours = ocp.SolverFDDP(p, codegen=True, nthreads=args.threads)
        theirs = crocoddyl.SolverFDDP(crocoddyl_reaching(robot, FRAME, TARGET, x0, T, DT, models.PANDA_ARMATURE,
                                                         nthreads=args.threads))
        xs, us = models.gravity_compensation(p)
        res = ours.solve(xs, us, maxiter=200, is_feasible=True)
        theirs.solve(xs, us, 200, True)
        n = res.iterations + 1
        t_ours = median_time(lambda: ours.solve(xs, us, maxiter=200, is_feasible=True), args.repeats)
        t_theirs = median_time(lambda: theirs.solve(xs, us, 200, True), args.repeats)
        phases = {
            "calc_diff": (median_time(ours.calc_diff, args.repeats), median_time(theirs.calcDiff, args.repeats)),
            "backward": (median_time(ours.backward_pass, args.repeats), median_time(theirs.backwardPass, args.repeats)),
            "forward": (median_time(lambda: ours.forward_pass(1.0), args.repeats), median_time(lambda: theirs.forwardPass(1.0), args.repeats)),
        }
        rows.append({
            "start": i, "iterations": res.iterations, "crocoddyl_iterations": theirs.iter, "converged": res.converged,
            "cost": res.cost, "crocoddyl_cost": theirs.cost,
            "per_iter_s": t_ours / n, "crocoddyl_per_iter_s": t_theirs / (theirs.iter + 1),
            "phases_s": {k: {"crocas": a, "crocoddyl": b} for k, (a, b) in phases.items()},
        })
        print(f"start {i:2d}: {res.iterations:3d} vs {theirs.iter:3d} iterations, cost {res.cost:.6e} vs {theirs.cost:.6e}, "
              f"{1e3 * t_ours / n:.2f} vs {1e3 * t_theirs / (theirs.iter + 1):.2f} ms/iter")

    med = lambda key: float(np.median([r[key] for r in rows]))  # noqa: E731
    phase_med = {k: {s: float(np.median([r["phases_s"][k][s] for r in rows])) for s in ("crocas", "crocoddyl")} for k in rows[0]["phases_s"]}
    summary = {
        "same_iterations": sum(r["iterations"] == r["crocoddyl_iterations"] for r in rows),
        "max_rel_cost_diff": max(abs(r["cost"] - r["crocoddyl_cost"]) / abs(r["crocoddyl_cost"]) for r in rows),
        "median_iterations": med("iterations"), "median_per_iter_s": med("per_iter_s"),
        "crocoddyl_median_per_iter_s": med("crocoddyl_per_iter_s"),
        "ratio_per_iter": med("per_iter_s") / med("crocoddyl_per_iter_s"),
        "phases_s": phase_med, "codegen_compile_s": codegen_s, "bridge_build": bridge_build,
    }
    print()
    print(f"{'':<22}{'crocas':>12}{'crocoddyl':>12}{'ratio':>8}   ({args.threads} thread(s) each)")
    print(f"{'per FDDP iteration':<22}{1e3 * summary['median_per_iter_s']:>10.2f}ms{1e3 * summary['crocoddyl_median_per_iter_s']:>10.2f}ms{summary['ratio_per_iter']:>8.2f}")
    for k, v in phase_med.items():
        print(f"{k:<22}{1e3 * v['crocas']:>10.2f}ms{1e3 * v['crocoddyl']:>10.2f}ms{v['crocas'] / v['crocoddyl']:>8.2f}")
    print(f"same iteration count on {summary['same_iterations']}/{len(rows)} starts; max relative cost difference {summary['max_rel_cost_diff']:.1e}")
    print(f"one-off: solver kernels code generation + gcc {codegen_s:.1f} s; bridge build "
          f"{'%.0f s' % bridge_build['seconds'] if bridge_build else 'not recorded (built before this was measured)'}")
    meta = {"casadi": ca.__version__, "crocoddyl": crocoddyl.__version__, "python": platform.python_version(),
            "T": T, "dt": DT, "starts": args.starts, "repeats": args.repeats, "statistic": "median", "threads": args.threads}
    stem = "arm_vs_crocoddyl" + ("" if args.threads == 1 else f"_threads{args.threads}")
    (args.out / f"{stem}.json").write_text(json.dumps({"meta": meta, "summary": summary, "rows": rows}, indent=2))
    plot(rows, phase_med, args.out / f"{stem}.png")
    print(f"wrote {args.out / stem}.json and .png")
    return summary


def plot(rows, phases, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot([1e3 * r["per_iter_s"] for r in rows], "o-", label="crocas")
    ax[0].plot([1e3 * r["crocoddyl_per_iter_s"] for r in rows], "s-", label="crocoddyl 3.2.1")
    ax[0].set_xlabel("random start")
    ax[0].set_ylabel("time per FDDP iteration [ms] (median)")
    ax[0].legend()
    names = list(phases)
    x = np.arange(len(names))
    ax[1].bar(x - 0.2, [1e3 * phases[k]["crocas"] for k in names], 0.4, label="crocas")
    ax[1].bar(x + 0.2, [1e3 * phases[k]["crocoddyl"] for k in names], 0.4, label="crocoddyl 3.2.1")
    ax[1].set_xticks(x, names)
    ax[1].set_ylabel("time over the horizon [ms] (median)")
    ax[1].legend()
    fig.suptitle("Panda reaching, T = 200, FDDP")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
