"""Tutorial 7 — model-free trajectory optimisation (MOTO).

Akrour et al.'s MOTO improves a time-dependent linear-Gaussian policy from rollouts alone: per time step, a
quadratic Q-function fitted to sampled returns, and a closed-form update within a KL bound and an entropy
bound. The system is a black box here — crocas' double-link pendulum swing-up, rolled out through its action
models' ``calc`` only. GPS (fitted linear dynamics and a KL-constrained LQR) is the baseline.

Run:  python docs/tutorials/t07_moto.py [--iterations 10]
"""

from __future__ import annotations

import argparse

import numpy as np

from crocas import moto


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=10)
    args = parser.parse_args(argv)

    swingup = moto.double_link_swingup(torque_limit=10.0, T=60)     # action models + a success test
    task = swingup.task                                              # = moto.Task.from_problem(problem, x0_cov)
    algo = moto.MOTO(task, rollouts_per_iter=20, kl_bound=0.1, entropy_reduction=0.1, seed=0, init_std=swingup.moto_init_std)
    costs = []
    for _ in range(args.iterations):
        info = algo.iterate()        # M rollouts, Q fits, dual, update
        costs.append(info["mean_cost"])
    final = algo.evaluate(20)        # the policy's mean, without noise
    print(f"MOTO: mean sampled cost {costs[0]:.2f} -> {costs[-1]:.2f} after {info['rollouts']} rollouts; "
          f"evaluation cost {np.mean(final['costs']):.2f}")
    gps = moto.GPS(task, rollouts_per_iter=20, kl_bound=0.1, init_std=swingup.init_std)
    g = [gps.iterate()["mean_cost"] for _ in range(args.iterations)]
    print(f"GPS:  mean sampled cost {g[0]:.2f} -> {g[-1]:.2f}")
    return {"moto_costs": np.array(costs), "gps_costs": np.array(g), "evaluation": final}


if __name__ == "__main__":
    main()
