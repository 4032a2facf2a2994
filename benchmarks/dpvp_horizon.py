"""∂PVP's learned value as a proxy for a longer preview horizon (paper App. A.3, made quantitative).

Per system (unicycle, cart-pole, Panda reaching): ∂PVP learns Vⁿ from ``--iterations`` iterations of
``--samples`` OCPs of horizon ``--train-T`` (checkpointed in ``--ckpt/<system>``, a re-run resumes).
Then, from ``--starts`` held-out starts (another random stream of the task's sampler; the Panda's at
rest), closed-loop MPC for ``--steps`` control steps at every preview horizon T of ``--horizons`` with
three terminal costs:

- ``none``: no terminal cost (the horizon alone);
- ``hand``: the terminal cost a user writes by hand (the classical examples' terminal weights, the
  Panda's reaching terminal: :attr:`~crocas.learned_terminal.DPVPTask.hand_terminal`);
- ``learned``: the learned Vⁿ (Gauss-Newton terminal).

The first OCP is solved to convergence (from the task's default warm start) before the loop starts;
every MPC step then runs at most ``--maxiter`` FDDP iterations (default 3) from the previous solution
shifted by one node. The plant is the OCP's own dynamics.

Criterion (the same for every controller): the closed-loop running cost of the ``--steps`` steps
plus the optimal cost-to-go of the reached state over the remaining ``--long − steps`` nodes (FDDP,
the task's own terminal), against the open-loop optimum over ``--long`` nodes from the start —
excess = closed-loop / optimum − 1 (median over the starts). The optimum is the best FDDP solution
from the task's reference warm starts and from the best closed loop of that start followed by its
cost-to-go solution, so no controller can beat it. ``--long``: 1000 nodes for the classical
systems; for the Panda 400 (FDDP on 7 DoF × 400 nodes from 50 starts and 750 tails is what fits in the
benchmark's time; its running cost does not vanish at rest — the state regularisation stays — so
the optimum grows with ``--long`` and dilutes relative excesses; the table states the absolute ones
too). Solve time per MPC step: median over every step of every start.

Closed loops, costs-to-go and optima are saved in ``--ckpt/<system>`` as they are computed (a
re-run with the same settings reloads them).

The value extension is measured directly too: Vⁿ against ``V(x, n·T)`` (the running cost over n·T nodes without
terminal, what the induction says Vⁿ approximates) on ``--extension-states`` held-out states, per iteration n; and
where the learned value is used: at the final states x_T of the learned-terminal OCPs from as many held-out starts,
Vⁿ(x_T) against V(x_T, n·T) (an OCP that steers to where the network underestimates shows a ratio far below 1).
``--value-net key=value …``: the value network (``ResidualValueNet``: activation, residual_dim, hidden);
``--velocity v``, ``--margin m``: the Panda's start distribution for training (the held-out starts stay the
default's); ``--samples``, ``--th-stop`` (the MPC steps'); each in a
checkpoint folder of its own.
``--augment f``: ∂PVP's data augmentation (``DPVP(augment=f)``: from iteration 2 on, a fraction f of each
iteration's starts are states the previous OCPs reached; checkpointed in ``<system>_augment<f>_<from>``; the
closed loops without the learned value are shared with the plain run's folder); ``--augment-targets long``: their
targets from the n·T-node OCPs without terminal instead of the T-node OCPs with Vⁿ⁻¹ (``…_long``); ``--refine R``:
R on-policy refinement rounds per iteration (``DPVP(refine=R)``, ``…_refineR``); ``--seed s``: ``…_seed<s>``.

Run:  python benchmarks/dpvp_horizon.py [--systems unicycle cartpole panda] [--starts 50] [--augment 0.5]
      python benchmarks/dpvp_horizon.py --merge a.json b.json --name dpvp_horizon   (one table and plot)
Writes dpvp_horizon.json and dpvp_horizon.png (excess and time per step against T; closed-loop
trajectories of one start, learned vs no terminal) and prints a table and the targets.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import platform
import time
import zipfile
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from crocas import learned_terminal as lt
from crocas import ocp

RESULTS = Path(__file__).resolve().parent / "results"

#: per system: task keywords, ∂PVP iterations and OCPs per iteration, closed-loop steps, long horizon
SYSTEMS = {
    "unicycle": {"task": {"dt": 0.1}, "iterations": 5, "samples": 200, "steps": 60, "long": 1000, "codegen": False},
    "cartpole": {"task": {"dt": 0.03}, "iterations": 5, "samples": 200, "steps": 100, "long": 1000, "codegen": False},
    "panda": {"task": {"dt": 0.03}, "iterations": 8, "samples": 150, "steps": 100, "long": 400, "codegen": True},
}
TERMINALS = ("none", "hand", "learned")
#: FDDP iterations of the full solves (first MPC step, costs-to-go, optima)
FULL_SOLVE = 500
#: th_stop of the costs-to-go and optima: the expected improvement left is below 1e-7 (absolute),
#: negligible against the costs compared (the default 1e-9 costs hundreds of iterations on the
#: unicycle's sideways offsets for nothing visible)
REFERENCE_TH_STOP = 1e-7


def _terminal(kind: str, task: lt.DPVPTask, loop: lt.DPVP) -> ocp.ActionModelAbstract:
    state = task.default_terminal.state
    if kind == "none":
        return lt.zero_terminal(state)
    if kind == "hand":
        return task.hand_terminal
    return loop.terminal()


def closed_loop(task: lt.DPVPTask, solver: ocp.SolverDDP, x0: np.ndarray, steps: int, maxiter: int,
                th_stop: float | None = None) -> dict:
    """``steps`` MPC steps from ``x0`` on ``solver``'s problem, the plant being the running model.
    The first OCP is solved to convergence before the loop starts (as a controller is started in
    practice); every step then gets ``maxiter`` iterations from the shifted previous solution, stopping earlier
    below ``th_stop`` (default: the solver's own, Crocoddyl's 1e-9)."""
    problem = solver.problem
    problem.x0 = x0
    xs0, us0 = task.default_warm_start(problem) if task.default_warm_start else (None, None)
    full = solver.options
    first = solver.solve(xs0, us0, maxiter=FULL_SOLVE)
    if th_stop is not None:
        solver.options = dataclasses.replace(full, th_stop=th_stop)
    mpc = ocp.MPC(problem, solver, maxiter=maxiter, xs_init=first.xs, us_init=first.us)
    plant = ocp.ShootingProblem(x0, [problem.running_models[0]], lt.zero_terminal(problem.state))
    xs, us = [np.asarray(x0, dtype=float)], []
    for _ in range(steps):
        u = mpc.step(xs[-1])
        plant.x0 = xs[-1]
        xs.append(np.asarray(plant.rollout([u])[1], dtype=float))
        us.append(u)
    solver.options = full
    return {"xs": np.array(xs), "us": np.array(us), "solve_times": np.array(mpc.solve_times),
            "iterations": np.array([r.iterations for r in mpc.results]),
            "failed_steps": int(sum(not _usable(r) for r in mpc.results))}


RUN_FIELDS = ("xs", "us", "solve_times", "iterations", "failed_steps")
TAIL_FIELDS = ("cost", "xs", "us")


def _save(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` atomically (a re-run of the study reloads it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part.npz")
    np.savez(part, **arrays)
    os.replace(part, path)


def _load(path: Path, fields: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The arrays saved at ``path``; ``None`` if absent or unreadable (then recomputed)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in fields}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
        print(f"{path.name}: unreadable ({type(e).__name__}: {e}); recomputing it")
        return None


def _cached_runs(path: Path, compute) -> list[dict]:
    """Closed loops: loaded from ``path``, or ``compute()``-d and saved there."""
    a = _load(path, RUN_FIELDS)
    if a is not None:
        return [{k: (int(a[k][i]) if k == "failed_steps" else a[k][i]) for k in RUN_FIELDS} for i in range(len(a["xs"]))]
    runs = compute()
    _save(path, {f: np.stack([np.asarray(r[f]) for r in runs]) for f in RUN_FIELDS})
    return runs


def _cached_tails(path: Path, compute) -> list[dict | None]:
    """Costs-to-go (``{"cost", "xs", "us"}``, ``None`` where FDDP failed): loaded from ``path``, or
    ``compute()``-d (a list of SolveResult | None) and saved there (NaN rows for the failed)."""
    a = _load(path, TAIL_FIELDS)
    if a is not None:
        return [None if not np.isfinite(a["cost"][i]) else {k: a[k][i] for k in TAIL_FIELDS} for i in range(len(a["cost"]))]
    results = compute()
    shape = next(({"xs": np.shape(r.xs), "us": np.shape(r.us)} for r in results if r is not None), None)
    tails = [None if r is None else {"cost": r.cost, "xs": np.asarray(r.xs), "us": np.asarray(r.us)} for r in results]
    if shape is not None:
        _save(path, {"cost": np.array([np.nan if t is None else t["cost"] for t in tails]),
                     **{k: np.stack([np.full(shape[k], np.nan) if t is None else t[k] for t in tails]) for k in ("xs", "us")}})
    return tails


def _usable(res: ocp.SolveResult) -> bool:
    return res.status in (ocp.SolverStatus.CONVERGED, ocp.SolverStatus.MAX_ITER) and bool(np.isfinite(res.cost))


def best_solve(task: lt.DPVPTask, solver: ocp.SolverDDP, x0: np.ndarray, warm: tuple = ()) -> ocp.SolveResult | None:
    """:meth:`~crocas.learned_terminal.DPVPTask.best_solution` from ``x0`` over the task's reference
    warm starts, the ``(xs, us)`` in ``warm`` and, for the classical systems, the infeasible guess
    jumping to their goal, the origin."""
    problem = solver.problem
    warm = list(warm)
    if task.default_warm_start is None:   # the classical systems' goal is the origin: a guess going straight there
        warm.append(([x0] + [problem.state.zero()] * problem.T, [np.zeros(problem.nu)] * problem.T))
    return task.best_solution(solver, x0, warm, maxiter=FULL_SOLVE)


def values_without_terminal(task: lt.DPVPTask, X: np.ndarray, horizon: int, codegen: bool) -> np.ndarray:
    """``V(x, horizon)`` (M,) at the rows of ``X``: the running cost over ``horizon`` nodes without terminal, FDDP's
    :func:`best_solve` (inf where none is usable) — what ∂PVP's induction says Vⁿ approximates at n·T nodes."""
    zero = lt.zero_terminal(task.default_terminal.state)
    solver = ocp.SolverFDDP(task.reference_problem(X[0], horizon, zero), codegen=codegen, th_stop=REFERENCE_TH_STOP)
    out = []
    for x0 in tqdm(X, desc=f"V(x, {horizon})", leave=False):
        best = best_solve(task, solver, x0)
        out.append(np.inf if best is None else best.cost)
    return np.array(out)


