r"""Terminal action models from a residual value network ``V(x) = ‖R(x)‖²``, with Gauss-Newton
derivatives

.. math::  V_x = 2 R_x^\top R, \qquad V_{xx} \approx 2 R_x^\top R_x \qquad (R_x = \partial R / \partial x).

Two adapters that agree to round-off:

- :class:`GaussNewtonTerminal` exports the network's layers into a CasADi expression; the model is
  an ordinary symbolic action model (residual ``√2 R``), so the OCP stays one CasADi graph and can be
  code-generated.
- :class:`TorchTerminal` keeps any ``torch.nn.Module`` computing ``R(x)`` and evaluates it through
  the numeric protocol (torch autograd for ``R_x``); solvers reach it through CasADi callbacks.
"""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import torch
from torch import nn

from .. import ocp
from ..ocp.validation import as_vector
from ..ocp.actions.protocol import CALC_OUTPUTS, DIFF_OUTPUTS, NODE_INPUTS
from ..ocp.actions.lq import integrate_jacobian
from .export import residual_expression
from .networks import ResidualValueNet


def _input_size(module: nn.Module) -> int | None:
    if isinstance(module, ResidualValueNet):
        return module.nx
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            return layer.in_features
    return None


def _check_network(module: nn.Module, state: ocp.StateAbstract) -> None:
    if not isinstance(module, nn.Module):
        raise ValueError(f"value_net: expected a torch.nn.Module, got {type(module).__name__}")
    if not isinstance(state, ocp.StateAbstract):
        raise ValueError(f"state: expected an ocp.StateAbstract, got {type(state).__name__}")
    n_in = _input_size(module)
    if n_in is not None and n_in != state.nx:
        raise ValueError(f"value_net: expected a network taking states of size nx = {state.nx}, got input size {n_in}")
    for name, p in list(module.named_parameters()) + list(module.named_buffers()):
        if p.is_floating_point() and not torch.isfinite(p).all():
            raise ValueError(f"value_net: parameter {name!r} holds non-finite values")


def _tangent_map(state: ocp.StateAbstract) -> ca.Function | None:
    """``x -> ∂(x ⊕ δx)/∂δx`` (nx × ndx) at ``δx = 0``; None for vector states (identity)."""
    xs = ca.SX.sym("x", state.nx)
    Dint = integrate_jacobian(state, xs)
    return None if Dint is None else ca.Function("Dint", [xs], [Dint])


