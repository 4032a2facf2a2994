"""Cart-pole swing-up with a force limit, solved by FDDP from a rollout of zero forces.

Run:  python examples/cartpole_swingup.py [--T 100] [--dt 0.03] [--out out/cartpole] [--no-plot]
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
    parser.add_argument("--T", type=int, default=100, help="horizon (number of running nodes)")
    parser.add_argument("--dt", type=float, default=0.03, help="time step [s]")
    parser.add_argument("--force-limit", type=float, default=20.0, help="|F| limit [N] (quadratic barrier)")
    parser.add_argument("--out", type=Path, default=Path("out/cartpole"), help="folder for the plot")
    parser.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    args = parser.parse_args(argv)

    # The task: from hanging (theta = pi) to upright at the origin; RK4 integration of the dynamics,
    # state/force regularisation, a barrier on the force limit and a heavy terminal state cost.
    problem = models.cartpole_problem(T=args.T, dt=args.dt, force_limit=args.force_limit)

    # Warm start: the rollout of zero forces is feasible, so we say so (is_feasible=True).
    us0 = [np.zeros(1)] * problem.T
    xs0 = problem.rollout(us0)

    log = ocp.CallbackLogger()
    solver = ocp.SolverFDDP(problem, callbacks=[ocp.CallbackVerbose(), log], codegen=True)
    result = solver.solve(xs0, us0, maxiter=300, is_feasible=True)
    print(f"{result.status.name}: cost {result.cost:.6f} after {result.iterations} iterations, "
          f"final state {np.round(result.xs[-1], 4)}, max |F| = {np.abs(result.us).max():.2f} N")
    if not args.no_plot:
        png = plot_solution(args.out / "cartpole.png", result.xs, result.us, args.dt, log.costs,
                            ["p [m]", "theta [rad]", "p_dot", "theta_dot"], ["F [N]"], "Cart-pole swing-up (FDDP)")
        print(f"plot: {png}")
    return result


if __name__ == "__main__":
    main()