def _ratio_summary(V_hat: np.ndarray, V_ref: np.ndarray) -> dict:
    """Medians of both and the median and quartiles of ``V_hat / V_ref`` where both are finite."""
    ok = np.isfinite(V_ref) & np.isfinite(V_hat)
    ratio = V_hat[ok] / V_ref[ok]
    return {"V_hat_median": float(np.median(V_hat[ok])), "V_ref_median": float(np.median(V_ref[ok])),
            "ratio_median": float(np.median(ratio)), "ratio_q25": float(np.quantile(ratio, 0.25)),
            "ratio_q75": float(np.quantile(ratio, 0.75)), "rel_error_median": float(np.median(np.abs(ratio - 1.0)))}


def value_extension(task: lt.DPVPTask, loop: lt.DPVP, X: np.ndarray, folder: Path, codegen: bool) -> list[dict]:
    """Vⁿ against ``V(x, n·T)`` (:func:`values_without_terminal`) at the held-out states ``X``, for every iteration n
    of ``loop``; the references are cached."""
    T, rows = loop.T, []
    for n in range(1, loop.iteration + 1):
        key = hashlib.sha256(json.dumps([X.tolist(), n * T]).encode()).hexdigest()[:12]
        path = folder.parent / f"{folder.name}_values" / f"V_{n * T}_{key}.npz"   # shared by the augmented and plain loops
        cached = _load(path, ("V",))
        if cached is None:
            cached = {"V": values_without_terminal(task, X, n * T, codegen)}
            _save(path, cached)
        V_ref = cached["V"]
        net = loop.networks_at(n)[0]
        with torch.no_grad():
            V_hat = net(torch.as_tensor(X, dtype=torch.float64)).numpy()
        rows.append({"n": n, "horizon": n * T, **_ratio_summary(V_hat, V_ref),
                     "references_failed": int((~np.isfinite(V_ref)).sum())})
    return rows


