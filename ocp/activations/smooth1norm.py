"""Smooth approximation of the 1-norm."""

from __future__ import annotations

import casadi as ca

from ..validation import positive
from .base import ActivationAbstract


class Smooth1Norm(ActivationAbstract):
    r"""``a(r) = Σᵢ √(ε + rᵢ²)`` (Crocoddyl's ``ActivationModelSmooth1Norm``), ``ε > 0``."""

    def __init__(self, nr: int | None = None, eps: float = 1.0):
        self.nr = nr
        self.eps = positive(eps, "eps")

    def value(self, r: ca.SX) -> ca.SX:
        return ca.sum1(ca.sqrt(self.eps + r**2))

    def __repr__(self) -> str:
        return f"Smooth1Norm(eps={self.eps})"
