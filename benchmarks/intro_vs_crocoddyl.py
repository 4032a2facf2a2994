"""crocas' equality-constrained FDDP (ocp.SolverIntro, compiled backend) side by side with Crocoddyl 3.2's
SolverIntro on Crocoddyl's inverse-dynamics examples, in one run.

Problems: ``arm_manipulation_invdyn.py`` (kinova, T = 100, full actuation: no equality rows),
``double_pendulum_invdyn.py`` (T = 100, one row per node: the passive joint's torque) and
``quadrotor_invdyn.py`` (hector, T = 33, two rows per node: the base forces the thrusters cannot make), each from
Crocoddyl's wheel (run as shipped) and its crocas declaration (tests/conformance/test_invdyn_examples.py), from the
default warm start; and the first phase of ``quadrupedal_gaits_invdyn.py`` (ANYmal's walk, contact inverse
dynamics: 6 + 3 per support foot rows per node) and of ``bipedal_gaits_invdyn.py`` (Talos' legs walking, 6 + 6 per
foot), from both builders (Crocoddyl's ``fwddyn=False`` and crocas' ``inverse=True``) and the quasi-static warm
start. One thread each (the wheel's problems default to 2 OpenMP threads). Both solvers use Crocoddyl's defaults
(100 iterations at most, LuNull / "lu_null"; the biped th_stop 1e-7 as its example); per round each solves once, interleaved; the table reports the medians over rounds of the time per
iteration and of the per-round ratio crocas / Crocoddyl, and checks that both took the same iterations to the same
cost.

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
from test_gaits import both  # noqa: E402
from test_invdyn_examples import EXAMPLES  # noqa: E402

from crocas import ocp  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from _timing import bar_plot, clock  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds: expected >= 1")
    from tqdm import tqdm

    def free_example(example):
        with contextlib.redirect_stdout(io.StringIO()):
            theirs = run_crocoddyl_example(example)["solver"].problem
        return theirs, EXAMPLES[example](), (), (), 1e-9

    def gait_example(case, th_stop):
        gait, theirs, x0 = both(case, inverse=True)
        T = gait.problem.T
        return (theirs, gait.problem, ([x0] * (T + 1), theirs.quasiStatic([x0] * T)),
                ([x0] * (T + 1), gait.problem.quasi_static([x0] * T)), th_stop)

    cases = [(e, lambda e=e: free_example(e)) for e in sorted(EXAMPLES)]
    cases += [("quadrupedal_gaits_invdyn.py (walk)", lambda: gait_example("walking", 1e-9)),
              ("bipedal_gaits_invdyn.py (walk)", lambda: gait_example("biped_walking", 1e-7))]
    rows = []
    for label, build in tqdm(cases, desc="examples", unit="example"):
        theirs_problem, problem, warm_c, warm, th_stop = build()
        theirs_problem.nthreads = 1   # the wheel's default is 2 OpenMP threads for calc/calcDiff; crocas runs on one
        ours = ocp.SolverIntro(problem, th_stop=th_stop, zero_upsilon=True)   # each solve as a fresh solver's
        r = ours.solve(*warm)   # warm-up (the libraries compiled)

        def crocoddyl_solve():
            s = crocoddyl.SolverIntro(theirs_problem)
            s.th_stop = th_stop
            s.solve(*warm_c, 100, False) if warm_c else s.solve()
            return s

        t_ours, t_theirs = [], []
        for _ in range(args.rounds):
            t_ours.append(clock(lambda: ours.solve(*warm)))
            t0 = time.perf_counter()
            theirs = crocoddyl_solve()
            t_theirs.append(time.perf_counter() - t0)
        n_ours, n_theirs = max(ours.iter, 1), max(theirs.iter, 1)
        per_ours, per_theirs = np.array(t_ours) / n_ours, np.array(t_theirs) / n_theirs
        rows.append({
            "problem": label, "T": problem.T, "rows_per_node": int(max(m.ng for m in problem.running_models)),
            "iterations": ours.iter, "iterations_crocoddyl": int(theirs.iter), "status": r.status.name,
            "same_iterations": bool(ours.iter == theirs.iter), "cost": ours.cost, "cost_crocoddyl": float(theirs.cost),
            "per_iter_ms": 1e3 * float(np.median(per_ours)), "per_iter_crocoddyl_ms": 1e3 * float(np.median(per_theirs)),
            "ratio": float(np.median(per_ours / per_theirs)),
            "ratio_range": [float(np.min(per_ours / per_theirs)), float(np.max(per_ours / per_theirs))],
        })
    print(f"{'problem':36s} {'T':>4s} {'nh':>3s} {'iters':>5s} {'same':>5s} {'crocas ms/it':>12s} {'Crocoddyl ms/it':>15s} {'ratio':>6s}")
    for w in rows:
        print(f"{w['problem']:36s} {w['T']:4d} {w['rows_per_node']:3d} {w['iterations']:5d} {str(w['same_iterations']):>5s} "
              f"{w['per_iter_ms']:12.3f} {w['per_iter_crocoddyl_ms']:15.3f} {w['ratio']:6.2f}")
    result = {"benchmark": "intro_vs_crocoddyl", "rounds": args.rounds, "machine": platform.platform(), "rows": rows}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "intro_vs_crocoddyl.json").write_text(json.dumps(result, indent=2))
    bar_plot(args.out / "intro_vs_crocoddyl.png",
             [w["problem"].replace("_invdyn.py", "").replace("_", " ") for w in rows],
             {"crocas SolverIntro (compiled)": [w["per_iter_ms"] for w in rows],
              "Crocoddyl SolverIntro": [w["per_iter_crocoddyl_ms"] for w in rows]},
             "ms per iteration (median)", fontsize=7, rotation=20)
    return result


if __name__ == "__main__":
    main()
