r"""Semi-implicit (symplectic) Euler for second-order systems — Crocoddyl's ``IntegratedActionModelEuler``.

For ``x = (q, v)`` and ``ẋ = (v, a)``: ``x' = x ⊕ (dt v + dt² a, dt a)``, i.e. ``v' = v + dt a`` and
``q' = q ⊕ dt v'``; the cost is ``dt ℓ(x, u)``. Requires an even tangent size (``ndx = 2 nv``).
"""

from __future__ import annotations

from typing import Callable

import casadi as ca

from ..states import StateAbstract


def semi_implicit_euler(
    state: StateAbstract, f: Callable[[ca.SX, ca.SX], ca.SX], x: ca.SX, u: ca.SX, dt: float
) -> tuple[ca.SX, list[tuple[float, ca.SX]]]:
    """Return ``(xnext, stages)``: the cost is ``Σ c·ℓ(y, u)`` over ``stages = [(c, y)]``."""
    if state.ndx % 2:
        raise ValueError(f"integrator: 'semi_implicit_euler' needs x = (q, v) with an even ndx, got ndx = {state.ndx}")
    nv = state.ndx // 2
    xd = f(x, u)
    v, a = xd[:nv], xd[nv:]
    return state.integrate(x, ca.vertcat(dt * v + dt**2 * a, dt * a)), [(dt, x)]
