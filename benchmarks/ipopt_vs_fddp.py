"""Panda reaching T = 200: FDDP, BoxFDDP, Crocoddyl's BoxFDDP, IPOPT and fatrop (multiple shooting) in one run.

Two OCPs: unconstrained, and with a torque limit on joint 2 (|τ₂| ≤ 8 N·m). Each solver starts
from gravity compensation; IPOPT and fatrop solve the same ShootingProblem transcribed by
SolverIpopt (exact Hessian; fatrop on the stage-wise ordering). Reported per solver: solve time (median of repeats; code generation excluded, it is
cached), iterations, final cost and constraint violation (dynamics defects, torque limits).

Run:  python benchmarks/ipopt_vs_fddp.py [--T 200] [--repeats 3] [--out benchmarks/results]
Writes ipopt_vs_fddp.json and ipopt_vs_fddp.png and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import warnings
from pathlib import Path

import casadi as ca
import crocoddyl
import numpy as np

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_time  # noqa: E402
from arm_oracle import crocoddyl_reaching  # noqa: E402

FRAME, TARGET, DT = "panda_hand_tcp", (0.4, 0.2, 0.5), 0.03


def violation(problem, xs, us) -> float:
    """Largest defect or bound violation of (xs, us) for ``problem`` (as SolverIpopt measures it)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ocp.SolverIpopt(problem, max_iter=1).constraint_violation(xs, us)


def run_case(name, robot, T, u_bounds, repeats):
    p = models.reaching_problem(robot, FRAME, TARGET, T=T, dt=DT, armature=models.PANDA_ARMATURE, u_bounds=u_bounds)
    cp = crocoddyl_reaching(robot, FRAME, TARGET, p.x0, T, DT, models.PANDA_ARMATURE, u_bounds=u_bounds)
    xs0, us0 = models.gravity_compensation(p)
    rows = []

    def record(solver, fn, res_of):
        t = median_time(fn, repeats)
        res = res_of()
        rows.append({"case": name, "solver": solver, "time_s": t, "iterations": res[0], "cost": res[1],
                     "violation": violation(p, res[2], res[3]), "converged": res[4]})

    if u_bounds is None:
        fddp = ocp.SolverFDDP(p, codegen=True)
        out = {}
        record("crocas FDDP", lambda: out.update(r=fddp.solve(xs0, us0, maxiter=300, is_feasible=True)),
               lambda: (out["r"].iterations, out["r"].cost, out["r"].xs, out["r"].us, out["r"].converged))
        croc = crocoddyl.SolverFDDP(cp)
        record("crocoddyl FDDP", lambda: croc.solve(xs0, us0, 300, True),
               lambda: (croc.iter, croc.cost, np.array(croc.xs), np.array(croc.us), True))
    else:
        box = ocp.SolverBoxFDDP(p, codegen=True)
        out = {}
        record("crocas BoxFDDP", lambda: out.update(r=box.solve(xs0, us0, maxiter=300, is_feasible=True)),
               lambda: (out["r"].iterations, out["r"].cost, out["r"].xs, out["r"].us, out["r"].converged))
        croc = crocoddyl.SolverBoxFDDP(cp)
        record("crocoddyl BoxFDDP", lambda: croc.solve(xs0, us0, 300, True),
               lambda: (croc.iter, croc.cost, np.array(croc.xs), np.array(croc.us), True))
    for label, solver in (("crocas IPOPT", "ipopt"), ("crocas fatrop", "fatrop")):
        if solver == "fatrop" and not ca.has_nlpsol("fatrop"):
            continue
        nlp, out_nlp = ocp.SolverIpopt(p, solver=solver), {}
        record(label, lambda nlp=nlp, out_nlp=out_nlp: out_nlp.update(r=nlp.solve(xs0, us0)),
               lambda out_nlp=out_nlp: (out_nlp["r"].iterations, out_nlp["r"].cost, out_nlp["r"].xs, out_nlp["r"].us,
                                        out_nlp["r"].converged))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--T", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    lim = np.array(robot.model.effortLimit, dtype=float)
    lim[1] = 8.0
    rows = run_case("unconstrained", robot, args.T, None, args.repeats)
    rows += run_case("torque limit |tau2| <= 8", robot, args.T, (-lim, lim), args.repeats)
    print(f"{'case':<26}{'solver':<19}{'time [s]':>10}{'iters':>7}{'cost':>12}{'violation':>11}")
    for r in rows:
        print(f"{r['case']:<26}{r['solver']:<19}{r['time_s']:>10.3f}{r['iterations']:>7}{r['cost']:>12.6f}{r['violation']:>11.1e}")
    by = {(r["case"], r["solver"]): r for r in rows}
    speedup = by[("unconstrained", "crocas IPOPT")]["time_s"] / by[("unconstrained", "crocas FDDP")]["time_s"]
    rel = abs(by[("unconstrained", "crocas IPOPT")]["cost"] - by[("unconstrained", "crocas FDDP")]["cost"]) / by[("unconstrained", "crocas FDDP")]["cost"]
    print(f"unconstrained: FDDP is {speedup:.1f}x faster than IPOPT; relative cost difference {rel:.1e}")
    meta = {"casadi": ca.__version__, "crocoddyl": crocoddyl.__version__, "python": platform.python_version(),
            "T": args.T, "dt": DT, "repeats": args.repeats, "statistic": "median"}
    summary = {"fddp_speedup_over_ipopt": speedup, "relative_cost_difference": rel}
    (args.out / "ipopt_vs_fddp.json").write_text(json.dumps({"meta": meta, "summary": summary, "rows": rows}, indent=2))
    plot(rows, args.out / "ipopt_vs_fddp.png")
    print(f"wrote {args.out / 'ipopt_vs_fddp.json'} and {args.out / 'ipopt_vs_fddp.png'}")
    return summary


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    labels = [f"{r['solver']}\n({r['case'].split()[0]})" for r in rows]
    ax.bar(np.arange(len(rows)), [r["time_s"] for r in rows])
    ax.set_xticks(np.arange(len(rows)), labels, fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("solve time [s] (median)")
    for i, r in enumerate(rows):
        ax.text(i, r["time_s"], f"{r['cost']:.4f}", ha="center", va="bottom", fontsize=7)
    ax.set_title("Panda reaching T = 200 (bar labels: final cost)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
