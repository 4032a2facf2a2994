"""Torque-controlled arm reaching a point with its end effector, solved by FDDP, shown in meshcat.

The default is the Franka Panda of example-robot-data with its fingers locked (7 DoF), T = 200
nodes of dt = 0.03 s, from a gravity-compensation warm start. ``--robot talos_arm`` runs
Crocoddyl's classic arm example instead.

Run:  python examples/arm_reaching.py [--robot panda|talos_arm] [--target X Y Z] [--no-viewer]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _plotting import plot_solution  # noqa: E402

ROBOTS = {
    # robot: (locked joints, end-effector frame, default target, armature)
    "panda": (models.PANDA_LOCKED, "panda_hand_tcp", (0.4, 0.2, 0.5), models.PANDA_ARMATURE),
    "talos_arm": ((), "gripper_left_joint", (0.2, 0.2, 0.2), None),
}


def main(argv: list[str] | None = None) -> ocp.SolveResult:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", choices=sorted(ROBOTS), default="panda")
    parser.add_argument("--target", type=float, nargs=3, default=None, help="end-effector target [m]")
    parser.add_argument("--T", type=int, default=200, help="horizon (number of running nodes)")
    parser.add_argument("--dt", type=float, default=0.03, help="time step [s]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random perturbation of the start")
    parser.add_argument("--perturb", type=float, default=0.0, help="uniform perturbation of q0 [rad]")
    parser.add_argument("--out", type=Path, default=Path("out/arm"), help="folder for the plot")
    parser.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    parser.add_argument("--no-viewer", action="store_true", help="do not start meshcat (headless runs)")
    parser.add_argument("--loops", type=int, default=3, help="how many times the viewer replays the motion")
    args = parser.parse_args(argv)

    # The robot: a reduced Pinocchio model whose algorithms are CasADi Functions (bridge, cached).
    locked, frame, target, armature = ROBOTS[args.robot]
    target = np.array(args.target if args.target is not None else target)
    robot = models.load(args.robot, locked=list(locked))
    rng = np.random.default_rng(args.seed)
    x0 = np.concatenate([robot.q0 + rng.uniform(-args.perturb, args.perturb, robot.nq), np.zeros(robot.nv)])

    # The OCP: free forward dynamics (with armature), semi-implicit Euler as in Crocoddyl,
    # reach + state/torque regularisation + a barrier on the joint position/velocity limits.
    problem = models.reaching_problem(robot, frame, target, x0=x0, T=args.T, dt=args.dt, armature=armature)
    xs0, us0 = models.gravity_compensation(problem)

    log = ocp.CallbackLogger()
    solver = ocp.SolverFDDP(problem, callbacks=[ocp.CallbackVerbose(), log], codegen=True)
    result = solver.solve(xs0, us0, maxiter=200, is_feasible=True)
    p_final = np.asarray(robot.frame_placement(frame)(result.xs[-1][: robot.nq])[0]).ravel()
    print(f"{result.status.name}: cost {result.cost:.6f} after {result.iterations} iterations; "
          f"end effector at {np.round(p_final, 4)} (target {target}, error {np.linalg.norm(p_final - target):.2e} m)")

    if not args.no_plot:
        png = plot_solution(args.out / f"{args.robot}_reaching.png", result.xs[:, : robot.nq], result.us, args.dt,
                            log.costs, [f"q{i}" for i in range(robot.nq)], [f"tau{i}" for i in range(robot.nv)],
                            f"{args.robot} reaching {target.tolist()} (FDDP)")
        print(f"plot: {png}")
    if not args.no_viewer:
        with models.Viewer(robot) as viewer:
            print(f"meshcat: open {viewer.url} (served on 127.0.0.1 only)")
            for _ in range(args.loops):
                viewer.play(result.xs, args.dt)
    return result


if __name__ == "__main__":
    main()
