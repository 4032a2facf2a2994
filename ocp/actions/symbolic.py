"""Action models built from CasADi expressions, compiled into CasADi ``Function`` objects."""

from __future__ import annotations

import weakref
from typing import Sequence

import casadi as ca
import numpy as np

from ..parameters import depends_only_on
from ..validation import casadi_name, column, distinct_symbols, symbol
from ..activations import WeightedQuadratic
from ..constraints import Constraints, check_bounds
from ..costs import Costs
from ..intermediates import jacobians, owners_in, resolve
from ..parameters import Parameter, constant, parameters_in, stacked_default, stacked_symbol
from ..states import StateAbstract, StateVector
from .base import ActionModelAbstract, FunctionProtocol
from .names import CONSTRAINT_DIFF_OUTPUTS, DIFF_OUTPUTS, NODE_INPUTS
from .lq import LQ, costs_lq, exact_lq, integrate_jacobian, point_jacobians, residual_lq


#: model -> its expressions ``(x, u, xnext, cost)`` before the intermediates are resolved (they are SX graphs of the
#: declaration, held for the second-order kernels of :mod:`crocas.ocp.sensitivities`; not part of a pickled model).
_NODE_EXPRESSIONS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def node_expressions(model) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX] | None:
    """``(x, u, xnext, cost)`` of a symbolic action model as declared — the intermediates of its dynamics still as
    their symbols (:mod:`crocas.ocp.intermediates`) — or None (another kind of model, or one unpickled here)."""
    return _NODE_EXPRESSIONS.get(model)


def node_functions(
    name: str, x: ca.SX, u: ca.SX, outputs: dict[str, ca.SX], extra: Sequence[ca.SX] = (),
    names: Sequence[str] = DIFF_OUTPUTS,
) -> tuple[tuple[Parameter, ...], ca.Function, ca.Function]:
    """The run-time parameters of a node's expressions and its ``calc_fn(x, u, p)`` /
    ``diff_fn(x, u, p)`` (``outputs`` holds every name of ``names``: ``DIFF_OUTPUTS``, or
    ``DIFFERENTIAL_OUTPUTS`` for a continuous model; ``calc_fn`` returns the first two). ``extra``
    are further expressions of the node (e.g. its path constraints) whose parameters belong to it
    too. Raises ValueError if anything depends on a symbol that is neither ``x``, ``u`` nor a Parameter."""
    exprs = resolve([outputs[k] for k in names] + list(extra))   # intermediates by their values, shared
    outputs = dict(zip(names, exprs))
    params = parameters_in(exprs, [x, u], name)   # refuses any other free symbol, with its name
    p = stacked_symbol(params)
    calc = ca.Function(casadi_name(f"{name}_calc"), [x, u, p], [outputs[k] for k in names[:2]],
                       list(NODE_INPUTS), list(names[:2]))
    diff = ca.Function(casadi_name(f"{name}_diff"), [x, u, p], [outputs[k] for k in names],
                       list(NODE_INPUTS), list(names))
    return params, calc, diff


def check_costs_dims(costs: Costs, nx: int, nu: int) -> None:
    """Raise if the residuals of ``costs`` were declared for other sizes than ``(nx, nu)``."""
    if not isinstance(costs, Costs):
        raise ValueError(f"costs: expected an ocp.Costs, got {type(costs).__name__}")
    if costs.nx is not None and costs.nx != nx:
        raise ValueError(f"costs: expected residuals of a state of size nx = {nx}, got nx = {costs.nx}")
    if costs.nu is not None and costs.nu != nu:
        raise ValueError(f"costs: expected residuals of a control of size nu = {nu}, got nu = {costs.nu}")


def check_residual_dynamics(costs: Costs, dynamics) -> None:
    """Raise if a residual of ``costs`` reads the intermediate expressions (e.g. contact forces) of
    other dynamics than the node's ``dynamics``: it would cost quantities of a different model."""
    for item in costs.items:
        # (a ScalarCost item and impulse dynamics declare neither)
        need, have = getattr(item.residual, "controls", None), getattr(dynamics, "controls", "generic")
        if need is not None and have != "generic" and need != have:   # generic dynamics: the user's word for it
            raise ValueError(
                f"costs: item {item.name!r} ({type(item.residual).__name__}) reads the control as {need}, but the "
                f"control of {dynamics!r} is {have} (under inverse dynamics build "
                "JointEffort from the dynamics: JointEffort(dynamics))"
            )
        own = getattr(item.residual, "dynamics", None)
        if own is not None and own is not dynamics:
            raise ValueError(
                f"costs: item {item.name!r} reads the quantities of {own!r}, expected this node's dynamics {dynamics!r} "
                "(build the residual from the same dynamics object as the node)"
            )


