"""Tutorial 3 — contacts: a quadruped stepping.

Solo12 stands on its four feet: contact dynamics (the KKT system of the rigid point contacts, solved in closed
form with its derivatives), friction cones on the contact forces as barriers, and a gait builder that writes
Crocoddyl's quadruped OCPs (supports, swings, touch-downs as impulse nodes). Warm start: every node at x0 with
the quasi-static torques (Crocoddyl's ``quasiStatic``).

Run:  python docs/tutorials/t03_contacts.py [--knots 10]
"""

from __future__ import annotations

import argparse

import numpy as np

from crocas import models, ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--knots", type=int, default=10, help="nodes per step (10 ms each)")
    args = parser.parse_args(argv)

    robot = models.load("solo12")
    feet = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
    x0 = np.concatenate([robot.model.referenceConfigurations["standing"], np.zeros(robot.nv)])

    # One contact node written by hand: three feet on the ground, the fourth tracked in the air. The cone reads
    # the force λ of this node's own contact dynamics (a residual on another model's forces is refused).
    dyn = models.ContactFwdDynamics(robot, [models.Contact3D(robot, f, "local_world_aligned", gains=(0.0, 30.0)) for f in feet[:3]])
    cone = models.FrictionCone(mu=0.7, nf=4)
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, x0), 1e-1).add("u", ocp.ControlResidual(dyn.nu), 1e-3)
    costs.add("cone", models.ContactFrictionCone(dyn, "FL_FOOT", cone), 10.0, ocp.QuadraticBarrier(cone.lb, cone.ub))
    node = ocp.IntegratedActionModel(dyn, costs, dt=1e-2, integrator="semi_implicit_euler")
    u0 = node.quasi_static(x0)
    forces = dyn.forces(x0, u0)
    weight = sum(f[2] for f in forces.values())
    print(f"quasi-static: the three feet carry {weight:.2f} N of the robot's {robot.mass * 9.81:.2f} N")

    # A whole gait from the builder: a trot step of each diagonal pair, one after the other.
    gait = models.QuadrupedGaits(robot, feet).trotting(x0, step_length=0.1, step_height=0.05, dt=1e-2,
                                                        step_knots=args.knots, support_knots=2)
    problem = gait.problem
    xs, us = [x0] * (problem.T + 1), problem.quasi_static([x0] * problem.T)
    result = ocp.SolverFDDP(problem).solve(xs, us, maxiter=100)
    print(f"trot: {result.status.name} in {result.iterations} iterations, base moved "
          f"{result.xs[-1][0] - x0[0]:.3f} m forward")
    return {"result": result, "weight": weight, "mass": robot.mass}


if __name__ == "__main__":
    main()
