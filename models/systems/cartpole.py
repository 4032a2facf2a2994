"""Cart-pole: dynamics and a swing-up OCP, declared through the public ``ocp`` API."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ... import ocp
from ...ocp.validation import positive


class CartPoleDynamics(ocp.Dynamics):
    r"""Cart ``M`` on a rail, point mass ``m`` at distance ``l`` on a massless pole.

    ``x = (p, θ, ṗ, θ̇)`` with ``θ = 0`` upright, ``u = F`` (horizontal force on the cart)::

        p̈ = (F + m sin θ (l θ̇² − g cos θ)) / (M + m sin²θ)
        θ̈ = (g sin θ − p̈ cos θ) / l
    """

    def __init__(self, cart_mass: float = 1.0, pole_mass: float = 0.1, length: float = 0.5, gravity: float = 9.81):
        self.cart_mass, self.pole_mass = positive(cart_mass, "cart_mass"), positive(pole_mass, "pole_mass")
        self.length, self.gravity = positive(length, "length"), positive(gravity, "gravity", strict=False)
        x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 1)
        M, m, l, g = self.cart_mass, self.pole_mass, self.length, self.gravity
        th, pd, thd = x[1], x[2], x[3]
        pdd = (u[0] + m * ca.sin(th) * (l * thd**2 - g * ca.cos(th))) / (M + m * ca.sin(th) ** 2)
        thdd = (g * ca.sin(th) - pdd * ca.cos(th)) / l
        super().__init__(x, u, ca.vertcat(pd, thd, pdd, thdd))


def cartpole_problem(
    x0: Sequence[float] | np.ndarray = (0.0, np.pi, 0.0, 0.0), T: int = 100, dt: float = 0.03,
    integrator: str = "rk4", force_limit: float = 20.0, dynamics: CartPoleDynamics | None = None,
) -> ocp.ShootingProblem:
    """Swing-up from hanging (``θ = π``) to upright at the origin.

    Running: ``½‖x‖²`` weighted (1, 1, 0.1, 0.1)·1e-2, ``1e-3 ½u²`` and a quadratic barrier (weight 10)
    keeping ``|F| ≤ force_limit``; terminal: ``½‖x‖²`` weighted (10, 100, 10, 10). Solve it from the
    rollout of zero forces (``is_feasible=True``).
    """
    dyn = CartPoleDynamics() if dynamics is None else dynamics
    xres = ocp.StateResidual(dyn.state)
    running = (
        ocp.Costs()
        .add("x", xres, 1e-2, ocp.WeightedQuadratic([1.0, 1.0, 0.1, 0.1]))
        .add("u", ocp.ControlResidual(1), 1e-3)
        .add("u_lim", ocp.ControlResidual(1), 1e1, ocp.QuadraticBarrier([-force_limit], [force_limit]))
    )
    terminal = ocp.Costs().add("x", xres, 1.0, ocp.WeightedQuadratic([10.0, 100.0, 10.0, 10.0]))
    rm = ocp.IntegratedActionModel(dyn, running, dt=dt, integrator=integrator, name="cartpole")
    tm = ocp.IntegratedActionModel(dyn, terminal, dt=0.0, name="cartpole_terminal")
    return ocp.ShootingProblem(x0, [rm] * T, tm)
