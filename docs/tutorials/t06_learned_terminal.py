"""Tutorial 6 — a learned terminal cost (∂PVP).

Parag & Mansard's ∂PVP on the unicycle: iteration 1 solves N OCPs of horizon T with no terminal cost and fits a
residual value network V(x) = ‖R(x)‖² to their costs and value gradients (Sobolev regression), and trajectory
networks x0 ↦ (X, U); iteration n solves the OCPs with Vⁿ⁻¹ as a Gauss-Newton terminal cost (the network
translated into CasADi, so the OCP stays one compiled graph), warm-started by the trajectory networks — Vⁿ then
approximates the value of horizon n·T. Every iteration is checkpointed and a run resumes where it stopped.

Run:  python docs/tutorials/t06_learned_terminal.py [--iterations 2] [--samples 40] [--out out/t06]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from crocas import learned_terminal as lt
from crocas import ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=2)
    parser.add_argument("--samples", type=int, default=40, help="OCPs solved per iteration")
    parser.add_argument("--out", type=Path, default=Path("out/t06"), help="checkpoint folder")
    args = parser.parse_args(argv)

    task = lt.unicycle_task(horizon=10)        # make_problem(x0, terminal) and sample_x0(rng, n), ready-made
    loop = task.loop(args.out, samples_per_iter=args.samples, value_training=lt.TrainOptions(epochs=300),
                     trajectory_training=lt.TrainOptions(epochs=300), progress=False)
    history = loop.run(iterations=args.iterations)   # resumes from args.out
    for h in history:
        print(f"iteration {h['iteration']}: mean cost {h['cost_mean']:.3f}, FDDP iterations {h['ddp_iterations_mean']:.1f}, "
              f"value validation loss {h['value_val_loss']:.3g}")
    x0 = np.array([1.0, -0.5, 0.3])
    problem = task.make_problem(x0, loop.terminal())    # a GaussNewtonTerminal: the network in CasADi
    result = ocp.SolverFDDP(problem).solve(*loop.warm_start(x0), maxiter=100)
    print(f"T = 10 with the learned terminal from {x0}: {result.status.name}, final state {np.round(result.xs[-1], 3)}")
    return {"history": history, "result": result, "x0": x0}


if __name__ == "__main__":
    main()
