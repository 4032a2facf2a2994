"""Quadruped gaits on ANYmal or solo12: walking, trotting, pacing, bounding and jumping, each phase
solved by FDDP from the end of the previous one (the problems of Crocoddyl's
``quadrupedal_gaits_fwddyn.py``, built by :class:`crocas.models.QuadrupedGaits`), plotted and played
back in meshcat.

Every support node is the KKT contact dynamics of the feet on the ground (forces as named expressions,
a friction cone per foot); every touch-down is an impulse node (nu = 0). Nodes of the same structure share
one model, their swing-foot and CoM targets are per-node parameters.

With ``--inverse`` the support nodes are inverse dynamics (the control: accelerations and the feet's forces; the
torques and the contact accelerations as equality constraints) solved by ``ocp.SolverIntro``: Crocoddyl's
``quadrupedal_gaits_invdyn.py``.

Run:  python examples/quadruped_gaits.py [--robot anymal|solo12] [--gaits walking trotting ...] [--inverse] [--no-viewer]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _gaits import plot_gait, solve_phases, whole_motion  # noqa: E402

ROBOTS = {"anymal": ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"), "solo12": ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")}

#: Crocoddyl's phases for ANYmal (step length, step height, dt, step knots, support knots; jump: height,
#: length, dt, ground knots, flying knots); solo12 (about a third of ANYmal's size) takes shorter steps.
PHASES = {
    "anymal": {
        "walking": (0.25, 0.15, 1e-2, 25, 2), "trotting": (0.15, 0.1, 1e-2, 25, 2), "pacing": (0.15, 0.1, 1e-2, 25, 5),
        "bounding": (0.15, 0.1, 1e-2, 25, 5), "jumping": (0.15, [0.0, 0.3, 0.0], 1e-2, 10, 20),
    },
    "solo12": {
        "walking": (0.1, 0.05, 1e-2, 25, 2), "trotting": (0.08, 0.05, 1e-2, 25, 2), "pacing": (0.08, 0.05, 1e-2, 25, 5),
        "bounding": (0.08, 0.05, 1e-2, 25, 5), "jumping": (0.08, [0.0, 0.1, 0.0], 1e-2, 10, 20),
    },
}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", choices=sorted(ROBOTS), default="anymal")
    parser.add_argument("--gaits", nargs="+", choices=list(PHASES["anymal"]), default=list(PHASES["anymal"]))
    parser.add_argument("--maxiter", type=int, default=100)
    parser.add_argument("--codegen", action="store_true", help="compile the solver kernels to C (1–2 min of gcc once per gait, cached)")
    parser.add_argument("--inverse", action="store_true", help="inverse-dynamics support nodes, solved by SolverIntro")
    parser.add_argument("--out", type=Path, default=Path("out/gaits"), help="folder for the plot")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--no-viewer", action="store_true", help="do not start meshcat (headless runs)")
    args = parser.parse_args(argv)

    robot = models.load(args.robot)
    feet = ROBOTS[args.robot]
    builder = models.QuadrupedGaits(robot, feet, inverse=args.inverse)
    solver = ocp.SolverIntro if args.inverse else ocp.SolverFDDP
    x0 = builder.x_default.copy()   # standing still
    # each phase by FDDP from Crocoddyl's warm start (x0 everywhere, quasi-static controls), the next
    # phase starting where this one ended
    gaits, results, costs = solve_phases(lambda name, x: getattr(builder, name)(x, *PHASES[args.robot][name]),
                                         args.gaits, x0, args.codegen, args.maxiter, solver)

    out = {"gaits": gaits, "results": results}
    if not args.no_plot:
        png = plot_gait(args.out / f"{args.robot}_gaits.png", robot, gaits, results, costs, feet, builder.mu,
                        f"{args.robot}: {', '.join(args.gaits)} ({'SolverIntro, inverse dynamics' if args.inverse else 'FDDP'})")
        print(f"plot: {png}")
        out["png"] = png
    if not args.no_viewer:
        xs = whole_motion(results)
        dt = PHASES[args.robot][args.gaits[0]][2]
        with models.Viewer(robot) as viewer:
            print(f"meshcat: open {viewer.url} (served on 127.0.0.1 only)")
            viewer.frame_robot(xs[0][: robot.nq])
            viewer.play(xs, dt)
    return out


if __name__ == "__main__":
    main()
