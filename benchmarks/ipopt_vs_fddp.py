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


def run_case(name, robot, T, u_bounds, repeats):
    p = models.reaching_problem(robot, FRAME, TARGET, T=T, dt=DT, armature=models.PANDA_ARMATURE, u_bounds=u_bounds)
    cp = crocoddyl_reaching(robot, FRAME, TARGET, p.x0, T, DT, models.PANDA_ARMATURE, u_bounds=u_bounds)
    xs0, us0 = models.gravity_compensation(p)
    checker = ocp.SolverIpopt(p)  # its constraint_violation(xs, us) measures every solution alike
    rows = []

    def record(label, run):
        """Time ``run`` (median of repeats); it returns (iterations, cost, xs, us, converged)."""
        results = []
        t = median_time(lambda: results.append(run()), repeats)
        it, cost, xs, us, converged = results[-1]
        rows.append({"case": name, "solver": label, "time_s": t, "iterations": it, "cost": cost,
                     "violation": checker.constraint_violation(xs, us), "converged": converged})

    def ours(solver, **kw):
        def run():
            r = solver.solve(xs0, us0, **kw)
            return r.iterations, r.cost, r.xs, r.us, r.converged
        return run

    def theirs(solver):
        def run():
            ok = solver.solve(xs0, us0, 300, True)
            return solver.iter, solver.cost, np.array(solver.xs), np.array(solver.us), ok
        return run

    if u_bounds is None:
        record("crocas FDDP", ours(ocp.SolverFDDP(p, codegen=True), maxiter=300, is_feasible=True))
        record("crocoddyl FDDP", theirs(crocoddyl.SolverFDDP(cp)))
    else:
        record("crocas BoxFDDP", ours(ocp.SolverBoxFDDP(p, codegen=True), maxiter=300, is_feasible=True))
        record("crocoddyl BoxFDDP", theirs(crocoddyl.SolverBoxFDDP(cp)))
    record("crocas IPOPT", ours(ocp.SolverIpopt(p)))
    if ca.has_nlpsol("fatrop"):
        record("crocas fatrop", ours(ocp.SolverIpopt(p, solver="fatrop")))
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
