"""Wall time of one MOTO iteration on the double-link swing-up (M = 20, T = 100), and of its dual
solve alone: the vectorised solver (``dual_solver="diagonal"``, the default) against the per-step
SciPy root finding (``"active_set"``, the reference), side by side.

1. Learning runs of ``--iterations`` iterations (default 100 = 2000 rollouts) with each dual solver,
   for the paper's settings and the concave variant (β₀ = 0.01, min_std 0.1: the one whose
   iterations got slow), same seed: median time per iteration early (iterations 1–10), in the middle
   and late (last 10), and its split into rollouts / policy evaluation (ρ_t, importance weights,
   Q fits) / policy update (duals + new policy). After ~10 iterations the two runs' iterates part
   (MOTO amplifies round-off: 1e-10 after one iteration, ×3 per iteration), so these are two
   similar runs, not one.
2. The same dual problems solved both ways: every policy update of the diagonal run is recorded and
   re-solved by both solvers (``--repeats`` times, median), a ratio on identical inputs.

Run:  python benchmarks/moto_iteration_time.py [--iterations 100] [--repeats 3] [--variants paper concave]
Writes benchmarks/results/moto_iteration_time.json and .png and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # small arrays: one BLAS thread
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from _timing import median_time  # noqa: E402
from crocas import moto  # noqa: E402
from crocas.moto import algorithm  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
VARIANTS = {"paper": {}, "concave": {"concave_q": True, "entropy_reduction": 0.01, "min_std": 0.1}}
PARTS = ("time", "time_rollouts", "time_evaluation", "time_update")


def learning_run(variant: str, solver: str, iterations: int, seed: int, record: list | None = None) -> list[dict]:
    su = moto.double_link_swingup(10.0)
    algo = moto.MOTO(su.task, rollouts_per_iter=20, seed=seed, init_std=su.moto_init_std, dual_solver=solver,
                     **VARIANTS[variant])
    solve = algorithm.solve_duals
    if record is not None:  # keep every dual problem the run poses
        algorithm.solve_duals = lambda batch, **kw: (record.append((batch, kw.get("start"))), solve(batch, **kw))[1]
    try:
        return [{k: v for k, v in algo.iterate().items() if k in PARTS + ("rollouts", "mean_cost")}
                for _ in tqdm(range(iterations), desc=f"{variant} / {solver}", leave=False)]
    finally:
        algorithm.solve_duals = solve


def phases(infos: list[dict], key: str) -> dict:
    t = np.array([i[key] for i in infos])
    n = len(t)
    return {"early": float(np.median(t[: min(10, n)])), "middle": float(np.median(t[n // 3 : 2 * n // 3 + 1])),
            "late": float(np.median(t[-min(10, n):])), "max": float(np.max(t))}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.iterations < 1 or args.repeats < 1:
        parser.error(f"--iterations and --repeats: expected >= 1, got {args.iterations} and {args.repeats}")
    results = {"setting": {"task": "double_link_10", "M": 20, "T": 100, "iterations": args.iterations,
                           "repeats": args.repeats, "seed": args.seed}, "runs": {}, "dual_only": {}}
    for variant in args.variants:
        recorded: list = []
        runs = {solver: learning_run(variant, solver, args.iterations, args.seed,
                                     recorded if solver == "diagonal" else None) for solver in moto.DUAL_SOLVERS}
        results["runs"][variant] = {s: {"per_iteration": r, **{k: phases(r, k) for k in PARTS}} for s, r in runs.items()}
        picks = recorded[:: max(1, len(recorded) // 20)]  # ~20 updates spread over the run
        dual = {s: [median_time(lambda b=b, st=st: moto.solve_duals(b, start=st, method=s), args.repeats)
                    for b, st in tqdm(picks, desc=f"{variant} duals / {s}", leave=False)] for s in moto.DUAL_SOLVERS}
        results["dual_only"][variant] = {s: float(np.median(v)) for s, v in dual.items()}
        results["dual_only"][variant]["ratio"] = results["dual_only"][variant]["active_set"] / results["dual_only"][variant]["diagonal"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "moto_iteration_time.json").write_text(json.dumps(results, indent=1))
    print(f"\nMOTO iteration wall time (s), double link, M = 20, T = 100, {args.iterations} iterations, seed {args.seed}")
    print(f"{'variant':9s} {'dual solver':12s} {'part':16s} {'early':>8s} {'middle':>8s} {'late':>8s} {'max':>8s}")
    for variant, runs in results["runs"].items():
        for solver, r in runs.items():
            for k in PARTS:
                p = r[k]
                print(f"{variant:9s} {solver:12s} {k:16s} {p['early']:8.4f} {p['middle']:8.4f} {p['late']:8.4f} {p['max']:8.4f}")
    print("\nOne policy update's duals (T = 100 steps), the same recorded problems, median (s):")
    for variant, d in results["dual_only"].items():
        print(f"{variant:9s} active_set {d['active_set']:.4f}   diagonal {d['diagonal']:.5f}   ratio {d['ratio']:.0f}x")
    plot(results, args.out / "moto_iteration_time.png")


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results["runs"]), figsize=(6 * len(results["runs"]), 4), squeeze=False)
    for ax, (variant, runs) in zip(axes[0], results["runs"].items()):
        for solver, r in runs.items():
            it = r["per_iteration"]
            ax.semilogy([i["rollouts"] for i in it], [i["time"] for i in it], label=f"{solver}: iteration")
            if solver == "diagonal":
                for k in PARTS[1:]:
                    ax.semilogy([i["rollouts"] for i in it], [i[k] for i in it], ":", label=f"{solver}: {k[5:]}")
        ax.axhline(0.1, color="k", lw=0.8, ls="--", label="target 0.1 s")
        ax.set(title=f"MOTO {variant}, double link, M = 20, T = 100", xlabel="learning rollouts", ylabel="seconds")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
