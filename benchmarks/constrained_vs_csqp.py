"""crocas' constrained SQP (ocp.SolverCSQP, compiled) side by side with mim-solvers 0.3's CSQP (one thread) and
IPOPT on the same OCPs, in one run.

Problems (tests/csqp_oracle.py): mim-solvers' examples/ur5.py (T = 40, dt = 0.05, end-effector box from node 1
on), the same with a torque box |τ| ≤ 60 N·m, Crocoddyl's quadrotor with the thrust box 0.1 ≤ u ≤ 5 (T = 200),
and mim-solvers' examples/solo12.py (N = 40; the exact friction cone, μ = 0.45 so that it binds; the example's
options). Both solvers start from (x0, …, x0) and zero (Solo12: quasi-static) controls, with termination_tol 1e-4. Per round, each solver solves once, interleaved; the table reports the
medians over rounds of the time per SQP iteration and of the per-round ratio crocas/mim-solvers, and checks
that both took the same SQP and ADMM iterations. IPOPT (tol 1e-10, exact Hessian) solves the same
transcription from the same warm start (its wall time, at most --ipopt-wall seconds: a solve stopped there gives a
lower bound of its time over CSQP's; on ur5 it stops at another local optimum, 3 % costlier); the referee of the
optimum is IPOPT warm-started from the CSQP solution (tol 1e-10, the same limit): the CSQP solution's cost
relative to it and its violation.

    python benchmarks/constrained_vs_csqp.py [--rounds 15] [--ipopt-wall 600] [--out benchmarks/results]

Writes constrained_vs_csqp.json and constrained_vs_csqp.png (time per iteration, both solvers, per problem).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
import csqp_oracle  # noqa: E402
from csqp_oracle import (SOLO_OPTIONS, crocas_quadrotor, crocas_solo12, crocas_ur5, mim_quadrotor, mim_solo12,  # noqa: E402
                         mim_ur5, solo12_warm_start)

from crocas import ocp  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from _timing import bar_plot, clock  # noqa: E402

TOL = 1e-4


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--maxiter", type=int, default=100)
    parser.add_argument("--ipopt-wall", type=float, default=600.0,
                        help="IPOPT's wall-time limit per solve [s] (ipopt.max_wall_time)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.maxiter < 1:
        parser.error("--rounds and --maxiter: expected >= 1")
    if not (np.isfinite(args.ipopt_wall) and args.ipopt_wall > 0):
        parser.error(f"--ipopt-wall: expected a time > 0 s, got {args.ipopt_wall}")
    csqp_oracle.TAU = 60.0
    cases = [
        # (label, crocas problem, mim-solvers problem, mim-solvers options, warm start, IPOPT?, note)
        ("ur5 ee box", lambda: crocas_ur5(), lambda: mim_ur5(), {"termination_tolerance": TOL}, None, True, ""),
        ("ur5 ee box + |tau| <= 60", lambda: crocas_ur5(torque_limit=True), lambda: mim_ur5(torque_limit=True),
         {"termination_tolerance": TOL}, None, True, ""),
        ("quadrotor 0.1 <= u <= 5", lambda: crocas_quadrotor(), lambda: mim_quadrotor(), {"termination_tolerance": TOL}, None,
         True, ""),
        ("solo12 friction cones (mu 0.45)", lambda: crocas_solo12(mu=0.45), lambda: mim_solo12(mu=0.45), dict(SOLO_OPTIONS),
         "quasi-static", False, "mim-solvers' cone residual is its example's Python class (part of its time); no IPOPT: "
         "the transcription's variables are the base quaternion's coordinates, whose norm the problem leaves free, so "
         "IPOPT's KKT matrix is singular — from the quasi-static warm start it was stopped after 15 minutes (2.5 GB "
         "resident) without a result, and warm-started at the CSQP solution it left it (600 s, 92 iterations, "
         "stopped at cost 0.135 against CSQP's 0.066)"),
    ]
    rows = []
    from tqdm import tqdm

    for label, build, build_mim, mim_options, warm_kind, with_ipopt, note in tqdm(cases, desc="problems", unit="problem"):
        pc, pm = build(), build_mim()
        options = dict(mim_options)
        ours = ocp.SolverCSQP(pc, termination_tol=options.pop("termination_tolerance"), **options)
        xs0, us0 = (solo12_warm_start(pc) if warm_kind else
                    ([pm.x0] * (pm.T + 1), [np.zeros(pm.runningModels[0].nu)] * pm.T))
        r = ours.solve(xs0, us0, args.maxiter)   # warm-up (and the libraries compiled)
        import mim_solvers

        theirs = mim_solvers.SolverCSQP(pm)
        for k, v in mim_options.items():
            setattr(theirs, k, v)
        theirs.solve(xs0, us0, args.maxiter)
        same = (ours.iter, ours.qp_iters) == (theirs.iter, int(theirs.qp_iters))
        t_ours, t_mim = [], []
        for _ in range(args.rounds):   # both solvers fresh each time: duals from zero, as the first solve
            ours.reset_duals()
            t_ours.append(clock(lambda: ours.solve(xs0, us0, args.maxiter)))
            theirs = mim_solvers.SolverCSQP(pm)
            for k, v in mim_options.items():
                setattr(theirs, k, v)
            t_mim.append(clock(lambda: theirs.solve(xs0, us0, args.maxiter)))
        same = same and (ours.iter, ours.qp_iters) == (theirs.iter, int(theirs.qp_iters))
        n_ours, n_mim = ours.iter + 1, theirs.iter + 1
        per_ours, per_mim = np.array(t_ours) / n_ours, np.array(t_mim) / n_mim
        ipopt = {}
        if with_ipopt:
            ip = ocp.SolverIpopt(pc, tol=1e-10, constr_viol_tol=1e-10, extra={"ipopt.max_wall_time": args.ipopt_wall})
            warm = (np.array(xs0), np.array(us0))
            t0 = time.perf_counter()
            ri = ip.solve(*warm)
            t_ip = time.perf_counter() - t0
            ref = ip.solve(r.xs, r.us)   # the referee: IPOPT polishing the CSQP solution to its own tolerance
            ipopt = {"ipopt_ms": 1e3 * t_ip, "ipopt_status": ri.status.name, "ipopt_message": ri.message,
                     "ipopt_iterations": ri.iterations, "ipopt_finished": ri.converged,
                     "ipopt_over_csqp": t_ip / float(np.median(t_ours)), "ipopt_cost": ri.cost,
                     "referee_cost": ref.cost, "referee_status": ref.status.name, "referee_iterations": ref.iterations,
                     "violation": float(ip.constraint_violation(r.xs, r.us)),
                     "violation_ipopt": float(ip.constraint_violation(ri.xs, ri.us))}
            if ref.converged:   # otherwise there is no optimum to compare with
                ipopt["cost_rel_to_referee"] = float((r.cost - ref.cost) / abs(ref.cost))
        rows.append({
            "problem": label, "note": note, "T": pc.T, "iterations": ours.iter, "iterations_mim": int(theirs.iter),
            "qp_iters_last": ours.qp_iters, "same_iterations": bool(same), "status": r.status.name,
            "per_iter_ms": 1e3 * float(np.median(per_ours)), "per_iter_mim_ms": 1e3 * float(np.median(per_mim)),
            "ratio": float(np.median(per_ours / per_mim)),
            "ratio_range": [float(np.min(per_ours / per_mim)), float(np.max(per_ours / per_mim))],
            "solve_ms": 1e3 * float(np.median(t_ours)), "solve_mim_ms": 1e3 * float(np.median(t_mim)),
            **ipopt,
        })
    print(f"{'problem':28s} {'iters':>5s} {'same':>5s} {'crocas ms/it':>12s} {'mim ms/it':>10s} {'ratio':>6s} "
          f"{'IPOPT/CSQP':>10s} {'cost vs optimum':>15s} {'violation':>9s} {'IPOPT cost (same warm start)':>28s}")
    for w in rows:
        line = (f"{w['problem']:28s} {w['iterations']:5d} {str(w['same_iterations']):>5s} {w['per_iter_ms']:12.3f} "
                f"{w['per_iter_mim_ms']:10.3f} {w['ratio']:6.3f}")
        if "ipopt_ms" in w:
            bound = "" if w["ipopt_finished"] else ">="
            line += (f" {bound + format(w['ipopt_over_csqp'], '.1f'):>10s} {w.get('cost_rel_to_referee', float('nan')):15.2e} "
                     f"{w['violation']:9.1e} {w['ipopt_cost'] if w['ipopt_finished'] else float('nan'):13.6f} "
                     f"(optimum {w['referee_cost']:.6f}, {w['referee_status']})")
        print(line)
    result = {"benchmark": "constrained_vs_csqp", "rounds": args.rounds, "termination_tol": TOL,
              "machine": platform.platform(), "rows": rows}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "constrained_vs_csqp.json").write_text(json.dumps(result, indent=2))
    bar_plot(args.out / "constrained_vs_csqp.png", [w["problem"] for w in rows],
             {"crocas SolverCSQP (compiled)": [w["per_iter_ms"] for w in rows],
              "mim-solvers CSQP": [w["per_iter_mim_ms"] for w in rows]}, "ms per SQP iteration (median)")
    return result


if __name__ == "__main__":
    main()
