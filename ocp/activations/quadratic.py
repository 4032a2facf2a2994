"""Quadratic activations."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ..parameters import Parameter, constant, default_value, expression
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
    r"""``a(r) = ½ rᵀ diag(w) r`` with non-negative weights ``w`` (nr,), numbers or an
    :class:`~crocas.ocp.Parameter` (then changeable at run time; its default is checked)."""

    def __init__(self, weights: Sequence[float] | np.ndarray | Parameter):
        w = constant(weights, "weights", size=weights.size if isinstance(weights, Parameter) else None)
        if np.any(default_value(w) < 0):
            raise ValueError(f"weights: expected non-negative values, got {default_value(w).tolist()}")
        self.weights = w
        self.nr = default_value(w).size

    def value(self, r: ca.SX) -> ca.SX:
        return 0.5 * ca.dot(r, expression(self.weights) * r)

    def __repr__(self) -> str:
        w = self.weights if isinstance(self.weights, Parameter) else self.weights.tolist()
        return f"WeightedQuadratic({w})"
