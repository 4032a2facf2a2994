"""What the gait examples share: solving phases in sequence and plotting the whole motion."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from _plotting import save_figure
from crocas import ocp


def solve_phases(build: Callable, labels: Sequence[str], x0: np.ndarray, codegen: bool, maxiter: int,
                 solver: type = ocp.SolverFDDP):
    """For each label, ``gait = build(label, x0)`` solved by ``solver`` (FDDP; ``ocp.SolverIntro`` for inverse
    dynamics) from Crocoddyl's warm start (x0 everywhere, quasi-static controls), the next phase starting where
    this one ended. Returns the gaits, the results and the cost per iteration of each phase."""
    gaits, results, costs = [], [], []
    for label in labels:
        gait = build(label, x0)
        P = gait.problem
        print(f"*** {label}: {P} ***")
        log = ocp.CallbackLogger()
        res = solver(P, callbacks=[ocp.CallbackVerbose(), log], codegen=codegen).solve([x0] * (P.T + 1), P.quasi_static([x0] * P.T), maxiter=maxiter)
        print(f"{label}: {res.status.name}, cost {res.cost:.6g} after {res.iterations} iterations")
        gaits.append(gait)
        results.append(res)
        costs.append(log.costs)
        x0 = res.xs[-1]
    return gaits, results, costs


def whole_motion(results) -> np.ndarray:
    """The states of consecutive phases as one trajectory (each phase's first state is the previous one's last)."""
    return np.concatenate([r.xs[:-1] for r in results] + [results[-1].xs[-1:]])


def gait_trajectories(robot, gaits, results, feet):
    """Per node of the concatenated gaits: time, CoM, feet heights and, for each foot, the contact
    force in the world's axes (NaN while it swings) with its friction-cone bound μ f_n."""
    import pinocchio as pin

    m, d = robot.model, robot.model.createData()
    t, com, heights, forces = [], [], {f: [] for f in feet}, {f: [] for f in feet}
    clock = 0.0
    for gait, res in zip(gaits, results):
        P = gait.problem
        for k, (model, support) in enumerate(zip(P.running_models, gait.supports)):
            x, u = res.xs[k], res.us[k]
            pin.framesForwardKinematics(m, d, x[: m.nq])
            com.append(pin.centerOfMass(m, d, x[: m.nq]))
            for f in feet:
                heights[f].append(d.oMf[m.getFrameId(f)].translation[2])
            lam = gait.forces(k, x, u) if not gait.impulses[k] else {}
            for f in feet:
                forces[f].append(lam[f][:3] if f in lam else np.full(3, np.nan))
            t.append(clock)
            clock += getattr(model, "dt", 0.0)
    return np.array(t), np.array(com), {f: np.array(h) for f, h in heights.items()}, {f: np.array(v) for f, v in forces.items()}


def plot_gait(path: Path, robot, gaits, results, costs, feet: Sequence[str], mu: float, title: str) -> Path:
    """CoM, feet heights, normal contact forces and the margin of the 4-facet friction pyramid
    (μ f_n − max(|f_x|, |f_y|) ≥ 0 inside it) along the whole motion, and the cost per iteration of
    each phase (``costs``: one list per phase), written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, com, heights, forces = gait_trajectories(robot, gaits, results, feet)
    fig, ax = plt.subplots(5, 1, figsize=(9, 13), sharex=False)
    for i, lab in enumerate("xyz"):
        ax[0].plot(t, com[:, i], label=f"CoM {lab}")
    ax[0].set_ylabel("CoM [m]")
    ax[0].legend(loc="best")
    for f in feet:
        ax[1].plot(t, heights[f], label=f)
    ax[1].set_ylabel("foot height [m]")
    ax[1].legend(loc="best", fontsize=7)
    for f in feet:
        ax[2].plot(t, forces[f][:, 2], label=f)
    ax[2].set_ylabel("normal force [N]")
    ax[2].legend(loc="best", fontsize=7)
    for f in feet:
        fz, ft = forces[f][:, 2], np.max(np.abs(forces[f][:, :2]), axis=1)
        ax[3].plot(t, mu * fz - ft, label=f)
    ax[3].axhline(0.0, color="k", lw=0.8)
    ax[3].set_ylabel("μ f_n − max|f_t| [N]")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(loc="best", fontsize=7)
    for i, c in enumerate(costs):
        ax[4].semilogy(c, "o-", label=f"phase {i + 1}")
    ax[4].legend(loc="best", fontsize=7)
    ax[4].set_xlabel("iteration")
    ax[4].set_ylabel("cost")
    return save_figure(fig, path, title)
