"""Tutorial 5 — constraints: a torque limit and an obstacle.

The Panda reaches past an obstacle with its second joint's torque limited. Box-FDDP enforces the control box in
its backward pass (a box QP per node) and clamps the rollout; path constraints — here a sphere the hand must stay
out of — are hard constraints of the multiple-shooting transcription that IPOPT solves, warm-started from
Box-FDDP's solution.

Run:  python docs/tutorials/t05_constraints.py [--T 40]
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np

from crocas import models, ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--T", type=int, default=40, help="horizon (nodes of 30 ms)")
    args = parser.parse_args(argv)

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    limit = np.array([87.0, 8.0, 87.0, 87.0, 12.0, 12.0, 12.0])           # |τ₂| ≤ 8 N·m binds
    centre, radius = np.array([0.45, 0.1, 0.55]), 0.08
    x = ca.SX.sym("x", 2 * robot.nv)
    hand = robot.frame_placement("panda_hand_tcp")(q=x[: robot.nq])["translation"]
    obstacle = ocp.Constraints().add(
        "obstacle", ocp.ExpressionResidual(x, ca.SX.sym("u", robot.nv), ca.sumsqr(hand - centre)), radius**2, np.inf)
    problem = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=args.T, armature=models.PANDA_ARMATURE,
                                      weights={"u_grav": 0.1}, u_bounds=(-limit, limit), constraints=obstacle)
    xs, us = models.gravity_compensation(problem)
    boxed = ocp.SolverBoxFDDP(problem).solve(xs, us, maxiter=200, is_feasible=True)   # warns: ignores the sphere
    print(f"Box-FDDP: {boxed.status.name}, max |τ₂| = {np.abs(boxed.us[:, 1]).max():.3f} N·m")
    nlp = ocp.SolverIpopt(problem).solve(boxed.xs, boxed.us)
    placement = robot.frame_placement("panda_hand_tcp")
    clearance = min(np.linalg.norm(np.asarray(placement(q=xk[: robot.nq])["translation"]).ravel() - centre) for xk in nlp.xs)
    print(f"IPOPT: {nlp.status.name}, violation {nlp.constraint_violation:.1e}, closest approach {clearance:.4f} m (radius {radius})")
    return {"boxed": boxed, "nlp": nlp, "clearance": clearance, "radius": radius, "limit": limit}


if __name__ == "__main__":
    main()
