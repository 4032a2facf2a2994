"""Explicit Euler: ``x' = x ⊕ dt f(x, u)``, cost ``dt ℓ(x, u)``."""

from __future__ import annotations

from typing import Callable

import casadi as ca

from ..states import StateAbstract


def euler(
    state: StateAbstract, f: Callable[[ca.SX, ca.SX], ca.SX], x: ca.SX, u: ca.SX, dt: float
) -> tuple[ca.SX, list[tuple[float, ca.SX]]]:
    """Return ``(xnext, stages)``: the cost is ``Σ c·ℓ(y, u)`` over ``stages = [(c, y)]``."""
    return state.integrate(x, dt * f(x, u)), [(dt, x)]
