"""Tutorial 4 — model predictive control.

The Panda tracks a target moving on a circle: at every control step the measured state becomes x0, the
target of the nodes ahead is set as a run-time parameter (one value per node), the previous solution shifted
by one node warm-starts one FDDP iteration, and the first control is applied. Nothing is rebuilt or compiled
from one step to the next. The plant here is the model itself (see the examples for numeric Pinocchio).

Run:  python docs/tutorials/t04_mpc.py [--steps 100]
"""

from __future__ import annotations

import argparse

import numpy as np

from crocas import models, ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=100, help="control steps of 10 ms")
    args = parser.parse_args(argv)

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    dt, T = 0.01, 30
    # tracking weighs the hand's position more than reaching once does (defaults: 1 and 1000)
    problem = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=T, dt=dt,
                                      armature=models.PANDA_ARMATURE, weights={"reach": 100.0, "t_reach": 1000.0})
    centre, radius, period = np.array([0.4, 0.0, 0.5]), 0.1, 4.0   # [m], [m], [s] per turn

    def target(t):   # the circle, at the times of the nodes ahead (T + 1 values)
        phase = 2 * np.pi * (t + dt * np.arange(T + 1)) / period
        return centre + radius * np.stack([np.zeros_like(phase), np.cos(phase), np.sin(phase)], axis=1)

    xs, us = models.gravity_compensation(problem)
    mpc = ocp.MPC(problem, ocp.SolverFDDP, maxiter=1, xs_init=xs, us_init=us)
    placement = robot.frame_placement("panda_hand_tcp")
    x, errors = problem.x0.copy(), []
    for k in range(args.steps):
        u = mpc.step(x, {"reach.target": target(k * dt)})        # x0 ← x, targets ahead, one iteration
        x = problem.running_models[0].calc(x, u, p=problem.node_parameters(0))[0]
        hand = np.asarray(placement(q=x[: robot.nq])["translation"]).ravel()
        errors.append(float(np.linalg.norm(hand - target((k + 1) * dt)[0])))
    print(f"tracking error: median {1e3 * np.median(errors[args.steps // 2:]):.1f} mm over the second half; "
          f"solve time median {1e3 * np.median(mpc.solve_times):.2f} ms per step")
    return {"errors": np.array(errors), "mpc": mpc}


if __name__ == "__main__":
    main()
