r"""The node contract: what problems, solvers, MOTO and ∂PVP accept of an action model — declared once, checked.

A node model (:class:`~crocas.ocp.ActionModelAbstract`) offers

- sizes ``nx, ndx`` (its ``state``, a :class:`~crocas.ocp.StateAbstract`), ``nu`` and ``nparam`` (the size of
  its stacked run-time ``parameters``, :class:`~crocas.ocp.Parameter`\ s, whose defaults are ``p_default``);
- four CasADi Functions of the named inputs :data:`NODE_INPUTS` ``(x (nx), u (nu), p (nparam))``:
  ``calc_fn -> CALC_OUTPUTS``, ``diff_fn -> DIFF_OUTPUTS``, ``constraint_fn -> ("g",)`` (size ``ng``) and
  ``constraint_diff_fn -> ("g", "Gx", "Gu")`` (its tangent Jacobians, for the constrained solvers),
  with the shapes of :func:`output_shapes` and no free symbols — solvers read their outputs by name;
- the control box ``u_lb, u_ub`` (nu,) (``has_control_limits``), the path-constraint bounds ``g_lb, g_ub``
  (ng,) and the ``constraints`` they come from (a :class:`~crocas.ocp.Constraints`);
- the numeric protocol ``calc(x, u=None, data=None, p=None) -> (xnext, cost)`` and
  ``calc_diff(x, u=None, data=None, p=None) -> ActionData`` on NumPy arrays (``p`` default: ``p_default``).

:func:`check_node_model` enforces the declarative part; :class:`~crocas.ocp.ShootingProblem` calls it on
every model it is given, so a model that breaks the contract is refused when the problem is declared, with
an error naming the model and what is wrong — never deep inside a solve.

Continuous dynamics (:class:`~crocas.ocp.DynamicsAbstract`) are the other contract: ``state``, ``nu``,
``xdot(x, u)`` and ``node_xdot(x, u)`` (the expression at a node's own symbols, possibly with
:mod:`~crocas.ocp.intermediates`), the ``parameters`` they contain, and ``quasi_static(x, values)`` where
they know one. Residuals that read a dynamics' intermediate quantities (contact forces) name it
(``residual.dynamics``); a node refuses residuals that read another dynamics' quantities.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..constraints import Constraints
from ..parameters import Parameter
from ..states import StateAbstract
from .base import ActionModelAbstract
from .names import (  # noqa: F401  (the contract's vocabulary, declared there)
    CALC_OUTPUTS, CONSTRAINT_DIFF_OUTPUTS, CONSTRAINT_OUTPUTS, DIFF_OUTPUTS, DIFFERENTIAL_OUTPUTS, NODE_INPUTS, NodeDerivatives,
)

def output_shapes(nx: int, ndx: int, nu: int, ng: int = 0) -> dict[str, tuple[int, int]]:
    """The (rows, cols) of every output name of the node Functions."""
    return {"xnext": (nx, 1), "xout": (ndx, 1), "cost": (1, 1), "Fx": (ndx, ndx), "Fu": (ndx, nu), "Lx": (ndx, 1),
            "Lu": (nu, 1), "Lxx": (ndx, ndx), "Lxu": (ndx, nu), "Luu": (nu, nu), "g": (ng, 1), "Gx": (ng, ndx), "Gu": (ng, nu)}


def _check_function(fn, name: str, outputs: tuple[str, ...], nx: int, nparam: int, nu: int, shapes: dict, where: str) -> None:
    if not isinstance(fn, ca.Function):
        raise ValueError(f"{where}: expected {name} to be a casadi.Function, got {type(fn).__name__}")
    if tuple(fn.name_in()) != NODE_INPUTS:
        raise ValueError(f"{where}: expected {name} inputs named {NODE_INPUTS}, got {tuple(fn.name_in())}")
    for i, (inp, want) in enumerate(zip(NODE_INPUTS, ((nx, 1), (nu, 1), (nparam, 1)))):
        got = fn.sparsity_in(i).shape
        if got != want and not (want[0] == 0 and 0 in got):
            raise ValueError(f"{where}: expected {name} input {inp!r} of shape {want}, got {got}")
    if tuple(fn.name_out()) != outputs:
        raise ValueError(f"{where}: expected {name} outputs named {outputs}, got {tuple(fn.name_out())}")
    for i, out in enumerate(outputs):
        got, want = fn.sparsity_out(i).shape, shapes[out]
        if got != want and not (0 in want and 0 in got):
            raise ValueError(f"{where}: expected {name} output {out!r} of shape {want}, got {got}")
    if fn.has_free():
        raise ValueError(f"{where}: {name} has free symbols {fn.get_free()} (every symbol must be x, u or an ocp.Parameter)")


def check_node_model(model, where: str) -> None:
    """Raise ``ValueError`` (naming ``where``, e.g. ``"running_models[3]"``) when ``model`` does not meet the
    node contract of the module docstring."""
    if not isinstance(model, ActionModelAbstract):
        raise ValueError(f"{where}: expected an ocp.ActionModelAbstract, got {type(model).__name__}")
    where = f"{where} ({model.name!r})"
    if not isinstance(getattr(model, "state", None), StateAbstract):
        raise ValueError(f"{where}: expected its state to be an ocp.StateAbstract, got {type(getattr(model, 'state', None)).__name__}")
    nu = model.nu
    if isinstance(nu, bool) or not isinstance(nu, (int, np.integer)) or nu < 0:
        raise ValueError(f"{where}: expected nu to be an integer >= 0, got {nu!r}")
    params = model.parameters
    if not isinstance(params, tuple) or not all(isinstance(q, Parameter) for q in params):
        raise ValueError(f"{where}: expected parameters to be a tuple of ocp.Parameter, got {params!r}")
    nparam = sum(q.size for q in params)
    if np.shape(model.p_default) != (nparam,):
        raise ValueError(f"{where}: expected p_default of shape ({nparam},) (its parameters stacked), got {np.shape(model.p_default)}")
    ng = model.ng
    shapes = output_shapes(model.nx, model.ndx, nu, ng)
    _check_function(model.calc_fn, "calc_fn", CALC_OUTPUTS, model.nx, nparam, nu, shapes, where)
    _check_function(model.diff_fn, "diff_fn", DIFF_OUTPUTS, model.nx, nparam, nu, shapes, where)
    _check_function(model.constraint_fn, "constraint_fn", CONSTRAINT_OUTPUTS, model.nx, nparam, nu, shapes, where)
    _check_function(model.constraint_diff_fn, "constraint_diff_fn", CONSTRAINT_DIFF_OUTPUTS, model.nx, nparam, nu, shapes, where)
    for name, arr, n in (("u_lb", model.u_lb, nu), ("u_ub", model.u_ub, nu), ("g_lb", model.g_lb, ng), ("g_ub", model.g_ub, ng)):
        if np.shape(arr) != (n,):
            raise ValueError(f"{where}: expected {name} of shape ({n},), got {np.shape(arr)}")
    for kind, lb, ub in (("u", model.u_lb, model.u_ub), ("g", model.g_lb, model.g_ub)):
        lb, ub = np.asarray(lb, float), np.asarray(ub, float)
        if np.isnan(lb).any() or np.isnan(ub).any():
            raise ValueError(f"{where}: expected {kind}_lb, {kind}_ub that are numbers or ±inf, got NaN")
        if np.any(lb > ub):
            raise ValueError(f"{where}: expected {kind}_lb <= {kind}_ub, got lb > ub at indices {np.nonzero(lb > ub)[0].tolist()}")
    if bool(model.has_control_limits) != bool(np.any(np.isfinite(model.u_lb)) or np.any(np.isfinite(model.u_ub))):
        raise ValueError(f"{where}: has_control_limits = {model.has_control_limits} contradicts its bounds u_lb, u_ub")
    if not isinstance(model.constraints, Constraints):
        raise ValueError(f"{where}: expected constraints to be an ocp.Constraints (empty if none), got {type(model.constraints).__name__}")
