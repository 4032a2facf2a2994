"""Plot helpers shared by the examples (matplotlib, saved to PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


def plot_solution(
    path: Path, xs: np.ndarray, us: np.ndarray, dt: float, costs: Sequence[float],
    state_labels: Sequence[str], control_labels: Sequence[str], title: str,
) -> Path:
    """States, controls and cost per iteration in one figure, written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(xs.shape[0]) * dt
    fig, ax = plt.subplots(3, 1, figsize=(8, 9))
    for i, lab in enumerate(state_labels):
        ax[0].plot(t, xs[:, i], label=lab)
    ax[0].set_ylabel("state")
    ax[0].legend(loc="best")
    for i, lab in enumerate(control_labels):
        ax[1].step(t[:-1], us[:, i], where="post", label=lab)
    ax[1].set_ylabel("control")
    ax[1].set_xlabel("time [s]")
    ax[1].legend(loc="best")
    ax[2].semilogy(np.arange(len(costs)), costs, "o-")
    ax[2].set_xlabel("iteration")
    ax[2].set_ylabel("cost")
    return save_figure(fig, path, title)


def save_figure(fig, path: Path, title: str) -> Path:
    """Title ``fig``, lay it out, write it to ``path`` (creating the folder) and close it."""
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
