"""Legged locomotion, crocas vs Crocoddyl, side by side in one run.

The gaits of Crocoddyl's examples — ANYmal walking, trotting and jumping (``quadrupedal_gaits_fwddyn.py``)
and Talos-legs walking (``bipedal_gaits_fwddyn.py``) — built by Crocoddyl's ``utils`` and by crocas'
gait builders, solved by FDDP from Crocoddyl's quasi-static warm start. For each gait: iterations,
final cost, median time per FDDP iteration and the split into derivatives (calcDiff over the horizon),
backward and forward pass (1 thread; crocas with code generation), and the one-off cost of generating
and compiling crocas' solver kernels for the gait into an empty cache.

Run:  python benchmarks/locomotion_vs_crocoddyl.py [--gaits walk trot jump biped_walk] [--repeats 5] [--cached]
Writes locomotion_vs_crocoddyl.json and .png into --out and prints a table.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import crocoddyl
import example_robot_data as erd
import numpy as np
from crocoddyl.utils.biped import SimpleBipedGaitProblem
from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_time  # noqa: E402

ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
#: Crocoddyl's example parameters for each gait
GAITS = {
    "walk": ("anymal", "walking", (0.25, 0.15, 1e-2, 25, 2)),
    "trot": ("anymal", "trotting", (0.15, 0.1, 1e-2, 25, 2)),
    "jump": ("anymal", "jumping", (0.15, [0.0, 0.3, 0.0], 1e-2, 10, 20)),
    "biped_walk": ("talos_legs", "walking", (0.6, 0.1, 0.03, 15, 4)),
}


def build(gait: str):
    """(crocas problem, Crocoddyl problem, x0). Each library gets its own copy of the arguments:
    Crocoddyl's ``createJumpingProblem`` writes into the ``jumpLength`` list it is given."""
    robot_name, kind, args = GAITS[gait]
    ours_args, args = copy.deepcopy(args), copy.deepcopy(args)
    m = erd.load(robot_name).model
    r = models.load(robot_name)
    if robot_name == "talos_legs":
        x0 = np.concatenate([m.referenceConfigurations["half_sitting"], np.zeros(m.nv)])
        theirs = SimpleBipedGaitProblem(m, "right_sole_link", "left_sole_link").createWalkingProblem(x0, *args)
        ours = models.BipedGaits(r, "right_sole_link", "left_sole_link").walking(x0, *ours_args)
    else:
        x0 = np.concatenate([m.referenceConfigurations["standing"], np.zeros(m.nv)])
        cg = SimpleQuadrupedalGaitProblem(m, *ANYMAL_FEET)
        theirs = getattr(cg, f"create{kind.capitalize()}Problem")(x0, *args)
        ours = getattr(models.QuadrupedGaits(r, ANYMAL_FEET), kind)(x0, *ours_args)
    theirs.nthreads = 1   # the PyPI wheel runs calc/calcDiff on 2 OpenMP threads by default; crocas runs on one
    return ours.problem, theirs, x0


