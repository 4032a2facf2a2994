"""∂PVP data generation throughput on the Panda: interpreted vs code-generated, process pool vs Ray.

The same loop (``lt.panda_task(horizon=--T)``, ``--samples`` OCPs per iteration, FDDP, 2 workers /
CPUs) runs two iterations under each configuration, in a fresh checkpoint folder each, with the same
seed: iteration 1 solves the OCPs without terminal cost, iteration 2 with the learned value as
Gauss-Newton terminal (weights as run-time parameters, so a code-generated solver is compiled once
per run). Per iteration: the wall time of solving, the part of it spent building (and compiling)
the driver's solver, and OCPs per second excluding that build. The datasets are compared per
iteration: against the first configuration, and against the first one with the same kernels
(interpreted or compiled; these must agree exactly — interpreted and compiled kernels round
differently, which FDDP's line search and then the trained networks amplify). Training is short
here (``--epochs``): it is not what is measured.

Code-generated kernels are cached on disk: the first configuration that needs one compiles it; the
table says where the compile happened. ``--repeats`` repeats every configuration (fresh folders;
medians reported).

Run:  python benchmarks/dpvp_throughput.py [--samples 150] [--T 100] [--repeats 1]
Writes dpvp_throughput.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from crocas import learned_terminal as lt

RESULTS = Path(__file__).resolve().parent / "results"
CONFIGS = {
    "interpreted, process pool": {"codegen": False, "executor": "process"},
    "codegen, process pool": {"codegen": True, "executor": "process"},
    "codegen, Ray": {"codegen": True, "executor": "ray"},
}


def run(config: dict, args, folder: Path) -> dict:
    task = lt.panda_task(horizon=args.T)
    executor = lt.RayExecutor(num_cpus=args.workers) if config["executor"] == "ray" else "process"
    loop = task.loop(folder, samples_per_iter=args.samples, workers=args.workers, executor=executor,
                     solver_options={"codegen": config["codegen"]}, seed=args.seed,
                     value_training=lt.TrainOptions(epochs=args.epochs),
                     trajectory_training=lt.TrainOptions(epochs=args.epochs))
    t0 = time.perf_counter()
    history = loop.run(2)
    wall = time.perf_counter() - t0
    data = [torch.load(folder / f"data_{n:03d}.pt", weights_only=True)["data"] for n in (1, 2)]
    return {"wall_s": wall, "iterations": [
        {"solve_s": h["solve_time"], "build_s": h["build_time"], "train_s": h["train_time"],
         "ocps_per_s": args.samples / (h["solve_time"] - h["build_time"]), "ddp_iterations_mean": h["ddp_iterations_mean"],
         "failed": h["failed"]} for h in history], "data": data}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=150)
    parser.add_argument("--T", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--epochs", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, list[dict]] = {name: [] for name in args.configs}
    scratch = Path(tempfile.mkdtemp(prefix="dpvp_throughput_"))
    try:
        for r in range(args.repeats):
            for name in args.configs:
                print(f"[{r + 1}/{args.repeats}] {name} ...", flush=True)
                runs[name].append(run(CONFIGS[name], args, scratch / f"{r}_{name.replace(', ', '_').replace(' ', '_')}"))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    def difference(a: list[dict], b: list[dict]) -> list[float]:
        """Per iteration, the largest difference of the solutions (cost, xs, us, Vx0) of two runs."""
        return [max(float((da[k].double() - db[k].double()).abs().max()) for k in ("cost", "xs", "us", "Vx0"))
                for da, db in zip(a, b)]

    # the interpreted and compiled kernels round differently; the same kernels must agree exactly
    reference = {codegen: next((rs[0]["data"] for n, rs in runs.items() if CONFIGS[n]["codegen"] == codegen), None)
                 for codegen in (False, True)}
    same = {name: {"vs_first": [max(d) for d in zip(*[difference(r["data"], runs[args.configs[0]][0]["data"]) for r in rs])],
                   "vs_same_kernels": [max(d) for d in zip(*[difference(r["data"], reference[CONFIGS[name]["codegen"]]) for r in rs])]}
            for name, rs in runs.items()}
    summary = {}
    for name, rs in runs.items():
        it = [[r["iterations"][n] for r in rs] for n in (0, 1)]
        summary[name] = {
            f"iteration_{n + 1}": {key: float(np.median([x[key] for x in it[n]])) for key in ("solve_s", "build_s", "ocps_per_s",
                                                                                          "ddp_iterations_mean")}
            for n in (0, 1)} | {"wall_s_median": float(np.median([r["wall_s"] for r in rs])),
                                "max_dataset_difference_per_iteration": same[name]}
    report = {"benchmark": "dpvp_throughput", "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "settings": vars(args) | {"out": str(args.out)}, "summary": summary,
              "runs": {name: [{k: v for k, v in r.items() if k != "data"} for r in rs] for name, rs in runs.items()}}
    (args.out / "dpvp_throughput.json").write_text(json.dumps(report, indent=1))
    print(f"\n∂PVP data generation, Panda reaching T = {args.T}, {args.samples} OCPs per iteration, {args.workers} workers "
          f"(medians of {args.repeats} run(s); OCPs/s exclude the driver's build)")
    print(f"{'configuration':<28}{'it1 solve s':>12}{'build s':>9}{'OCPs/s':>8}{'it2 solve s':>12}{'build s':>9}{'OCPs/s':>8}"
          f"{'max |Δ| vs first (it1, it2)':>30}{'vs same kernels':>20}")
    for name, s in summary.items():
        a, b = s["iteration_1"], s["iteration_2"]
        print(f"{name:<28}{a['solve_s']:>12.1f}{a['build_s']:>9.1f}{a['ocps_per_s']:>8.2f}{b['solve_s']:>12.1f}"
              f"{b['build_s']:>9.1f}{b['ocps_per_s']:>8.2f}"
              + f"{', '.join(f'{d:.1e}' for d in s['max_dataset_difference_per_iteration']['vs_first']):>30}"
              + f"{', '.join(f'{d:.1e}' for d in s['max_dataset_difference_per_iteration']['vs_same_kernels']):>20}")


if __name__ == "__main__":
    main()
