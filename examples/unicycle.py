"""Unicycle to the origin, solved by FDDP — the smallest complete crocas program.

Run:  python examples/unicycle.py [--T 200] [--out out/unicycle] [--no-plot]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _plotting import plot_solution  # noqa: E402


def main(argv: list[str] | None = None) -> ocp.SolveResult:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--T", type=int, default=200, help="horizon (number of running nodes)")
    parser.add_argument("--x0", type=float, nargs=3, default=[-1.0, -1.0, 1.0], help="initial (px, py, theta)")
    parser.add_argument("--out", type=Path, default=Path("out/unicycle"), help="folder for the plot")
    parser.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    args = parser.parse_args(argv)

    # One running model (dt = 0.1, cost ½‖(10 x, u)‖²) shared by all T nodes, and a terminal one.
    running, terminal = models.unicycle(dt=0.1), models.unicycle(terminal=True)
    problem = ocp.ShootingProblem(np.array(args.x0), [running] * args.T, terminal)

    # FDDP from the default warm start (zero states: infeasible, FDDP closes the gaps).
    log = ocp.CallbackLogger()
    solver = ocp.SolverFDDP(problem, callbacks=[ocp.CallbackVerbose(), log], codegen=True)
    result = solver.solve(maxiter=100)
    print(f"{result.status.name}: cost {result.cost:.6f} after {result.iterations} iterations, "
          f"final state {np.round(result.xs[-1], 4)}")
    if not args.no_plot:
        png = plot_solution(args.out / "unicycle.png", result.xs, result.us, 0.1, log.costs,
                            ["px", "py", "theta"], ["v", "omega"], "Unicycle to the origin (FDDP)")
        print(f"plot: {png}")
    return result


if __name__ == "__main__":
    main()
