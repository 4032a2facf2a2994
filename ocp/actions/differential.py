r"""Continuous-time models: dynamics ``ẋ = f(x, u)`` (a tangent vector, size ndx) plus a cost rate."""

from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca
import numpy as np

from ..parameters import depends_only_on
from ..validation import column, distinct_symbols, symbol
from ..constraints import Constraints
from ..costs import Costs
from ..parameters import stacked_default
from ..states import StateAbstract, StateVector
from ..intermediates import jacobians
from .base import DerivativeBuffers, NodeArguments, write_outputs
from .lq import LQ, costs_lq, integrate_jacobian
from .names import DIFFERENTIAL_OUTPUTS
from .symbolic import check_costs_dims, check_intermediate_owners, check_residual_dynamics, node_functions


class DynamicsAbstract(ABC):
    r"""Continuous dynamics ``ẋ = f(x, u)``, ``ẋ`` in the tangent space (size ndx): a ``state``, a
    control size ``nu`` and :meth:`xdot` as a CasADi expression. Robot dynamics
    (:class:`~crocas.models.FreeFwdDynamics`) and the classical systems subclass it."""

    state: StateAbstract
    nu: int
    #: What the control is: ``"actuation"`` (an actuation model's input — torques, thrusts: robot forward
    #: dynamics), ``"accelerations"`` (inverse dynamics) or ``"generic"``. A residual that reads the control
    #: as one of them (``JointEffort(actuation)`` reads it as torques) is refused on dynamics whose control is
    #: another specific kind (generic dynamics accept it: their author knows what their control is).
    controls: str = "generic"

    def node_constraints(self) -> Constraints:
        """Path constraints every running node of these dynamics carries (inverse dynamics: the unactuated
        torques ``τ_k = 0``); default none."""
        return Constraints()

    @abstractmethod
    def xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """``f(x, u)`` (ndx,) as an expression of the given symbols."""

    def node_xdot(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """``f(x, u)`` as the action models take it: at a node's own symbols it may hold
        :class:`~crocas.ocp.intermediates.Intermediate` symbols whose closed-form Jacobians replace
        CasADi's AD (robot dynamics: the analytic ABA / KKT derivatives); :meth:`xdot` is the plain
        expression. Default: :meth:`xdot`."""
        return self.xdot(x, u)

    def quasi_static(self, x: np.ndarray, values: dict | None = None) -> np.ndarray:
        """A control (nu,) that holds the configuration of ``x`` at rest (with the parameter ``values``
        ``{name: value}``), where the dynamics know one (robot dynamics do); NotImplementedError otherwise."""
        raise NotImplementedError(f"{type(self).__name__} knows no quasi-static control")


class Dynamics(DynamicsAbstract):
    r"""Continuous dynamics from raw expressions: ``Dynamics(x, u, xdot)`` (which may contain
    :class:`~crocas.ocp.Parameter` objects, e.g. a mass known only at run time)."""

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
        return self._fn(x, u)


class DifferentialActionModel(NodeArguments):
    r"""Dynamics plus a running cost rate ``ℓ(x, u)``: the continuous model that
    :class:`~crocas.ocp.IntegratedActionModel` discretises (not a node model itself: its outputs are ẋ,
    :data:`~crocas.ocp.actions.protocol.DIFFERENTIAL_OUTPUTS`, so a problem refuses it).

    Its numeric protocol writes ``ẋ`` into ``xout`` (Crocoddyl's name; a tangent vector of size
    ndx) and ``Fx, Fu`` as ``∂ẋ/∂x`` (tangent) and ``∂ẋ/∂u``; ``calc`` returns ``(xout, cost)``.
    ``diff_fn(x, u, p) -> DIFFERENTIAL_OUTPUTS`` takes its run-time ``parameters`` like an action
    model's.
    """

    def __init__(self, dynamics: DynamicsAbstract, costs: Costs | None = None, name: str = "differential"):
        if not isinstance(dynamics, DynamicsAbstract):
            raise ValueError(f"dynamics: expected an ocp.DynamicsAbstract (e.g. ocp.Dynamics), got {type(dynamics).__name__}")
        self.dynamics = dynamics
        self.state = dynamics.state
        self.nu = dynamics.nu
        self.name = name
        costs = Costs() if costs is None else costs
        check_costs_dims(costs, self.state.nx, self.nu)
        check_residual_dynamics(costs, dynamics)
        self.costs = costs.snapshot()
        x, u = ca.SX.sym("x", self.state.nx), ca.SX.sym("u", self.nu)
        xdot = dynamics.node_xdot(x, u)
        lq = self.cost_lq(x, u)
        check_intermediate_owners(list(lq), [dynamics], f"model {name!r}: its costs")
        Fx, Fu = jacobians(xdot, x, u, integrate_jacobian(self.state, x))
        outputs = dict(xout=xdot, cost=lq.l, Fx=Fx, Fu=Fu, Lx=lq.Lx, Lu=lq.Lu, Lxx=lq.Lxx, Lxu=lq.Lxu, Luu=lq.Luu)
        self.parameters, self.calc_fn, self.diff_fn = node_functions(name, x, u, outputs, names=DIFFERENTIAL_OUTPUTS)
        self.p_default = stacked_default(self.parameters)

    def cost_lq(self, x: ca.SX, u: ca.SX) -> LQ:
        """Gauss-Newton LQ of the cost rate at symbolic ``(x, u)``."""
        return costs_lq(self.costs, self.state, x, u)

    def create_data(self) -> "DifferentialActionData":
        """Buffers of this model (``xout``: ``ẋ``, size ndx)."""
        return DifferentialActionData(self.ndx, self.nu)

    def calc(self, x, u=None, data: "DifferentialActionData | None" = None, p=None):
        d = self.calc_diff(x, u, data, p)
        return d.xout.copy(), d.cost

    def calc_diff(self, x, u=None, data: "DifferentialActionData | None" = None, p=None) -> "DifferentialActionData":
        x, u = self._check_xu(x, u)
        data = self.create_data() if data is None else data
        return write_outputs(data, self.diff_fn(x, u, self._check_p(p)), DIFFERENTIAL_OUTPUTS)


class DifferentialActionData(DerivativeBuffers):
    """Buffers of a :class:`DifferentialActionModel`: ``xout`` = ẋ (ndx,) and the
    :class:`~crocas.ocp.actions.base.DerivativeBuffers` (``Fx, Fu``: of ẋ)."""

    def __init__(self, ndx: int, nu: int):
        super().__init__(ndx, nu)
        self.xout = np.zeros(ndx)

    def __repr__(self) -> str:
        return f"DifferentialActionData(ndx={self.ndx}, nu={self.nu}, cost={self.cost})"
