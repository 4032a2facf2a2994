r"""The networks of ∂PVP: a residual value network and state/control trajectory networks.

Both normalise their input with fixed buffers (``x_mean``, ``x_scale``) set from the training data
(:meth:`fit_normalisation`); the buffers are part of the ``state_dict`` and of the CasADi export, so a
saved network is self-contained.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

from ..ocp.validation import integer

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "softplus": nn.Softplus, "sigmoid": nn.Sigmoid}


def _check_sizes(name: str, value, minimum: int = 1) -> None:
    integer(value, name, minimum)


def mlp(n_in: int, hidden: Sequence[int], n_out: int, activations: Sequence[str]) -> nn.Sequential:
    """``Linear → act → … → Linear`` with ``len(hidden)`` hidden layers; ``activations[i]`` follows
    hidden layer ``i`` (names from :data:`ACTIVATIONS`)."""
    hidden = list(hidden)
    for i, h in enumerate(hidden):
        _check_sizes(f"hidden[{i}]", h)
    if len(activations) != len(hidden):
        raise ValueError(f"activations: expected {len(hidden)} names (one per hidden layer), got {list(activations)}")
    layers: list[nn.Module] = []
    sizes = [n_in] + hidden
    for i, act in enumerate(activations):
        if act not in ACTIVATIONS:
            raise ValueError(f"activations[{i}]: expected one of {sorted(ACTIVATIONS)}, got {act!r}")
        layers += [nn.Linear(sizes[i], sizes[i + 1]), ACTIVATIONS[act]()]
    layers.append(nn.Linear(sizes[-1], n_out))
    return nn.Sequential(*layers)


class _Normalised(nn.Module):
    """Input normalisation ``z = (x − x_mean) / x_scale`` with buffers, and an input-size check."""

    def __init__(self, nx: int):
        super().__init__()
        _check_sizes("nx", nx)
        self.nx = nx
        self.register_buffer("x_mean", torch.zeros(nx, dtype=torch.float64))
        self.register_buffer("x_scale", torch.ones(nx, dtype=torch.float64))

    def _input(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.nx:
            raise ValueError(f"x: expected states of size nx = {self.nx} in the last dimension, got shape {tuple(x.shape)}")
        return (x - self.x_mean) / self.x_scale

    @torch.no_grad()
    def _fit_input(self, X: torch.Tensor) -> None:
        self.x_mean.copy_(X.mean(0))
        std = X.std(0) if X.shape[0] > 1 else torch.ones_like(self.x_scale)
        self.x_scale.copy_(torch.where(std > 1e-8, std, torch.ones_like(std)))


class ResidualValueNet(_Normalised):
    r"""``V(x) = ‖R(x)‖²`` with ``R(x) = √s · MLP((x − x̄)/σ)``.

    Shapes: ``x`` (..., nx) → ``residual`` (..., residual_dim), ``forward`` (...,). ``s`` (buffer
    ``v_scale``) brings the MLP's O(1) outputs to the scale of the training values. Defaults follow
    the paper: 3 hidden tanh layers, a residual of dimension 3.
    """

    def __init__(self, nx: int, hidden: Sequence[int] = (64, 64, 64), residual_dim: int = 3, activation: str = "tanh"):
        super().__init__(nx)
        _check_sizes("residual_dim", residual_dim)
        self.residual_dim = residual_dim
        self.body = mlp(nx, hidden, residual_dim, [activation] * len(hidden)).double()
        self.register_buffer("v_scale", torch.ones((), dtype=torch.float64))

    def residual(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sqrt(self.v_scale) * self.body(self._input(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (self.residual(x) ** 2).sum(-1)

    def value_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``V(x)`` (B,) and ``∇ₓV(x)`` (B, nx) by autograd; keeps the graph (for Sobolev losses)."""
        x = x.detach().requires_grad_(True)
        v = self(x)
        (g,) = torch.autograd.grad(v.sum(), x, create_graph=True)
        return v, g

    @torch.no_grad()
    def fit_normalisation(self, X: torch.Tensor, V: torch.Tensor) -> None:
        """Set ``x_mean, x_scale`` from the states ``X`` (N, nx) and ``v_scale`` from the values ``V`` (N,)."""
        self._fit_input(X)
        self.v_scale.copy_(torch.clamp(V.abs().mean(), min=1e-8))


class TrajectoryNet(_Normalised):
    r"""``x0 ↦ Y`` (horizon, out_dim): the state trajectory (``out_dim = nx``) or the control
    trajectory (``out_dim = nu``) of the OCP solved from ``x0``.

    ``Y = ȳ + σ_y ⊙ MLP((x0 − x̄)/σ)`` reshaped; hidden activations cycle through ``activations``
    (the paper's ReLU, ELU, Tanh over 6 hidden layers by default).
    """

    def __init__(
        self, nx: int, horizon: int, out_dim: int, hidden: Sequence[int] = (128,) * 6,
        activations: Sequence[str] = ("relu", "elu", "tanh"),
    ):
        super().__init__(nx)
        _check_sizes("horizon", horizon)
        _check_sizes("out_dim", out_dim, 0)
        self.horizon, self.out_dim = horizon, out_dim
        acts = [activations[i % len(activations)] for i in range(len(hidden))]
        n_out = horizon * out_dim
        self.body = mlp(nx, hidden, n_out, acts).double()
        self.register_buffer("y_mean", torch.zeros(n_out, dtype=torch.float64))
        self.register_buffer("y_scale", torch.ones(n_out, dtype=torch.float64))

    def forward(self, x0: torch.Tensor) -> torch.Tensor:
        y = self.y_mean + self.y_scale * self.body(self._input(x0))
        return y.reshape(*x0.shape[:-1], self.horizon, self.out_dim)

    @torch.no_grad()
    def fit_normalisation(self, X0: torch.Tensor, Y: torch.Tensor) -> None:
        """Set the buffers from inputs ``X0`` (N, nx) and targets ``Y`` (N, horizon, out_dim)."""
        self._fit_input(X0)
        flat = Y.reshape(Y.shape[0], -1)
        self.y_mean.copy_(flat.mean(0))
        std = flat.std(0) if flat.shape[0] > 1 else torch.ones_like(self.y_scale)
        scale = torch.clamp(std, min=1e-6 * max(1.0, float(flat.abs().max()) if flat.numel() else 1.0))
        self.y_scale.copy_(scale)


def default_scale(values: torch.Tensor) -> float:
    """Root mean square of ``values`` (≥ 1e-12): the unit of a loss term."""
    return max(math.sqrt(float((values**2).mean())) if values.numel() else 1.0, 1e-12)
