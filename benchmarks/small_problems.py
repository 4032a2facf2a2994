"""crocas vs Crocoddyl on small problems, side by side in one run.

Problems: unicycle T = 200 (DDP and FDDP) and a random LQR with nx = 37, nu = 12, N = 100 (FDDP).
For each: iterations, median solve time over repeats, time per iteration, and per-phase times
(derivatives over the horizon, backward pass, forward pass), with the ratio crocas / crocoddyl.
Crocoddyl runs single-threaded here; crocas uses code-generated kernels (compiled once, cached).

Run:  python benchmarks/small_problems.py [--repeats 30] [--out benchmarks/results]
Writes small_problems.json and small_problems.png and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import casadi as ca
import crocoddyl
import numpy as np

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_time  # noqa: E402


def unicycle_case(T=200):
    x0 = np.array([-1.0, -1.0, 1.0])
    ours = ocp.ShootingProblem(x0, [models.unicycle()] * T, models.unicycle(terminal=True))
    theirs = crocoddyl.ShootingProblem(x0, [crocoddyl.ActionModelUnicycle()] * T, crocoddyl.ActionModelUnicycle())
    theirs.nthreads = 1   # the wheel's default is 2 OpenMP threads; crocas runs on one
    return ours, theirs


def lqr_case(nx=37, nu=12, T=100, seed=0):
    rng = np.random.default_rng(seed)
    d = models.random_lqr(nx, nu, rng)
    x0 = rng.standard_normal(nx)
    ours = ocp.ShootingProblem(x0, [models.lqr(d)] * T, models.lqr(d, terminal=True))
    c = crocoddyl.ActionModelLQR(d.A, d.B, d.Q, d.R, d.N, d.f, d.q, d.r)
    theirs = crocoddyl.ShootingProblem(x0, [c] * T, c)
    theirs.nthreads = 1
    return ours, theirs


def measure(name, problem, cproblem, solver: str, repeats: int) -> dict:
    ours_cls, theirs_cls = {"ddp": (ocp.SolverDDP, crocoddyl.SolverDDP), "fddp": (ocp.SolverFDDP, crocoddyl.SolverFDDP)}[solver]
    t0 = time.perf_counter()
    ours = ours_cls(problem, codegen=True)
    build = time.perf_counter() - t0
    theirs = theirs_cls(cproblem)
    res = ours.solve(maxiter=200)
    theirs.solve([], [], 200)
    assert res.iterations == theirs.iter and abs(res.cost - theirs.cost) <= 1e-9 * max(1.0, abs(theirs.cost)), (
        f"{name}: crocas and crocoddyl disagree ({res.iterations} vs {theirs.iter} iterations)")
    n_passes = res.iterations + 1
    t_ours = median_time(lambda: ours.solve(maxiter=200), repeats)
    t_theirs = median_time(lambda: theirs.solve([], [], 200), repeats)
    # phases at the last iterate of a solve
    ours.solve(maxiter=200)
    theirs.solve([], [], 200)
    phases = {
        "calc_diff": (median_time(ours.calc_diff, repeats), median_time(theirs.calcDiff, repeats)),
        "backward": (median_time(ours.backward_pass, repeats), median_time(theirs.backwardPass, repeats)),
        "forward": (median_time(lambda: ours.forward_pass(1.0), repeats), median_time(lambda: theirs.forwardPass(1.0), repeats)),
    }
    return {
        "problem": name, "solver": solver, "T": problem.T, "nx": problem.nx, "nu": problem.nu,
        "iterations": res.iterations, "crocoddyl_iterations": theirs.iter, "cost": res.cost,
        "solve_s": t_ours, "crocoddyl_solve_s": t_theirs,
        "per_iter_s": t_ours / n_passes, "crocoddyl_per_iter_s": t_theirs / n_passes,
        "ratio_per_iter": (t_ours / n_passes) / (t_theirs / n_passes),
        "phases_s": {k: {"crocas": a, "crocoddyl": b, "ratio": a / b} for k, (a, b) in phases.items()},
        "one_off_build_s": build,
    }


def plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r['problem']}\n{r['solver'].upper()}" for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.bar(x - 0.2, [1e6 * r["per_iter_s"] for r in rows], 0.4, label="crocas")
    ax.bar(x + 0.2, [1e6 * r["crocoddyl_per_iter_s"] for r in rows], 0.4, label="crocoddyl 3.2.1")
    for i, r in enumerate(rows):
        ax.text(i, 1e6 * max(r["per_iter_s"], r["crocoddyl_per_iter_s"]), f"×{r['ratio_per_iter']:.2f}", ha="center", va="bottom")
    ax.set_xticks(x, labels)
    ax.set_ylabel("time per iteration [µs] (median)")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    uni, cuni = unicycle_case()
    rows.append(measure("unicycle T=200", uni, cuni, "ddp", args.repeats))
    rows.append(measure("unicycle T=200", uni, cuni, "fddp", args.repeats))
    lq, clq = lqr_case()
    rows.append(measure("LQR 37x12 N=100", lq, clq, "fddp", max(5, args.repeats // 3)))
    header = f"{'problem':<17}{'solver':<7}{'iters':>6}{'crocas/iter':>13}{'croc/iter':>12}{'ratio':>7}  {'diff':>6}{'back':>6}{'fwd':>6}  (phase ratios)"
    print(header)
    for r in rows:
        ph = r["phases_s"]
        print(f"{r['problem']:<17}{r['solver']:<7}{r['iterations']:>6}{1e6 * r['per_iter_s']:>11.1f}µs{1e6 * r['crocoddyl_per_iter_s']:>10.1f}µs"
              f"{r['ratio_per_iter']:>7.2f}  {ph['calc_diff']['ratio']:>6.2f}{ph['backward']['ratio']:>6.2f}{ph['forward']['ratio']:>6.2f}")
    meta = {"casadi": ca.__version__, "crocoddyl": crocoddyl.__version__, "python": platform.python_version(),
            "machine": platform.machine(), "repeats": args.repeats, "statistic": "median"}
    (args.out / "small_problems.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    plot(rows, args.out / "small_problems.png")
    print(f"wrote {args.out / 'small_problems.json'} and {args.out / 'small_problems.png'}")
    return rows


if __name__ == "__main__":
    main()
