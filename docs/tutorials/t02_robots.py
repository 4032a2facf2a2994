"""Tutorial 2 — a robot from example-robot-data.

The Panda arm (its fingers locked) reaches a point with its hand: free forward dynamics from Pinocchio through
the Pinocchio–CasADi bridge (ABA and its analytic derivatives), a frame-translation cost, a gravity-compensation
control cost and a barrier on the joint limits; FDDP from a gravity-compensation warm start. The first load of a
robot builds its expression graphs (cached), the first solve compiles its kernels (cached).

Run:  python docs/tutorials/t02_robots.py [--T 100] [--viewer]
"""

from __future__ import annotations

import argparse

import numpy as np

from crocas import models, ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--T", type=int, default=100, help="horizon (nodes of 30 ms)")
    parser.add_argument("--viewer", action="store_true", help="play the motion in meshcat (prints its URL)")
    args = parser.parse_args(argv)

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))          # 7 DoF, a crocas Robot
    dyn = models.FreeFwdDynamics(robot, armature=models.PANDA_ARMATURE)     # ẋ = (v, ABA(q, v, τ))
    state = dyn.state                                                        # Lie-group aware (here: vectors)
    target = np.array([0.4, 0.2, 0.5])
    costs = ocp.Costs()
    costs.add("reach", models.FrameTranslation(robot, "panda_hand_tcp", target), 1.0)
    costs.add("u_grav", models.ControlGravity(robot), 1e-3)                 # τ − g(q)
    costs.add("x_lim", ocp.StateResidual(state), 10.0, ocp.QuadraticBarrier(*state.limits()))
    running = ocp.IntegratedActionModel(dyn, costs, dt=0.03, integrator="semi_implicit_euler")
    terminal = ocp.IntegratedActionModel(dyn, ocp.Costs().add("reach", models.FrameTranslation(robot, "panda_hand_tcp", target), 1e3),
                                         dt=0.0)
    x0 = np.concatenate([robot.q0, np.zeros(robot.nv)])
    problem = ocp.ShootingProblem(x0, [running] * args.T, terminal)

    xs, us = models.gravity_compensation(problem)      # x = x0 held by gravity-compensating torques
    result = ocp.SolverFDDP(problem).solve(xs, us, maxiter=200, is_feasible=True)
    placement = robot.frame_placement("panda_hand_tcp")           # a CasADi Function q -> (translation, rotation)
    reached = np.asarray(placement(q=result.xs[-1][: robot.nq])["translation"]).ravel()
    print(f"{result.status.name} in {result.iterations} iterations; hand at {np.round(reached, 4)} (target {target})")
    if args.viewer:
        viewer = models.Viewer(robot)
        print(f"meshcat: {viewer.url}")
        viewer.play(result.xs, dt=0.03)
    return {"result": result, "robot": robot, "target": target}


if __name__ == "__main__":
    main()
