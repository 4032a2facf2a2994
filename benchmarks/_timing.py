"""Timing helper shared by the benchmarks: median wall time of repeated calls after a warm-up."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np


def clock(fn: Callable[[], object]) -> float:
    """Wall-clock seconds of one call ``fn()``."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def median_time(fn: Callable[[], object], repeats: int) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def bar_plot(path, labels, series: dict, ylabel: str, fontsize: int = 10, rotation: float = 0) -> None:
    """Side-by-side bars (one group per label, one bar per ``series`` entry ``{legend: values}``) written to ``path``
    (nothing when matplotlib is missing)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(6, 3.2))
    x = np.arange(len(labels))
    width = 0.8 / len(series)
    for i, (name, values) in enumerate(series.items()):
        ax.bar(x + (i - (len(series) - 1) / 2) * width, values, width, label=name)
    ax.set_xticks(x, labels, fontsize=fontsize, rotation=rotation)
    ax.set_ylabel(ylabel)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

