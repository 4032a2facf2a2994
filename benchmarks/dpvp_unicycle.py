"""∂PVP on the unicycle: learned values against V(x, T = 1000), per iteration (paper Figs. 4–6).

``--iterations`` ∂PVP iterations of ``--samples`` OCPs of horizon ``--T`` (dt = 0.1), checkpointed in
``--ckpt`` (a re-run resumes). For every iteration n: the relative error of Vⁿ against the
long-horizon value V(x, 1000) (FDDP) on the loop's validation states and on a grid of positions
(θ = 0), the error of the plain horizon-nT value V(x, nT) for comparison (what Vⁿ should approach),
and the Bellman residual mean|Vⁿ − Vⁿ⁻¹| / mean|Vⁿ|. Value maps at iterations 1, 5 and 10.

Run:  python benchmarks/dpvp_unicycle.py [--iterations 10] [--T 4] [--samples 200]
Writes dpvp_unicycle.json and dpvp_unicycle.png and prints a table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from crocas import learned_terminal as lt

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--T", type=int, default=4)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--grid", type=int, default=21)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ckpt", type=Path, default=RESULTS / "dpvp_unicycle_ckpt")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    task = lt.unicycle_task(horizon=args.T)
    loop = task.loop(args.ckpt, samples_per_iter=args.samples, seed=args.seed)
    history = loop.run(args.iterations)
    Xv = loop.validation_x0
    g = np.linspace(-2, 2, args.grid)
    Xg = np.array([[x, y, 0.0] for y in g for x in g])
    V_long_v, V_long_g = task.reference_values(Xv, 1000), task.reference_values(Xg, 1000)
    rows, maps = [], {}
    for n in range(1, args.iterations + 1):
        value_net = loop.networks_at(n)[0]
        with torch.no_grad():
            Vn_v = value_net(torch.as_tensor(Xv)).numpy()
            Vn_g = value_net(torch.as_tensor(Xg)).numpy()
        V_nT = task.reference_values(Xv, n * args.T)
        rows.append({"iteration": n, "horizon_equivalent": n * args.T,
                     "error_validation": float(np.mean(np.abs(Vn_v - V_long_v)) / np.mean(V_long_v)),
                     "error_grid": float(np.mean(np.abs(Vn_g - V_long_g)) / np.mean(V_long_g)),
                     "error_of_V_nT": float(np.mean(np.abs(V_nT - V_long_v)) / np.mean(V_long_v)),
                     "fit_error_vs_V_nT": float(np.mean(np.abs(Vn_v - V_nT)) / np.mean(V_nT)),
                     "bellman_residual": history[n - 1]["bellman_residual"],
                     "ddp_iterations_mean": history[n - 1]["ddp_iterations_mean"]})
        if n in (1, 5, 10):
            maps[n] = Vn_g.reshape(args.grid, args.grid)
    report = {"benchmark": "dpvp_unicycle", "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
              "per_iteration": rows, "training_time_s": sum(h["solve_time"] + h["train_time"] for h in history)}
    (args.out / "dpvp_unicycle.json").write_text(json.dumps(report, indent=1))
    print(f"\n∂PVP unicycle, T = {args.T}, {args.samples} OCPs per iteration; errors relative to V(x, 1000)")
    print(f"{'iter':>4}{'≈ horizon':>10}{'err Vⁿ (val)':>14}{'err Vⁿ (grid)':>15}{'err V(x,nT)':>13}{'Bellman res.':>14}")
    for r in rows:
        br = "-" if r["bellman_residual"] is None else f"{r['bellman_residual']:.4f}"
        print(f"{r['iteration']:>4}{r['horizon_equivalent']:>10}{r['error_validation']:>14.4f}{r['error_grid']:>15.4f}"
              f"{r['error_of_V_nT']:>13.4f}{br:>14}")
    _plot(args.out / "dpvp_unicycle.png", rows, maps, V_long_g.reshape(args.grid, args.grid))


def _plot(path, rows, maps, V_long):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(16, 7))
    panels = sorted(maps) + ["long"]
    for i, key in enumerate(panels):
        a = fig.add_subplot(2, len(panels), i + 1)
        V = V_long if key == "long" else maps[key]
        im = a.imshow(V, origin="lower", extent=(-2, 2, -2, 2), vmin=V_long.min(), vmax=V_long.max())
        a.set_title("V(x, T=1000)" if key == "long" else f"learned V^{key}")
        a.set_xlabel("x")
        a.set_ylabel("y")
    fig.colorbar(im, ax=fig.axes)
    a = fig.add_subplot(2, 2, 3)
    it = [r["iteration"] for r in rows]
    a.semilogy(it, [r["error_validation"] for r in rows], "o-", label="learned Vⁿ vs V(x, 1000)")
    a.semilogy(it, [r["error_of_V_nT"] for r in rows], "s--", label="V(x, nT) vs V(x, 1000)")
    a.set_xlabel("∂PVP iteration")
    a.set_ylabel("relative error")
    a.legend()
    a = fig.add_subplot(2, 2, 4)
    a.semilogy(it[1:], [r["bellman_residual"] for r in rows[1:]], "o-")
    a.set_xlabel("∂PVP iteration")
    a.set_ylabel("Bellman residual mean|Vⁿ − Vⁿ⁻¹| / mean|Vⁿ|")
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
