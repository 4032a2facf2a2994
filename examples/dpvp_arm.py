"""∂PVP on the Panda: a learned terminal value + trajectory warm start cut DDP's iterations.

Trains a small ∂PVP loop on Panda reaching (``--iterations`` × ``--samples`` OCPs of horizon
``--T``, q uniform within the joint limits, checkpointed in ``--out/ckpt``: re-running resumes and
only evaluates), then solves the reaching OCP from fresh starts two ways with FDDP:

- DDP alone: the task's own terminal cost (reach 1e3), gravity-compensation warm start;
- ∂PVP: the learned Gauss-Newton terminal V(x) = ‖R(x)‖², warm start from the trajectory networks.

Prints iterations and costs, and plays the last ∂PVP motion in meshcat (``--no-viewer`` to skip).
The full measurement (200+ starts, 1e-9 and 1e-5 thresholds, long-horizon cost) is
benchmarks/dpvp_arm.py.

Run:  python examples/dpvp_arm.py [--iterations 3] [--samples 60] [--starts 5] [--no-viewer]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from crocas import learned_terminal as lt
from crocas import models, ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--samples", type=int, default=60, help="OCPs per ∂PVP iteration")
    parser.add_argument("--T", type=int, default=100, help="horizon (dt = 0.03)")
    parser.add_argument("--starts", type=int, default=5, help="fresh starts to compare on")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/dpvp_arm"))
    parser.add_argument("--no-viewer", action="store_true")
    args = parser.parse_args(argv)

    task = lt.panda_task(horizon=args.T)
    loop = task.loop(args.out / "ckpt", samples_per_iter=args.samples, seed=args.seed)
    for h in loop.run(args.iterations):
        print(f"∂PVP iteration {h['iteration']}: mean FDDP iterations {h['ddp_iterations_mean']:.1f}, "
              f"solve {h['solve_time']:.0f} s, train {h['train_time']:.0f} s")

    starts = task.sample_x0(np.random.default_rng([args.seed, 99]), args.starts)
    base = task.reference_problem(starts[0], args.T)
    learned = task.make_problem(starts[0], loop.terminal())
    s_base, s_learned = ocp.SolverFDDP(base), ocp.SolverFDDP(learned)
    rows = []
    print(f"{'start':>5}{'DDP its':>9}{'∂PVP its':>10}{'DDP cost':>11}{'∂PVP cost':>11}")
    for i, x0 in enumerate(starts):
        base.x0 = learned.x0 = x0
        r0 = s_base.solve(*models.gravity_compensation(base), maxiter=500, is_feasible=True)
        r1 = s_learned.solve(*loop.warm_start(x0), maxiter=500)
        rows.append((r0.iterations, r1.iterations, r0.cost, r1.cost, r1))
        print(f"{i:>5}{r0.iterations:>9}{r1.iterations:>10}{r0.cost:>11.4f}{r1.cost:>11.4f}")
    print(f"mean iterations: DDP {np.mean([r[0] for r in rows]):.2f}, ∂PVP {np.mean([r[1] for r in rows]):.2f}")

    if not args.no_viewer:
        with models.Viewer(task.default_terminal.differential.dynamics.robot) as viewer:
            print(f"meshcat: {viewer.url}")
            for _ in range(3):
                viewer.play(rows[-1][4].xs, dt=0.03)
    return {"rows": rows, "history": loop.history}


if __name__ == "__main__":
    main()
