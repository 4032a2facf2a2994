r"""Supervised training of the ∂PVP networks, deterministic and with early stopping.

Sobolev regression of the value network on ``(xᵢ, Vᵢ, ∇Vᵢ)`` minimises

.. math::  w_V \frac{1}{N}\sum_i \frac{(V_θ(x_i) - V_i)^2}{s_V^2}
         + w_∇ \frac{1}{N}\sum_i \frac{\|∇_x V_θ(x_i) - ∇V_i\|^2}{s_∇^2}

with ``s_V``, ``s_∇`` the root mean squares of the targets (so the weights are unit-free). The
trajectory networks are fitted by plain mean-squared error on normalised outputs. A random split
holds out ``validation`` of the samples; the parameters of the best validation epoch are kept.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import torch

from ..ocp.validation import integer
from .networks import ResidualValueNet, TrajectoryNet, default_scale


@dataclass
class TrainOptions:
    """Optimiser and stopping settings (Adam on mini-batches).

    ``epochs`` upper bound; ``patience`` epochs without validation improvement stop the run;
    ``batch_size`` None = full batch; ``value_weight`` / ``gradient_weight`` weigh the Sobolev terms.
    """

    epochs: int = 2000
    lr: float = 1e-3
    batch_size: int | None = None
    weight_decay: float = 0.0
    validation: float = 0.2
    patience: int = 200
    value_weight: float = 1.0
    gradient_weight: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("epochs", "patience"):
            v = getattr(self, name)
            setattr(self, name, integer(v, name, 1))
        if self.batch_size is not None:
            self.batch_size = integer(self.batch_size, "batch_size", 1, "None or an integer")
        if not self.lr > 0:
            raise ValueError(f"lr: expected > 0, got {self.lr!r}")
        if not 0.0 <= self.validation < 1.0:
            raise ValueError(f"validation: expected a fraction in [0, 1), got {self.validation!r}")
        for name in ("value_weight", "gradient_weight", "weight_decay"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)!r}")
        if self.value_weight == 0 and self.gradient_weight == 0:
            raise ValueError("value_weight, gradient_weight: expected at least one > 0, got both 0")


@dataclass
class TrainReport:
    """Loss history (per epoch) and the epoch whose parameters were kept."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = 0

    @property
    def best_val(self) -> float:
        losses = self.val_loss if self.val_loss else self.train_loss
        return losses[self.best_epoch] if losses else float("nan")


def _split(n: int, fraction: float, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    perm = torch.randperm(n, generator=gen)
    n_val = int(round(fraction * n)) if n >= 5 else 0
    return perm[n_val:], perm[:n_val]


def _fit(model: torch.nn.Module, loss_fn, n: int, options: TrainOptions) -> TrainReport:
    """Generic loop: ``loss_fn(idx) -> scalar`` on sample indices ``idx``."""
    gen = torch.Generator().manual_seed(options.seed)
    torch.manual_seed(options.seed)
    train, val = _split(n, options.validation, gen)
    opt = torch.optim.Adam(model.parameters(), lr=options.lr, weight_decay=options.weight_decay)
    report, best, best_state, stale = TrainReport(), float("inf"), None, 0
    bs = options.batch_size or len(train)
    for epoch in range(options.epochs):
        model.train()
        order = train[torch.randperm(len(train), generator=gen)]
        total = 0.0
        for i in range(0, len(order), bs):
            idx = order[i : i + bs]
            opt.zero_grad()
            loss = loss_fn(idx)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        report.train_loss.append(total / max(len(order), 1))
        if len(val):
            model.eval()
            vloss = float(loss_fn(val).detach())
            report.val_loss.append(vloss)
        else:
            vloss = report.train_loss[-1]
        if vloss < best:
            best, best_state, stale, report.best_epoch = vloss, copy.deepcopy(model.state_dict()), 0, epoch
        else:
            stale += 1
            if stale >= options.patience:
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    return report


def _as_tensor(a, name: str, shape_tail: tuple, n: int | None = None) -> torch.Tensor:
    t = torch.as_tensor(a, dtype=torch.float64)
    if t.ndim != 1 + len(shape_tail) or tuple(t.shape[1:]) != shape_tail or (n is not None and t.shape[0] != n):
        want = ("N" if n is None else str(n),) + tuple(str(s) for s in shape_tail)
        raise ValueError(f"{name}: expected an array of shape ({', '.join(want)}), got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError(f"{name}: expected finite values, got non-finite entries")
    return t


def sobolev_fit(
    net: ResidualValueNet, X, V, dV, options: TrainOptions | None = None, normalise: bool = True,
) -> TrainReport:
    """Fit ``net`` to values ``V`` (N,) and gradients ``dV`` (N, nx) at states ``X`` (N, nx).

    ``normalise`` first sets the network's normalisation buffers from the data (do it when training
    from scratch or when the data distribution moved; fine-tuning keeps them).
    """
    options = options or TrainOptions()
    if not isinstance(net, ResidualValueNet):
        raise ValueError(f"net: expected a ResidualValueNet, got {type(net).__name__}")
    X = _as_tensor(X, "X", (net.nx,))
    V = _as_tensor(V, "V", (), X.shape[0])
    dV = _as_tensor(dV, "dV", (net.nx,), X.shape[0])
    if normalise:
        net.fit_normalisation(X, V)
    sv, sg = default_scale(V), default_scale(dV)

    def loss_fn(idx):
        v, g = net.value_and_gradient(X[idx])
        loss = options.value_weight * ((v - V[idx]) ** 2).mean() / sv**2
        if options.gradient_weight:
            loss = loss + options.gradient_weight * ((g - dV[idx]) ** 2).sum(-1).mean() / sg**2
        return loss

    return _fit(net, loss_fn, X.shape[0], options)


def fit_trajectory(net: TrajectoryNet, X0, Y, options: TrainOptions | None = None) -> TrainReport:
    """Fit ``net`` to trajectories ``Y`` (N, horizon, out_dim) from initial states ``X0`` (N, nx);
    the loss is the MSE in the network's normalised output units."""
    options = options or TrainOptions()
    if not isinstance(net, TrajectoryNet):
        raise ValueError(f"net: expected a TrajectoryNet, got {type(net).__name__}")
    X0 = _as_tensor(X0, "X0", (net.nx,))
    Y = _as_tensor(Y, "Y", (net.horizon, net.out_dim), X0.shape[0])
    net.fit_normalisation(X0, Y)
    flat = Y.reshape(Y.shape[0], -1)

    def loss_fn(idx):
        pred = net(X0[idx]).reshape(len(idx), -1)
        return (((pred - flat[idx]) / net.y_scale) ** 2).mean()

    return _fit(net, loss_fn, X0.shape[0], options)
