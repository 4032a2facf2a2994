"""Inverse optimal control through the solver: recover a Panda's hidden reaching target and cost weights
from demonstrations, by gradient descent through the OCP as a torch layer.

The demonstrations are crocas' own solutions of the reaching OCP (``models.reaching_problem``, T = 40 nodes
of 0.05 s) from ``--demos`` random starts, with the hidden target and the hidden weights of the running reach
and state-regularisation costs, plus Gaussian noise on every state. The learner knows the OCP's form, not those five
numbers: it starts from another target and the default weights and minimises the mean squared distance of
its solutions to the demonstrations over ``(target, log w_reach, log w_x_reg)`` with L-BFGS. Every loss
evaluation solves the ``--demos`` OCPs (FDDP, each warm-started from its previous solution) and
back-propagates through them with the solver's adjoint sensitivities (``learned_terminal.OCPLayer``: one
Riccati pass per OCP, exact derivatives of the solution map).

Prints the recovered values against the true ones and writes ``--out/ioc.png`` (the loss, the recovered vs
true values, the end-effector paths) and ``--out/ioc.json``.

Run:  python examples/ioc_reaching.py [--demos 10] [--noise 1e-3] [--iterations 30]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from crocas import models, ocp
from crocas.learned_terminal import OCPLayer

TRUE = {"target": (0.45, 0.25, 0.45), "w_reach": 3.0, "w_x_reg": 0.03}
GUESS = {"target": (0.35, 0.0, 0.6), "w_reach": 1.0, "w_x_reg": 0.01}   # the library's default weights


def make_problem(robot, T: int = 40, dt: float = 0.05) -> ocp.ShootingProblem:
    """The Panda reaching OCP with its target, the running reach weight and the state regularisation weight of the
    running nodes as run-time parameters (the torque and terminal weights stay the library's: they fix the scale).
    The terminal reach weight would not be identifiable from such demonstrations: every solution ends on the target
    whatever it is, so the loss hardly depends on it."""
    weights = {"reach": ocp.Parameter("w_reach", 1, [1.0]), "x_reg": ocp.Parameter("w_x_reg", 1, [1e-2])}
    return models.reaching_problem(robot, "panda_hand_tcp", GUESS["target"], T=T, dt=dt, armature=models.PANDA_ARMATURE,
                                   weights=weights)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--demos", type=int, default=10, help="demonstrated trajectories")
    parser.add_argument("--noise", type=float, default=1e-3, help="std of the noise on the demonstrated states")
    parser.add_argument("--iterations", type=int, default=200, help="L-BFGS iterations (at most)")
    parser.add_argument("--T", type=int, default=40)
    parser.add_argument("--workers", type=int, default=1, help="processes solving the demonstrations' OCPs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/ioc"))
    parser.add_argument("--no-plot", action="store_true")
    args = parser.parse_args(argv)
    if args.demos < 1 or args.iterations < 1 or args.T < 2 or not args.noise >= 0:
        parser.error("--demos, --iterations >= 1, --T >= 2 and --noise >= 0 expected")

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    problem = make_problem(robot, args.T)
    rng = np.random.default_rng(args.seed)
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    q0 = robot.q0 + 0.3 * (rng.random((args.demos, robot.nq)) - 0.5) * np.minimum(hi - lo, 2.0)
    x0 = torch.tensor(np.hstack([q0, np.zeros((args.demos, robot.nv))]))
    gravity = lambda p: models.gravity_compensation(p)   # noqa: E731  (each OCP's first warm start)
    layer = OCPLayer(problem, ["reach.target", "w_reach", "w_x_reg"], warm_start=gravity, maxiter=500, workers=args.workers)

    # the demonstrations: solutions at the hidden values, plus noise
    B = args.demos
    rep = lambda v: torch.tensor(v, dtype=torch.float64).reshape(1, -1).repeat(B, 1)  # noqa: E731
    with torch.no_grad():
        xs_true, _ = layer(rep(TRUE["target"]), rep([TRUE["w_reach"]]), rep([TRUE["w_x_reg"]]), x0=x0)
    layer.reset_warm_starts()   # the learner starts from gravity compensation, not from the hidden solutions
    demos = xs_true + args.noise * torch.from_numpy(rng.standard_normal(xs_true.shape))
    scale = torch.tensor([1.0] * robot.nq + [0.1] * robot.nv, dtype=torch.float64)   # velocities count less

    target = torch.tensor(GUESS["target"], dtype=torch.float64, requires_grad=True)
    log_w = torch.tensor([np.log(GUESS["w_reach"]), np.log(GUESS["w_x_reg"])], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([target, log_w], lr=0.2, max_iter=args.iterations, line_search_fn="strong_wolfe",
                            tolerance_grad=1e-12, tolerance_change=1e-14, history_size=20)
    history = []

    def loss_fn():
        opt.zero_grad()
        w = log_w.exp()
        xs, _ = layer(target.reshape(1, 3).repeat(B, 1), w[0].reshape(1, 1).repeat(B, 1), w[1].reshape(1, 1).repeat(B, 1), x0=x0)
        loss = (((xs - demos) * scale) ** 2).sum(dim=(1, 2)).mean()
        loss.backward()
        history.append({"loss": float(loss.detach()), "target": target.detach().tolist(), "w": w.detach().tolist()})
        print(f"eval {len(history):3d}  loss {float(loss):.6e}  target {np.round(target.detach().numpy(), 5)}  "
              f"w_reach {float(w[0]):.4f}  w_x_reg {float(w[1]):.5f}", flush=True)
        return loss

    start = time.perf_counter()
    try:
        opt.step(loss_fn)
    finally:
        layer.close()
    elapsed = time.perf_counter() - start
    best = min(history, key=lambda h: h["loss"])
    err_target = float(np.linalg.norm(np.array(best["target"]) - np.array(TRUE["target"])))
    err_w = [abs(best["w"][0] / TRUE["w_reach"] - 1), abs(best["w"][1] / TRUE["w_x_reg"] - 1)]
    print(f"\nrecovered target {np.round(best['target'], 5)} (true {TRUE['target']}): error {1e3 * err_target:.3f} mm")
    print(f"recovered w_reach {best['w'][0]:.4f} (true {TRUE['w_reach']}): {100 * err_w[0]:.2f} %;  "
          f"w_x_reg {best['w'][1]:.5f} (true {TRUE['w_x_reg']}): {100 * err_w[1]:.2f} %")
    print(f"{len(history)} loss evaluations ({B} OCPs solved and differentiated each) in {elapsed:.1f} s")
    result = {"true": TRUE, "guess": GUESS, "recovered": {"target": best["target"], "w_reach": best["w"][0],
              "w_x_reg": best["w"][1]}, "target_error_m": err_target, "weight_errors": err_w, "history": history,
              "demos": B, "noise": args.noise, "T": args.T, "seconds": elapsed}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ioc.json").write_text(json.dumps(result, indent=1))
    if not args.no_plot:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        result["plot"] = str(plot(args.out / "ioc.png", history, robot, problem, demos.numpy(), best))
        print(f"plot: {result['plot']}")
    return result


def plot(path: Path, history: list[dict], robot, problem, demos: np.ndarray, best: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    ax[0].semilogy([h["loss"] for h in history])
    ax[0].set(xlabel="loss evaluation", ylabel="mean squared distance to the demonstrations", title="IOC loss (L-BFGS)")
    names = ["target x", "target y", "target z", "w_reach", "w_x_reg"]
    true = list(TRUE["target"]) + [TRUE["w_reach"], TRUE["w_x_reg"]]
    guess = list(GUESS["target"]) + [GUESS["w_reach"], GUESS["w_x_reg"]]
    found = list(best["target"]) + list(best["w"])
    rel = lambda v: [a / t for a, t in zip(v, true)]  # noqa: E731
    idx = np.arange(len(names))
    ax[1].bar(idx - 0.25, rel(guess), 0.25, label="initial guess")
    ax[1].bar(idx, rel(found), 0.25, label="recovered")
    ax[1].bar(idx + 0.25, [1.0] * len(names), 0.25, label="true")
    ax[1].set_xticks(idx, names)
    ax[1].set(ylabel="value / true value", title="recovered vs true")
    ax[1].legend()
    fk = robot.frame_placement("panda_hand_tcp")
    for k, xs in enumerate(demos):
        ee = np.array([np.asarray(fk(x[: robot.nq])[0]).ravel() for x in xs])
        ax[2].plot(ee[:, 0], ee[:, 1], color="0.6", lw=1, label="demonstrations" if k == 0 else None)
    ax[2].plot(*TRUE["target"][:2], "k*", ms=14, label="true target")
    ax[2].plot(*best["target"][:2], "r+", ms=14, mew=2, label="recovered target")
    ax[2].plot(*GUESS["target"][:2], "bx", ms=10, label="initial guess")
    ax[2].set(xlabel="x [m]", ylabel="y [m]", title="end-effector paths (top view)")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main()