class GaussNewtonTerminal(ocp.ActionModel):
    """Terminal model (``nu = 0``, ``x' = x``) with cost ``V(x) = ‖R(x)‖² = ½‖√2 R(x)‖²``, ``R``
    the CasADi export of ``value_net`` (a :class:`ResidualValueNet` or a ``Sequential`` of supported
    layers giving ``R``); Gauss-Newton ``Lxx = 2 RₓᵀRₓ``. ``weight`` scales the cost.

    With ``parametric=True`` the network's weights, biases and normalisation buffers are run-time
    :class:`~crocas.ocp.Parameter` objects named ``"<name>.<state_dict key>"`` (``weight_parameters``:
    key → Parameter): :meth:`load_weights` puts another network of the same architecture into a
    problem built on this model — compiled kernels included — without rebuilding anything.
    """

    def __init__(self, value_net: nn.Module, state: ocp.StateAbstract, weight: float = 1.0, name: str = "learned_terminal",
                 parametric: bool = False):
        _check_network(value_net, state)
        if not (np.isfinite(weight) and weight > 0):
            raise ValueError(f"weight: expected a finite weight > 0, got {weight!r}")
        x, u = ca.SX.sym("x", state.nx), ca.SX.sym("u", 0)
        self.weight_parameters: dict[str, ocp.Parameter] = {}
        R = residual_expression(value_net, x, self.weight_parameters if parametric else None, prefix=f"{name}.")
        self.residual_dim = R.size1()
        super().__init__(x, u, next_state=x, residual=np.sqrt(2.0 * weight) * R, state=state, name=name)
        self.calc_fn, self.diff_fn = self._matrix_functions(value_net, weight)

    def _matrix_functions(self, value_net: nn.Module, weight: float) -> tuple[ca.Function, ca.Function]:
        """``calc_fn`` / ``diff_fn`` with the same inputs and outputs as the scalar (SX) ones the
        base class builds, in MX: the layers stay matrix products, and ``Rₓ`` is MX's reverse/forward
        mode through them. The SX graph of a 64×3 network and its Jacobian is ~85 k scalar
        instructions, a 2 MB C file that gcc compiles in many minutes; the MX one is a few dozen
        matrix operations (loops in C), and evaluates faster interpreted too.

        ``cost = ½‖r‖²``, ``Lx = JᵀR``, ``Lxx = JᵀJ`` with ``r = √(2w) R(x)``, ``J = ∂r/∂x ·
        ∂(x ⊕ δx)/∂δx`` (tangent space), ``Fx = I`` (``x' = x``), no control."""
        state, nx, ndx = self.state, self.state.nx, self.state.ndx
        x, u, p = ca.MX.sym("x", nx), ca.MX.sym("u", 0), ca.MX.sym("p", self.nparam)
        slices, offset = {}, 0
        for param in self.parameters:   # p stacks the parameters column-major in this order
            slices[param.name] = ca.reshape(p[offset:offset + param.size], *param.shape)
            offset += param.size
        values = {key: slices[param.name] for key, param in self.weight_parameters.items()} or None
        r = np.sqrt(2.0 * weight) * residual_expression(value_net, x, values=values)
        J = ca.jacobian(r, x)
        Dint = _tangent_map(state)
        if Dint is not None:
            J = ca.mtimes(J, Dint(x))
        out = {"xnext": x, "cost": 0.5 * ca.dot(r, r), "Fx": ca.MX.eye(ndx), "Fu": ca.MX(ndx, 0),
               "Lx": ca.mtimes(J.T, r), "Lu": ca.MX(0, 1), "Lxx": ca.mtimes(J.T, J), "Lxu": ca.MX(ndx, 0), "Luu": ca.MX(0, 0)}
        calc = ca.Function(self.calc_fn.name(), [x, u, p], [out[n] for n in CALC_OUTPUTS], list(NODE_INPUTS), list(CALC_OUTPUTS))
        diff = ca.Function(self.diff_fn.name(), [x, u, p], [out[n] for n in DIFF_OUTPUTS], list(NODE_INPUTS), list(DIFF_OUTPUTS))
        return calc, diff

    def weight_values(self, value_net: nn.Module) -> dict[str, np.ndarray]:
        """Parameter name → value of ``value_net``'s tensors, for a parametric model (same architecture)."""
        if not self.weight_parameters:
            raise ValueError("value_net: this terminal was built with parametric=False; its weights are constants")
        _check_network(value_net, self.state)
        tensors = value_net.state_dict()
        missing = sorted(set(self.weight_parameters) - set(tensors))
        if missing:
            raise ValueError(f"value_net: expected the architecture this terminal was built from; it lacks {missing[:4]}")
        out = {}
        for key, param in self.weight_parameters.items():
            value = tensors[key].detach().cpu().double().numpy()
            if value.size != param.size:
                raise ValueError(f"value_net: {key!r} has {value.size} entries, the terminal's parameter {param.size}")
            out[param.name] = value.reshape(-1) if param.shape[1] == 1 else value.reshape(param.shape)
        return out

    def load_weights(self, problem: ocp.ShootingProblem, value_net: nn.Module) -> None:
        """Set ``value_net``'s weights in ``problem`` at its terminal node (this model must be it)."""
        if problem.terminal_model is not self:
            raise ValueError("problem: expected a problem whose terminal model is this GaussNewtonTerminal")
        for name, value in self.weight_values(value_net).items():
            problem.set_parameter(name, value, nodes=problem.T)


