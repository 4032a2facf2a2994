"""Quadratic activations."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .._validation import as_vector
from .base import ActivationAbstract


class Quadratic(ActivationAbstract):
    r"""``a(r) = ½ ‖r‖²`` (``Ar = r``, ``Arr = I``)."""

    def __init__(self, nr: int | None = None):
        self.nr = nr

    def value(self, r: ca.SX) -> ca.SX:
        return 0.5 * ca.sumsqr(r)

    def __repr__(self) -> str:
        return "Quadratic()"


class WeightedQuadratic(ActivationAbstract):
    r"""``a(r) = ½ rᵀ diag(w) r`` with non-negative weights ``w`` (nr,)."""

    def __init__(self, weights: Sequence[float] | np.ndarray):
        w = as_vector(weights, "weights")
        if np.any(w < 0):
            raise ValueError(f"weights: expected non-negative values, got {w.tolist()}")
        self.weights = w
        self.nr = w.size

    def value(self, r: ca.SX) -> ca.SX:
        return 0.5 * ca.dot(r, ca.DM(self.weights) * r)

    def __repr__(self) -> str:
        return f"WeightedQuadratic({self.weights.tolist()})"