def terminal_states(task: lt.DPVPTask, loop: lt.DPVP, X: np.ndarray, folder: Path, codegen: bool) -> dict:
    """Where the learned value is used: the OCP of horizon T with the last Vⁿ as terminal, solved from the held-out
    starts ``X`` — at its final state x_T, Vⁿ(x_T) against the value it stands for there, ``V(x_T, n·T)`` (no
    terminal), and the fastest joint velocity |v_T| (a multibody state's; NaN otherwise). A ratio far below 1 is
    the OCP steering to where the network underestimates (cached in ``folder``)."""
    n, T = loop.iteration, loop.T
    key = hashlib.sha256(json.dumps([X.tolist(), n, T]).encode()).hexdigest()[:12]
    path = folder / f"terminal_states_{key}.npz"
    cached = _load(path, ("V_hat", "V_ref", "v_max"))
    if cached is None:
        short = ocp.SolverFDDP(task.reference_problem(X[0], T, loop.terminal()), codegen=codegen)
        xT = []
        for x0 in tqdm(X, desc="x_T of the learned-terminal OCPs", leave=False):
            best = best_solve(task, short, x0)
            xT.append(np.full(X.shape[1], np.nan) if best is None else np.asarray(best.xs[-1]))
        xT = np.array(xT)
        ok = np.all(np.isfinite(xT), axis=1)
        V_ref = np.full(len(X), np.nan)
        if ok.any():
            V_ref[ok] = values_without_terminal(task, xT[ok], n * T, codegen)
        V_hat = np.where(ok, loop.value(np.where(ok[:, None], xT, X)), np.nan)
        nv = getattr(task.default_terminal.state, "nv", None)
        cached = {"V_hat": V_hat, "V_ref": V_ref, "v_max": np.abs(xT[:, -nv:]).max(axis=1) if nv else np.full(len(X), np.nan)}
        _save(path, cached)
    ok = np.isfinite(cached["V_ref"]) & np.isfinite(cached["V_hat"])
    return {"n": n, "horizon": n * T, "states": int(ok.sum()), **_ratio_summary(cached["V_hat"], cached["V_ref"]),
            "v_max_median": float(np.median(cached["v_max"][ok]))}