class TorchTerminal(ocp.NumericActionModel):
    """Terminal model from any ``torch.nn.Module`` ``R: (B, nx) -> (B, nr)`` through the numeric
    protocol: ``cost = w‖R(x)‖²``, ``Lx = 2w RₓᵀR``, ``Lxx = 2w RₓᵀRₓ`` with ``Rₓ`` by torch
    autograd (float64), taken in the tangent space (``Rₓ = ∂R/∂x · ∂(x ⊕ δx)/∂δx``) on manifolds. The module is deep-copied at construction (the model is immutable); for a
    :class:`ResidualValueNet` its ``residual`` method is used."""

    def __init__(self, value_net: nn.Module, state: ocp.StateAbstract, weight: float = 1.0, name: str = "torch_terminal"):
        _check_network(value_net, state)
        if not (np.isfinite(weight) and weight > 0):
            raise ValueError(f"weight: expected a finite weight > 0, got {weight!r}")
        net = copy.deepcopy(value_net).double().eval()
        for p in net.parameters():
            p.requires_grad_(False)
        self._net, self.weight = net, float(weight)
        self._R = net.residual if isinstance(net, ResidualValueNet) else net
        super().__init__(state, 0, name)
        self._Dint = _tangent_map(state)
        with torch.no_grad():
            probe = self._R(torch.zeros(1, state.nx, dtype=torch.float64))
        if probe.ndim != 2 or probe.shape[0] != 1:
            raise ValueError(f"value_net: expected an output of shape (B, nr) for input (B, nx), got {tuple(probe.shape)}")
        self.residual_dim = probe.shape[1]

    def _residual(self, x: np.ndarray | torch.Tensor) -> torch.Tensor:
        r = self._R(torch.as_tensor(x, dtype=torch.float64).reshape(1, -1))[0]
        if not torch.isfinite(r).all():
            x_val = x.detach().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
            raise ValueError(f"value_net: non-finite residual {r.detach().tolist()} at x = {x_val.tolist()}")
        return r

    def calc(self, x, u=None, data: ocp.ActionData | None = None, p=None):
        x = as_vector(x, "x", size=self.nx, finite=False)
        with torch.no_grad():
            r = self._residual(x).numpy()
        cost = self.weight * float(r @ r)
        if data is not None:
            data.xnext[:] = x
            data.cost = cost
        return x.copy(), cost

    def calc_diff(self, x, u=None, data: ocp.ActionData | None = None, p=None) -> ocp.ActionData:
        x = as_vector(x, "x", size=self.nx, finite=False)
        data = self.create_data() if data is None else data
        xt = torch.as_tensor(x, dtype=torch.float64)
        J = torch.autograd.functional.jacobian(lambda z: self._residual(z), xt).numpy()   # ∂R/∂x (nr, nx)
        if self._Dint is not None:  # tangent space: ∂R(x ⊕ δx)/∂δx = ∂R/∂x · ∂(x ⊕ δx)/∂δx (nr, ndx)
            J = J @ np.asarray(self._Dint(x), dtype=float)
        with torch.no_grad():
            r = self._residual(x).numpy()
        data.xnext[:] = x
        data.cost = self.weight * float(r @ r)
        data.Fx[:, :] = np.eye(self.ndx)
        data.Lx[:] = 2.0 * self.weight * J.T @ r
        data.Lxx[:, :] = 2.0 * self.weight * J.T @ J
        return data


def zero_terminal(state: ocp.StateAbstract, name: str = "zero_terminal") -> ocp.ActionModel:
    """Terminal model with zero cost (∂PVP's first iteration: no terminal cost)."""
    x, u = ca.SX.sym("x", state.nx), ca.SX.sym("u", 0)
    return ocp.ActionModel(x, u, next_state=x, state=state, name=name)
