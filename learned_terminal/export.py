"""Translate torch MLPs into CasADi expressions, layer by layer: weights and normalisation buffers
become ``DM`` constants, or run-time :class:`~crocas.ocp.Parameter` objects (``parameters=``) so that a
compiled OCP takes new weights as data.

Supported layers: ``Linear``, ``Tanh``, ``ReLU``, ``ELU``, ``Softplus``, ``Sigmoid``, ``LeakyReLU``,
``Identity``, nested ``Sequential``, and crocas' :class:`~.networks.ResidualValueNet` (its residual)
and :class:`~.networks.TrajectoryNet`. Anything else raises a ``ValueError`` naming the layer — use
:class:`~.terminal.TorchTerminal` (numeric protocol) for such networks.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from torch import nn

from ..ocp import Parameter
from .networks import ResidualValueNet, TrajectoryNet


def _dm(t) -> ca.DM:
    return ca.DM(t.detach().cpu().double().numpy())


class _Constants:
    """Where an exported tensor goes: a DM (``parameters`` None) or a Parameter named
    ``prefix + <the tensor's name in the module>``, recorded in ``parameters`` (name → Parameter)."""

    def __init__(self, parameters: dict | None, prefix: str):
        self.parameters, self.prefix = parameters, prefix

    def __call__(self, tensor, name: str):
        if self.parameters is None:
            return _dm(tensor)
        value = tensor.detach().cpu().double().numpy()
        shape = value.shape if value.ndim == 2 else (max(value.size, 1), 1)
        param = Parameter(self.prefix + name, shape, value.reshape(shape))
        self.parameters[name] = param
        return param.sym


class _Given:
    """Where an exported tensor goes: the given CasADi matrix of its ``state_dict`` key (e.g. the
    slices of an MX parameter vector)."""

    def __init__(self, values: dict):
        self.values = values

    def __call__(self, tensor, name: str):
        return self.values[name]


def _layer(layer: nn.Module, z: ca.SX, const: _Constants, path: str) -> ca.SX:
    if isinstance(layer, nn.Sequential):
        for i, sub in enumerate(layer):
            z = _layer(sub, z, const, f"{path}{i}.")
        return z
    if isinstance(layer, nn.Linear):
        out = ca.mtimes(const(layer.weight, path + "weight"), z)
        return out + const(layer.bias, path + "bias") if layer.bias is not None else out
    if isinstance(layer, nn.Tanh):
        return ca.tanh(z)
    if isinstance(layer, nn.ReLU):
        return ca.if_else(z > 0, z, 0.0)   # torch's derivative at 0 is 0 (CasADi's fmax gives ½ there)
    if isinstance(layer, nn.ELU):
        return ca.if_else(z > 0, z, layer.alpha * (ca.exp(z) - 1))
    if isinstance(layer, nn.Softplus):
        b = float(layer.beta)
        return ca.if_else(b * z > layer.threshold, z, ca.log1p(ca.exp(b * z)) / b)
    if isinstance(layer, nn.Sigmoid):
        return 1 / (1 + ca.exp(-z))
    if isinstance(layer, nn.LeakyReLU):
        return ca.if_else(z > 0, z, layer.negative_slope * z)
    if isinstance(layer, nn.Identity):
        return z
    raise ValueError(
        f"module: cannot export layer {type(layer).__name__} to CasADi (supported: Linear, Tanh, ReLU, ELU, "
        "Softplus, Sigmoid, LeakyReLU, Identity, Sequential); use learned_terminal.TorchTerminal instead"
    )


def residual_expression(module: nn.Module, x: ca.SX, parameters: dict | None = None, prefix: str = "",
                        values: dict | None = None) -> ca.SX:
    """The CasADi expression of ``module``'s output at the symbol ``x`` (SX or MX): ``R(x)`` of a
    :class:`ResidualValueNet`, the flattened prediction of a :class:`TrajectoryNet`, or a plain
    ``Sequential``'s output. With a dict ``parameters``, every weight, bias and normalisation buffer
    is a run-time :class:`~crocas.ocp.Parameter` named ``prefix`` + its ``state_dict`` key (e.g.
    ``"value.body.0.weight"``), recorded there under that key; with ``values`` (``state_dict`` key →
    CasADi matrix of the tensor's shape, column vectors for 1-D tensors) they are those matrices;
    otherwise they are constants."""
    const = _Given(values) if values is not None else _Constants(parameters, prefix)
    symbolic = parameters is not None or values is not None
    if isinstance(module, ResidualValueNet):
        z = (x - const(module.x_mean, "x_mean")) / const(module.x_scale, "x_scale")
        scale = ca.sqrt(const(module.v_scale, "v_scale")) if symbolic else np.sqrt(float(module.v_scale))
        return scale * _layer(module.body, z, const, "body.")
    if isinstance(module, TrajectoryNet):
        z = (x - const(module.x_mean, "x_mean")) / const(module.x_scale, "x_scale")
        return const(module.y_mean, "y_mean") + const(module.y_scale, "y_scale") * _layer(module.body, z, const, "body.")
    return _layer(module, x, const, "")


def to_function(module: nn.Module, nx: int, name: str = "net") -> ca.Function:
    """``module`` as a ``casadi.Function`` ``x (nx,) -> y``."""
    x = ca.SX.sym("x", nx)
    return ca.Function(name, [x], [residual_expression(module, x)], ["x"], ["y"])
