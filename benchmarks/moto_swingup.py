"""MOTO vs the GPS baseline on the double-link (and quad-link) swing-up, with the paper's ablations.

For every (task, method, M, seed) run: learn until ``--rollouts`` learning rollouts; every
``--eval-every`` rollouts evaluate the policy's mean on ``--eval`` episodes (fixed evaluation
stream): mean cost and *success* (all episodes end within 0.3 rad of upright, |q̇| < 1 rad/s).
The reference is the DDP optimum of the same OCP (FDDP, best of several random warm starts, from
the mean initial state), also evaluated as a feedback policy (its Riccati gains) on the same
evaluation episodes. Ablations on the double link with M = 20: −EC (no entropy constraint),
−IS (no importance sampling: only the current samples of step t), −DP (Monte-Carlo Q targets).
Diagnosis (``--methods MOTO "MOTO oracle-Q" "MOTO oracle-rho" "MOTO oracle-Q+rho" GPS``): MOTO with
its fitted Q replaced by the model's second-order expansion around the policy's mean
(:mod:`crocas.moto.oracle`) and/or its fitted state distributions by 500-rollout ones.
"MOTO concave" (not in the paper) updates with the concave part of the fitted Q_aa, β₀ = 0.01 and
an exploration floor of 0.1 N·m. The OCP has many local optima, and the learners only improve
locally: each run also reports FDDP warm-started from its final policy's mean controls (the optimum
of the basin it ended in), and the DDP reference the spread over its random starts.

Initial exploration per method (``--moto-std``, ``--gps-std``): each method's own setting on the
task (:class:`~crocas.moto.SwingUp`: MOTO 1 N·m, GPS half the torque limit); MOTO diverges at
GPS's, and GPS is slower at MOTO's.

Each finished run is saved in ``--runs`` (JSON) and skipped when the script is re-run, so an
interrupted benchmark resumes; ``--finished-only`` reports what is finished of a larger request (a sweep whose
slowest cells were cut) and says which configurations it left out. Runs go to a process pool (``--workers``).

Run:  python benchmarks/moto_swingup.py [--seeds 5] [--rollouts 3000] [--quad] [--ablations] [--extra-seeds 2]
      [--extra-rollouts 1000] [--methods ...] [--name moto_swingup]
Writes <name>.json and <name>.png (default moto_swingup) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

# one BLAS thread per worker: the fits are small, and threaded BLAS in two workers on two cores
# oversubscribes them (measured 1.4x slower per run)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from crocas import moto, ocp  # noqa: E402
from crocas.moto import MOTOOptions  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
ORACLE_RHO = 500  # rollouts per policy of the large-sample state distributions (not counted as learning)
EVAL_SEED = 12345  # every method's policy is evaluated on the same initial states
BOOTSTRAP = 5000  # resamples of the seeds for every interval
LEVEL = 0.90  # the intervals' coverage


def make_task(task: str, protocol: str = "crocas") -> moto.SwingUp:
    """``"double"`` (|τ| ≤ 10), ``"double<limit>"``, ``"quad"`` (|τ| ≤ 25), ``"quad<limit>"`` of the named protocol."""
    proto = moto.protocol(protocol)
    for stem, default, make in (("double", 10.0, proto.double_link), ("quad", 25.0, proto.quad_link)):
        if task.startswith(stem):
            return make(float(task[len(stem):]) if task[len(stem):] else default)
    raise ValueError(f"task: expected double[<limit>] or quad[<limit>], got {task!r}")


def task_name(stem: str, limit: float, default: float) -> str:
    return stem if limit == default else f"{stem}{limit:g}"
#: MOTO's options per method on top of the command line's; "MOTO concave": the concave part of Q_aa
#: (MOTOOptions.concave_q), which makes a small entropy reduction β₀ = 0.01 usable (without it the
#: variance blows up on some seeds)
#: and an exploration floor of 0.1 N·m (MOTOOptions.min_std; it only binds after ~5000 rollouts)
VARIANTS = {"MOTO": {}, "MOTO concave": {"concave_q": True, "entropy_reduction": 0.01, "min_std": 0.1},
            "MOTO -EC": {"entropy_constraint": False}, "MOTO -IS": {"importance_sampling": False},
            "MOTO -DP": {"dynamic_programming": False},
            # diagnosis (moto.oracle): the fitted Q and/or ρ_t replaced by the model's / a large sample's
            "MOTO oracle-Q": {"oracle_q": True}, "MOTO oracle-rho": {"oracle_rho": ORACLE_RHO},
            "MOTO oracle-Q+rho": {"oracle_q": True, "oracle_rho": ORACLE_RHO},
            # the paper's Fig. 1b/2b comparison: β₀ = 0.5 next to the default 0.1
            "MOTO b0.5": {"entropy_reduction": 0.5},
            # the backward (DDP-like) update: Q_t bootstrapped from the already improved π_{t+1}
            "MOTO backward": {"bootstrap": "updated"},
            # the paper's update with an exploration floor (MOTOOptions.min_std, N·m)
            "MOTO floor0.1": {"min_std": 0.1}, "MOTO floor0.2": {"min_std": 0.2}, "MOTO floor0.3": {"min_std": 0.3},
            # the Q fit from fewer neighbouring time steps (default ±2)
            "MOTO window0": {"time_window": 0}, "MOTO window1": {"time_window": 1},
            # one KL budget for the whole trajectory (one η for every step), as GPS bounds it
            "MOTO trajectory-KL": {"kl_allocation": "trajectory"},
            # floors on ρ_t's covariance (default 1e-6): broader importance weights over the ±2 steps'
            # samples; with the backward pass, the KL bound then also limits the gains in state
            # directions the samples barely span, which it otherwise propagates unbounded
            "MOTO reg": {"state_reg": 1e-2}, "MOTO reg0.1": {"state_reg": 0.1}, "MOTO reg0.3": {"state_reg": 0.3},
            "MOTO reg0.03": {"state_reg": 0.03}, "MOTO reg0.1 window0": {"state_reg": 0.1, "time_window": 0},
            "MOTO reg0.1 window5": {"state_reg": 0.1, "time_window": 5},
            "MOTO reg1": {"state_reg": 1.0}, "MOTO backward reg": {"bootstrap": "updated", "state_reg": 1e-2}}
#: the paper's ablations (M = 20 panel)
ABLATIONS = ("MOTO -EC", "MOTO -IS", "MOTO -DP")


def ddp_reference(su: moto.SwingUp, n_eval: int, starts: int = 32, seed: int = 0) -> dict:
    """Best FDDP solution over random-control warm starts (the OCP is non-convex), from the mean
    initial state (``cost``), and the same solution as a feedback policy ``u = ū_t − K_t (x − x̄_t)``
    (its Riccati gains) on the learners' evaluation episodes, which start from the initial-state
    distribution (``policy_cost``: what a linear policy around the optimum achieves there)."""
    p = su.problem
    rng = np.random.default_rng(seed)
    best, start_costs = None, []
    for i in range(starts):
        us = [rng.normal(0.0, su.init_std / 2, p.nu) for _ in range(p.T)]
        res, K = _fddp(p, us)
        start_costs.append(float(res.cost))
        if res.status in (ocp.SolverStatus.CONVERGED, ocp.SolverStatus.MAX_ITER) and (best is None or res.cost < best[0].cost):
            best = (res, K, i)
    res, K, i = best
    gains = -K  # π_t(x) = ū_t − K_t (x − x̄_t) as a linear-Gaussian policy's mean
    offsets = res.us - np.einsum("tij,tj->ti", gains, res.xs[:-1])
    policy = moto.LinearGaussianPolicy(gains, offsets, np.tile(np.eye(p.nu), (p.T, 1, 1)))
    ev = su.task.evaluate(policy, n_eval, np.random.default_rng(EVAL_SEED))
    return {"cost": float(res.cost), "success": bool(su.success(res.xs[-1:])[0]), "iterations": res.iterations,
            "start": i, "start_costs": start_costs, "start_cost_median": float(np.median(start_costs)),
            "policy_cost": float(np.nanmean(ev["costs"])),
            "policy_success": bool(np.all(su.success(ev["final_states"])))}


def _fddp(problem: ocp.ShootingProblem, us: list) -> tuple:
    """FDDP (at most 1000 iterations) from the rollout of ``us``: the result and its feedback gains."""
    solver = ocp.SolverFDDP(problem)
    res = solver.solve(problem.rollout(us), us, maxiter=1000, is_feasible=True)
    return res, np.array(solver.K)


def local_reference(su: moto.SwingUp, policy: moto.LinearGaussianPolicy) -> dict:
    """FDDP warm-started from the controls of the policy's mean rollout from the mean initial state:
    ``start_cost`` that rollout's cost, ``cost`` the local optimum FDDP reaches from it (a proxy for
    the optimum of the basin the learner ended in; FDDP's first steps may still leave it). The OCP
    has many local optima — FDDP from 32 random controls ends at a median 1.6x the best — and MOTO
    and GPS only improve locally."""
    p = su.problem
    ro = su.task.rollout(policy, 1, np.random.default_rng(0), noise=False, X0=p.x0[None])
    if ro.diverged[0]:
        return {"start_cost": float("nan"), "cost": float("nan"), "success": False}
    res, _ = _fddp(p, list(ro.U[0]))
    return {"start_cost": float(ro.returns()[0]), "cost": float(res.cost), "success": bool(su.success(res.xs[-1:])[0]),
            "iterations": res.iterations, "status": res.status.name}


def one_run(spec: dict) -> dict:
    su = make_task(spec["task"], spec.get("protocol", "crocas"))
    M, seed = spec["M"], spec["seed"]
    if spec["method"] == "GPS":
        algo = moto.GPS(su.task, rollouts_per_iter=M, kl_bound=spec["kl"], seed=seed, init_std=spec["std"])
    else:
        options = {**spec["options"], "entropy_reduction": spec["beta0"]}
        algo = moto.MOTO(su.task, rollouts_per_iter=M, kl_bound=spec["kl"], seed=seed, init_std=spec["std"], **options)
    curve, t0, next_eval, error = [], time.perf_counter(), 0, None
    while algo.rollouts < spec["rollouts"]:
        try:
            info = algo.iterate()
        except (FloatingPointError, RuntimeError, np.linalg.LinAlgError) as e:  # a diverged learner: say so, keep its curve
            error = f"{type(e).__name__} after {algo.rollouts} rollouts: {e}"
            if not curve:
                curve.append({"rollouts": algo.rollouts, "mean_cost": float("inf"), "success": False,
                              "success_fraction": 0.0, "sample_cost": float("nan"), "diverged": -1})
            break
        if algo.rollouts >= next_eval or algo.rollouts >= spec["rollouts"]:
            ev = algo.evaluate(spec["eval"], seed=EVAL_SEED)
            succ = su.success(ev["final_states"])
            curve.append({"rollouts": algo.rollouts, "mean_cost": float(np.nanmean(ev["costs"])),
                          "success": bool(np.all(succ)), "success_fraction": float(np.mean(succ)),
                          "sample_cost": info["mean_cost"], "diverged": info["diverged"]})
            next_eval = algo.rollouts + spec["eval_every"]
    elapsed = time.perf_counter() - t0
    return {**spec, "curve": curve, "time_s": elapsed, "local_ddp": local_reference(su, algo.policy), "error": error}


def _beta0(method: str, default: float) -> float:
    """The entropy reduction a MOTO variant runs with (its own, else the command line's)."""
    return VARIANTS[method].get("entropy_reduction", default)


def run_key(spec: dict) -> str:
    options = spec.get("options", {})
    return (f"{spec['task']}_{spec['method'].replace(' ', '')}_M{spec['M']}_s{spec['seed']}_r{spec['rollouts']}"
            f"_std{spec['std']:g}_kl{spec['kl']:g}" + (f"_b{spec['beta0']:g}" if spec["method"] != "GPS" else "")
            + (f"_K{options['reuse_iterations']}" if "reuse_iterations" in options else "")
            + (f"_g{options['decay']:.4g}" if "decay" in options else "")
            + (f"_w{options['time_window']}" if "time_window" in options else "")
            + (f"_ridge{options['ridge']:g}" if "ridge" in options else "")
            + (f"_p{spec['protocol']}" if spec.get("protocol", "crocas") != "crocas" else ""))


def label(method: str, kl: float, ridge: float | None, grid: bool) -> str:
    """A method's name in the tables: with its ε and ridge when the run sweeps them."""
    return f"{method} ε={kl:g} ridge={ridge:g}" if grid and method != "GPS" else method


def seed_statistics(values, level: float = LEVEL, resamples: int = BOOTSTRAP, seed: int = 0) -> dict:
    """Mean, median and geometric mean of per-seed values, each with its percentile-bootstrap
    interval (``level`` coverage; ``resamples`` resamples of the seeds, fixed stream). A seed whose
    value is ∞ (a learner that diverged before its first evaluation) makes the mean and the
    geometric mean ∞; the median stays finite while fewer than half are."""
    v = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, (resamples, v.size))
    lo, hi = 100 * (1 - level) / 2, 100 * (1 + level) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.log(v)
        stats = {"mean": (np.mean, v), "median": (np.median, v), "geomean": (lambda a, axis=None: np.exp(np.mean(a, axis=axis)), logs)}
        out = {"n": int(v.size), "level": level}
        for name, (f, a) in stats.items():
            boot = f(a[idx], axis=1)
            out[name] = float(f(a))
            out[f"{name}_ci"] = [float(np.percentile(boot, lo)), float(np.percentile(boot, hi))]
    return out


