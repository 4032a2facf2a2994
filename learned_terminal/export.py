"""Translate torch MLPs into CasADi expressions, layer by layer (weights become ``DM`` constants).

Supported layers: ``Linear``, ``Tanh``, ``ReLU``, ``ELU``, ``Softplus``, ``Sigmoid``, ``LeakyReLU``,
``Identity``, nested ``Sequential``, and crocas' :class:`~.networks.ResidualValueNet` (its residual)
and :class:`~.networks.TrajectoryNet`. Anything else raises a ``ValueError`` naming the layer — use
:class:`~.terminal.TorchTerminal` (numeric protocol) for such networks.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from torch import nn

from .networks import ResidualValueNet, TrajectoryNet


def _dm(t) -> ca.DM:
    return ca.DM(t.detach().cpu().double().numpy())


def _layer(layer: nn.Module, z: ca.SX) -> ca.SX:
    if isinstance(layer, nn.Sequential):
        for sub in layer:
            z = _layer(sub, z)
        return z
    if isinstance(layer, nn.Linear):
        out = ca.mtimes(_dm(layer.weight), z)
        return out + _dm(layer.bias) if layer.bias is not None else out
    if isinstance(layer, nn.Tanh):
        return ca.tanh(z)
    if isinstance(layer, nn.ReLU):
        return ca.fmax(z, 0)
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


def residual_expression(module: nn.Module, x: ca.SX) -> ca.SX:
    """The CasADi expression of ``module``'s output at the symbol ``x``: ``R(x)`` of a
    :class:`ResidualValueNet`, the flattened prediction of a :class:`TrajectoryNet`, or a plain
    ``Sequential``'s output."""
    if isinstance(module, ResidualValueNet):
        z = (x - _dm(module.x_mean)) / _dm(module.x_scale)
        return np.sqrt(float(module.v_scale)) * _layer(module.body, z)
    if isinstance(module, TrajectoryNet):
        z = (x - _dm(module.x_mean)) / _dm(module.x_scale)
        return _dm(module.y_mean) + _dm(module.y_scale) * _layer(module.body, z)
    return _layer(module, x)


def to_function(module: nn.Module, nx: int, name: str = "net") -> ca.Function:
    """``module`` as a ``casadi.Function`` ``x (nx,) -> y``."""
    x = ca.SX.sym("x", nx)
    return ca.Function(name, [x], [residual_expression(module, x)], ["x"], ["y"])
