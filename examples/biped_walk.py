"""Talos legs walking: two gait cycles of Crocoddyl's ``bipedal_gaits_fwddyn.py`` walking phases
(6D flat-foot contacts, a wrench cone per sole, swing feet tracked as placements), built by
:class:`crocas.models.BipedGaits`, each solved by FDDP from the end of the previous one, plotted and
played back in meshcat. ``--inverse``: inverse-dynamics support nodes solved by ``ocp.SolverIntro`` (Crocoddyl's
``bipedal_gaits_invdyn.py``).

Run:  python examples/biped_walk.py [--cycles 2] [--step-length 0.6] [--inverse] [--no-viewer]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _gaits import plot_gait, solve_phases, whole_motion  # noqa: E402

FEET = ("right_sole_link", "left_sole_link")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=2, help="walking phases (each: a right and a left step)")
    parser.add_argument("--step-length", type=float, default=0.6)
    parser.add_argument("--step-height", type=float, default=0.1)
    parser.add_argument("--dt", type=float, default=0.03)
    parser.add_argument("--step-knots", type=int, default=15)
    parser.add_argument("--support-knots", type=int, default=4)
    parser.add_argument("--maxiter", type=int, default=100)
    parser.add_argument("--codegen", action="store_true", help="compile the solver kernels to C (1–2 min of gcc once per gait, cached)")
    parser.add_argument("--inverse", action="store_true", help="inverse-dynamics support nodes, solved by SolverIntro")
    parser.add_argument("--out", type=Path, default=Path("out/gaits"))
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--no-viewer", action="store_true", help="do not start meshcat (headless runs)")
    args = parser.parse_args(argv)

    robot = models.load("talos_legs")
    builder = models.BipedGaits(robot, *FEET, inverse=args.inverse)
    x0 = builder.x_default.copy()   # half sitting, at rest
    def walk(label: str, x):
        return builder.walking(x, args.step_length, args.step_height, args.dt, args.step_knots, args.support_knots)

    gaits, results, costs = solve_phases(walk, [f"walking cycle {i + 1}" for i in range(args.cycles)], x0,
                                         args.codegen, args.maxiter, ocp.SolverIntro if args.inverse else ocp.SolverFDDP)

    out = {"gaits": gaits, "results": results}
    if not args.no_plot:
        png = plot_gait(args.out / "talos_legs_walk.png", robot, gaits, results, costs, FEET, builder.mu,
                        f"Talos legs: {args.cycles} walking cycles ({'SolverIntro, inverse dynamics' if args.inverse else 'FDDP'})")
        print(f"plot: {png}")
        out["png"] = png
    if not args.no_viewer:
        xs = whole_motion(results)
        with models.Viewer(robot) as viewer:
            print(f"meshcat: open {viewer.url} (served on 127.0.0.1 only)")
            viewer.frame_robot(xs[0][: robot.nq])
            viewer.play(xs, args.dt)
    return out


if __name__ == "__main__":
    main()
