r"""Step-length searches of the DDP family: which step lengths ``α`` a solver tries after a backward pass.

A line search is handed a ``trial(α) -> Trial`` callable: it runs the forward pass at ``α`` and says
whether the solver's acceptance test passed (``accepted``), the actual decrease of the cost ``dV``
(NaN for a failed rollout) and the expected decrease model ``d = [d₀, d₁]``
(``ΔV_exp(α) = α(d₀ + ½αd₁)``). :meth:`LineSearchAbstract.search` returns the last step length tried —
the accepted one, or the shortest when none was. The solver keeps its own acceptance test (Crocoddyl's),
so a line search only chooses *which* steps to try.

- :class:`Backtracking` (the default): the given ``alphas`` in order, as Crocoddyl
  (``1, ½, ¼, …, 2⁻⁹``); the iterates are Crocoddyl's.
- :class:`Interpolation`: Armijo backtracking by quadratic interpolation (Nocedal & Wright §3.5): after a
  rejected ``α``, the minimiser of the parabola through ``φ(0) = 0``, ``φ′(0) = −d₀`` and ``φ(α) = −dV``,
  kept within ``[low·α, high·α]``, until ``α < alpha_min``.
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Iterable
from typing import Callable, NamedTuple, Sequence

import numpy as np


def check_alphas(alphas) -> tuple[float, ...]:
    """``alphas`` as a non-empty tuple of step lengths in (0, 1] (NumPy numbers accepted), or a ValueError."""
    if isinstance(alphas, (str, bytes)) or not isinstance(alphas, Iterable) or isinstance(alphas, np.ndarray) and alphas.ndim != 1:
        raise ValueError(f"alphas: expected a non-empty sequence of step lengths in (0, 1], e.g. (1.0, 0.5, 0.25), got {alphas!r}")
    values = list(alphas)
    bad = [a for a in values if isinstance(a, (bool, np.bool_)) or not isinstance(a, numbers.Real) or not 0 < a <= 1]
    if not values or bad:
        raise ValueError(f"alphas: expected a non-empty sequence of step lengths in (0, 1], got {alphas!r}")
    return tuple(float(a) for a in values)


class Trial(NamedTuple):
    """The outcome of one trial step: ``accepted`` by the solver's test, the actual decrease ``dV``
    (NaN when the rollout failed) and the expected-decrease coefficients ``d = [d₀, d₁]``."""

    accepted: bool
    dV: float
    d: np.ndarray


class LineSearchAbstract(ABC):
    """Chooses the step lengths a DDP-family solver tries (see the module docstring)."""

    @abstractmethod
    def search(self, trial: Callable[[float], Trial]) -> float:
        """Try step lengths with ``trial`` until one is accepted or the search gives up; the last ``α`` tried."""


class Backtracking(LineSearchAbstract):
    """The step lengths ``alphas`` in order (each in (0, 1]); Crocoddyl's default ``2⁻ⁿ, n = 0…9``."""

    def __init__(self, alphas: Sequence[float] = tuple(2.0**-n for n in range(10))):
        self.alphas = check_alphas(alphas)

    def search(self, trial: Callable[[float], Trial]) -> float:
        alpha = self.alphas[0]
        for alpha in self.alphas:
            if trial(alpha).accepted:
                break
        return alpha

    def __repr__(self) -> str:
        return f"Backtracking(alphas={self.alphas})"


class Interpolation(LineSearchAbstract):
    """Armijo backtracking by quadratic interpolation from ``α = 1`` (see the module docstring):
    each new ``α`` within ``[low, high]`` × the previous one, at least ``alpha_min``."""

    def __init__(self, low: float = 0.1, high: float = 0.5, alpha_min: float = 2.0**-10):
        for name, v in (("low", low), ("high", high), ("alpha_min", alpha_min)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise ValueError(f"{name}: expected a finite number, got {v!r}")
        if not 0 < low <= high < 1:
            raise ValueError(f"low, high: expected 0 < low <= high < 1, got {low}, {high}")
        if not 0 < alpha_min < 1:
            raise ValueError(f"alpha_min: expected a number in (0, 1), got {alpha_min}")
        self.low, self.high, self.alpha_min = float(low), float(high), float(alpha_min)

    def search(self, trial: Callable[[float], Trial]) -> float:
        alpha = 1.0
        while True:
            t = trial(alpha)
            if t.accepted:
                return alpha
            nxt = self.high * alpha                     # a failed rollout (NaN) or no curvature: halve, or so
            slope = float(t.d[0])
            if np.isfinite(t.dV) and slope > 0:
                curvature = -t.dV + slope * alpha       # φ(α) − (φ(0) + φ′(0)α), φ(α) = −dV
                if curvature > 0:
                    nxt = slope * alpha * alpha / (2.0 * curvature)
            nxt = min(max(nxt, self.low * alpha), self.high * alpha)
            if nxt < self.alpha_min:
                return alpha
            alpha = nxt

    def __repr__(self) -> str:
        return f"Interpolation(low={self.low}, high={self.high}, alpha_min={self.alpha_min})"
