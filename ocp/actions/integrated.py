"""Discretisation of a continuous model by Euler, semi-implicit Euler or RK2/3/4 (dt = 0 gives a terminal model)."""

from __future__ import annotations

from typing import Literal

import casadi as ca
import numpy as np

from ..validation import as_vector
from ..constraints import Constraints
from ..costs import Costs
from ..integrators import INTEGRATORS
from ..intermediates import resolve
from ..parameters import unstacked
from .differential import DifferentialActionModel, Dynamics
from .lq import LQ, point_jacobians
from .symbolic import SymbolicActionModel


class IntegratedActionModel(SymbolicActionModel):
    r"""``x' = Φ_dt(x, u)`` and ``ℓ_dt(x, u) = Σᵢ cᵢ ℓ(yᵢ, u)`` for an integrator's stage points ``yᵢ``.

    ``IntegratedActionModel(dynamics, costs, dt=0.03, integrator="rk4")`` or
    ``IntegratedActionModel(differential_model, dt=...)``. With ``dt = 0`` the model is terminal:
    ``x' = x`` and the cost is ``ℓ(x, u)`` itself (as in Crocoddyl). Given as a problem's terminal
    model, a model with ``dt > 0`` counts as its ``dt = 0`` counterpart (Crocoddyl ignores ``dt`` on
    the terminal node); a running node needs ``dt > 0``.

    ``integrator``: ``"euler"`` (explicit, ``x ⊕ dt ẋ``), ``"semi_implicit_euler"`` (for
    ``x = (q, v)``: ``v' = v + dt a``, ``q' = q ⊕ dt v'`` — what Crocoddyl's Euler does) or
    ``"rk2"`` / ``"rk3"`` / ``"rk4"`` (Crocoddyl's ``IntegratedActionModelRK`` tableaus, see
    :mod:`~crocas.ocp.integrators.rk`). The cost Hessian is Gauss-Newton through the stages: ``Lxx = Σ cᵢ Yᵢᵀ ℓ''(yᵢ) Yᵢ`` with the
    stage Jacobians ``Yᵢ = ∂yᵢ/∂(x, u)``. ``u_bounds`` and ``constraints`` declare a control box
    and path constraints (see :class:`~crocas.ocp.ActionModel`); a running node also carries the
    dynamics' own (``dynamics.node_constraints()``: inverse dynamics' unactuated torques ``τ_k = 0``),
    first, at ``(x, u)``.
    """

    def __init__(
        self,
        dynamics: Dynamics | DifferentialActionModel,
        costs: Costs | None = None,
        dt: float = 0.01,
        integrator: Literal["euler", "semi_implicit_euler", "rk2", "rk3", "rk4"] = "euler",
        name: str = "integrated",
        u_bounds: tuple | None = None,
        constraints: Constraints | None = None,
    ):
        if isinstance(dynamics, DifferentialActionModel):
            if costs is not None:
                raise ValueError("costs: already part of the DifferentialActionModel, expected None")
            differential = dynamics
        else:
            differential = DifferentialActionModel(dynamics, costs)
        try:
            dt = float(dt)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"dt: expected a number >= 0, got {dt!r}") from exc
        if not dt >= 0 or dt == float("inf"):
            raise ValueError(f"dt: expected a finite time step >= 0, got {dt}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: expected one of {sorted(INTEGRATORS)}, got {integrator!r}")
        self.differential, self.dt, self.integrator = differential, dt, integrator
        self._terminal: IntegratedActionModel | None = None
        self._declaration = dict(name=name, u_bounds=u_bounds, constraints=constraints)
        state, nu = differential.state, differential.nu
        x, u = ca.SX.sym("x", state.nx), ca.SX.sym("u", nu)
        if dt == 0:
            xnext, lq = x, differential.cost_lq(x, u)
        else:
            xnext, stages = INTEGRATORS[integrator](state, differential.dynamics.node_xdot, x, u, dt)
            lq = LQ.zero(state.ndx, nu)
            for c, y in stages:
                if y is x:
                    lq_y = differential.cost_lq(x, u)
                else:
                    ys = ca.SX.sym("y", state.nx)
                    at_y = LQ(*resolve(list(differential.cost_lq(ys, u))))   # its intermediates belong to ys
                    lq_y = LQ(*[ca.substitute(e, ys, y) for e in at_y])
                    lq_y = lq_y.pull_back(*point_jacobians(state, y, x, u))
                lq = lq + lq_y.scale(c)
        if dt > 0:   # the dynamics' own path constraints (inverse dynamics: unactuated torques) hold on running nodes
            own = differential.dynamics.node_constraints()
            constraints = own.union(constraints) if len(own) else constraints
        super().__init__(state, x, u, xnext, lq, name=name, u_bounds=u_bounds, constraints=constraints,
                         dynamics=(differential.dynamics,))

    def quasi_static(self, x: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """The dynamics' quasi-static control (``DynamicsAbstract.quasi_static``: robot dynamics know one), at
        the node's parameters ``p`` (default: their defaults; e.g. which contacts are on)."""
        if self.nu == 0:
            return np.zeros(0)
        values = unstacked(self.parameters, self.p_default if p is None else p)
        return self.differential.dynamics.quasi_static(as_vector(x, "x", size=self.nx), values)

    def as_terminal(self) -> "IntegratedActionModel":
        """This model as a terminal node: itself when ``dt = 0``, else its ``dt = 0`` counterpart
        (``x' = x``, cost ``ℓ(x, u)`` unscaled) — Crocoddyl ignores ``dt`` on the terminal node."""
        if self.dt == 0:
            return self
        if self._terminal is None:
            d = self._declaration
            self._terminal = IntegratedActionModel(self.differential, dt=0.0, integrator=self.integrator, name=d["name"],
                                                   u_bounds=d["u_bounds"], constraints=d["constraints"])
        return self._terminal
