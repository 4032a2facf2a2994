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
   - the dual over ``(η, ω)`` (:mod:`~crocas.moto.dual`) with ``ε = kl_bound`` and
     ``β = H(π_t) − entropy_reduction``, and the closed-form update of ``π_t``.

Ablation switches: ``entropy_constraint``, ``importance_sampling`` (off: only the current iteration's
samples of step t, uniform weights), ``dynamic_programming``. Not in the paper: ``concave_q``
(update with the concave part of the fitted ``Q_aa``), ``min_std`` (an entropy floor), and two
other update rules for diagnosis — ``bootstrap="updated"`` (Q_t bootstrapped from the improved
π_{t+1}, a DDP-like backward pass) and ``kl_allocation="trajectory"`` (one KL budget Tε for all
steps, as GPS); see :class:`MOTOOptions`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields

import numpy as np

from ..ocp.validation import integer
from . import oracle
from .dual import DUAL_SOLVERS, KL_ALLOCATIONS, DualBatch, DualSolutions, concave_part, solve_duals
from .estimation import Quadratic, expected_q, fit_quadratic, importance_weights, log_mixture, upper_triangle
from .policy import LinearGaussianPolicy, gaussian_entropy
from .task import Rollouts, Task

log = logging.getLogger(__name__)
LOG2PI = np.log(2 * np.pi)
#: values of :attr:`MOTOOptions.bootstrap`
BOOTSTRAPS = ("sampling", "updated")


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
    #: added to every fitted state covariance ρ_t (times I, state units squared); it enters the dual
    #: and the importance weights' densities. Not in the paper; 0.1 helps on the double link at M = 200
    #: (broader weights over the neighbouring steps' samples; README "Benchmarks")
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
    #: how the per-step duals are solved: ``"diagonal"`` (:func:`~.dual.solve_duals`, every step at
    #: once, vectorised) or ``"active_set"`` (:func:`~.dual.solve_dual` step by step, root finding
    #: with SciPy — the reference; same minimiser, much slower)
    dual_solver: str = "diagonal"
    #: the value bootstrapped into the Q fit of step t: ``"sampling"`` (default; the paper as
    #: implemented here) ``V_{t+1}`` of the sampling policy, so every step is improved against the old
    #: policy's Q and the duals of all steps are solved at once; ``"updated"`` (not in the paper): the
    #: update runs backwards like DDP's backward pass — ``π_{t+1}`` is improved first and ``Q_t`` is
    #: fitted on ``r + V_{t+1}`` of the *new* ``π_{t+1}`` (closed form from the fitted ``Q_{t+1}``), so
    #: each step improves against the improved future (one dual per step, solved in turn). Measured
    #: unstable on the double link (README): the fits' optimism compounds over the backward pass
    bootstrap: str = "sampling"
    #: how the KL bound is shared among the time steps (not in the paper): ``"step"`` (the paper)
    #: ``E_{ρ_t} KL_t ≤ ε`` at every step; ``"trajectory"``: ``Σ_t E_{ρ_t} KL_t ≤ Tε`` with one
    #: multiplier η for all steps, as GPS bounds the KL of the whole trajectory — the update moves
    #: more where the fitted Q promises more (see :func:`~.dual.solve_duals`)
    kl_allocation: str = "step"
    #: diagnostic oracle (not model-free): improve with the Q-functions of the sampling policy from
    #: the task's known model (:func:`~.oracle.model_q_functions`) instead of the fitted ones
    oracle_q: bool = False
    #: diagnostic oracle: ``n > 0`` replaces the fitted ``ρ_t`` by each stored policy's own state
    #: distribution from ``n`` extra rollouts (:func:`~.oracle.state_distributions`; not counted in
    #: ``rollouts``), both in the dual and in the importance weights' densities
    oracle_rho: int = 0

    def __post_init__(self) -> None:
        # >= 2: the first update fits the state distributions and Q-functions on its own samples alone
        self.rollouts_per_iter = integer(self.rollouts_per_iter, "rollouts_per_iter", 2, "an integer M")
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
        if not (np.isfinite(self.state_reg) and self.state_reg >= 0):
            raise ValueError(f"state_reg: expected a finite floor >= 0 on the state covariances, got {self.state_reg!r}")
        if self.min_std is not None and not (np.isfinite(self.min_std) and self.min_std > 0):
            raise ValueError(f"min_std: expected a positive exploration floor (or None), got {self.min_std!r}")
        self.oracle_rho = integer(self.oracle_rho, "oracle_rho", 0, "a number of rollouts (0: off)")
        if self.oracle_rho == 1:
            raise ValueError("oracle_rho: expected 0 (off) or at least 2 rollouts, got 1")
        if self.bootstrap not in BOOTSTRAPS:
            raise ValueError(f"bootstrap: expected one of {BOOTSTRAPS}, got {self.bootstrap!r}")
        if self.bootstrap == "updated" and (self.oracle_q or not self.dynamic_programming):
            raise ValueError("bootstrap: 'updated' needs fitted Q-functions with dynamic-programming targets "
                             "(oracle_q=False, dynamic_programming=True)")
        if self.kl_allocation not in KL_ALLOCATIONS:
            raise ValueError(f"kl_allocation: expected one of {KL_ALLOCATIONS}, got {self.kl_allocation!r}")
        if self.kl_allocation == "trajectory" and (self.bootstrap != "sampling" or self.dual_solver != "diagonal"):
            raise ValueError("kl_allocation: 'trajectory' couples every step's dual; it needs bootstrap='sampling' "
                             "and dual_solver='diagonal'")
        if self.dual_solver not in DUAL_SOLVERS:
            raise ValueError(f"dual_solver: expected one of {DUAL_SOLVERS}, got {self.dual_solver!r}")
        if not np.all(np.asarray(self.init_std, dtype=float) > 0):
            raise ValueError(f"init_std: expected positive exploration noise, got {self.init_std!r}")


