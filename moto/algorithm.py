r"""MOTO — Model-Free Trajectory Optimization (Akrour, Abdolmaleki, Abdulsamad & Neumann, ICML 2016).

One :meth:`MOTO.iterate`:

1. ``M`` rollouts of the current policy (batched, seeded); diverged episodes are excluded;
2. for ``t = T−1 … 0`` (backwards):

   - ``ρ_t = N(μ_t, Σ_t)``: weighted Gaussian fit of the states at t over the last ``K`` iterations,
     weights ``γ^age`` (the state distribution of the mixture of recent policies);
   - importance weights ``w = ρ_t(s) π_t(a|s) / q(s, a)`` for the transitions pooled from the last K
     iterations and the time steps ``|τ − t| ≤ time_window`` of the same stage, ``q`` the mixture
     of their sampling distributions ``ρ_τ π_τ^{(j)}`` (balance heuristic);
   - weighted ridge fit of a quadratic ``Q_t(s, a)`` of the sampling policy (rewards ``r = −cost``) on
     targets ``r + V_{t+1}(s')`` (dynamic programming; ``V_{t+1}(s) = E_{a∼π_{t+1}}[Q_{t+1}(s, a)]`` in
     closed form for the current ``π_{t+1}``, ``V_T`` fitted to the terminal rewards) or on the
     Monte-Carlo reward-to-go of the episode (``dynamic_programming=False``; only samples of the same
     time step);
   - the dual over ``(η, ω)`` (:mod:`.dual`) with ``ε = kl_bound`` and
     ``β = H(π_t) − entropy_reduction``, and the closed-form update of ``π_t``.

Ablation switches: ``entropy_constraint``, ``importance_sampling`` (off: only the current iteration's
samples of step t, uniform weights), ``dynamic_programming``. Not in the paper: ``concave_q``
(update with the concave part of the fitted ``Q_aa``) and ``min_std`` (an entropy floor); see
:class:`MOTOOptions`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..ocp._validation import integer
from .dual import DualProblem, concave_part, solve_dual
from .estimation import Quadratic, fit_quadratic, gaussian_logpdf, importance_weights, log_mixture, weighted_gaussian
from .policy import LinearGaussianPolicy, gaussian_entropy
from .task import Rollouts, Task

log = logging.getLogger(__name__)


@dataclass
class MOTOOptions:
    """Hyper-parameters (defaults from the paper's pendulum experiments where it gives them)."""

    rollouts_per_iter: int = 10
    kl_bound: float = 0.1
    entropy_reduction: float = 0.1
    reuse_iterations: int = 5
    decay: float = 0.9
    time_window: int = 2
    ridge: float = 1e-6
    init_std: float | tuple = 1.0
    entropy_constraint: bool = True
    importance_sampling: bool = True
    dynamic_programming: bool = True
    state_reg: float = 1e-6
    #: improve with the concave part of the fitted action curvature ``Q_aa`` (its positive
    #: eigenvalues set to 0; policy evaluation keeps the full fit): where sampling noise or torque
    #: saturation makes the fit convex in some action direction, the KL-optimal update inflates the
    #: variance there without bound (measured on the double link, β₀ = 0.01: std → 19 N·m, whirl)
    concave_q: bool = False
    #: entropy floor (not in the paper): the entropy bound stops at ``H(N(·, min_std²·I))``, so the
    #: exploration stops shrinking there (it is never forced to grow). Without it, the entropy falls
    #: by β₀ every iteration for ever: the KL-bounded step of the mean shrinks with the std, progress
    #: stalls and, once the action spread is small next to the Q fit's error, the mean wanders off
    #: (measured on the double link, β₀ = 0.01: plateau near 8000 rollouts, collapse at std ≈ 0.02 N·m)
    min_std: float | None = None

    def __post_init__(self) -> None:
        self.rollouts_per_iter = integer(self.rollouts_per_iter, "rollouts_per_iter", 1, "an integer M")
        if not (np.isfinite(self.kl_bound) and self.kl_bound > 0):
            raise ValueError(f"kl_bound: expected ε > 0, got {self.kl_bound!r}")
        if not (np.isfinite(self.entropy_reduction) and self.entropy_reduction >= 0):
            raise ValueError(f"entropy_reduction: expected β₀ >= 0, got {self.entropy_reduction!r}")
        self.reuse_iterations = integer(self.reuse_iterations, "reuse_iterations", 1, "an integer K")
        if not 0 < self.decay <= 1:
            raise ValueError(f"decay: expected γ in (0, 1], got {self.decay!r}")
        self.time_window = integer(self.time_window, "time_window", 0)
        if not self.ridge >= 0:
            raise ValueError(f"ridge: expected >= 0, got {self.ridge!r}")
        if self.min_std is not None and not (np.isfinite(self.min_std) and self.min_std > 0):
            raise ValueError(f"min_std: expected a positive exploration floor (or None), got {self.min_std!r}")
        if not np.all(np.asarray(self.init_std, dtype=float) > 0):
            raise ValueError(f"init_std: expected positive exploration noise, got {self.init_std!r}")


class MOTO:
    """MOTO on a :class:`~.task.Task` (see the module docstring).

    ``algo.iterate()`` returns a dict with at least ``iteration``, ``rollouts`` (cumulative learning
    rollouts), ``mean_cost`` (of this iteration's valid samples), ``diverged``, ``mean_kl``,
    ``mean_entropy``, ``fallbacks``; ``algo.policy`` is the current :class:`LinearGaussianPolicy`.
    """

    def __init__(self, task: Task, rollouts_per_iter: int = 10, kl_bound: float = 0.1, entropy_reduction: float = 0.1,
                 seed: int = 0, policy: LinearGaussianPolicy | None = None, **options):
        if not isinstance(task, Task):
            raise ValueError(f"task: expected a moto.Task, got {type(task).__name__}")
        self.options = MOTOOptions(rollouts_per_iter=rollouts_per_iter, kl_bound=kl_bound,
                                   entropy_reduction=entropy_reduction, **options)
        self.task = task
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        if policy is None:
            policy = LinearGaussianPolicy.zeros(task.T, task.nx, task.nu, self.options.init_std)
        elif (policy.T, policy.nx, policy.nu) != (task.T, task.nx, task.nu):
            raise ValueError(f"policy: expected (T, nx, nu) = {(task.T, task.nx, task.nu)}, got {(policy.T, policy.nx, policy.nu)}")
        self.policy = policy
        self.memory: list[tuple[Rollouts, LinearGaussianPolicy]] = []
        self.iteration = 0
        self.rollouts = 0
        self.Q: list[Quadratic | None] = [None] * task.T
        #: per step, the last update's η, ω, KL, entropy, β and the ρ_t it used
        self.last_update: list[dict | None] = [None] * task.T
        self._duals: list[tuple[float, float] | None] = [None] * task.T  # warm starts of the dual

    # ---- public -------------------------------------------------------------------------------
    def iterate(self) -> dict:
        t0 = time.perf_counter()
        ro = self.collect()
        n_valid = int(ro.valid.sum())
        info = {"iteration": self.iteration + 1, "rollouts": self.rollouts, "diverged": int(ro.diverged.sum()),
                "mean_cost": float(np.mean(ro.returns()[ro.valid])) if n_valid else float("nan")}
        if ro.diverged.any():
            log.warning("MOTO iteration %d: %d of %d rollouts diverged (non-finite state or cost); excluded",
                        self.iteration + 1, int(ro.diverged.sum()), len(ro.diverged))
        if sum(int(r.valid.sum()) for r, _ in self.memory) < 2:
            raise RuntimeError(f"MOTO iteration {self.iteration + 1}: fewer than 2 valid rollouts; cannot fit")
        new, stats, _ = self._update()
        self.policy = new
        self.iteration += 1
        info.update(stats, time=time.perf_counter() - t0)
        return info

    def evaluate(self, n: int = 10, noise: bool = False, seed: int | None = None) -> dict:
        """``n`` episodes of the current policy (its mean unless ``noise``) from the initial-state
        distribution, with their own random stream: ``costs (n,)``, ``final_states (n, nx)``,
        ``states (n, T+1, nx)``."""
        return self.task.evaluate(self.policy, n, np.random.default_rng([self.seed, 7_000_003] if seed is None else seed), noise)

    # ---- internals ----------------------------------------------------------------------------
    def state_distributions(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``ρ_t`` for t = 0..T: weighted Gaussians over the stored iterations (weights γ^age)."""
        o, T = self.options, self.task.T
        out = []
        ages = np.arange(len(self.memory))[::-1]
        for t in range(T + 1):
            S, w = [], []
            for (ro, _), age in zip(self.memory, ages):
                v = ro.valid
                S.append(ro.X[v, t])
                w.append(np.full(v.sum(), o.decay**age))
            out.append(weighted_gaussian(np.vstack(S), np.concatenate(w), o.state_reg))
        return out

    def _samples_for(self, t: int) -> list[tuple[int, int]]:
        """(memory index j, time step τ) sources of the transitions used to fit Q_t."""
        o, task = self.options, self.task
        last = len(self.memory) - 1
        if not o.importance_sampling:
            return [(last, t)]
        taus = [t] if not o.dynamic_programming else [
            tau for tau in range(max(0, t - o.time_window), min(task.T, t + o.time_window + 1))
            if task.stages[tau] == task.stages[t]]
        return [(j, tau) for j in range(len(self.memory)) for tau in taus]

    def fit_q_functions(self) -> list[Quadratic]:
        """Policy evaluation only: the quadratic ``Q_t`` (t = 0..T−1) of the current policy, fitted
        from the stored rollouts (call after at least one :meth:`iterate` or :meth:`collect`)."""
        return self._update(improve=False)[2]

    def collect(self) -> Rollouts:
        """Roll out the current policy (``M`` episodes) and store them, without updating it."""
        o = self.options
        ro = self.task.rollout(self.policy, o.rollouts_per_iter, self.rng, noise=True)
        self.rollouts += o.rollouts_per_iter
        self.memory = (self.memory + [(ro, self.policy)])[-o.reuse_iterations :]
        return ro

    def _pooled(self, t: int, rho: list, V: Quadratic | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """States, actions, Q targets (None without ``V`` under DP) and importance weights of the
        transitions used to fit ``Q_t`` (see :meth:`_samples_for`)."""
        o = self.options
        sources = self._samples_for(t)
        S, A, Y, counts = [], [], [], []
        for j, tau in sources:
            ro = self.memory[j][0]
            v = ro.valid
            S.append(ro.X[v, tau])
            A.append(ro.U[v, tau])
            counts.append(int(v.sum()))
            if not o.dynamic_programming:
                Y.append(-np.sum(ro.C[v, tau:], axis=1))  # Monte-Carlo reward-to-go (incl. terminal)
            elif V is not None:
                Y.append(-ro.C[v, tau] + V(ro.X[v, tau + 1]))
        S, A = np.vstack(S), np.vstack(A)
        Y = np.concatenate(Y) if Y else None
        if len(sources) == 1:
            return S, A, Y, np.ones(len(S))
        log_rho = {tau: gaussian_logpdf(S, *rho[tau]) for tau in {tau for _, tau in sources}}
        comps = np.array([log_rho[tau] + self.memory[j][1].log_prob(tau, S, A) for j, tau in sources])
        logq = log_mixture(comps, np.array(counts, dtype=float))
        logp = gaussian_logpdf(S, *rho[t]) + self.policy.log_prob(t, S, A)
        return S, A, Y, importance_weights(logp, logq)

    def importance_weights(self, t: int) -> np.ndarray:
        """The (mean-1) importance weights of the transitions pooled for step ``t``."""
        return self._pooled(t, self.state_distributions(), None)[3]

    def _entropy_bound(self, entropy: float) -> float:
        """``β = H(π_t) − β₀``, not below the floor of ``min_std`` unless ``H(π_t)`` already is."""
        o = self.options
        beta = entropy - o.entropy_reduction
        if o.min_std is None:
            return beta
        return max(beta, min(entropy, gaussian_entropy(o.min_std**2 * np.eye(self.task.nu))))

    def _update(self, improve: bool = True) -> tuple[LinearGaussianPolicy, dict, list[Quadratic]]:
        o, task = self.options, self.task
        T, nx = task.T, task.nx
        rho = self.state_distributions()
        old = self.policy
        K, k, Sigma = old.K.copy(), old.k.copy(), old.Sigma.copy()
        kls, ents, fallbacks, n_eff, Qs = [], [], 0, [], [None] * T
        record: list[dict | None] = [None] * T
        # V_T: quadratic fit of the terminal rewards (DP), as a function of the state
        XT = np.vstack([ro.X[ro.valid, T] for ro, _ in self.memory])
        rT = -np.concatenate([ro.C[ro.valid, T] for ro, _ in self.memory])
        wT = np.concatenate([np.full(ro.valid.sum(), o.decay**a) for (ro, _), a in
                             zip(self.memory, np.arange(len(self.memory))[::-1])])
        V = fit_quadratic(XT, rT, wT, o.ridge)
        for t in range(T - 1, -1, -1):
            S, A, Y, w = self._pooled(t, rho, V)
            n_eff.append(float(w.sum() ** 2 / np.sum(w**2)))
            Qt = fit_quadratic(np.hstack([S, A]), Y, w, o.ridge)
            Qs[t] = Qt
            V = _expected_q(Qt, old.K[t], old.k[t], old.Sigma[t], nx)  # V_t of the sampling policy
            if not improve:
                continue
            H, g = Qt.H, Qt.g
            Q_aa, Q_as, q_a = H[nx:, nx:], H[nx:, :nx], g[nx:]
            if o.concave_q:
                Q_aa = concave_part(Q_aa)
            beta = self._entropy_bound(old.entropy(t)) if o.entropy_constraint else None
            d = DualProblem(rho[t][0], rho[t][1], K[t], k[t], Sigma[t], Q_aa, Q_as, q_a, o.kl_bound, beta)
            try:
                sol = solve_dual(d, start=self._duals[t])
                self._duals[t] = (sol.eta, sol.omega)
                K[t], k[t], Sigma[t] = sol.K, sol.k, sol.Sigma
                kls.append(sol.kl)
                ents.append(sol.entropy)
                record[t] = {"eta": sol.eta, "omega": sol.omega, "kl": sol.kl, "entropy": sol.entropy, "beta": beta,
                             "fallback": sol.fallback, "rho": rho[t]}
                fallbacks += int(sol.fallback)
            except (np.linalg.LinAlgError, ValueError) as e:  # keep π_t; never accept a non-PD update
                log.warning("MOTO: policy update at t = %d failed (%s); π_t kept", t, e)
                fallbacks += 1
        self.Q = Qs
        if improve:
            self.last_update = record
        stats = {"mean_kl": float(np.mean(kls)) if kls else float("nan"),
                 "mean_entropy": float(np.mean(ents)) if ents else float("nan"),
                 "fallbacks": fallbacks, "mean_effective_samples": float(np.mean(n_eff))}
        return LinearGaussianPolicy(K, k, Sigma), stats, Qs


def _expected_q(Q: Quadratic, K: np.ndarray, k: np.ndarray, Sigma: np.ndarray, nx: int) -> Quadratic:
    r"""``V(s) = E_{a∼N(Ks+k, Σ)}[Q(s, a)]``, a quadratic in s (closed form)."""
    H, g, c = Q.H, Q.g, Q.c
    Hss, Has, Haa = H[:nx, :nx], H[nx:, :nx], H[nx:, nx:]
    gs, ga = g[:nx], g[nx:]
    Hv = Hss + K.T @ Has + Has.T @ K + K.T @ Haa @ K
    gv = gs + K.T @ ga + Has.T @ k + K.T @ Haa @ k
    cv = c + ga @ k + 0.5 * k @ Haa @ k + 0.5 * np.trace(Haa @ Sigma)
    return Quadratic(float(cv), gv, 0.5 * (Hv + Hv.T))