def study(name: str, args) -> dict:
    cfg = SYSTEMS[name]
    sampler = {k: v for k, v in (("velocity", args.velocity), ("margin", args.margin)) if v is not None} if name == "panda" else {}
    task = lt.TASKS[name](horizon=args.train_T, **cfg["task"], **sampler)
    # the held-out starts of every variant: the default task's (another start distribution trains the loop only)
    default = lt.TASKS[name](horizon=args.train_T, **cfg["task"]) if sampler else task
    value_net = _value_net(args.value_net)
    suffix = ("".join(f"_{k[0]}{v:g}" for k, v in sampler.items())
              + ("" if not args.augment else f"_augment{args.augment:g}_{args.augment_from}"
                 + ("" if args.augment_targets == "bellman" else f"_{args.augment_targets}"))
              + "".join(f"_{k}{'x'.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in sorted(value_net.items()))
              + ("" if args.samples in (None, cfg["samples"]) else f"_n{args.samples}")
              + ("" if not args.refine else f"_refine{args.refine}")
              + ("" if args.seed == 0 else f"_seed{args.seed}"))
    loop = task.loop(args.ckpt / (name + suffix), samples_per_iter=args.samples or cfg["samples"], seed=args.seed,
                     augment=args.augment, augment_from=args.augment_from, augment_targets=args.augment_targets,
                     refine=args.refine, **({"value_net": value_net} if value_net else {}))
    t0 = time.perf_counter()
    history = loop.run(args.iterations or cfg["iterations"])
    train_wall = sum(h["solve_time"] + h["train_time"] for h in history)
    starts = default.sample_x0(np.random.default_rng([args.seed, 31337]), args.starts)
    if name == "panda":
        starts[:, task.default_terminal.state.nq:] = 0.0   # reaching starts at rest
    steps, long = args.steps or cfg["steps"], args.long or cfg["long"]
    codegen = cfg["codegen"]
    # closed loops and costs-to-go are kept per (system, T, terminal, settings): a re-run after an
    # interruption only redoes what is missing
    folder = args.ckpt / (name + suffix)
    extension = value_extension(task, loop, loop.validation_x0[: args.extension_states], args.ckpt / name, codegen)
    at_terminal = terminal_states(task, loop, starts[: args.extension_states], folder, codegen)
    settings = hashlib.sha256(json.dumps([starts.tolist(), steps, args.maxiter, len(history), args.seed]
                                         + ([] if args.th_stop is None else [args.th_stop])).encode()).hexdigest()[:12]
    runs = {}
    for T in args.horizons:
        for kind in TERMINALS:
            def compute(T=T, kind=kind) -> list[dict]:
                solver = ocp.SolverFDDP(task.reference_problem(starts[0], T, _terminal(kind, task, loop)), codegen=codegen)
                return [closed_loop(task, solver, x0, steps, args.maxiter, args.th_stop)
                        for x0 in tqdm(starts, desc=f"{name}: MPC T = {T}, {kind} terminal", leave=False)]

            # the closed loops without the learned value do not depend on the loop's options: shared with the plain run
            where = folder if kind == "learned" else args.ckpt / name
            runs[(T, kind)] = _cached_runs(where / f"closed_loop_T{T}_{kind}_{settings}.npz", compute)
    # every controller's criterion: running cost of its closed loop (a problem without terminal cost)
    # + the optimal cost-to-go of where it ended
    prefix_problem = task.reference_problem(starts[0], steps, lt.zero_terminal(task.default_terminal.state))
    tail_solver = ocp.SolverFDDP(task.reference_problem(starts[0], long - steps), codegen=codegen, th_stop=REFERENCE_TH_STOP)
    totals, tails = {}, {}
    for key, rs in tqdm(runs.items(), desc=f"{name}: costs-to-go over {long - steps} nodes", leave=False):
        tails[key] = _cached_tails((folder if key[1] == "learned" else args.ckpt / name) / f"tail_T{key[0]}_{key[1]}_{settings}_{long}.npz",
                                   lambda rs=rs: [best_solve(task, tail_solver, r["xs"][-1]) for r in rs])
        totals[key] = np.array([prefix_problem.calc(r["xs"], r["us"]) + (t["cost"] if t is not None else np.inf)
                                for r, t in zip(rs, tails[key])])
    # the optimum over `long` nodes: FDDP from the reference warm starts and from the best closed loop + its tail
    path = folder / f"optimum_{settings}_{long}_{'_'.join(map(str, sorted(args.horizons)))}.npz"
    cached = _load(path, ("optimum", "improved"))
    if cached is None:
        long_solver = ocp.SolverFDDP(task.reference_problem(starts[0], long), codegen=codegen, th_stop=REFERENCE_TH_STOP)
        cached = {"optimum": np.empty(len(starts)), "improved": np.zeros(len(starts), dtype=bool)}
        for i, x0 in enumerate(tqdm(starts, desc=f"{name}: optima over {long} nodes", leave=False)):
            cold = best_solve(task, long_solver, x0)
            key = min(totals, key=lambda k: totals[k][i])
            r, t = runs[key][i], tails[key][i]
            warm = [] if t is None else [(np.vstack([r["xs"][:-1], t["xs"]]), np.vstack([r["us"], t["us"]]))]
            best = best_solve(task, long_solver, x0, warm)
            cached["optimum"][i] = best.cost
            cached["improved"][i] = cold is None or best.cost < cold.cost - 1e-9 * abs(cold.cost)
        _save(path, cached)
    optimum, improved = cached["optimum"], int(cached["improved"].sum())
    rows = []
    for key, rs in runs.items():
        T, kind = key
        excess = totals[key] / optimum - 1.0
        times = np.concatenate([r["solve_times"] for r in rs])
        its = np.concatenate([r["iterations"] for r in rs])
        rows.append({"T": T, "terminal": kind, "excess_median": float(np.median(excess)),
                     "excess_q25": float(np.quantile(excess, 0.25)), "excess_q75": float(np.quantile(excess, 0.75)),
                     "excess_max": float(np.max(excess)), "absolute_excess_median": float(np.median(totals[key] - optimum)),
                     "step_time_median_s": float(np.median(times)), "step_iterations_mean": float(its.mean()),
                     "failed_steps": int(sum(r["failed_steps"] for r in rs)),
                     "failed_tails": int(sum(t is None for t in tails[key])), "excess": excess.tolist()})
    example = {kind: runs[(args.plot_T, kind)][0]["xs"].tolist() for kind in ("none", "learned") if (args.plot_T, kind) in runs}
    return {"system": name, "augment": args.augment, "augment_from": args.augment_from if args.augment else None,
            "augment_targets": args.augment_targets if args.augment else None, "refine": args.refine,
            "refinement_ratios": [h.get("refinement_ratios") or [] for h in history],
            "velocity": sampler.get("velocity"), "margin": sampler.get("margin"),
            "value_net": {k: list(v) if isinstance(v, tuple) else v for k, v in value_net.items()},
            "augmented_per_iteration": [h.get("augmented", 0) for h in history], "value_extension": extension,
            "terminal_states": at_terminal,
            "train_T": args.train_T, "dpvp_iterations": len(history),
            "samples_per_iteration": loop.N, "training_wall_s": train_wall,
            "wall_s_this_run": time.perf_counter() - t0, "steps": steps, "long": long, "dt": cfg["task"]["dt"],
            "optimum_median": float(np.median(optimum)), "optimum_from_closed_loop_warm_start": improved,
            "rows": rows, "targets": targets(rows), "example_start": starts[0].tolist(), "example": example}


def _value_net(items: list[str]) -> dict:
    """``--value-net`` ``key=value`` pairs → :class:`~crocas.learned_terminal.ResidualValueNet` keywords
    (``hidden=64,64``: a tuple of ints; ``residual_dim=14``: an int; ``activation=elu``: a string)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in ("hidden", "residual_dim", "activation"):
            raise SystemExit(f"--value-net: expected hidden=…, residual_dim=… or activation=…, got {item!r}")
        out[key] = tuple(int(v) for v in value.split(",")) if key == "hidden" else int(value) if key == "residual_dim" else value
    return out


def targets(rows: list[dict]) -> dict:
    """The issue's targets from one system's rows (excesses are medians over the starts)."""
    at = {(r["T"], r["terminal"]): r for r in rows}
    out = {}
    if (10, "learned") in at:
        e = at[(10, "learned")]["excess_median"]
        out["T10_learned_within_5pct"] = {"excess": e, "met": e <= 0.05}
        if (10, "none") in at:
            en = at[(10, "none")]["excess_median"]
            out["T10_learned_at_most_half_of_none"] = {"learned": e, "none": en, "met": e <= 0.5 * en}
    if (5, "learned") in at:
        e = at[(5, "learned")]["excess_median"]
        out["T5_learned_within_10pct"] = {"excess": e, "met": e <= 0.10}
    if (10, "learned") in at:
        base = [r for r in rows if r["terminal"] != "learned" and r["excess_median"] <= 0.05]
        ref = at[(10, "learned")]["step_time_median_s"]
        if base:
            best = min(base, key=lambda r: (r["T"], r["step_time_median_s"]))
            ratio = best["step_time_median_s"] / ref
            out["shortest_T_within_5pct_without_learned"] = {"T": best["T"], "terminal": best["terminal"],
                                                             "time_ratio_vs_T10_learned": ratio, "met": ratio >= 5.0}
        else:
            out["shortest_T_within_5pct_without_learned"] = {"T": None, "met": None,
                                                             "note": "no horizon tried reaches 5 % without the learned value"}
    return out


def _plot(path: Path, results: list[dict], plot_T: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results)
    fig, axes = plt.subplots(4, n, figsize=(4.6 * n, 14.5), squeeze=False)
    colours = {"none": "tab:red", "hand": "tab:orange", "learned": "tab:blue"}
    for j, res in enumerate(results):
        for kind in TERMINALS:
            rs = [r for r in res["rows"] if r["terminal"] == kind]
            Ts = [r["T"] for r in rs]
            axes[0, j].plot(Ts, [100 * r["excess_median"] for r in rs], "o-", color=colours[kind], label=kind)
            axes[0, j].fill_between(Ts, [100 * r["excess_q25"] for r in rs], [100 * r["excess_q75"] for r in rs],
                                    color=colours[kind], alpha=0.15)
            axes[1, j].plot(Ts, [1e3 * r["step_time_median_s"] for r in rs], "o-", color=colours[kind], label=kind)
        horizons = sorted({r["T"] for r in res["rows"]})
        for ax in axes[:2, j]:
            ax.set_xscale("log")
            ax.set_xticks(horizons, [str(T) for T in horizons])
            ax.minorticks_off()
        axes[0, j].axhline(5, color="k", lw=0.8, ls="--")
        axes[0, j].set_ylim(bottom=0)   # excesses are >= 0: the optimum is at least as good as every closed loop
        axes[0, j].set(yscale="symlog", title=f"{res['system']}: closed-loop excess",
                       xlabel="MPC horizon T", ylabel="median excess over the optimum [%]")
        axes[1, j].set(yscale="log", xlabel="MPC horizon T", ylabel="median solve time per step [ms]")
        axes[0, j].legend()
        ex = res["example"]
        for kind, xs in ex.items():
            xs = np.asarray(xs)
            if res["system"] == "unicycle":
                axes[2, j].plot(xs[:, 0], xs[:, 1], color=colours[kind], label=f"{kind}, T = {plot_T}")
                axes[2, j].set(xlabel="x", ylabel="y")
            else:
                t = np.arange(len(xs)) * res["dt"]
                axes[2, j].plot(t, xs[:, : xs.shape[1] // 2], color=colours[kind], lw=1)
                axes[2, j].plot([], [], color=colours[kind], label=f"{kind}, T = {plot_T}")
                axes[2, j].set(xlabel="t [s]", ylabel="configuration")
        axes[2, j].set_title(f"{res['system']}: closed loop, one held-out start")
        axes[2, j].legend()
        ext = res.get("value_extension") or []
        if ext:
            H = [e["horizon"] for e in ext]
            axes[3, j].plot(H, [e["V_ref_median"] for e in ext], "k--o", label="V(x, n·T) (long-horizon solves)")
            axes[3, j].plot(H, [e["V_hat_median"] for e in ext], "o-", color=colours["learned"], label="Vⁿ (learned)")
            axes[3, j].set(xlabel="n·T (nodes)", ylabel="median over held-out states",
                           title=f"{res['system']}: value extension (augment {res.get('augment', 0):g})")
            axes[3, j].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=list(SYSTEMS))
    parser.add_argument("--horizons", nargs="+", type=int, default=[5, 10, 20, 50, 100])
    parser.add_argument("--starts", type=int, default=50)
    parser.add_argument("--train-T", type=int, default=10)
    parser.add_argument("--iterations", type=int, default=None, help="∂PVP iterations (default: per system)")
    parser.add_argument("--samples", type=int, default=None, help="OCPs per ∂PVP iteration (default: per system)")
    parser.add_argument("--steps", type=int, default=None, help="closed-loop steps (default: per system)")
    parser.add_argument("--long", type=int, default=None, help="nodes of the reference optimum (default: per system)")
    parser.add_argument("--maxiter", type=int, default=3, help="FDDP iterations per MPC step")
    parser.add_argument("--th-stop", type=float, default=None,
                        help="the MPC steps' th_stop (default: FDDP's 1e-9; the first solve of each closed loop keeps it)")
    parser.add_argument("--plot-T", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--augment", type=float, default=0.0,
                        help="∂PVP data augmentation: the fraction of each iteration's starts taken from the states the "
                             "previous iteration's OCPs reached (DPVP(augment=...))")
    parser.add_argument("--augment-from", choices=("terminal", "trajectory"), default="terminal")
    parser.add_argument("--augment-targets", choices=("bellman", "long"), default="bellman",
                        help="the augmented starts' value targets: the T-node OCPs with the previous value as terminal, or "
                             "the n·T-node OCPs without terminal (DPVP(augment_targets=...))")
    parser.add_argument("--refine", type=int, default=0,
                        help="on-policy refinement rounds per ∂PVP iteration (DPVP(refine=...)): long-horizon targets at "
                             "the x_T the OCPs with Vⁿ itself reach, then Vⁿ refitted")
    parser.add_argument("--value-net", nargs="+", default=[], metavar="KEY=VALUE",
                        help="the value network (ResidualValueNet keywords), e.g. activation=elu residual_dim=14 hidden=64,64,64; "
                             "checkpointed in a folder named after them")
    parser.add_argument("--velocity", type=float, default=None,
                        help="the Panda's start distribution: joint velocities uniform in ±velocity rad/s (panda_task's "
                             "velocity; default its 0.5); checkpointed in panda_v<velocity>[_augment…]")
    parser.add_argument("--margin", type=float, default=None,
                        help="the Panda's start distribution: joint positions within the limits shrunk by this fraction of "
                             "each range (panda_task's margin; default its 0.2; 0 = the whole range); the held-out starts "
                             "stay the default task's")
    parser.add_argument("--extension-states", type=int, default=32,
                        help="held-out states of the value-extension measurement (Vⁿ against V(x, n·T))")
    parser.add_argument("--ckpt", type=Path, default=RESULTS / "dpvp_horizon_ckpt")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--name", default="dpvp_horizon", help="stem of the JSON and PNG files")
    parser.add_argument("--merge", nargs="+", type=Path, default=None,
                        help="only combine the results of earlier runs (their JSON files) into one table and plot")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    if args.merge:
        for path in args.merge:
            results.extend(json.loads(path.read_text())["results"])
    for name in [] if args.merge else args.systems:
        results.append(study(name, args))
        report = {"benchmark": "dpvp_horizon", "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
                  "settings": vars(args) | {"ckpt": str(args.ckpt), "out": str(args.out)}, "results": results}
        (args.out / f"{args.name}.json").write_text(json.dumps(report, indent=1))   # after every system
    if args.merge:
        (args.out / f"{args.name}.json").write_text(json.dumps(
            {"benchmark": "dpvp_horizon", "merged_from": [str(p) for p in args.merge], "results": results}, indent=1))
    for res in results:
        print(f"\n{res['system']}: Vⁿ from {res['dpvp_iterations']} ∂PVP iterations × {res['samples_per_iteration']} OCPs "
              f"(T = {res['train_T']}, training {res['training_wall_s'] / 60:.1f} min); {len(res['rows'][0]['excess'])} starts, "
              f"{res['steps']} MPC steps, optimum over {res['long']} nodes (median {res['optimum_median']:.4g}; "
              f"{res['optimum_from_closed_loop_warm_start']} of the optima improved by warm-starting from the best closed loop)")
        print(f"{'T':>5} {'terminal':<9}{'excess med':>11}{'q25':>8}{'q75':>8}{'abs med':>10}{'ms/step':>9}{'it/step':>8}{'failed':>7}{'no tail':>8}")
        for r in res["rows"]:
            print(f"{r['T']:>5} {r['terminal']:<9}{100 * r['excess_median']:>10.2f}%{100 * r['excess_q25']:>7.1f}%"
                  f"{100 * r['excess_q75']:>7.1f}%{r['absolute_excess_median']:>10.3g}{1e3 * r['step_time_median_s']:>9.2f}"
                  f"{r['step_iterations_mean']:>8.2f}{r['failed_steps']:>7}{r['failed_tails']:>8}")
        if res.get("value_extension"):
            print(f"  value extension (augment {res.get('augment', 0)}): Vⁿ / V(x, n·T) on {args.extension_states} held-out states")
            for e in res["value_extension"]:
                print(f"    n = {e['n']}: V(x, {e['horizon']}) median {e['V_ref_median']:.4g}, Vⁿ median {e['V_hat_median']:.4g}, "
                      f"ratio median {e['ratio_median']:.3f} [{e['ratio_q25']:.3f}, {e['ratio_q75']:.3f}]")
        if res.get("terminal_states"):
            e = res["terminal_states"]
            print(f"  at x_T of the learned-terminal OCPs from {e['states']} held-out starts: V{e['n']} median {e['V_hat_median']:.4g}, "
                  f"V(x_T, {e['horizon']}) median {e['V_ref_median']:.4g}, ratio median {e['ratio_median']:.3f} "
                  f"[{e['ratio_q25']:.3f}, {e['ratio_q75']:.3f}]" + ("" if np.isnan(e["v_max_median"]) else
                                                                      f"; fastest joint |v_T| median {e['v_max_median']:.2f} rad/s"))
        for key, t in res["targets"].items():
            print(f"  target {key}: {'met' if t['met'] else 'NOT met' if t['met'] is not None else 'n/a'} "
                  + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in t.items() if k != "met"))
    _plot(args.out / f"{args.name}.png", results, args.plot_T)
    print(f"wrote {args.out / (args.name + '.json')} and .png")


if __name__ == "__main__":
    main()