def mean_difference(a, b, level: float = LEVEL, resamples: int = BOOTSTRAP, seed: int = 0) -> dict:
    """``mean(a) − mean(b)`` over seeds (unpaired: the two methods' seeds are independent runs) with
    its bootstrap interval, and the fraction of (a, b) seed pairs where a is lower."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    rng = np.random.default_rng(seed)
    ia, ib = rng.integers(0, a.size, (resamples, a.size)), rng.integers(0, b.size, (resamples, b.size))
    with np.errstate(invalid="ignore"):
        boot = a[ia].mean(axis=1) - b[ib].mean(axis=1)
        lo, hi = 100 * (1 - level) / 2, 100 * (1 + level) / 2
        return {"mean_difference": float(a.mean() - b.mean()),
                "ci": [float(np.nanpercentile(boot, lo)), float(np.nanpercentile(boot, hi))],
                "fraction_lower": float(np.mean(a[:, None] < b[None, :]))}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--M", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--rollouts", type=int, default=3000)
    parser.add_argument("--eval", type=int, default=10)
    parser.add_argument("--eval-every", type=int, default=200)
    parser.add_argument("--kl", type=float, nargs="+", default=[0.1],
                        help="MOTO's KL bound ε; several values: every MOTO method runs with each (× --ridge)")
    parser.add_argument("--ridge", type=float, nargs="+", default=None,
                        help="MOTO's ridge on the Q fit (default: MOTOOptions' 1e-6); several values: a grid with --kl")
    parser.add_argument("--protocol", choices=sorted(moto.PROTOCOLS), default="crocas",
                        help="the task variant and MOTO options (moto.PROTOCOLS; 'paper': no terminal cost, wrapped "
                             "angles, no sample reuse; 'paper-reuse': the paper's task with sample reuse)")
    parser.add_argument("--double-limits", type=float, nargs="+", default=[10.0],
                        help="torque limits of the double-link runs (the paper's Fig. 1b: 25, Fig. 1c: 10)")
    parser.add_argument("--beta0", type=float, default=0.1)
    parser.add_argument("--gps-kl", type=float, default=0.1)
    parser.add_argument("--moto-std", type=float, default=None, help="MOTO's initial exploration (default: the task's moto_init_std)")
    parser.add_argument("--gps-std", type=float, default=None, help="GPS's initial exploration (default: the task's init_std)")
    parser.add_argument("--quad", action="store_true", help="also the quad-link (M = 20)")
    parser.add_argument("--ablations", action="store_true", help="−EC, −IS, −DP on the double link, M = 20")
    parser.add_argument("--extra-seeds", type=int, default=2, help="seeds of the quad-link runs and the ablations")
    parser.add_argument("--extra-rollouts", type=int, default=1000, help="budget of the quad-link runs and the ablations")
    parser.add_argument("--methods", nargs="+", default=["MOTO", "MOTO concave", "GPS"],
                        help="methods of the MOTO-vs-GPS runs (the ablations are always MOTO -EC/-IS/-DP)")
    parser.add_argument("--ddp-starts", type=int, default=32, help="random warm starts of the DDP reference")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--runs", type=Path, default=RESULTS / "moto_runs")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--name", default="moto_swingup", help="stem of the result files (JSON, PNG)")
    parser.add_argument("--reuse", type=int, default=None,
                        help="MOTO's reuse_iterations K (1: no sample reuse, the paper's M = 200/400 setting; "
                             "default: MOTOOptions' 5). GPS always fits on the current iteration's samples")
    parser.add_argument("--quad-limits", type=float, nargs="+", default=[25.0],
                        help="torque limits of the quad-link runs (the paper also runs a reduced one)")
    parser.add_argument("--quad-M", type=int, nargs="+", default=[20], help="rollouts per iteration on the quad link")
    parser.add_argument("--finished-only", action="store_true",
                        help="report the requested runs that are finished (in --runs) and run nothing; the JSON lists the "
                             "configurations left out and how many seeds each misses")
    parser.add_argument("--schedule-from", type=int, default=None, metavar="M0",
                        help="the paper's M sweep (Fig. 2c): at M rollouts per iteration MOTO runs with the decay "
                             "γ^(M/M0) and the entropy reduction β₀·M/M0, the schedules of M0 per rollout")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.methods) - set(VARIANTS) - {"GPS"})
    if unknown:
        parser.error(f"--methods: expected some of {sorted(VARIANTS) + ['GPS']}, got {unknown}")
    args.runs.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)

    base = {"rollouts": args.rollouts, "eval": args.eval, "eval_every": args.eval_every, "beta0": args.beta0}
    if args.protocol != "crocas":
        base["protocol"] = args.protocol
    specs = []
    extra = {**base, "rollouts": args.extra_rollouts}
    doubles = [task_name("double", limit, 10.0) for limit in args.double_limits]
    quads = [task_name("quad", limit, 25.0) for limit in args.quad_limits] if args.quad else []
    sus = {t: make_task(t, args.protocol) for t in doubles + quads + (["double"] if args.ablations else [])}
    stds = {t: (su.moto_init_std if args.moto_std is None else args.moto_std,
                su.init_std if args.gps_std is None else args.gps_std) for t, su in sus.items()}
    ridges = [None] if args.ridge is None else args.ridge
    grid = len(args.kl) > 1 or len(ridges) > 1
    proto = moto.protocol(args.protocol).moto

    def spec(b: dict, task: str, method: str, M: int, seed: int, kl: float = args.kl[0], ridge: float | None = None) -> dict:
        if method == "GPS":
            return {**b, "task": task, "method": "GPS", "M": M, "seed": seed, "kl": args.gps_kl, "std": stds[task][1]}
        options = {**proto, **VARIANTS[method]}
        if args.reuse is not None:
            options["reuse_iterations"] = args.reuse
        if ridge is not None:
            options["ridge"] = ridge
        beta0 = _beta0(method, args.beta0)
        if args.schedule_from is not None:
            scale = M / args.schedule_from
            options = {**options, "decay": MOTOOptions.decay**scale}
            beta0 *= scale
        return {**b, "task": task, "method": method, "label": label(method, kl, MOTOOptions.ridge if ridge is None else ridge, grid),
                "M": M, "seed": seed, "kl": kl, "std": stds[task][0], "beta0": beta0, "options": options}

    def specs_of(b: dict, task: str, method: str, M: int, seed: int) -> list:
        if method == "GPS":
            return [spec(b, task, method, M, seed)]
        return [spec(b, task, method, M, seed, kl, ridge) for kl in args.kl for ridge in ridges]

    for task, Ms, seeds, b in [(t, args.M, args.seeds, base) for t in doubles] + [(t, args.quad_M, args.extra_seeds, extra)
                                                                                  for t in quads]:
        specs += [s for M in Ms for seed in range(seeds) for method in args.methods for s in specs_of(b, task, method, M, seed)]
    if args.ablations:  # compared with the full MOTO M = 20 runs over the same first rollouts
        specs += [s for method in ABLATIONS for seed in range(args.extra_seeds) for s in specs_of(extra, "double", method, 20, seed)]
    todo = [s for s in specs if not _finished(args.runs / f"{run_key(s)}.json", s)]
    not_run: dict[str, int] = {}   # --finished-only: configuration -> seeds left out
    if args.finished_only:
        for s in todo:
            key = f"{s['task']} {s.get('label', s['method'])} M={s['M']}"
            not_run[key] = not_run.get(key, 0) + 1
        specs, todo = [s for s in specs if s not in todo], []
        if not specs:
            parser.error("--finished-only: none of the requested runs is finished")
    with mp.get_context("fork").Pool(args.workers) as pool:
        for res in tqdm(pool.imap_unordered(one_run, todo), total=len(todo), desc="runs"):
            (args.runs / f"{run_key(res)}.json").write_text(json.dumps(res))
    # labelled as this invocation names them (a run saved by one without a grid has no ε/ridge in its label)
    runs = [{**json.loads((args.runs / f"{run_key(s)}.json").read_text()), "label": s.get("label", s["method"])} for s in specs]

    refs = {task: ddp_reference(sus[task], args.eval, args.ddp_starts) for task in dict.fromkeys(s["task"] for s in specs)}
    for task, ref in refs.items():  # FDDP from the learners' final controls sometimes finds a better optimum
        local = [r["local_ddp"]["cost"] for r in runs if r["task"] == task and np.isfinite(r["local_ddp"]["cost"])]
        ref["lowest_local_optimum"] = float(min(local)) if local else None
    summary = {}
    for r in runs:
        key = f"{r['task']} {r.get('label', r['method'])} M={r['M']}"
        summary.setdefault(key, {"runs": []})["runs"].append(r)
    table = {}
    for key, entry in summary.items():
        rs = entry["runs"]
        first = [next((c["rollouts"] for c in r["curve"] if c["success"]), None) for r in rs]
        final = [r["curve"][-1]["mean_cost"] for r in rs]
        at_extra = [max((c for c in r["curve"] if c["rollouts"] <= args.extra_rollouts), key=lambda c: c["rollouts"])["mean_cost"]
                    for r in rs]
        ref = refs[rs[0]["task"]]["cost"]
        table[key] = {"seeds": len(rs), "rollouts": rs[0]["rollouts"], "final_cost_median": float(np.median(final)),
                      f"cost_at_{args.extra_rollouts}_median": float(np.median(at_extra)),
                      "final_cost_over_ddp_median": float(np.median(final) / ref),
                      "final_success_rate": float(np.mean([r["curve"][-1]["success"] for r in rs])),
                      "first_success_rollouts": first,
                      # over all seeds, a seed that never swings up counting as ∞ (None: most never do)
                      "median_first_success": _median_or_none([np.inf if f is None else f for f in first]),
                      "seeds_swung_up": sum(f is not None for f in first),
                      # the final policy's mean rollout from the mean initial state over the optimum
                      # FDDP reaches from its controls (convergence within the policy's own basin)
                      "final_over_local_ddp_median": float(np.median([r["local_ddp"]["start_cost"] / r["local_ddp"]["cost"]
                                                                      for r in rs])),
                      "local_ddp_over_ddp_median": float(np.median([r["local_ddp"]["cost"] for r in rs]) / ref),
                      "time_s_median": float(np.median([r["time_s"] for r in rs])),
                      "errors": [r["error"] for r in rs if r.get("error")],
                      # the paper's statistic is the mean over runs; its median and geometric mean beside it
                      "final_cost": seed_statistics(final), f"cost_at_{args.extra_rollouts}": seed_statistics(at_extra),
                      "final_costs": final}
    comparisons = {}
    for key, entry in table.items():  # every MOTO configuration against GPS on the same task and M
        task, M = key.split()[0], key.split()[-1]
        gps = table.get(f"{task} GPS {M}")
        if gps is not None and key != f"{task} GPS {M}":
            comparisons[key] = {"against": f"{task} GPS {M}", **mean_difference(entry["final_costs"], gps["final_costs"])}
    best = {}
    for key, entry in table.items():  # the best (lowest mean final cost) configuration of each method per task and M
        task, M, method = key.split()[0], key.split()[-1], " ".join(key.split()[1:-1]).split(" ε=")[0]
        slot = f"{task} {method} {M}"
        if slot not in best or entry["final_cost"]["mean"] < table[best[slot]]["final_cost"]["mean"]:
            best[slot] = key
    report = {"benchmark": "moto_swingup", "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
              "ddp_reference": refs, "summary": table, "against_gps": comparisons, "best": best, "not_run": not_run,
              "curves": {k: [r["curve"] for r in v["runs"]] for k, v in summary.items()}}
    (args.out / f"{args.name}.json").write_text(json.dumps(report, indent=1))
    budgets = sorted({r["rollouts"] for r in runs})
    print(f"\nswing-up, {' / '.join(map(str, budgets))} learning rollouts per run, evaluation on {args.eval} noise-free episodes")
    print("DDP optimum: " + ", ".join(f"{t}: {r['cost']:.4f} (success {r['success']}); as a feedback policy on the "
                                      f"evaluation episodes {r['policy_cost']:.4f} (success {r['policy_success']}); "
                                      f"median over its {len(r['start_costs'])} random starts {r['start_cost_median']:.4f}"
                                      for t, r in refs.items()))
    print("lowest optimum FDDP found from the learners' final controls: " + ", ".join(
        f"{t}: {r['lowest_local_optimum']:.4f}" for t, r in refs.items() if r["lowest_local_optimum"] is not None))
    print("/local: the final policy from the mean start over the optimum FDDP reaches from its controls; "
          "local/DDP: that local optimum over the DDP optimum (medians over seeds)")
    at = f"cost@{args.extra_rollouts}"
    print(f"{'task method M':<26}{'seeds':>6}{'rollouts':>9}{at:>11}{'final cost':>12}{'/DDP':>9}{'success':>9}"
          f"{'swung up':>10}{'1st success (median)':>22}{'/local':>8}{'local/DDP':>10}")
    for key, s in table.items():
        fs = "never" if s["median_first_success"] is None else f"{s['median_first_success']:.0f}"
        print(f"{key:<26}{s['seeds']:>6}{s['rollouts']:>9}{s[f'cost_at_{args.extra_rollouts}_median']:>11.3f}"
              f"{s['final_cost_median']:>12.4f}{s['final_cost_over_ddp_median']:>9.1f}"
              f"{100 * s['final_success_rate']:>8.0f}%{s['seeds_swung_up']:>7}/{s['seeds']:<2}{fs:>22}"
              f"{s['final_over_local_ddp_median']:>8.2f}{s['local_ddp_over_ddp_median']:>10.2f}")
    pct = int(100 * LEVEL)
    print(f"\nfinal cost over seeds: mean, median, geometric mean [{pct} % bootstrap intervals]")
    for key, s in table.items():
        f = s["final_cost"]
        print(f"{key:<40}" + "".join(f"{name} {f[name]:.3g} [{f[name + '_ci'][0]:.3g}, {f[name + '_ci'][1]:.3g}]   "
                                     for name in ("mean", "median", "geomean")))
    if comparisons:
        print(f"\nmean final cost minus GPS's on the same task and M [{pct} % bootstrap interval], fraction of seed pairs lower")
        for key, c in comparisons.items():
            print(f"{key:<40}{c['mean_difference']:+.3g} [{c['ci'][0]:+.3g}, {c['ci'][1]:+.3g}]   {c['fraction_lower']:.2f}")
    if any(" ε=" in k for k in table):
        print("\nbest configuration per method and M (lowest mean final cost): "
              + "; ".join(f"{slot}: {key.split(' ε=')[1].rsplit(' M=', 1)[0] if ' ε=' in key else key}"
                          for slot, key in best.items()))
    _plot(args.out / f"{args.name}.png", summary, refs)


def _finished(path: Path, spec: dict) -> bool:
    """A run saved with this spec's options and everything the table needs (older files are re-run)."""
    if not path.exists():
        return False
    saved = json.loads(path.read_text())
    return "local_ddp" in saved and saved.get("options") == spec.get("options")


