r"""GPS-style trajectory optimisation under unknown dynamics (Levine & Abbeel, NIPS 2014) — the
baseline MOTO is compared with.

Per iteration, from the same kind of rollouts as MOTO:

1. fit time-varying linear-Gaussian dynamics ``x_{t+1} ~ N(F_t (x, u) + f_t, W_t)`` by ridge
   regression on the rollouts of the last ``reuse_iterations`` iterations;
2. expand the (known) cost to second order around the sample mean trajectory
   (``task.cost_derivatives``);
3. KL-constrained LQR: the policy minimising ``E[ℓ]`` under the fitted dynamics subject to
   ``KL(p_new(τ) ‖ p_old(τ)) ≤ ε·T`` is the maximum-entropy LQR solution of the cost
   ``ℓ/η − log π_old(u|x)``: ``K = −Q_uu⁻¹Q_ux``, ``k = −Q_uu⁻¹q_u``, ``Σ = Q_uu⁻¹``; η is found by
   bisection (in log space) so that the trajectory KL, computed by propagating the Gaussian state
   distribution through the fitted dynamics, matches the bound.

The policy class is the same :class:`~.policy.LinearGaussianPolicy` as MOTO's.
"""

from __future__ import annotations

import time

import numpy as np

from ..ocp.validation import integer
from .policy import LinearGaussianPolicy, gaussian_kl
from .task import Rollouts, Task


