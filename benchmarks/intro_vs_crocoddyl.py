"""crocas' equality-constrained FDDP (ocp.SolverIntro, compiled backend) side by side with Crocoddyl 3.2's
SolverIntro on Crocoddyl's inverse-dynamics examples, in one run.

Problems: ``arm_manipulation_invdyn.py`` (kinova, T = 100, full actuation: no equality rows),
``double_pendulum_invdyn.py`` (T = 100, one row per node: the passive joint's torque) and
``quadrotor_invdyn.py`` (hector, T = 33, two rows per node: the base forces the thrusters cannot make), each from
Crocoddyl's wheel (run as shipped) and its crocas declaration (tests/conformance/test_invdyn_examples.py). Both
solve from the default warm start with Crocoddyl's defaults (100 iterations at most, LuNull / "lu_null"); per
round each solves once, interleaved; the table reports the medians over rounds of the time per iteration and of
the per-round ratio crocas / Crocoddyl, and checks that both took the same iterations to the same cost.

    python benchmarks/intro_vs_crocoddyl.py [--rounds 15] [--out benchmarks/results]

Writes intro_vs_crocoddyl.json and intro_vs_crocoddyl.png.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "conformance"))
import crocoddyl  # noqa: E402

from test_crocoddyl_examples import run_crocoddyl_example  # noqa: E402
from test_invdyn_examples import EXAMPLES  # noqa: E402

from crocas import ocp  # noqa: E402


def clock(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds: expected >= 1")
    from tqdm import tqdm

    rows = []
    for example in tqdm(sorted(EXAMPLES), desc="examples", unit="example"):
        with contextlib.redirect_stdout(io.StringIO()):
            theirs_problem = run_crocoddyl_example(example)["solver"].problem
        problem = EXAMPLES[example]()
        ours = ocp.SolverIntro(problem)
        r = ours.solve()   # warm-up (the libraries compiled)
        t_ours, t_theirs = [], []
        for _ in range(args.rounds):
            t_ours.append(clock(lambda: ours.solve()))
            theirs = crocoddyl.SolverIntro(theirs_problem)
            t_theirs.append(clock(lambda: theirs.solve()))
        n_ours, n_theirs = max(ours.iter, 1), max(theirs.iter, 1)
        per_ours, per_theirs = np.array(t_ours) / n_ours, np.array(t_theirs) / n_theirs
        rows.append({
            "problem": example, "T": problem.T, "rows_per_node": problem.running_models[0].ng,
            "iterations": ours.iter, "iterations_crocoddyl": int(theirs.iter), "status": r.status.name,
            "same_iterations": bool(ours.iter == theirs.iter), "cost": ours.cost, "cost_crocoddyl": float(theirs.cost),
            "per_iter_ms": 1e3 * float(np.median(per_ours)), "per_iter_crocoddyl_ms": 1e3 * float(np.median(per_theirs)),
            "ratio": float(np.median(per_ours / per_theirs)),
            "ratio_range": [float(np.min(per_ours / per_theirs)), float(np.max(per_ours / per_theirs))],
        })
    print(f"{'problem':28s} {'T':>4s} {'nh':>3s} {'iters':>5s} {'same':>5s} {'crocas ms/it':>12s} {'Crocoddyl ms/it':>15s} {'ratio':>6s}")
    for w in rows:
        print(f"{w['problem']:28s} {w['T']:4d} {w['rows_per_node']:3d} {w['iterations']:5d} {str(w['same_iterations']):>5s} "
              f"{w['per_iter_ms']:12.3f} {w['per_iter_crocoddyl_ms']:15.3f} {w['ratio']:6.2f}")
    result = {"benchmark": "intro_vs_crocoddyl", "rounds": args.rounds, "machine": platform.platform(), "rows": rows}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "intro_vs_crocoddyl.json").write_text(json.dumps(result, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.2))
        x = np.arange(len(rows))
        ax.bar(x - 0.2, [w["per_iter_ms"] for w in rows], 0.4, label="crocas SolverIntro (compiled)")
        ax.bar(x + 0.2, [w["per_iter_crocoddyl_ms"] for w in rows], 0.4, label="Crocoddyl SolverIntro")
        ax.set_xticks(x, [w["problem"].replace(".py", "") for w in rows], fontsize=8)
        ax.set_ylabel("ms per iteration (median)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / "intro_vs_crocoddyl.png", dpi=120)
    except ImportError:
        pass
    return result


if __name__ == "__main__":
    main()