def check_intermediate_owners(exprs: Sequence[ca.SX], allowed: Sequence[object], what: str) -> None:
    """Raise if ``exprs`` (a node's costs or constraints) read intermediate quantities — contact forces,
    constrained accelerations — of dynamics other than ``allowed`` (the node's own): a residual built from
    another dynamics object would cost that model's forces, silently, whether or not it says which it reads."""
    foreign = [o for o in owners_in(exprs) if all(o is not a for a in allowed)]
    if foreign:
        own = ", ".join(repr(a) for a in allowed) or "none (this model has no dynamics of its own)"
        raise ValueError(f"{what}: read the quantities (forces, accelerations) of {foreign[0]!r}, expected only this node's "
                         f"dynamics: {own} (build every residual from the node's own dynamics object)")


def cost_lq(
    state: StateAbstract,
    x: ca.SX,
    u: ca.SX,
    cost: ca.SX | None = None,
    residual: ca.SX | None = None,
    weights: Sequence[float] | np.ndarray | None = None,
    costs: Costs | None = None,
) -> LQ:
    """The LQ of one of: an explicit ``cost`` (exact Hessian), a ``residual`` with optional
    diagonal ``weights`` (``½ rᵀ diag(w) r``, Gauss-Newton) or a :class:`Costs` sum."""
    given = [n for n, v in (("cost", cost), ("residual", residual), ("costs", costs)) if v is not None]
    if len(given) > 1:
        raise ValueError(f"cost, residual, costs: expected at most one of them, got {given}")
    if weights is not None and residual is None:
        raise ValueError("weights: only meaningful together with residual=")
    if cost is not None:
        cost = column(cost, "cost")
        if cost.shape != (1, 1):
            raise ValueError(f"cost: expected a scalar expression, got shape {cost.shape}")
        depends_only_on(cost, [x, u], "cost")
        return exact_lq(state, x, u, cost)
    if residual is not None:
        r = column(residual, "residual")
        depends_only_on(r, [x, u], "residual")
        w = np.ones(r.size1()) if weights is None else constant(weights, "weights")
        n = w.size if isinstance(w, Parameter) else np.size(w)
        if n != r.size1():
            raise ValueError(f"weights: expected size {r.size1()} (the residual's), got size {n}")
        return residual_lq(state, x, u, r, WeightedQuadratic(w), 1.0)
    if costs is not None:
        check_costs_dims(costs, state.nx, u.size1())
        return costs_lq(costs.snapshot(), state, x, u)
    return LQ.zero(state.ndx, u.size1())


class SymbolicActionModel(FunctionProtocol, ActionModelAbstract):
    """An action model whose transition and LQ are CasADi expressions of symbols ``x``, ``u``.

    It compiles two Functions with named inputs ``(x, u, p)``:

    - ``calc_fn  -> (xnext, cost)``
    - ``diff_fn  -> (xnext, cost, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu)``

    which solvers map over the horizon and code-generate. ``p`` stacks the run-time
    :class:`~crocas.ocp.Parameter` objects found in the expressions (``parameters``, defaults
    ``p_default``); any other free symbol is refused.
    """

    def __init__(
        self, state: StateAbstract, x: ca.SX, u: ca.SX, xnext: ca.SX, lq: LQ, name: str = "action",
        u_bounds: tuple | None = None, constraints: Constraints | None = None, dynamics: Sequence[object] = (),
    ):
        self.state = state
        self.nu = u.size1()
        self.name = name
        g = self._declare_constraints(x, u, u_bounds, constraints)
        # costs and constraints may read the intermediates of the node's dynamics (given, or found in xnext) only
        check_intermediate_owners(list(lq) + [g], list(dynamics) + owners_in([xnext]), f"model {name!r}: its costs or constraints")
        Fx, Fu = point_jacobians(state, xnext, x, u)
        outputs = dict(xnext=xnext, cost=lq.l, Fx=Fx, Fu=Fu, Lx=lq.Lx, Lu=lq.Lu, Lxx=lq.Lxx, Lxu=lq.Lxu, Luu=lq.Luu)
        self.parameters, self.calc_fn, self.diff_fn = node_functions(name, x, u, outputs, extra=[g])
        _NODE_EXPRESSIONS[self] = (x, u, xnext, lq.l)
        self.p_default = stacked_default(self.parameters)
        p = stacked_symbol(self.parameters)
        self.constraint_fn = ca.Function(casadi_name(f"{self.name}_constraints"), [x, u, p], resolve([g]), list(NODE_INPUTS), ["g"])
        # the Jacobians through the intermediates' supplied derivatives (e.g. contact forces), as Fx, Fu are
        Gx, Gu = jacobians(g, x, u, integrate_jacobian(state, x)) if g.size1() else (ca.SX(0, state.ndx), ca.SX(0, self.nu))
        self.constraint_diff_fn = ca.Function(casadi_name(f"{self.name}_constraints_diff"), [x, u, p], resolve([g, Gx, Gu]),
                                              list(NODE_INPUTS), list(CONSTRAINT_DIFF_OUTPUTS))

    def _declare_constraints(self, x: ca.SX, u: ca.SX, u_bounds: tuple | None, constraints: Constraints | None) -> ca.SX:
        """Control box ``u_lb ≤ u ≤ u_ub`` (``has_control_limits``) and path constraints
        ``g_lb ≤ g(x, u) ≤ g_ub`` (``ng``); returns ``g``."""
        if u_bounds is None:
            self.u_lb, self.u_ub = np.full(self.nu, -np.inf), np.full(self.nu, np.inf)
        else:
            if not isinstance(u_bounds, (tuple, list)) or len(u_bounds) != 2:
                raise ValueError(f"u_bounds: expected a pair (lb, ub), got {u_bounds!r}")
            self.u_lb, self.u_ub = check_bounds(u_bounds[0], u_bounds[1], self.nu, "u_bounds")
        self.has_control_limits = bool(np.any(np.isfinite(self.u_lb)) or np.any(np.isfinite(self.u_ub)))
        if constraints is not None and not isinstance(constraints, Constraints):
            raise ValueError(f"constraints: expected an ocp.Constraints, got {type(constraints).__name__}")
        self.constraints = Constraints() if constraints is None else constraints.snapshot()
        parts, lbs, ubs = [], [], []
        for item in self.constraints.items:
            for dim, have in (("nx", self.state.nx), ("nu", self.nu)):
                want = getattr(item.residual, dim)
                if want is not None and want != have:
                    raise ValueError(f"constraint {item.name!r}: its residual expects {dim} = {want}, the model has {have}")
            parts.append(item.residual.expr(x, u))
            lbs.append(item.lb)
            ubs.append(item.ub)
        g = ca.vertcat(*parts) if parts else ca.SX(0, 1)
        self.ng = g.size1()
        self.g_lb = np.concatenate(lbs) if lbs else np.zeros(0)
        self.g_ub = np.concatenate(ubs) if ubs else np.zeros(0)
        return g

    def __repr__(self) -> str:
        extra = f", parameters={[q.name for q in self.parameters]}" if self.parameters else ""
        return f"{type(self).__name__}(name={self.name!r}, nx={self.nx}, ndx={self.ndx}, nu={self.nu}{extra})"