class GPS:
    """See the module docstring. ``kl_bound`` is per time step (the trajectory bound is ``ε·T``),
    so that it is comparable with MOTO's per-step ``kl_bound``."""

    def __init__(self, task: Task, rollouts_per_iter: int = 10, kl_bound: float = 0.1, seed: int = 0,
                 init_std: float | tuple = 1.0, reuse_iterations: int = 1, ridge: float = 1e-6,
                 policy: LinearGaussianPolicy | None = None):
        if not isinstance(task, Task):
            raise ValueError(f"task: expected a moto.Task, got {type(task).__name__}")
        if task.cost_derivatives is None:
            raise ValueError("task: GPS needs the cost derivatives (task.cost_derivatives); build it with Task.from_problem")
        rollouts_per_iter = integer(rollouts_per_iter, "rollouts_per_iter", 2, "an integer M")
        if not (np.isfinite(kl_bound) and kl_bound > 0):
            raise ValueError(f"kl_bound: expected ε > 0, got {kl_bound!r}")
        reuse_iterations = integer(reuse_iterations, "reuse_iterations", 1)
        self.task, self.M, self.epsilon = task, rollouts_per_iter, kl_bound
        self.reuse, self.ridge = reuse_iterations, ridge
        self.seed, self.rng = seed, np.random.default_rng(seed)
        self.policy = policy or LinearGaussianPolicy.zeros(task.T, task.nx, task.nu, init_std)
        self.memory: list[Rollouts] = []
        self.iteration = self.rollouts = 0

    def iterate(self) -> dict:
        t0 = time.perf_counter()
        task = self.task
        ro = task.rollout(self.policy, self.M, self.rng, noise=True)
        self.rollouts += self.M
        self.memory = (self.memory + [ro])[-self.reuse :]
        info = {"iteration": self.iteration + 1, "rollouts": self.rollouts, "diverged": int(ro.diverged.sum()),
                "mean_cost": float(np.mean(ro.returns()[ro.valid])) if ro.valid.any() else float("nan")}
        valid = sum(int(r.valid.sum()) for r in self.memory)
        if valid < 2:   # as MOTO: nothing to fit dynamics to (every rollout diverged: non-finite states or costs)
            raise RuntimeError(f"GPS iteration {self.iteration + 1}: {valid} valid rollout(s) of {sum(len(r.valid) for r in self.memory)} "
                               f"in memory ({info['diverged']} of this iteration's {self.M} diverged to non-finite states or costs); "
                               "cannot fit the dynamics. The policy is unchanged: lower init_std or check the task's step")
        dyn = self._fit_dynamics()
        cost = self._cost_expansion(ro)
        new, eta, kl = self._kl_lqr(dyn, cost)
        self.policy = new
        self.iteration += 1
        info.update(eta=eta, trajectory_kl=kl, mean_kl=kl / task.T, time=time.perf_counter() - t0)
        return info

    def evaluate(self, n: int = 10, noise: bool = False, seed: int | None = None) -> dict:
        """As :meth:`MOTO.evaluate <crocas.moto.MOTO.evaluate>`."""
        return self.task.evaluate(self.policy, n, np.random.default_rng([self.seed, 7_000_003] if seed is None else seed), noise)

    # ---- pieces -------------------------------------------------------------------------------
    def _fit_dynamics(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """``(F_t (nx, nx+nu), f_t (nx,), W_t (nx, nx))`` per step by ridge least squares."""
        task = self.task
        nx, nu = task.nx, task.nu
        out = []
        for t in range(task.T):
            Z = np.vstack([np.hstack([r.X[r.valid, t], r.U[r.valid, t]]) for r in self.memory])
            Y = np.vstack([r.X[r.valid, t + 1] for r in self.memory])
            mu = Z.mean(0)
            sd = Z.std(0)
            sd = np.where(sd > 1e-12, sd, 1.0)
            Zc, Yc = (Z - mu) / sd, Y - Y.mean(0)  # ridge in standardised coordinates
            G = Zc.T @ Zc + self.ridge * len(Z) * np.eye(nx + nu)
            F = np.linalg.solve(G, Zc.T @ Yc).T / sd
            f = Y.mean(0) - F @ mu
            R = Y - Z @ F.T - f
            W = R.T @ R / max(len(Z) - 1, 1) + 1e-8 * np.eye(nx)
            out.append((F, f, 0.5 * (W + W.T)))
        return out

    def _cost_expansion(self, ro: Rollouts) -> list[tuple[np.ndarray, np.ndarray]]:
        """Global quadratic ``½zᵀCz + zᵀc`` of each step's cost (z = (x, u); terminal: x only)
        from the derivatives at the sample mean ``z̄``."""
        task = self.task
        Xm, Um = np.nanmean(ro.X[ro.valid], axis=0), np.nanmean(ro.U[ro.valid], axis=0)
        out = []
        for t in range(task.T + 1):
            if t < task.T:
                _, lx, lu, lxx, lxu, luu = task.cost_derivatives(t, Xm[t], Um[t])
                H = np.block([[lxx, lxu], [lxu.T, luu]])
                g = np.concatenate([lx, lu])
                z = np.concatenate([Xm[t], Um[t]])
            else:
                _, lx, _, lxx, _, _ = task.cost_derivatives(t, Xm[t], None)
                H, g, z = lxx, lx, Xm[t]
            out.append((0.5 * (H + H.T), g - H @ z))
        return out

    def _backward(self, eta: float, dyn, cost):
        task, old = self.task, self.policy
        nx, nu = task.nx, task.nu
        Cn, cn = cost[task.T]
        Vxx, vx = Cn / eta, cn / eta
        K, k, S = np.zeros((task.T, nu, nx)), np.zeros((task.T, nu)), np.zeros((task.T, nu, nu))
        for t in range(task.T - 1, -1, -1):
            P = np.linalg.inv(old.Sigma[t])
            J = np.hstack([-old.K[t], np.eye(nu)])  # u − Kx − k = J z − k
            C = cost[t][0] / eta + J.T @ P @ J
            c = cost[t][1] / eta - J.T @ P @ old.k[t]
            F, f, _ = dyn[t]
            Qzz = C + F.T @ Vxx @ F
            qz = c + F.T @ (Vxx @ f + vx)
            Qzz = 0.5 * (Qzz + Qzz.T)
            Quu, Qux, Qxx = Qzz[nx:, nx:], Qzz[nx:, :nx], Qzz[:nx, :nx]
            L = np.linalg.cholesky(Quu)  # LinAlgError: η too small
            Quu_inv = np.linalg.inv(L.T) @ np.linalg.inv(L)
            K[t] = -Quu_inv @ Qux
            k[t] = -Quu_inv @ qz[nx:]
            S[t] = 0.5 * (Quu_inv + Quu_inv.T)
            Vxx = Qxx + Qux.T @ K[t]
            Vxx = 0.5 * (Vxx + Vxx.T)
            vx = qz[:nx] + Qux.T @ k[t]
        return LinearGaussianPolicy(K, k, S)

    def _trajectory_kl(self, new: LinearGaussianPolicy, dyn) -> float:
        task, old = self.task, self.policy
        mu, cov = task.x0_mean.copy(), task.x0_cov + 1e-9 * np.eye(task.nx)
        total = 0.0
        for t in range(task.T):
            total += gaussian_kl(mu, cov, (new.K[t], new.k[t], new.Sigma[t]), (old.K[t], old.k[t], old.Sigma[t]))
            F, f, W = dyn[t]
            Kn = new.K[t]
            mz = np.concatenate([mu, Kn @ mu + new.k[t]])
            Sz = np.block([[cov, cov @ Kn.T], [Kn @ cov, Kn @ cov @ Kn.T + new.Sigma[t]]])
            mu, cov = F @ mz + f, F @ Sz @ F.T + W
            cov = 0.5 * (cov + cov.T)
        return float(total)

    def _kl_lqr(self, dyn, cost) -> tuple[LinearGaussianPolicy, float, float]:
        target = self.epsilon * self.task.T

        def kl_at(log_eta):
            try:
                pol = self._backward(np.exp(log_eta), dyn, cost)
            except np.linalg.LinAlgError:
                return None, np.inf
            kl = self._trajectory_kl(pol, dyn)
            return pol, (kl if np.isfinite(kl) else np.inf)

        lo, hi = -20.0, 40.0
        best = None
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            pol, kl = kl_at(mid)
            if kl > target:
                lo = mid
            else:
                hi, best = mid, (pol, mid, kl)
                if kl > 0.9 * target:
                    break
        if best is None:  # even the most conservative η violates the bound: keep the policy
            return self.policy, float(np.exp(hi)), 0.0
        pol, le, kl = best
        return pol, float(np.exp(le)), float(kl)

