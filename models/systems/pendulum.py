"""Inverted pendulum: dynamics and a swing-up OCP, declared through the public ``ocp`` API."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ... import ocp
from ...ocp.validation import positive


class PendulumDynamics(ocp.Dynamics):
    r"""Point mass ``m`` on a massless rod ``l``, viscous friction ``b``; ``x = (θ, θ̇)``, ``θ = 0``
    hanging down, ``u = τ``: ``m l² θ̈ = τ − b θ̇ − m g l sin θ``."""

    def __init__(self, mass: float = 1.0, length: float = 1.0, damping: float = 0.0, gravity: float = 9.81):
        self.mass, self.length = positive(mass, "mass"), positive(length, "length")
        self.damping, self.gravity = positive(damping, "damping", strict=False), positive(gravity, "gravity", strict=False)
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
        m, l, b, g = self.mass, self.length, self.damping, self.gravity
        acc = (u[0] - b * x[1] - m * g * l * ca.sin(x[0])) / (m * l**2)
        super().__init__(x, u, ca.vertcat(x[1], acc))


def pendulum_problem(
    x0: Sequence[float] | np.ndarray = (0.0, 0.0), T: int = 100, dt: float = 0.02, integrator: str = "rk4",
    dynamics: PendulumDynamics | None = None,
) -> ocp.ShootingProblem:
    """Swing-up to ``(π, 0)``: running ``0.01‖x − x*‖² + 0.01‖u‖²``, terminal ``100‖x − x*‖²``."""
    dyn = PendulumDynamics() if dynamics is None else dynamics
    target = np.array([np.pi, 0.0])
    running = ocp.Costs().add("x", ocp.StateResidual(dyn.state, target), 1e-2).add("u", ocp.ControlResidual(1), 1e-2)
    terminal = ocp.Costs().add("x", ocp.StateResidual(dyn.state, target), 1e2)
    rm = ocp.IntegratedActionModel(dyn, running, dt=dt, integrator=integrator, name="pendulum")
    tm = ocp.IntegratedActionModel(dyn, terminal, dt=0.0, name="pendulum_terminal")
    return ocp.ShootingProblem(x0, [rm] * T, tm)