class ActionModel(SymbolicActionModel):
    """A discrete-time action model from raw CasADi expressions.

    Parameters
    ----------
    x, u : casadi.SX
        Symbols of the state (nx,) and control (nu,); ``u`` may be empty (``SX.sym("u", 0)``)
        for a terminal model.
    next_state : casadi.SX
        ``f(x, u)``, an expression of size nx.
    cost, residual, weights, costs
        At most one cost description: an explicit scalar ``cost`` (exact Hessian), a
        ``residual`` r with optional diagonal ``weights`` (cost ``½ rᵀ diag(w) r``, Gauss-Newton
        Hessian ``Rᵀ W R``), or an :class:`~crocas.ocp.Costs` sum. None of them: zero cost.
        Any of them may contain :class:`~crocas.ocp.Parameter` objects (``weights`` may be one).
    state : StateAbstract, optional
        Defaults to ``StateVector(nx)``.
    u_bounds : (lb, ub), optional
        Control box, enforced by the box solvers (clamping) and by ``SolverIpopt``.
    constraints : Constraints, optional
        Path constraints ``lb ≤ r(x, u) ≤ ub``, enforced by ``SolverIpopt``.

    Examples
    --------
    >>> x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    >>> dt = 0.1
    >>> m = ActionModel(x, u, next_state=x + dt * ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1]),
    ...                 residual=ca.vertcat(10 * x, u))
    >>> m.calc([1.0, 0.0, 0.0], [0.0, 0.0])[1]
    50.0
    """

    def __init__(
        self,
        x: ca.SX,
        u: ca.SX,
        next_state: ca.SX,
        cost: ca.SX | None = None,
        residual: ca.SX | None = None,
        weights: Sequence[float] | np.ndarray | None = None,
        costs: Costs | None = None,
        state: StateAbstract | None = None,
        name: str = "action",
        u_bounds: tuple | None = None,
        constraints: Constraints | None = None,
    ):
        x, u = symbol(x, "x"), symbol(u, "u")
        distinct_symbols(x, u)
        if x.numel() == 0:
            raise ValueError("x: expected a state symbol of size >= 1, got size 0")
        state = StateVector(x.size1()) if state is None else state
        if state.nx != x.size1():
            raise ValueError(f"x: expected size nx = {state.nx} of the given state, got size {x.size1()}")
        xnext = column(next_state, "next_state")
        if xnext.size1() != state.nx:
            raise ValueError(f"next_state: expected size nx = {state.nx}, got size {xnext.size1()}")
        depends_only_on(xnext, [x, u], "next_state")
        lq = cost_lq(state, x, u, cost=cost, residual=residual, weights=weights, costs=costs)
        super().__init__(state, x, u, xnext, lq, name=name, u_bounds=u_bounds, constraints=constraints)
