r"""Oracles for diagnosing MOTO (not part of the method: they use what a model-free learner cannot).

- :func:`model_q_functions`: the Q-functions of a linear-Gaussian policy ``π`` (rewards ``r = −cost``)
  from the task's known model — their second-order expansion around ``π``'s mean trajectory
  ``x̄₀ = E x₀``, ``ū_t = K_t x̄_t + k_t``, ``x̄_{t+1} = f_t(x̄_t, ū_t)`` (DDP's, for the given policy):

  .. math::  Q_t(z) = −ℓ_t(z̄_t) − ∇ℓ_tᵀδz − ½δzᵀ∇²ℓ_tδz + V_{t+1}(x̄_{t+1} + J_tδz)
             + ½δzᵀ(Σ_i ∂_iV_{t+1}(x̄_{t+1})\,∇²f_{t,i})δz,\quad
             V_t(s) = E_{a∼π_t(·|s)} Q_t(s, a),\quad V_T = −ℓ_T\ \text{(expanded)},

  ``z = (s, a)``, ``δz = z − z̄_t``, ``J_t = [F_x, F_u]`` (``second_order=False`` drops the dynamics'
  curvature: Gauss-Newton). On a linear-quadratic task it is exact; on a smooth one it is the limit
  of MOTO's fit as the exploration and initial-state spread shrink.
- :func:`state_distributions`: ``ρ_t = N(μ_t, Σ_t)`` of a policy from many of its own rollouts (a
  large-sample replacement of MOTO's fit from the recent iterations' samples).

:class:`~.algorithm.MOTO` switches them in with ``oracle_q=True`` / ``oracle_rho=n``.
"""

from __future__ import annotations

import numpy as np

from .estimation import Quadratic, expected_q
from .policy import LinearGaussianPolicy
from .task import Task


def _reward_expansion(c: float, grad: np.ndarray, hess: np.ndarray, zbar: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``−(c + ∇ᵀ(z − z̄) + ½(z − z̄)ᵀ∇²(z − z̄))`` as ``(c, g, H)`` in absolute ``z``."""
    return -c + grad @ zbar - 0.5 * zbar @ hess @ zbar, -grad + hess @ zbar, -hess


def model_q_functions(task: Task, policy: LinearGaussianPolicy, second_order: bool = True) -> list[Quadratic]:
    """``Q_t`` (t = 0..T−1) of ``policy`` from the task's model (see the module docstring), as
    quadratics in ``z = (s, a)`` like MOTO's fits. Needs ``task.dynamics_derivatives`` and
    ``task.cost_derivatives`` (:meth:`Task.from_problem` provides both on vector states)."""
    if task.dynamics_derivatives is None or task.cost_derivatives is None or (
            second_order and task.dynamics_curvature is None):
        raise ValueError(f"task: the model oracle needs dynamics and cost derivatives; task {task.name!r} has "
                         f"dynamics_derivatives={task.dynamics_derivatives is not None}, cost_derivatives="
                         f"{task.cost_derivatives is not None} (build it with Task.from_problem on a vector state)")
    T, nx = task.T, task.nx
    xs, us, J = [task.x0_mean], [], []
    for t in range(T):
        us.append(policy.K[t] @ xs[t] + policy.k[t])
        xn, Fx, Fu = task.dynamics_derivatives(t, xs[t], us[t])
        xs.append(xn)
        J.append(np.hstack([Fx, Fu]))
    c, lx, _, lxx, _, _ = task.cost_derivatives(T, xs[T], None)
    V = Quadratic(*_reward_expansion(c, lx, lxx, xs[T]))
    Qs: list[Quadratic] = [None] * T
    for t in range(T - 1, -1, -1):
        c, lx, lu, lxx, lxu, luu = task.cost_derivatives(t, xs[t], us[t])
        zbar = np.concatenate([xs[t], us[t]])
        cq, g, H = _reward_expansion(c, np.concatenate([lx, lu]), np.block([[lxx, lxu], [lxu.T, luu]]), zbar)
        if second_order:  # ½δzᵀ(Σᵢ λᵢ∇²fᵢ)δz with λ = ∇V_{t+1}(x̄_{t+1})
            C = task.dynamics_curvature(t, xs[t], us[t], V.g + V.H @ xs[t + 1])
            H, g, cq = H + C, g - C @ zbar, cq + 0.5 * zbar @ C @ zbar
        b = xs[t + 1] - J[t] @ zbar  # x_{t+1} ≈ b + J z
        H = H + J[t].T @ V.H @ J[t]
        g = g + J[t].T @ (V.g + V.H @ b)
        cq = cq + V.c + V.g @ b + 0.5 * b @ V.H @ b
        Qs[t] = Quadratic(float(cq), g, 0.5 * (H + H.T))
        V = expected_q(Qs[t], policy.K[t], policy.k[t], policy.Sigma[t], nx)
    return Qs


def state_distributions(task: Task, policy: LinearGaussianPolicy, n: int, rng: np.random.Generator,
                        reg: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """``(μ (T+1, nx), Σ (T+1, nx, nx))``: the Gaussian fit of ``policy``'s states at every step
    from ``n`` of its own noisy rollouts (diverged episodes excluded), plus ``reg·I``."""
    ro = task.rollout(policy, n, rng, noise=True)
    X = ro.X[ro.valid]
    if len(X) < 2:
        raise RuntimeError(f"oracle state distribution: {len(X)} of {n} rollouts stayed finite; need at least 2")
    mu = X.mean(axis=0)
    D = X - mu
    cov = np.einsum("ntd,nte->tde", D, D) / len(X)
    return mu, 0.5 * (cov + np.swapaxes(cov, 1, 2)) + reg * np.eye(task.nx)
