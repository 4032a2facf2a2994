"""Panda reaching with torque limits and an obstacle: BoxFDDP vs IPOPT on the same OCP.

The reaching OCP of ``arm_reaching.py`` gets a torque limit on joint 2 and a spherical obstacle
that the end effector must stay out of (a path constraint ``‖p(q) − c‖² ≥ r²`` at every node),
placed on the path that the torque-limited motion takes while it is still moving. SolverBoxFDDP enforces the torque limits only; SolverIpopt
(direct multiple shooting) enforces both, warm-started from the BoxFDDP solution.

Run:  python examples/arm_constrained.py [--T 100] [--torque-limit 8] [--radius 0.05] [--no-viewer]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import casadi as ca
import numpy as np

from crocas import models, ocp

FRAME, TARGET = "panda_hand_tcp", np.array([0.4, 0.2, 0.5])


def main(argv: list[str] | None = None) -> dict[str, ocp.SolveResult]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--T", type=int, default=100, help="horizon (number of running nodes)")
    parser.add_argument("--dt", type=float, default=0.03, help="time step [s]")
    parser.add_argument("--torque-limit", type=float, default=8.0, help="|tau_2| limit [N m]")
    parser.add_argument("--radius", type=float, default=0.05, help="obstacle radius [m]")
    parser.add_argument("--out", type=Path, default=Path("out/arm_constrained"), help="folder for the plot")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--no-viewer", action="store_true", help="do not start meshcat (headless runs)")
    args = parser.parse_args(argv)

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    lim = np.array(robot.model.effortLimit, dtype=float)
    lim[1] = args.torque_limit
    common = dict(T=args.T, dt=args.dt, armature=models.PANDA_ARMATURE, u_bounds=(-lim, lim))

    # 1. Torque limits only: BoxFDDP from gravity compensation.
    boxed = models.reaching_problem(robot, FRAME, TARGET, **common)
    xs0, us0 = models.gravity_compensation(boxed)
    solver = ocp.SolverBoxFDDP(boxed, codegen=True)  # one-off code generation, cached
    t0 = time.perf_counter()
    box = solver.solve(xs0, us0, maxiter=300, is_feasible=True)
    t_box = time.perf_counter() - t0

    # 2. The obstacle sits where that motion passes 0.5 s after the start.
    placement = robot.frame_placement(FRAME)
    ee = lambda xs: np.array([np.asarray(placement(x[: robot.nq])[0]).ravel() for x in xs])  # noqa: E731
    centre = ee(box.xs)[min(args.T, int(round(0.5 / args.dt)))]
    x, u = ca.SX.sym("x", robot.nq + robot.nv), ca.SX.sym("u", robot.nv)
    distance2 = ca.sumsqr(placement(x[: robot.nq])[0] - ca.DM(centre))
    obstacle = ocp.Constraints().add("obstacle", ocp.ExpressionResidual(x, u, distance2), args.radius**2, np.inf)
    constrained = models.reaching_problem(robot, FRAME, TARGET, constraints=obstacle, **common)

    # 3. IPOPT with both constraints, warm-started from the BoxFDDP solution.
    nlp = ocp.SolverIpopt(constrained)
    t0 = time.perf_counter()
    ipopt = nlp.solve(box.xs, box.us)
    t_ipopt = time.perf_counter() - t0

    def clearance(xs):
        return float(np.min(np.linalg.norm(ee(xs) - centre, axis=1)) - args.radius)

    print(f"{'solver':<12}{'status':<12}{'iters':>6}{'time [s]':>10}{'cost':>12}{'max|tau2|':>11}{'clearance [m]':>15}")
    for name, res, t in (("BoxFDDP", box, t_box), ("IPOPT", ipopt, t_ipopt)):
        print(f"{name:<12}{res.status.name:<12}{res.iterations:>6}{t:>10.2f}{res.cost:>12.6f}"
              f"{np.abs(res.us[:, 1]).max():>11.4f}{clearance(res.xs):>15.4f}")
    print("(BoxFDDP ignores the obstacle by design: negative clearance means it passes through it)")

    if not args.no_plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = np.arange(args.T + 1) * args.dt
        fig, ax = plt.subplots(2, 1, figsize=(8, 6))
        for name, res in (("BoxFDDP (torque limits)", box), ("IPOPT (torque limits + obstacle)", ipopt)):
            ax[0].plot(t, np.linalg.norm(ee(res.xs) - centre, axis=1), label=name)
            ax[1].step(t[:-1], res.us[:, 1], where="post", label=name)
        ax[0].axhline(args.radius, color="k", ls="--", label="obstacle radius")
        ax[0].set_ylabel("distance to obstacle [m]")
        ax[0].legend()
        ax[1].axhline(args.torque_limit, color="k", ls="--")
        ax[1].axhline(-args.torque_limit, color="k", ls="--")
        ax[1].set_ylabel("tau_2 [N m]")
        ax[1].set_xlabel("time [s]")
        fig.tight_layout()
        args.out.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out / "arm_constrained.png", dpi=100)
        plt.close(fig)
        print(f"plot: {args.out / 'arm_constrained.png'}")
    if not args.no_viewer:
        with models.Viewer(robot) as viewer:
            print(f"meshcat: open {viewer.url} (served on 127.0.0.1 only)")
            viewer.play(box.xs, args.dt)
            viewer.play(ipopt.xs, args.dt)
    return {"box_fddp": box, "ipopt": ipopt}


if __name__ == "__main__":
    main()
