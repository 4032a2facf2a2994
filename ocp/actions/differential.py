r"""Continuous-time models: dynamics ``ẋ = f(x, u)`` (a tangent vector, size ndx) plus a cost rate."""

from __future__ import annotations

import casadi as ca

from .._validation import column, depends_only_on, distinct_symbols, symbol
from ..costs import Costs
from ..parameters import stacked_default
from ..states import StateAbstract, StateVector
from .base import ActionData, ActionModelAbstract, write_outputs
from .lq import LQ, costs_lq, tangent_jacobian
from .symbolic import check_costs_dims, node_functions


class Dynamics:
    r"""Continuous dynamics ``ẋ = f(x, u)`` with ``ẋ`` in the tangent space (size ndx).

    Built from raw expressions (``Dynamics(x, u, xdot)``, which may contain
    :class:`~crocas.ocp.Parameter` objects, e.g. a mass known only at run time), or subclassed with
    :meth:`xdot` overridden (``state`` and ``nu`` set by the subclass), as robot dynamics do.
    """

    state: StateAbstract
    nu: int

    def __init__(self, x: ca.SX, u: ca.SX, xdot: ca.SX, state: StateAbstract | None = None):
        x, u = symbol(x, "x"), symbol(u, "u")
        distinct_symbols(x, u)
        self.state = StateVector(x.size1()) if state is None else state
        if self.state.nx != x.size1():
            raise ValueError(f"x: expected size nx = {self.state.nx} of the given state, got size {x.size1()}")
        xdot = column(xdot, "xdot")
        if xdot.size1() != self.state.ndx:
            raise ValueError(f"xdot: expected size ndx = {self.state.ndx}, got size {xdot.size1()}")
        depends_only_on(xdot, [x, u], "xdot")
        self.nu = u.size1()
        self._fn = ca.Function("xdot", [x, u], [xdot], ["x", "u"], ["xdot"], {"allow_free": True})  # parameters stay symbols

    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """``f(x, u)`` (ndx,) as an expression of the given symbols."""
        return self._fn(x, u)


class DifferentialActionModel(ActionModelAbstract):
    r"""Dynamics plus a running cost rate ``ℓ(x, u)``: the continuous model that
    :class:`~crocas.ocp.IntegratedActionModel` discretises.

    Its numeric protocol reports ``xnext`` as ``ẋ`` (Crocoddyl's ``xout``) and ``Fx, Fu`` as
    ``∂ẋ/∂x`` (tangent) and ``∂ẋ/∂u``; ``diff_fn(x, u, p)`` takes its run-time ``parameters``
    like an action model's.
    """

    def __init__(self, dynamics: Dynamics, costs: Costs | None = None, name: str = "differential"):
        if not isinstance(dynamics, Dynamics):
            raise ValueError(f"dynamics: expected an ocp.Dynamics, got {type(dynamics).__name__}")
        self.dynamics = dynamics
        self.state = dynamics.state
        self.nu = dynamics.nu
        self.name = name
        costs = Costs() if costs is None else costs
        check_costs_dims(costs, self.state.nx, self.nu)
        self.costs = costs.snapshot()
        x, u = ca.SX.sym("x", self.state.nx), ca.SX.sym("u", self.nu)
        xdot = dynamics.xdot(x, u)
        lq = self.cost_lq(x, u)
        Fx, Fu = tangent_jacobian(xdot, self.state, x), ca.jacobian(xdot, u)
        outputs = dict(xnext=xdot, cost=lq.l, Fx=Fx, Fu=Fu, Lx=lq.Lx, Lu=lq.Lu, Lxx=lq.Lxx, Lxu=lq.Lxu, Luu=lq.Luu)
        self.parameters, self.calc_fn, self.diff_fn = node_functions(name, x, u, outputs)
        self.p_default = stacked_default(self.parameters)

    def cost_lq(self, x: ca.SX, u: ca.SX) -> LQ:
        """Gauss-Newton LQ of the cost rate at symbolic ``(x, u)``."""
        return costs_lq(self.costs, self.state, x, u)

    def create_data(self) -> ActionData:
        """Buffers of this model: ``xnext`` holds ``ẋ``, a tangent vector of size ndx (not nx)."""
        return ActionData(self.ndx, self.ndx, self.nu)

    def calc(self, x, u=None, data: ActionData | None = None, p=None):
        d = self.calc_diff(x, u, data, p)
        return d.xnext.copy(), d.cost

    def calc_diff(self, x, u=None, data: ActionData | None = None, p=None) -> ActionData:
        x, u = self._check_xu(x, u)
        data = self.create_data() if data is None else data
        return write_outputs(data, self.diff_fn(x, u, self._check_p(p)))
