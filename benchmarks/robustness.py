"""Robustness sweep: random starts over whole joint ranges, crocas vs Crocoddyl 3.2.1 side by side.

The reaching OCP of ``models.reaching_problem`` (default T = 200, dt = 0.03, semi-implicit Euler,
gravity-compensation warm start) on four arms of example-robot-data — panda (100 starts), ur5,
kinova (continuous joints) and talos_arm (50 each) — each start drawn uniformly over the joint ranges
at rest; FDDP and DDP, 200 iterations at most; crocas with code-generated kernels, Crocoddyl with its
own models. Per robot and solver, for both: converged / max-iter / reg-max / non-finite / absurd (cost
above 1e6 × the warm start's, or a non-finite state); the status agreement rate; and how the
disagreements split (both failed differently, a convergence tail, round-off sensitive: crocas
disagrees with itself when only the round-off changes — compiled vs interpreted kernels).

Run:  python benchmarks/robustness.py [--scale 1.0] [--T 200] [--out benchmarks/results]
Writes robustness.json and robustness.png and prints the table. (--scale 0.2 for a quick look.)
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections import Counter
from pathlib import Path

import casadi as ca
import crocoddyl
import numpy as np
from tqdm.auto import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "conformance"))
import arms  # noqa: E402

COUNTS = {"panda": 100, "ur5": 50, "kinova": 50, "talos_arm": 50}
STATUSES = ("CONVERGED", "MAX_ITER", "REG_MAX", "NON_FINITE")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scale", type=float, default=1.0, help="fraction of the starts per robot (default 1: 250 starts)")
    parser.add_argument("--T", type=int, default=200, help="horizon (default 200, reaching_problem's)")
    parser.add_argument("--maxiter", type=int, default=arms.MAXITER)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args()
    if not 0 < args.scale <= 10 or args.T < 1 or args.maxiter < 1:
        parser.error("expected 0 < --scale <= 10, --T >= 1, --maxiter >= 1")
    args.out.mkdir(parents=True, exist_ok=True)

    rows, t0 = [], time.perf_counter()
    jobs = [(name, solver, x0) for name, n in COUNTS.items() for solver in ("fddp", "ddp")
            for x0 in arms.starts(name, max(1, round(n * args.scale)), args.seed)]
    for name, solver, x0 in tqdm(jobs, desc="robustness sweep", unit="solve pair"):
        row = arms.solve_both(name, solver, x0, maxiter=args.maxiter, horizon=args.T)
        row["kind"] = arms.classify(row)
        if row["kind"] == "disagree":
            row["roundoff_sensitive"] = arms.roundoff_sensitive(row, maxiter=args.maxiter, horizon=args.T)
        rows.append(row)

    summary = {}
    for name in COUNTS:
        for solver in ("fddp", "ddp"):
            sel = [r for r in rows if r["robot"] == name and r["solver"] == solver]
            entry = {"starts": len(sel)}
            for who in ("crocas", "crocoddyl"):
                c = Counter(r[who]["status"] for r in sel)
                entry[who] = {s.lower(): c.get(s, 0) for s in STATUSES} | {"absurd": sum(r[who]["absurd"] for r in sel)}
            entry["status_agreement"] = sum(r["crocas"]["status"] == r["crocoddyl"]["status"] for r in sel) / len(sel)
            entry["kinds"] = dict(Counter(r["kind"] for r in sel))
            entry["roundoff_sensitive"] = sum(bool(r.get("roundoff_sensitive")) for r in sel)
            entry["unexplained"] = sum(r["kind"] == "disagree" and not r.get("roundoff_sensitive") for r in sel)
            summary[f"{name}/{solver}"] = entry
    total = len(rows)
    overall = {
        "starts": total // 2, "solves": total,
        "absurd_crocas": sum(r["crocas"]["absurd"] for r in rows), "absurd_crocoddyl": sum(r["crocoddyl"]["absurd"] for r in rows),
        "status_agreement": sum(r["crocas"]["status"] == r["crocoddyl"]["status"] for r in rows) / total,
        "outcome_agreement": sum((r["crocas"]["status"] == "CONVERGED") == (r["crocoddyl"]["status"] == "CONVERGED") for r in rows) / total,
        "unexplained_disagreements": sum(e["unexplained"] for e in summary.values()),
        "seconds": time.perf_counter() - t0,
    }
    print_table(summary, overall)
    meta = {"casadi": ca.__version__, "crocoddyl": crocoddyl.__version__, "python": platform.python_version(),
            "T": args.T, "maxiter": args.maxiter, "seed": args.seed, "scale": args.scale}
    (args.out / "robustness.json").write_text(json.dumps({"meta": meta, "overall": overall, "summary": summary, "rows": rows}, indent=1))
    plot(summary, args.out / "robustness.png")
    print(f"wrote {args.out / 'robustness.json'} and {args.out / 'robustness.png'}")


def print_table(summary: dict, overall: dict) -> None:
    head = f"{'robot/solver':<16}{'n':>4}  {'crocas conv/max/reg/nan/absurd':>31}  {'Crocoddyl conv/max/reg/nan/absurd':>34}  {'status agree':>12}  notes"
    print(head)
    print("-" * len(head))
    for key, e in summary.items():
        cells = ["/".join(str(e[who][k]) for k in ("converged", "max_iter", "reg_max", "non_finite", "absurd")) for who in ("crocas", "crocoddyl")]
        notes = ", ".join(f"{k} {v}" for k, v in sorted(e["kinds"].items()) if k != "agree")
        if e["roundoff_sensitive"]:
            notes += f" (round-off sensitive {e['roundoff_sensitive']})"
        print(f"{key:<16}{e['starts']:>4}  {cells[0]:>31}  {cells[1]:>34}  {100 * e['status_agreement']:>11.1f}%  {notes}")
    print(f"overall: {overall['starts']} starts, {overall['solves']} solve pairs; absurd crocas {overall['absurd_crocas']}, "
          f"Crocoddyl {overall['absurd_crocoddyl']}; status agreement {100 * overall['status_agreement']:.1f}%, "
          f"converged-or-not agreement {100 * overall['outcome_agreement']:.1f}%; "
          f"unexplained disagreements {overall['unexplained_disagreements']}; {overall['seconds']:.0f} s")


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(summary)
    fig, ax = plt.subplots(figsize=(10, 4))
    w = 0.38
    colours = {"converged": "#3a7", "max_iter": "#db3", "reg_max": "#c53", "non_finite": "#555", "absurd": "#000"}
    for j, who in enumerate(("crocas", "crocoddyl")):
        bottom = np.zeros(len(keys))
        for k in ("converged", "max_iter", "reg_max", "non_finite"):
            vals = np.array([summary[key][who][k] / summary[key]["starts"] for key in keys])
            ax.bar(np.arange(len(keys)) + (j - 0.5) * w, vals, w, bottom=bottom, color=colours[k],
                   label=k if j == 0 else None, edgecolor="white", hatch="" if who == "crocas" else "//")
            bottom += vals
    ax.set_xticks(np.arange(len(keys)), [f"{k}\nagree {100 * summary[k]['status_agreement']:.0f}%\nabsurd "
                                         f"{summary[k]['crocas']['absurd']} | {summary[k]['crocoddyl']['absurd']}" for k in keys], fontsize=8)
    ax.set_ylabel("fraction of starts")
    ax.set_title("Random starts over the joint range: crocas (plain) vs Crocoddyl (hatched); absurd results crocas | Crocoddyl")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