def measure(gait: str, repeats: int, cached: bool = False) -> dict:
    t0 = time.perf_counter()
    P, cp, x0 = build(gait)
    build_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:   # the one-off compile, into an empty cache (unless --cached)
        if not cached:
            os.environ["CROCAS_CODEGEN_CACHE"] = tmp
        t0 = time.perf_counter()
        ours = ocp.SolverFDDP(P, codegen=True)
        compile_s = None if cached else time.perf_counter() - t0
        os.environ.pop("CROCAS_CODEGEN_CACHE", None)
        xs = [x0] * (P.T + 1)
        us = P.quasi_static([x0] * P.T)
        theirs = crocoddyl.SolverFDDP(cp)
        usc = cp.quasiStatic([x0] * cp.T)
        res = ours.solve(xs, us, maxiter=100)
        theirs.solve(xs, usc, 100, False)
        n, nc = res.iterations + 1, theirs.iter + 1
        t_ours = median_time(lambda: ours.solve(xs, us, maxiter=100), repeats)
        t_theirs = median_time(lambda: theirs.solve(xs, usc, 100, False), repeats)
        phases = {
            "derivatives": (median_time(ours.calc_diff, repeats), median_time(theirs.calcDiff, repeats)),
            "backward": (median_time(ours.backward_pass, repeats), median_time(theirs.backwardPass, repeats)),
            "forward": (median_time(lambda: ours.forward_pass(1.0), repeats), median_time(lambda: theirs.forwardPass(1.0), repeats)),
        }
    row = {
        "gait": gait, "T": P.T, "iterations": res.iterations, "crocoddyl_iterations": theirs.iter, "converged": res.converged,
        "cost": res.cost, "crocoddyl_cost": theirs.cost, "per_iter_s": t_ours / n, "crocoddyl_per_iter_s": t_theirs / nc,
        "ratio_per_iter": (t_ours / n) / (t_theirs / nc), "build_s": build_s, "compile_s": compile_s,
        "phases_s": {k: {"crocas": a, "crocoddyl": b} for k, (a, b) in phases.items()},
        "kernel_groups": len(P.groups), "distinct_models": len(P.distinct_models),
    }
    print(f"{gait:<11} T={P.T:3d}: {res.iterations} vs {theirs.iter} iterations, cost {res.cost:.6e} vs {theirs.cost:.6e}, "
          f"{1e3 * row['per_iter_s']:.2f} vs {1e3 * row['crocoddyl_per_iter_s']:.2f} ms/iter ({row['ratio_per_iter']:.2f}x), "
          f"compile {'(cached)' if compile_s is None else '%.0f s' % compile_s}", flush=True)
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gaits", nargs="+", default=list(GAITS), choices=list(GAITS))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cached", action="store_true",
                        help="use the kernels already in the user cache (no compile-time measurement)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [measure(g, args.repeats, args.cached) for g in args.gaits]

    print()
    print(f"{'gait':<11}{'T':>5}{'iters':>8}{'crocas':>11}{'crocoddyl':>11}{'ratio':>7}   split crocas/crocoddyl (ms): "
          f"derivatives, backward, forward{'':>4}{'compile':>8}")
    for r in rows:
        ph = r["phases_s"]
        split = ", ".join(f"{1e3 * ph[k]['crocas']:.1f}/{1e3 * ph[k]['crocoddyl']:.1f}" for k in ("derivatives", "backward", "forward"))
        print(f"{r['gait']:<11}{r['T']:>5}{r['iterations']:>4}/{r['crocoddyl_iterations']:<3}{1e3 * r['per_iter_s']:>9.2f}ms"
              f"{1e3 * r['crocoddyl_per_iter_s']:>9.2f}ms{r['ratio_per_iter']:>7.2f}   {split:<48}"
              f"{'cached' if r['compile_s'] is None else '%6.0f s' % r['compile_s']:>8}")
    meta = {"casadi": ca.__version__, "crocoddyl": crocoddyl.__version__, "python": platform.python_version(),
            "repeats": args.repeats, "statistic": "median", "threads": 1}
    (args.out / "locomotion_vs_crocoddyl.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    plot(rows, args.out / "locomotion_vs_crocoddyl.png")
    print(f"wrote {args.out / 'locomotion_vs_crocoddyl.json'} and {args.out / 'locomotion_vs_crocoddyl.png'}")
    return rows


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    phases = ("derivatives", "backward", "forward")
    x = np.arange(len(rows))
    for j, who in enumerate(("crocas", "crocoddyl")):
        bottom = np.zeros(len(rows))
        for k, ph in enumerate(phases):
            h = np.array([1e3 * r["phases_s"][ph][who] for r in rows])
            ax.bar(x + (j - 0.5) * 0.38, h, 0.36, bottom=bottom, color=f"C{k}", alpha=1.0 if j == 0 else 0.55,
                   label=f"{ph} ({who})")
            bottom += h
    ax.set_xticks(x, [f"{r['gait']}\nT={r['T']}" for r in rows])
    ax.set_ylabel("time per FDDP iteration [ms] (median)")
    ax.set_title("left bar: crocas (code generation), right bar: Crocoddyl 3.2.1")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
