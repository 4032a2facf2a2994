r"""Explicit Runge-Kutta schemes on a manifold, as Crocoddyl's ``IntegratedActionModelRK``.

Stage ``i`` evaluates the dynamics at ``yᵢ = x ⊕ dt cᵢ kᵢ₋₁`` (``y₁ = x``), ``kᵢ = f(yᵢ, u)`` with
the control held constant, and ``x' = x ⊕ dt Σ bᵢ kᵢ``; the cost is ``dt Σ bᵢ ℓ(yᵢ, u)`` at the same
stage points. Crocoddyl's tableaus:

- RK2 (explicit midpoint): ``c = (0, ½)``, ``b = (0, 1)``;
- RK3 (Heun's third order): ``c = (0, ⅓, ⅔)``, ``b = (¼, 0, ¾)``;
- RK4 (classical): ``c = (0, ½, ½, 1)``, ``b = (⅙, ⅓, ⅓, ⅙)``.
"""

from __future__ import annotations

from typing import Callable

import casadi as ca

from ..states import StateAbstract

Stages = list[tuple[float, ca.SX]]


def rk2(state: StateAbstract, f: Callable[[ca.SX, ca.SX], ca.SX], x: ca.SX, u: ca.SX, dt: float) -> tuple[ca.SX, Stages]:
    """Explicit midpoint (Crocoddyl's ``RKType.two``): ``(xnext, stages)``, the cost being
    ``Σ w·ℓ(y, u)`` over ``stages = [(w, y)]``."""
    k1 = f(x, u)
    y2 = state.integrate(x, 0.5 * dt * k1)
    return state.integrate(x, dt * f(y2, u)), [(dt, y2)]


def rk3(state: StateAbstract, f: Callable[[ca.SX, ca.SX], ca.SX], x: ca.SX, u: ca.SX, dt: float) -> tuple[ca.SX, Stages]:
    """Heun's third-order scheme (Crocoddyl's ``RKType.three``)."""
    k1 = f(x, u)
    y2 = state.integrate(x, dt / 3.0 * k1)
    k2 = f(y2, u)
    y3 = state.integrate(x, 2.0 * dt / 3.0 * k2)
    k3 = f(y3, u)
    return state.integrate(x, dt / 4.0 * (k1 + 3 * k3)), [(dt / 4.0, x), (0.75 * dt, y3)]


def rk4(state: StateAbstract, f: Callable[[ca.SX, ca.SX], ca.SX], x: ca.SX, u: ca.SX, dt: float) -> tuple[ca.SX, Stages]:
    """Classical RK4 (Crocoddyl's ``RKType.four`` / ``IntegratedActionModelRK4``)."""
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
