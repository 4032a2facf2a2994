"""∂PVP on Panda reaching: DDP iterations with the learned terminal + warm start vs DDP alone.

Training: ``--iterations`` ∂PVP iterations of ``--samples`` OCPs (horizon ``--horizon``, dt 0.03,
q uniform within the joint limits shrunk by 20 %, v uniform in ±0.5 rad/s), checkpointed in ``--ckpt`` (a re-run
resumes; delete the folder to retrain). Training wall time = Σ (solve + train) over the iterations.

Evaluation on ``--eval`` fresh uniformly sampled configurations at rest (another random stream),
same solver (FDDP), same maxiter, at Crocoddyl's default threshold th_stop = 1e-9 and at 1e-5:

- ``ddp``: the task's OCP with its own terminal cost (reach 1e3), gravity-compensation warm start;
- ``learned+gravity``: the learned terminal, gravity-compensation warm start;
- ``dpvp``: the learned terminal, warm start from the trajectory networks.

Long-horizon cost of the 1e-9 solutions: the running cost of the T-node prefix plus the optimal
running cost of continuing from its final state to ``--long`` nodes (DDP on the remaining nodes,
no terminal cost: the infinite-horizon criterion that ∂PVP's value approximates) — both methods
measured the same way.

Warm-start sensitivity (first ``--sensitivity`` starts): FDDP iterations (th_stop 1e-9, the
learned terminal) from the converged ∂PVP solution moved back towards the networks' prediction by
a fraction a of the prediction error (a = 0.1, 0.3, 1): how much a better trajectory network could
save on this OCP.

Run:  python benchmarks/dpvp_arm.py [--iterations 20] [--samples 150] [--eval 200] [--sensitivity 30]
Writes dpvp_arm.json and dpvp_arm.png (iteration histograms, paper Fig. 3) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from crocas import learned_terminal as lt
from crocas import models, ocp

RESULTS = Path(__file__).resolve().parent / "results"


def _prefix_cost(problem: ocp.ShootingProblem, xs, us) -> float:
    X, U = problem.stack(xs, us)
    return float(np.sum(np.asarray(problem.calc_fn(X, U, problem.ps)[1])))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--samples", type=int, default=150)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--eval", type=int, default=200)
    parser.add_argument("--long", type=int, default=1000)
    parser.add_argument("--maxiter", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sensitivity", type=int, default=30)
    parser.add_argument("--ckpt", type=Path, default=RESULTS / "dpvp_arm_ckpt")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    task = lt.panda_task(horizon=args.horizon)
    loop = task.loop(args.ckpt, samples_per_iter=args.samples, seed=args.seed)
    t0 = time.perf_counter()
    history = loop.run(args.iterations)
    wall_this_run = time.perf_counter() - t0
    train_s = sum(h["solve_time"] + h["train_time"] for h in history)
    terminal = loop.terminal()

    starts = task.sample_x0(np.random.default_rng([args.seed, 424242]), args.eval)
    starts[:, task.default_terminal.state.nq:] = 0.0  # evaluation: configurations at rest
    T = args.horizon
    p_ddp = task.reference_problem(starts[0], T)
    p_lt = task.make_problem(starts[0], terminal)
    p_tail = task.reference_problem(starts[0], args.long - T, lt.zero_terminal(p_ddp.state))
    tail = ocp.SolverFDDP(p_tail, codegen=True)
    rows = {f"{m}@{th:g}": [] for m in ("ddp", "learned+gravity", "dpvp") for th in (1e-9, 1e-5)}
    long_cost = {"ddp": [], "dpvp": []}
    solutions = []  # (start index, x0, ∂PVP solution at 1e-9) for the sensitivity study
    for i, x0 in enumerate(tqdm(starts, desc="evaluating")):
        for th in (1e-9, 1e-5):
            for name, prob, ws in (("ddp", p_ddp, "gravity"), ("learned+gravity", p_lt, "gravity"), ("dpvp", p_lt, "nets")):
                prob.x0 = x0
                solver = _solver(prob, th)
                xs, us = models.gravity_compensation(prob) if ws == "gravity" else loop.warm_start(x0)
                res = solver.solve(xs, us, maxiter=args.maxiter, is_feasible=ws == "gravity")
                ok = res.status == ocp.SolverStatus.CONVERGED
                rows[f"{name}@{th:g}"].append({"iterations": res.iterations, "converged": ok, "cost": res.cost})
                if th == 1e-9 and name == "dpvp" and ok:
                    solutions.append((i, x0, res.xs, res.us))
                if th == 1e-9 and name in long_cost:
                    if ok:
                        p_tail.x0 = res.xs[-1]
                        tres = tail.solve(*models.gravity_compensation(p_tail), maxiter=args.maxiter)
                        prefix = _prefix_cost(p_ddp, res.xs, res.us)
                        long_cost[name].append(prefix + tres.cost if tres.status == ocp.SolverStatus.CONVERGED else np.nan)
                    else:
                        long_cost[name].append(np.nan)

    sensitivity = _sensitivity(p_lt, loop, solutions[: args.sensitivity], args.maxiter)
    ddp_same = [rows["ddp@1e-09"][i]["iterations"] for i, *_ in solutions[: args.sensitivity]]
    sensitivity["ddp_alone_same_starts"] = {"mean": float(np.mean(ddp_same)), "median": float(np.median(ddp_same))}
    prediction = _prediction_error(loop, solutions)
    summary = {}
    for key, rs in rows.items():
        its = np.array([r["iterations"] for r in rs], dtype=float)
        conv = np.array([r["converged"] for r in rs])
        summary[key] = {"mean_iterations": float(its.mean()), "median_iterations": float(np.median(its)),
                        "mean_iterations_converged": float(its[conv].mean()) if conv.any() else None,
                        "converged": int(conv.sum()), "starts": len(rs)}
    both = np.isfinite(long_cost["ddp"]) & np.isfinite(long_cost["dpvp"])
    lc_ddp, lc_dpvp = np.array(long_cost["ddp"])[both], np.array(long_cost["dpvp"])[both]
    report = {
        "benchmark": "dpvp_arm",
        "machine": {"cpus": __import__("os").cpu_count(), "python": platform.python_version()},
        "settings": vars(args) | {"ckpt": str(args.ckpt), "out": str(args.out)},
        "training": {"iterations": len(history), "samples_per_iteration": args.samples, "wall_time_s": train_s,
                     "wall_time_this_run_s": wall_this_run, "history": history},
        "evaluation": summary,
        "iteration_ratio": {th: summary[f"ddp@{th}"]["mean_iterations"] / summary[f"dpvp@{th}"]["mean_iterations"]
                            for th in ("1e-09", "1e-05")},
        "long_horizon": {"nodes": args.long, "compared": int(both.sum()), "ddp_mean": float(lc_ddp.mean()),
                         "dpvp_mean": float(lc_dpvp.mean()), "ddp_median": float(np.median(lc_ddp)),
                         "dpvp_median": float(np.median(lc_dpvp)),
                         "dpvp_not_worse_fraction": float(np.mean(lc_dpvp <= lc_ddp * (1 + 1e-6)))},
        "warm_start_sensitivity": sensitivity,
        "prediction_error": prediction,
        "raw": rows,
    }
    (args.out / "dpvp_arm.json").write_text(json.dumps(report, indent=1))
    print(f"\n∂PVP Panda reaching: {len(history)} iterations × {args.samples} OCPs (T = {T}), "
          f"training {train_s / 60:.1f} min; {args.eval} evaluation starts")
    print(f"{'method':<24}{'mean it':>9}{'median':>8}{'converged':>11}")
    for key, s in summary.items():
        print(f"{key:<24}{s['mean_iterations']:>9.2f}{s['median_iterations']:>8.0f}{s['converged']:>6}/{s['starts']}")
    for th, r in report["iteration_ratio"].items():
        print(f"iterations ddp / dpvp at th_stop {th}: {r:.2f}×")
    lh = report["long_horizon"]
    print(f"long-horizon ({args.long} nodes) cost: ddp {lh['ddp_mean']:.5f}, dpvp {lh['dpvp_mean']:.5f} (means over "
          f"{lh['compared']}); dpvp not worse on {100 * lh['dpvp_not_worse_fraction']:.0f} %")
    print(f"warm-start sensitivity ({sensitivity['starts']} starts, th_stop 1e-9): FDDP iterations from the optimum "
          "+ a × (network prediction − optimum): " + ", ".join(
              f"a = {a}: mean {v['mean']:.2f} / median {v['median']:g}" for a, v in sensitivity["by_fraction"].items())
          + f"; DDP alone on the same starts: mean {sensitivity['ddp_alone_same_starts']['mean']:.2f} / median "
            f"{sensitivity['ddp_alone_same_starts']['median']:g}")
    print(f"control network vs the converged ∂PVP controls ({prediction['starts']} starts, normalised MSE): median "
          f"{prediction['network_median']:.3f} (mean {prediction['network_mean']:.3f}); the training mean: median "
          f"{prediction['training_mean_median']:.3f} (mean {prediction['training_mean_mean']:.3f})")
    _plot(args.out / "dpvp_arm.png", rows, history)


def _prediction_error(loop, solutions: list) -> dict:
    """Per start, the mean squared error of the predicted controls against the converged ∂PVP
    controls in the control network's normalised units (its ``y_scale``), and that of the
    training mean ``y_mean`` (a network that learned nothing)."""
    net = loop.control_net
    scale, mean = net.y_scale.numpy(), net.y_mean.numpy()
    err, base = [], []
    for _, x0, _, us_opt in solutions:
        u_opt = np.asarray(us_opt, dtype=float).ravel()
        u_net = np.asarray(loop.warm_start(x0)[1], dtype=float).ravel()
        err.append(float(np.mean(((u_net - u_opt) / scale) ** 2)))
        base.append(float(np.mean(((mean - u_opt) / scale) ** 2)))
    return {"starts": len(solutions), "network_median": float(np.median(err)), "network_mean": float(np.mean(err)),
            "training_mean_median": float(np.median(base)), "training_mean_mean": float(np.mean(base))}


def _sensitivity(problem: ocp.ShootingProblem, loop, solutions: list, maxiter: int) -> dict:
    """FDDP iterations from ``optimum + a·(prediction − optimum)`` for a ∈ {0.1, 0.3, 1}."""
    solver = _solver(problem, 1e-9)
    out = {}
    for a in (0.1, 0.3, 1.0):
        its = []
        for _, x0, xs_opt, us_opt in solutions:
            problem.x0 = x0
            xs_w, us_w = loop.warm_start(x0)
            xs = [np.asarray(o) + a * (np.asarray(w) - np.asarray(o)) for o, w in zip(xs_opt, xs_w)]
            us = [np.asarray(o) + a * (np.asarray(w) - np.asarray(o)) for o, w in zip(us_opt, us_w)]
            xs[0] = np.asarray(x0, dtype=float)
            its.append(solver.solve(xs, us, maxiter=maxiter, is_feasible=False).iterations)
        out[str(a)] = {"mean": float(np.mean(its)), "median": float(np.median(its)), "iterations": its}
    return {"starts": len(solutions), "by_fraction": out}


_SOLVERS: dict = {}


def _solver(problem: ocp.ShootingProblem, th: float) -> ocp.SolverFDDP:
    key = (id(problem), th)
    if key not in _SOLVERS:
        _SOLVERS[key] = ocp.SolverFDDP(problem, codegen=True, th_stop=th)
    return _SOLVERS[key]


def _plot(path: Path, rows: dict, history: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for a, th in zip(ax[:2], ("1e-09", "1e-05")):
        data = [[r["iterations"] for r in rows[f"{m}@{th}"]] for m in ("ddp", "learned+gravity", "dpvp")]
        top = max(max(d) for d in data)
        bins = np.arange(0, min(top, 100) + 2) - 0.5
        for d, lab in zip(data, ("DDP (task terminal, gravity warm start)", "learned terminal, gravity warm start",
                                 "∂PVP (learned terminal + nets warm start)")):
            a.hist(np.clip(d, 0, 100), bins=bins, alpha=0.5, label=f"{lab}: mean {np.mean(d):.2f}")
        a.set_xlabel("FDDP iterations")
        a.set_ylabel("starts")
        a.set_title(f"th_stop = {th}")
        a.legend(fontsize=7)
    it = [h["iteration"] for h in history]
    ax[2].plot(it, [h["ddp_iterations_mean"] for h in history], "o-", label="mean solver iterations (training OCPs)")
    br = [h["bellman_residual"] if h["bellman_residual"] is not None else np.nan for h in history]
    ax2 = ax[2].twinx()
    ax2.semilogy(it, br, "s--", color="C3", label="Bellman residual")
    ax[2].set_xlabel("∂PVP iteration")
    ax[2].legend(loc="upper left", fontsize=7)
    ax2.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
