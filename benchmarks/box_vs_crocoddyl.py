"""Panda reaching with a torque limit (|τ₂| ≤ 8 N·m), BoxFDDP: crocas vs Crocoddyl, time per iteration.

The OCP of ``benchmarks/ipopt_vs_fddp.py`` (T = 200, dt = 0.03, gravity-compensation warm start) on
random starts (q0 + U(−0.4, 0.4) rad). On this OCP the two BoxFDDP implementations take different
paths after a few iterations (its Quu is ill-conditioned, see the README), so the comparison is per
iteration: both run the same number of iterations (``--iterations``) from the same warm start, and
the time of the solve is divided by the iterations made. Also reported: crocas'
solver with code generation (``codegen=True``: compiled kernels, the box pass in C) and without
(``codegen=False``: interpreted CasADi kernels, the box pass in NumPy).

Run:  python benchmarks/box_vs_crocoddyl.py [--starts 5] [--iterations 10] [--repeats 3] [--out benchmarks/results]
Writes box_vs_crocoddyl.json and prints a table.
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
sys.path.insert(0, str(ROOT / "benchmarks"))
from _timing import median_time  # noqa: E402
from arm_oracle import crocoddyl_reaching  # noqa: E402

FRAME, TARGET, DT, T = "panda_hand_tcp", (0.4, 0.2, 0.5), 0.03, 200
LIMIT = np.array([87.0, 8.0, 87.0, 87.0, 12.0, 12.0, 12.0])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--starts", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args(argv)
    if args.starts < 1 or args.iterations < 1 or args.repeats < 1:
        parser.error("--starts, --iterations and --repeats: expected >= 1")
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    rng = np.random.default_rng(0)
    bounds = (-LIMIT, LIMIT)
    rows = []
    p = models.reaching_problem(robot, FRAME, TARGET, T=T, dt=DT, armature=models.PANDA_ARMATURE, u_bounds=bounds)
    solvers = {"crocas C": ocp.SolverBoxFDDP(p, codegen=True), "crocas codegen=False": ocp.SolverBoxFDDP(p, codegen=False)}
    for s in range(args.starts):
        x0 = np.concatenate([robot.q0 + rng.uniform(-0.4, 0.4, robot.nq), np.zeros(robot.nv)])
        p.x0 = x0
        cp = crocoddyl_reaching(robot, FRAME, TARGET, x0, T, DT, models.PANDA_ARMATURE, u_bounds=bounds)
        xs0, us0 = models.gravity_compensation(p)
        theirs = crocoddyl.SolverBoxFDDP(cp)
        row = {"start": s}
        done = {}

        def ours(solver, label):
            def run():
                done[label] = solver.solve(xs0, us0, maxiter=args.iterations, is_feasible=True).iterations
            return run

        def croc():
            theirs.solve(xs0, us0, args.iterations, True)
            done["crocoddyl"] = theirs.iter

        for label, solver in solvers.items():
            t = median_time(ours(solver, label), args.repeats if label == "crocas C" else 1)
            row[label] = t / max(done[label], 1)
        t = median_time(croc, args.repeats)
        row["crocoddyl"] = t / max(done["crocoddyl"], 1)
        row["iterations"] = dict(done)
        rows.append(row)
        print(f"start {s}: crocas {1e3 * row['crocas C']:.2f} ms/iter ({done['crocas C']} it), codegen=False "
              f"{1e3 * row['crocas codegen=False']:.2f}, Crocoddyl {1e3 * row['crocoddyl']:.2f} ms/iter ({done['crocoddyl']} it)", flush=True)
    med = {k: float(np.median([r[k] for r in rows])) for k in ("crocas C", "crocas codegen=False", "crocoddyl")}
    print()
    print(f"Panda BoxFDDP, |tau_2| <= 8 N m, T = {T}, {args.iterations} iterations from gravity compensation, "
          f"{args.starts} starts (medians)")
    print(f"{'per iteration':28s}{'ms':>8s}{'/ Crocoddyl':>13s}")
    for k in med:
        print(f"{k:28s}{1e3 * med[k]:8.2f}{med[k] / med['crocoddyl']:13.2f}")
    result = {"benchmark": "box_vs_crocoddyl", "T": T, "iterations": args.iterations, "starts": args.starts,
              "repeats": args.repeats, "per_iteration_s": med, "ratio_crocas_over_crocoddyl": med["crocas C"] / med["crocoddyl"],
              "rows": rows, "machine": platform.platform(), "crocoddyl": crocoddyl.__version__}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "box_vs_crocoddyl.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out / 'box_vs_crocoddyl.json'}")
    return result


if __name__ == "__main__":
    main()
