"""The unicycle of Crocoddyl's ``ActionModelUnicycle``, declared through the public ``ocp`` API."""

from __future__ import annotations

import casadi as ca

from ... import ocp


def unicycle(dt: float = 0.1, weights: tuple[float, float] = (10.0, 1.0), terminal: bool = False) -> ocp.ActionModel:
    r"""State ``x = (px, py, θ)``, control ``u = (v, ω)``; ``x' = x + dt (v cos θ, v sin θ, ω)``.

    Cost ``½‖(w₀ x, w₁ u)‖²`` (residual, Gauss-Newton). The terminal variant has ``nu = 0``,
    ``x' = x`` and cost ``½‖w₀ x‖²`` — what Crocoddyl computes for ``calc(data, x)``.
    """
    x = ca.SX.sym("x", 3)
    w0, w1 = weights
    if terminal:
        u = ca.SX.sym("u", 0)
        return ocp.ActionModel(x, u, next_state=x, residual=w0 * x, name="unicycle_terminal")
    if not dt > 0:
        raise ValueError(f"dt: expected a time step > 0, got {dt}")
    u = ca.SX.sym("u", 2)
    xnext = x + dt * ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1])
    return ocp.ActionModel(x, u, next_state=xnext, residual=ca.vertcat(w0 * x, w1 * u), name="unicycle")
