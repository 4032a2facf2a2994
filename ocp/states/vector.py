"""Euclidean state ℝⁿ."""

from __future__ import annotations

import casadi as ca

from .base import StateAbstract


class StateVector(StateAbstract):
    """The state space ℝⁿˣ with ``integrate(x, dx) = x + dx`` and ``difference(x0, x1) = x1 - x0``.

    >>> StateVector(3).ndx
    3
    """

    is_vector = True

    def __init__(self, nx: int):
        if not isinstance(nx, (int,)) or isinstance(nx, bool) or nx < 1:
            raise ValueError(f"nx: expected a positive integer, got {nx!r}")
        self.nx = int(nx)
        self.ndx = int(nx)

    def integrate(self, x: ca.SX, dx: ca.SX) -> ca.SX:
        return x + dx

    def difference(self, x0: ca.SX, x1: ca.SX) -> ca.SX:
        return x1 - x0

    def __repr__(self) -> str:
        return f"StateVector({self.nx})"
