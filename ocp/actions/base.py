r"""Action models: the discrete-time building block of an optimal control problem.

An action model describes one node of the horizon: the transition and the cost

.. math::  x' = f(x, u), \qquad \ell(x, u)

and, through :meth:`ActionModelAbstract.calc_diff`, their linear-quadratic approximation at
``(x, u)``, written in Crocoddyl's symbols (tangent perturbations ``δx ∈ ℝⁿᵈˣ``, ``δu ∈ ℝⁿᵘ``)::

    f(x ⊕ δx, u + δu) ⊖ f(x, u) ≈ Fx δx + Fu δu                  Fx: (ndx, ndx), Fu: (ndx, nu)
    ℓ(x ⊕ δx, u + δu) ≈ ℓ + Lxᵀδx + Luᵀδu
                        + ½ δxᵀ Lxx δx + δxᵀ Lxu δu + ½ δuᵀ Luu δu    Lx: (ndx,), Lu: (nu,),
                                                                      Lxx: (ndx, ndx), Lxu: (ndx, nu),
                                                                      Luu: (nu, nu)

``xnext`` is ``f(x, u)`` (nx,) and ``cost`` is ``ℓ(x, u)``. For a cost that is a weighted residual,
``Lxx, Lxu, Luu`` are the Gauss-Newton terms ``Rᵀ W R``.

A *terminal* model is an action model whose control is ignored: either ``nu == 0``, or an
integrated model with ``dt = 0`` evaluated at ``u = 0``; solvers use only ``cost, Lx, Lxx`` there.

Numeric protocol (every model, symbolic or not): ``calc(x, u) -> (xnext, cost)`` and
``calc_diff(x, u) -> ActionData`` on NumPy arrays. Both accept an optional ``data`` created by
:meth:`create_data`, into which the results are written in place, and the node's parameter vector
``p`` (default: the model's ``p_default``); ``calc_diff`` computes everything from ``(x, u, p)``
itself and never relies on state left elsewhere.

Solver protocol (the node contract, :mod:`~crocas.ocp.actions.protocol`, checked by :func:`~crocas.ocp.actions.protocol.check_node_model` when a
problem is declared): the CasADi Functions ``calc_fn(x, u, p) -> (xnext, cost)``,
``diff_fn(x, u, p) -> DIFF_OUTPUTS`` and ``constraint_fn(x, u, p) -> g``, the sizes ``nx, ndx, nu,
nparam, ng``, the control box ``u_lb, u_ub`` (``has_control_limits``), the path constraints
(``constraints``, bounds ``g_lb, g_ub``) and the run-time ``parameters`` (:class:`~crocas.ocp.Parameter`,
stacked in that order into ``p``). Outputs are read by name (:data:`DIFF_OUTPUTS`, :class:`NodeDerivatives`),
never by position.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from ..validation import as_vector
from ..parameters import Parameter, stacked_default
from ..states import StateAbstract

from .names import CALC_OUTPUTS, DIFF_OUTPUTS, NODE_INPUTS, NodeDerivatives  # noqa: F401  (the contract's names)


def write_outputs(data: "ActionData", outputs: Mapping[str, Any] | Sequence[Any], names: Sequence[str] = DIFF_OUTPUTS) -> "ActionData":
    """Copy the outputs of a ``diff_fn`` (a dict by name, or a list in the order of ``names``) into
    the fields of ``data`` of the same names, in place; an output with no field of that name is refused."""
    items = list(outputs.items() if isinstance(outputs, Mapping) else zip(names, outputs))
    unknown = [key for key, _ in items if not isinstance(getattr(data, key, None), (np.ndarray, float, int))]
    if unknown:
        raise ValueError(f"outputs: {unknown} are no fields of {type(data).__name__} (its fields: "
                         f"{[k for k, v in vars(data).items() if isinstance(v, (np.ndarray, float))]})")
    for key, val in items:
        arr = np.asarray(val)
        if key == "cost":
            data.cost = arr.item()
        elif getattr(data, key).ndim == 1:
            getattr(data, key)[:] = arr.reshape(-1)
        else:
            getattr(data, key)[:, :] = arr
    return data


@dataclass
class DerivativeBuffers:
    """The cost and derivative buffers every node's data holds: ``cost``, ``Fx`` (ndx, ndx), ``Fu``
    (ndx, nu), ``Lx`` (ndx,), ``Lu`` (nu,), ``Lxx`` (ndx, ndx), ``Lxu`` (ndx, nu), ``Luu`` (nu, nu)."""

    ndx: int
    nu: int
    cost: float = field(init=False, default=0.0)
    Fx: np.ndarray = field(init=False)
    Fu: np.ndarray = field(init=False)
    Lx: np.ndarray = field(init=False)
    Lu: np.ndarray = field(init=False)
    Lxx: np.ndarray = field(init=False)
    Lxu: np.ndarray = field(init=False)
    Luu: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        ndx, nu = self.ndx, self.nu
        self.Fx, self.Fu = np.zeros((ndx, ndx)), np.zeros((ndx, nu))
        self.Lx, self.Lu = np.zeros(ndx), np.zeros(nu)
        self.Lxx, self.Lxu, self.Luu = np.zeros((ndx, ndx)), np.zeros((ndx, nu)), np.zeros((nu, nu))


class ActionData(DerivativeBuffers):
    """Mutable buffers of one node, sized from the model (see the module docstring for the maths):
    ``xnext`` (nx,) and the :class:`DerivativeBuffers`."""

    def __init__(self, nx: int, ndx: int, nu: int):
        self.nx = nx
        super().__init__(ndx, nu)
        self.xnext = np.zeros(nx)

    def __repr__(self) -> str:
        return f"ActionData(nx={self.nx}, ndx={self.ndx}, nu={self.nu}, cost={self.cost})"


class FunctionProtocol:
    """The numeric protocol of a model whose ``calc_fn`` / ``diff_fn`` are its definition: ``calc``
    and ``calc_diff`` evaluate them (mixed into :class:`ActionModelAbstract` subclasses)."""

    def calc(self, x, u=None, data: "ActionData | None" = None, p=None):
        x, u = self._check_xu(x, u)
        xnext, cost = self.calc_fn(x, u, self._check_p(p))
        xnext, cost = np.asarray(xnext).reshape(-1), float(cost)
        if data is not None:
            data.xnext[:] = xnext
            data.cost = cost
        return xnext, cost

    def calc_diff(self, x, u=None, data: "ActionData | None" = None, p=None) -> "ActionData":
        x, u = self._check_xu(x, u)
        data = self.create_data() if data is None else data
        return write_outputs(data, self.diff_fn(x, u, self._check_p(p)))


class NodeArguments:
    """What every model with numeric ``calc`` / ``calc_diff`` on ``(x, u, p)`` shares — a discrete action model
    and a continuous (differential) one: the sizes from its ``state``, ``nu`` and ``parameters``, and the
    checks of the numeric arguments."""

    state: StateAbstract
    nu: int
    name: str = "model"
    #: Run-time parameters, stacked in this order into ``p``; their stacked default values.
    parameters: tuple[Parameter, ...] = ()
    p_default: np.ndarray = np.zeros(0)

    @property
    def nparam(self) -> int:
        """Size of the stacked parameter vector ``p``."""
        return int(self.p_default.size)

    @property
    def nx(self) -> int:
        return self.state.nx

    @property
    def ndx(self) -> int:
        return self.state.ndx

    def _check_xu(self, x: np.ndarray, u: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        x = as_vector(x, "x", size=self.nx, finite=False)
        u = np.zeros(self.nu) if u is None else as_vector(u, "u", size=self.nu, finite=False)
        return x, u

    def stack_parameters(self, values: Mapping[str, Any] | None = None) -> np.ndarray:
        """The vector ``p`` of this model with the given parameters (name → value) and the others at
        their defaults, e.g. ``model.calc(x, u, p=model.stack_parameters({"damping": 0.3}))``."""
        values = dict(values or {})
        known = {q.name for q in self.parameters}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"values: model {self.name!r} has no parameter(s) {unknown} (its parameters: {sorted(known)})")
        return stacked_default(self.parameters, {q.name: q.check_value(values[q.name], f"value of parameter {q.name!r}")
                                                 for q in self.parameters if q.name in values})

    def _check_p(self, p: np.ndarray | None) -> np.ndarray:
        """The node parameter vector: ``p_default`` when None, else checked against ``np``."""
        if p is None:
            return self.p_default
        p = as_vector(p, "p", size=self.nparam)
        k = 0
        for q in self.parameters:   # switches (Parameter.allowed) take only their values here too
            if q.allowed is not None:
                q.check_value(q.unflat(p[k : k + q.size]), f"p: the entries of parameter {q.name!r}")
            k += q.size
        return p


class ActionModelAbstract(NodeArguments, ABC):
    """Base class of action models: a state space, a control size, the numeric protocol and the
    solver protocol (see the module docstring). Every concrete model sets all of the attributes
    declared here."""

    state: StateAbstract
    nu: int
    name: str = "action"
    #: ``(x, u, p) -> (xnext, cost)``
    calc_fn: ca.Function
    #: ``(x, u, p) -> DIFF_OUTPUTS``
    diff_fn: ca.Function
    #: ``(x, u, p) -> g`` (size ``ng``; path constraints ``g_lb ≤ g ≤ g_ub``)
    constraint_fn: ca.Function
    #: ``(x, u, p) -> (g, Gx, Gu)``: ``g`` and its Jacobians in the tangent of ``x`` (ng, ndx) and in ``u`` (ng, nu)
    constraint_diff_fn: ca.Function
    ng: int = 0
    g_lb: np.ndarray
    g_ub: np.ndarray
    #: The path constraints ``g`` comes from (an :class:`~crocas.ocp.Constraints`, empty if none).
    constraints: Any
    #: Control box ``u_lb ≤ u ≤ u_ub`` (±inf: no limit) and whether any entry is finite.
    u_lb: np.ndarray
    u_ub: np.ndarray
    has_control_limits: bool = False
    #: True when the Functions call back into Python (MX only, no code generation).
    is_numeric: bool = False

    def create_data(self) -> ActionData:
        """A fresh :class:`ActionData` sized for this model."""
        return ActionData(self.nx, self.ndx, self.nu)

    def quasi_static(self, x: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """A control (nu,) that holds the configuration of ``x`` at rest, where the model knows one
        (Crocoddyl's ``quasiStatic``: the usual warm start of legged OCPs), at the node's parameters ``p``
        (default: their defaults). Models without controls
        return an empty vector; models that know no such control raise NotImplementedError."""
        if self.nu == 0:
            return np.zeros(0)
        raise NotImplementedError(f"model {self.name!r} ({type(self).__name__}) knows no quasi-static control")

    @abstractmethod
    def calc(
        self, x: np.ndarray, u: np.ndarray | None = None, data: ActionData | None = None, p: np.ndarray | None = None
    ) -> tuple[np.ndarray, float]:
        """Next state (nx,) and cost at ``(x, u)``; ``u=None`` means zero control (terminal use)."""

    @abstractmethod
    def calc_diff(
        self, x: np.ndarray, u: np.ndarray | None = None, data: ActionData | None = None, p: np.ndarray | None = None
    ) -> ActionData:
        """All of ``xnext, cost, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu`` at ``(x, u)``."""