def _median_or_none(values: list[float]) -> float | None:
    m = float(np.median(values))
    return m if np.isfinite(m) else None


def _other_variant(method: str) -> bool:
    """A MOTO variant outside the main, ablation and oracle panels (update rules, floors, windows, …)."""
    return method not in ("MOTO", "MOTO concave", "GPS", *ABLATIONS) and "oracle" not in method


def _plot(path: Path, summary: dict, refs: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = any(" ε=" in k for k in summary)  # an ε × ridge sweep: one panel per task and M, every configuration in it
    tasks_m = list(dict.fromkeys((k.split()[0], k.split()[-1]) for k in summary))

    def in_panel(name: str, key: str) -> bool:
        task, method = key.split()[0], " ".join(key.split()[1:-1])
        if grid:
            return (task, key.split()[-1]) == tuple(name.split("|"))
        if name == "double":
            return task.startswith("double") and method in ("MOTO", "MOTO concave", "GPS")
        if name == "double_oracle":
            return task.startswith("double") and (method in ("MOTO", "GPS") or "oracle" in method) and key.endswith("M=20")
        if name == "double_abl":
            return task.startswith("double") and method in ("MOTO", *ABLATIONS) and key.endswith("M=20")
        if name == "double_variants":
            return task.startswith("double") and (method in ("MOTO", "GPS") or _other_variant(method))
        return task.startswith("quad")

    if grid:
        panels = [(f"{t}|{m}", f"{t} {m}: ε × ridge") for t, m in tasks_m]
    else:
        panels = [("double", "double link: MOTO vs GPS"), ("double_variants", "double link: MOTO variants"),
                  ("double_abl", "double link M=20: ablations"), ("double_oracle", "double link M=20: oracle Q / ρ"),
                  ("quad", "quad link")]
        methods = [" ".join(k.split()[1:-1]) for k in summary]
        panels = [(n, t) for n, t in panels if any(in_panel(n, k) for k in summary)  # only panels with runs; the
                  and (n != "double_abl" or any(" -" in k for k in summary))          # ablations' only with ablations,
                  and (n != "double_oracle" or any("oracle" in k for k in summary))   # the oracles' only with oracles,
                  and (n != "double_variants" or any(map(_other_variant, methods)))]  # the variants' only with variants
    fig, ax = plt.subplots(2, len(panels), figsize=(16 * len(panels) / 3 + 1, 8), squeeze=False)
    tasks = list(dict.fromkeys(k.split()[0] for k in summary))
    for col, (name, title) in enumerate(panels):
        keys = [k for k in summary if in_panel(name, k)]
        top = []
        for i, key in enumerate(keys):
            entry = summary[key]
            styles = ("-", "--", ":")[tasks.index(key.split()[0]) % 3]   # one line style per task, one colour per method
            color = "k" if " GPS " in f" {key} " else (plt.cm.tab10 if len(keys) <= 10 else plt.cm.tab20)(i % 20)
            curves = entry["runs"]
            # a learner that diverged keeps its last policy (what the tables count): its last point carried forward
            longest = max(curves, key=lambda r: len(r["curve"]))["curve"]
            x = [c["rollouts"] for c in longest]

            def padded(field: str) -> np.ndarray:
                return np.array([[c[field] for c in r["curve"]] + [r["curve"][-1][field]] * (len(x) - len(r["curve"]))
                                 for r in curves], dtype=float)

            cost, succ = padded("mean_cost"), padded("success")
            # the mean over seeds (the paper's curves) with its bootstrap band, the median dotted
            band = np.array([seed_statistics(c, resamples=1000)["mean_ci"] for c in cost.T])
            line, = ax[0, col].semilogy(x, cost.mean(axis=0), styles, label=key, color=color)
            median = np.median(cost, axis=0)
            ax[0, col].semilogy(x, median, ls=":", lw=0.8, color=line.get_color())
            ax[0, col].fill_between(x, band[:, 0], band[:, 1], color=line.get_color(), alpha=0.15)
            ax[1, col].plot(x, succ.mean(axis=0), styles, color=line.get_color(), label=key)
            top.append(np.nanmax(np.where(np.isfinite(median), median, np.nan)))
        if top and np.isfinite(np.nanmax(top)):   # a mean made astronomical by one diverged seed runs off the top
            ax[0, col].set_ylim(top=1e3 * np.nanmax(top))
        floor = [ref["cost"] for ref in refs.values() if ref["cost"] > 0]
        if floor:   # a band reaching towards 0 would stretch the log axis over decades nobody reads
            ax[0, col].set_ylim(bottom=0.3 * min(floor))
        for t, ref in refs.items():
            if (t == name.split("|")[0]) if grid else (t.startswith("quad") == (name == "quad")):
                ax[0, col].axhline(ref["cost"], color="k", ls="--", lw=0.8, label=f"DDP optimum ({t})")
        ax[0, col].set_title(title)
        ax[0, col].set_ylabel(f"evaluation cost (mean, {int(100 * LEVEL)} % band; median dotted)")
        ax[1, col].set_ylabel("fraction of seeds with full success")
        ax[1, col].set_xlabel("learning rollouts")
        ax[0, col].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
