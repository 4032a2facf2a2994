r"""Classical 4th-order Runge-Kutta on a manifold (Crocoddyl's ``IntegratedActionModelRK4``).

``k₁ = f(x)``, ``k₂ = f(x ⊕ ½dt k₁)``, ``k₃ = f(x ⊕ ½dt k₂)``, ``k₄ = f(x ⊕ dt k₃)``,
``x' = x ⊕ dt/6 (k₁ + 2k₂ + 2k₃ + k₄)``; the cost is ``dt/6 (ℓ(y₁) + 2ℓ(y₂) + 2ℓ(y₃) + ℓ(y₄))``
at the same stage points ``yᵢ``, with the control held constant.
"""

from __future__ import annotations

from typing import Callable

import casadi as ca

from ..states import StateAbstract


def rk4(
    state: StateAbstract, f: Callable[[ca.SX, ca.SX], ca.SX], x: ca.SX, u: ca.SX, dt: float
) -> tuple[ca.SX, list[tuple[float, ca.SX]]]:
    """Return ``(xnext, stages)``: the cost is ``Σ c·ℓ(y, u)`` over ``stages = [(c, y)]``."""
    y1 = x
    k1 = f(y1, u)
    y2 = state.integrate(x, 0.5 * dt * k1)
    k2 = f(y2, u)
    y3 = state.integrate(x, 0.5 * dt * k2)
    k3 = f(y3, u)
    y4 = state.integrate(x, dt * k3)
    k4 = f(y4, u)
    xnext = state.integrate(x, dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
    return xnext, [(dt / 6.0, y1), (dt / 3.0, y2), (dt / 3.0, y3), (dt / 6.0, y4)]
