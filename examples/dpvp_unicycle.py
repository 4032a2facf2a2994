"""∂PVP on the unicycle: learn a terminal value so that a short-horizon OCP acts like a long one.

Each ∂PVP iteration solves ``--samples`` OCPs of horizon ``--T`` (FDDP, in a process pool), fits the
value network V(x) = ‖R(x)‖² to (cost, Vx[0]) by Sobolev regression, and uses it as the Gauss-Newton
terminal cost of the next iteration: Vⁿ approximates the value of horizon n·T. Checkpoints go to
``--out/ckpt`` (re-running resumes). At the end the learned Vⁿ is compared with V(x, T = 1000)
from long-horizon DDP on a grid of positions (θ = 0), and written as a PNG.

Run:  python examples/dpvp_unicycle.py [--iterations 5] [--T 4] [--samples 200] [--out out/dpvp_unicycle]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from crocas import learned_terminal as lt
from crocas import ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--T", type=int, default=4, help="horizon of each OCP (dt = 0.1)")
    parser.add_argument("--samples", type=int, default=200, help="OCPs per iteration")
    parser.add_argument("--grid", type=int, default=9, help="value map resolution per axis")
    parser.add_argument("--out", type=Path, default=Path("out/dpvp_unicycle"))
    parser.add_argument("--no-plot", action="store_true")
    args = parser.parse_args(argv)

    task = lt.unicycle_task(horizon=args.T)
    loop = task.loop(args.out / "ckpt", samples_per_iter=args.samples)
    history = loop.run(args.iterations)
    print(f"{'iter':>4} {'FDDP its':>9} {'Bellman residual':>17} {'value val. loss':>16}")
    for h in history:
        br = "-" if h["bellman_residual"] is None else f"{h['bellman_residual']:.4f}"
        print(f"{h['iteration']:>4} {h['ddp_iterations_mean']:>9.2f} {br:>17} {h['value_val_loss']:>16.2e}")

    # compare Vⁿ (and V¹) with the long-horizon value on a grid of positions, heading 0
    g = np.linspace(-2, 2, args.grid)
    X = np.array([[x, y, 0.0] for y in g for x in g])
    V_long = task.reference_values(X, 1000)
    V_T = task.reference_values(X, args.T)
    V_n = loop.value(X)
    err_T = np.mean(np.abs(V_T - V_long)) / np.mean(V_long)
    err_n = np.mean(np.abs(V_n - V_long)) / np.mean(V_long)
    print(f"relative error vs V(x, 1000): horizon-{args.T} OCP {err_T:.3f}, learned V^{loop.iteration} {err_n:.3f}")

    # an OCP of horizon T with the learned terminal, warm-started by the trajectory networks
    x0 = np.array([1.5, -1.0, 0.5])
    problem = task.make_problem(x0, loop.terminal())
    res = ocp.SolverFDDP(problem, callbacks=[ocp.CallbackVerbose()]).solve(*loop.warm_start(x0), maxiter=200)
    print(f"{res.status.name}: T = {args.T} with the learned terminal, cost {res.cost:.3f} "
          f"(V(x0, 1000) = {task.reference_values(x0, 1000)[0]:.3f})")

    if not args.no_plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        args.out.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(1, 3, figsize=(14, 4))
        for a, V, title in zip(ax, (V_T, V_n, V_long), (f"V(x, T={args.T})", f"learned V^{loop.iteration}", "V(x, T=1000)")):
            im = a.imshow(V.reshape(args.grid, args.grid), origin="lower", extent=(-2, 2, -2, 2),
                          vmin=V_long.min(), vmax=V_long.max())
            a.set_title(title)
            a.set_xlabel("x")
            a.set_ylabel("y")
        fig.colorbar(im, ax=ax.tolist())
        png = args.out / "dpvp_unicycle.png"
        fig.savefig(png, dpi=110)
        plt.close(fig)
        print(f"plot: {png}")
    return {"history": history, "error_T": err_T, "error_learned": err_n, "result": res}


if __name__ == "__main__":
    main()