class MOTO:
    """MOTO on a :class:`~.task.Task` (see the module docstring).

    ``algo.iterate()`` returns a dict with at least ``iteration``, ``rollouts`` (cumulative learning
    rollouts), ``mean_cost`` (of this iteration's valid samples), ``diverged``, ``mean_kl``,
    ``mean_entropy``, ``fallbacks`` and wall times in seconds: ``time`` (the whole iteration) =
    ``time_rollouts`` + ``time_evaluation`` (ρ_t, importance weights, Q fits) + ``time_update``
    (the duals and the new policy); ``algo.policy`` is the current :class:`LinearGaussianPolicy`.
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
        if self.options.oracle_q and task.dynamics_derivatives is None:
            raise ValueError(f"oracle_q: needs the task's model (dynamics_derivatives); task {task.name!r} has none "
                             f"(build it with Task.from_problem on a vector state)")
        self.memory: list[tuple[Rollouts, LinearGaussianPolicy]] = []
        #: with ``oracle_rho``: each stored policy's large-sample (μ_t, Σ_t), aligned with ``memory``
        self._oracle_rho: list[tuple[np.ndarray, np.ndarray]] = []
        self._oracle_rng = np.random.default_rng([seed, 9_000_011])
        self.iteration = 0
        self.rollouts = 0
        self.Q: list[Quadratic | None] = [None] * task.T
        #: per step, the last update's η, ω, KL, entropy, β and the ρ_t it used
        self.last_update: list[dict | None] = [None] * task.T
        #: warm starts of the dual: the last update's (η, ω) per step (NaN: none yet)
        self._dual_start = (np.full(task.T, np.nan), np.full(task.T, np.nan))
        self._timing: dict[str, float] = {}

    # ---- public -------------------------------------------------------------------------------
    def iterate(self) -> dict:
        t0 = time.perf_counter()
        ro = self.collect()
        self._timing = {"time_rollouts": time.perf_counter() - t0}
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
        info.update(stats, **self._timing, time=time.perf_counter() - t0)
        return info

    def evaluate(self, n: int = 10, noise: bool = False, seed: int | None = None) -> dict:
        """``n`` episodes of the current policy (its mean unless ``noise``) from the initial-state
        distribution, with their own random stream: ``costs (n,)``, ``final_states (n, nx)``,
        ``states (n, T+1, nx)``."""
        return self.task.evaluate(self.policy, n, np.random.default_rng([self.seed, 7_000_003] if seed is None else seed), noise)

    # ---- internals ----------------------------------------------------------------------------
    def state_distributions(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``ρ_t`` for t = 0..T: weighted Gaussians over the stored iterations (weights γ^age); with
        ``oracle_rho``, the last stored (sampling) policy's large-sample ones."""
        pool = _Pool(self.memory, self.options, self.policy, self._oracle_rho)
        return list(zip(pool.rho_mu, pool.rho_cov))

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
        if o.oracle_rho:
            rho = oracle.state_distributions(self.task, self.policy, o.oracle_rho, self._oracle_rng, o.state_reg)
            self._oracle_rho = (self._oracle_rho + [rho])[-o.reuse_iterations :]
        return ro

    def _pooled(self, t: int, pool: "_Pool", V: Quadratic | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """States, actions, Q targets (None without ``V`` under DP) and importance weights of the
        transitions used to fit ``Q_t`` (see :meth:`_samples_for`)."""
        o = self.options
        sources = self._samples_for(t)
        S = np.vstack([pool.X[j][:, tau] for j, tau in sources])
        A = np.vstack([pool.U[j][:, tau] for j, tau in sources])
        if not o.dynamic_programming:  # Monte-Carlo reward-to-go (incl. terminal)
            Y = np.concatenate([-np.sum(pool.C[j][:, tau:], axis=1) for j, tau in sources])
        elif V is not None:
            Y = (np.concatenate([-pool.C[j][:, tau] for j, tau in sources])
                 + V(np.vstack([pool.X[j][:, tau + 1] for j, tau in sources])))
        else:
            Y = None
        if len(sources) == 1:
            return S, A, Y, np.ones(len(S))
        js, taus = (np.array(a) for a in zip(*sources))
        counts = np.array([len(pool.X[j]) for j in js], dtype=float)
        # log ρ_τ(s) + log π^{(j)}_τ(a|s) of every source (j, τ), and of the current policy at t (last row)
        logd = pool.log_densities(np.append(js, pool.current), np.append(taus, t), t, S, A)
        return S, A, Y, importance_weights(logd[-1], log_mixture(logd[:-1], counts))

    def importance_weights(self, t: int) -> np.ndarray:
        """The (mean-1) importance weights of the transitions pooled for step ``t``."""
        return self._pooled(t, _Pool(self.memory, self.options, self.policy, self._oracle_rho), None)[3]

    def _entropy_bound(self, entropy: float) -> float:
        """``β = H(π_t) − β₀``, not below the floor of ``min_std`` unless ``H(π_t)`` already is."""
        o = self.options
        beta = entropy - o.entropy_reduction
        if o.min_std is None:
            return beta
        return max(beta, min(entropy, gaussian_entropy(o.min_std**2 * np.eye(self.task.nu))))

    def _fit_q_functions(self, pool: "_Pool", old: LinearGaussianPolicy, n_eff: list[float],
                         improve_step=None) -> list[Quadratic]:
        """``Q_t`` (t = T−1 … 0), each fitted on targets ``r + V_{t+1}(s')`` (``V_T``: a quadratic fit of
        the terminal rewards); appends each step's effective sample size. ``V_t`` is the expectation of
        ``Q_t`` under the sampling policy ``old``, or, with ``improve_step(t, Q_t) -> (K, k, Σ)``, under
        the policy it returns for step t (the backward, DDP-like update)."""
        o, T, nx = self.options, self.task.T, self.task.nx
        V = fit_quadratic(np.vstack([X[:, T] for X in pool.X]), -np.concatenate([C[:, T] for C in pool.C]),
                          pool.weights, o.ridge)
        Qs: list[Quadratic] = [None] * T
        for t in range(T - 1, -1, -1):
            S, A, Y, w = self._pooled(t, pool, V)
            n_eff.append(float(w.sum() ** 2 / np.sum(w**2)))
            try:
                Qs[t] = fit_quadratic(np.hstack([S, A]), Y, w, o.ridge)
            except np.linalg.LinAlgError as e:
                raise RuntimeError(
                    f"MOTO iteration {self.iteration + 1}: the Q fit at t = {t} is singular ({e}): the importance "
                    f"weights leave an effective {n_eff[-1]:.1f} of {len(w)} transitions (largest |state| "
                    f"{np.max(np.abs(S)):.3g}); the learner has diverged — a smaller kl_bound or entropy_reduction, "
                    f"or more rollouts_per_iter, keeps the policy near its samples") from e
            pi_t = (old.K[t], old.k[t], old.Sigma[t]) if improve_step is None else improve_step(t, Qs[t])
            V = expected_q(Qs[t], *pi_t, nx)
        return Qs

    def _duals(self, pool: "_Pool", old: LinearGaussianPolicy, Qs: list[Quadratic], beta: np.ndarray | None,
               steps: slice) -> "DualSolutions":
        """The policy updates of ``steps`` (a slice of time steps; ``Qs`` their Q-functions) from their duals."""
        o, nx = self.options, self.task.nx
        Q_aa = np.stack([Q.H[nx:, nx:] for Q in Qs])
        Q_as, q_a = np.stack([Q.H[nx:, :nx] for Q in Qs]), np.stack([Q.g[nx:] for Q in Qs])
        if o.concave_q:
            Q_aa = concave_part(Q_aa)
        batch = DualBatch(pool.rho_mu[steps], pool.rho_cov[steps], old.K[steps], old.k[steps], old.Sigma[steps],
                          Q_aa, Q_as, q_a, o.kl_bound, None if beta is None else beta[steps])
        t0 = time.perf_counter()
        sol = solve_duals(batch, start=tuple(a[steps] for a in self._dual_start), method=o.dual_solver,
                          allocation=o.kl_allocation)
        self._timing["time_update"] = self._timing.get("time_update", 0.0) + time.perf_counter() - t0
        return sol

    def _update(self, improve: bool = True) -> tuple[LinearGaussianPolicy, dict, list[Quadratic]]:
        """Policy evaluation backwards over t (``Q_t`` fitted on targets built from ``V_{t+1}``), then
        the policy update: with ``bootstrap="sampling"`` — the duals of different steps being
        independent given the fits — every step at once (:func:`~.dual.solve_duals`); with
        ``"updated"``, step by step inside the backward pass."""
        o, task = self.options, self.task
        T = task.T
        t0 = time.perf_counter()
        self._timing["time_update"] = 0.0
        pool = _Pool(self.memory, o, self.policy, self._oracle_rho)
        old = self.policy
        n_eff: list[float] = []
        beta = np.array([self._entropy_bound(old.entropy(t)) for t in range(T)]) if o.entropy_constraint else None
        if improve and o.bootstrap == "updated":
            per_step: list[DualSolutions | None] = [None] * T

            def improve_step(t: int, Q_t: Quadratic) -> tuple:
                per_step[t] = s = self._duals(pool, old, [Q_t], beta, slice(t, t + 1))
                return (old.K[t], old.k[t], old.Sigma[t]) if s.failed[0] else (s.K[0], s.k[0], s.Sigma[0])

            Qs = self._fit_q_functions(pool, old, n_eff, improve_step)
            sol = DualSolutions(*(np.concatenate([getattr(s, f.name) for s in per_step]) for f in fields(DualSolutions)))
        else:
            Qs = oracle.model_q_functions(task, old) if o.oracle_q else self._fit_q_functions(pool, old, n_eff)
            sol = self._duals(pool, old, Qs, beta, slice(0, T)) if improve else None
        self.Q = Qs
        stats = {"mean_effective_samples": float(np.mean(n_eff)) if n_eff else float("nan")}
        self._timing["time_evaluation"] = time.perf_counter() - t0 - self._timing["time_update"]
        if not improve:
            return old, stats, Qs
        ok = ~sol.failed
        for t in np.flatnonzero(sol.failed):  # keep π_t; never accept a non-PD update
            log.warning("MOTO: policy update at t = %d failed; π_t kept", t)
        K, k, Sigma = (np.where(ok.reshape((T,) + (1,) * (a.ndim - 1)), new, a)
                       for new, a in ((sol.K, old.K), (sol.k, old.k), (sol.Sigma, old.Sigma)))
        self._dual_start = tuple(np.where(ok, new, prev) for new, prev in zip((sol.eta, sol.omega), self._dual_start))
        self.last_update = [None if not ok[t] else
                            {"eta": float(sol.eta[t]), "omega": float(sol.omega[t]), "kl": float(sol.kl[t]),
                             "entropy": float(sol.entropy[t]), "beta": None if beta is None else float(beta[t]),
                             "fallback": bool(sol.fallback[t]), "rho": (pool.rho_mu[t], pool.rho_cov[t])}
                            for t in range(T)]
        stats.update(mean_kl=float(np.mean(sol.kl[ok])) if ok.any() else float("nan"),
                     mean_entropy=float(np.mean(sol.entropy[ok])) if ok.any() else float("nan"),
                     fallbacks=int(np.sum(sol.fallback | sol.failed)))
        return LinearGaussianPolicy(K, k, Sigma), stats, Qs


class _Pool:
    """The stored iterations as arrays, for one update: per iteration j the valid episodes'
    ``X[j] (n_j, T+1, nx)``, ``U[j]``, ``C[j]``; ``weights`` γ^age per episode; ``ρ_t`` for
    t = 0..T (``rho_mu (T+1, nx)``, ``rho_cov``); and the joint densities ``ρ_τ(s) π^{(j)}_τ(a|s)``
    of the stored policies ``j`` (index ``current`` = the policy being improved)."""

    def __init__(self, memory: list, o: MOTOOptions, current: LinearGaussianPolicy, oracle_rho: list | None = None):
        ages = np.arange(len(memory))[::-1]
        self.X = [ro.X[ro.valid] for ro, _ in memory]
        self.U = [ro.U[ro.valid] for ro, _ in memory]
        self.C = [ro.C[ro.valid] for ro, _ in memory]
        self.weights = np.concatenate([np.full(len(X), o.decay**a) for X, a in zip(self.X, ages)])
        X = np.concatenate(self.X)  # (N, T+1, nx)
        nx = X.shape[2]
        wn = self.weights / self.weights.sum()
        self.rho_mu = np.einsum("n,ntd->td", wn, X)
        D = X - self.rho_mu
        cov = np.einsum("n,ntd,nte->tde", wn, D, D)
        self.rho_cov = 0.5 * (cov + np.swapaxes(cov, 1, 2)) + o.state_reg * np.eye(nx)
        policies = [pol for _, pol in memory] + [current]
        self.current = len(policies) - 1
        if oracle_rho:  # each stored policy's own ρ; the target: the last stored (sampling) policy's
            self.rho_mu, self.rho_cov = oracle_rho[-1]
            mus, covs = np.stack([m for m, _ in oracle_rho] + [self.rho_mu]), np.stack([c for _, c in oracle_rho] + [self.rho_cov])
        else:  # one fitted ρ for every policy
            mus, covs = (np.broadcast_to(a, (len(policies),) + a.shape) for a in (self.rho_mu, self.rho_cov))
        self._rho_mu = mus  # (J, T+1, nx)
        self._rho_P, self._rho_h = _precision(covs)
        self._K, self._k = np.stack([p.K for p in policies]), np.stack([p.k for p in policies])  # (J, T, nu, nx)
        self._pi_P, self._pi_h = _precision(np.stack([p.Sigma for p in policies]))
        # Hessian of −log(ρ_τ(s) π^{(j)}_τ(a|s)) in y = (s, a): [[KᵀPK + P_ρ, −KᵀP], [−PK, P]]
        PK = self._pi_P @ self._K
        KtPK = np.swapaxes(self._K, -1, -2) @ PK + self._rho_P[:, : self._K.shape[1]]
        self._H = np.block([[KtPK, -np.swapaxes(PK, -1, -2)], [-PK, self._pi_P]])  # (J, T, d, d)

    def log_densities(self, js: np.ndarray, taus: np.ndarray, t: int, S: np.ndarray, A: np.ndarray) -> np.ndarray:
        """``log ρ_τ(s) + log π^{(j)}_τ(a|s)`` for every pair of ``(js, taus)`` at the rows of
        ``S, A``: (len(js), N). Evaluated as quadratics in ``z = y − y₀``, ``y₀ = (μ_t, mean of π_t
        at μ_t)`` (exact value and gradient at y₀, so no cancellation of large terms), all pairs in
        one product with the quadratic features of z."""
        nx = S.shape[1]
        s0 = self.rho_mu[t]
        y0 = np.concatenate([s0, self._K[self.current, t] @ s0 + self._k[self.current, t]])
        K, Pp = self._K[js, taus], self._pi_P[js, taus]
        ds = s0 - self._rho_mu[js, taus]                                      # (P, nx)
        r0 = y0[nx:] - np.einsum("pux,x->pu", K, s0) - self._k[js, taus]      # (P, nu)
        Pr_ds, Pp_r0 = np.einsum("pab,pb->pa", self._rho_P[js, taus], ds), np.einsum("pab,pb->pa", Pp, r0)
        grad = np.hstack([-Pr_ds + np.einsum("pux,pu->px", K, Pp_r0), -Pp_r0])  # of the log density at y₀
        const = -0.5 * (np.sum(ds * Pr_ds, 1) + np.sum(r0 * Pp_r0, 1)) - self._rho_h[js, taus] - self._pi_h[js, taus]
        Z = np.hstack([S, A]) - y0
        i, j, half = upper_triangle(Z.shape[1])
        quad = -half * self._H[js, taus][:, i, j]                              # (P, d(d+1)/2)
        return quad @ (Z[:, i] * Z[:, j]).T + grad @ Z.T + const[:, None]  # (P, N), C-contiguous


def _precision(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Σ⁻¹`` and ``½ log|2πΣ|`` of a stack of PSD covariances ``(..., n, n)`` (from a Cholesky factor;
    a matrix that round-off made indefinite — states of very different scales — gets the smallest
    jitter ``10^k·ε·tr(Σ)/n·I`` that makes it factorisable)."""
    if not np.all(np.isfinite(cov)):
        bad = np.argwhere(~np.isfinite(cov).all(axis=(-2, -1)))[0]
        raise FloatingPointError(f"MOTO: a state or action covariance is not finite (index {tuple(int(i) for i in bad)}): the sampled "
                                 f"episodes reached states whose squares overflow; the policy has diverged")
    try:
        L = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        L = _jittered_cholesky(cov)
    Linv = np.linalg.inv(L)
    n = cov.shape[-1]
    return np.swapaxes(Linv, -1, -2) @ Linv, np.sum(np.log(np.diagonal(L, axis1=-2, axis2=-1)), axis=-1) + 0.5 * n * LOG2PI


def _jittered_cholesky(cov: np.ndarray) -> np.ndarray:
    flat = cov.reshape((-1,) + cov.shape[-2:])
    out = np.empty_like(flat)
    n = cov.shape[-1]
    for i, S in enumerate(flat):
        scale = max(np.trace(S) / n, np.finfo(float).tiny)
        for k in range(-1, 17):
            try:
                out[i] = np.linalg.cholesky(S + (0.0 if k < 0 else 10.0**k * np.finfo(float).eps * scale) * np.eye(n))
                break
            except np.linalg.LinAlgError:
                continue
        else:
            raise np.linalg.LinAlgError(f"MOTO: covariance {np.unravel_index(i, cov.shape[:-2])} cannot be factorised "
                                        f"even with jitter (eigenvalues {np.linalg.eigvalsh(S)})")
    return out.reshape(cov.shape)
