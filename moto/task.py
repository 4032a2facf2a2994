r"""Black-box episodic tasks: a batched step function, an initial-state distribution, a horizon.

MOTO and the GPS baseline see a system only through :class:`Task`: ``step(t, X, U) -> (X', c)`` on
batches ``X (M, nx)``, ``U (M, nu)`` (``c (M,)``, the cost of step t), an optional terminal cost
``final_cost(X) -> (M,)``, ``x0 ~ N(x0_mean, x0_cov)`` and the horizon ``T``. Episodes are rolled out
for all M samples at once; a sample whose state or cost becomes non-finite is marked *diverged*, its
later entries are NaN and it is excluded from every fit.

``stages`` tells which time steps share the same dynamics and cost (transitions of one stage may be
reused at another time step of that stage); by default every step is its own stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..ocp import ShootingProblem
from ..ocp._validation import as_vector, integer


@dataclass
class Rollouts:
    """``M`` episodes: states ``X (M, T+1, nx)``, actions ``U (M, T, nu)``, costs ``C (M, T+1)``
    (``C[:, T]`` the terminal cost) and ``diverged (M,)`` (excluded from fits, NaN after divergence)."""

    X: np.ndarray
    U: np.ndarray
    C: np.ndarray
    diverged: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return ~self.diverged

    def returns(self) -> np.ndarray:
        """Total episode cost (M,) (NaN for diverged episodes)."""
        return self.C.sum(axis=1)


class Task:
    """A finite-horizon task for model-free policy search (see the module docstring).

    Parameters
    ----------
    step : callable
        ``step(t, X, U) -> (X_next, costs)`` batched over the rows of ``X (M, nx)``, ``U (M, nu)``.
    x0_mean, x0_cov : array
        Initial-state distribution (``x0_cov`` (nx, nx) symmetric positive semi-definite).
    horizon : int
        Number of steps T.
    nu : int
        Action size.
    final_cost : callable, optional
        ``X (M, nx) -> (M,)`` terminal cost.
    stages : sequence, optional
        Length-T stage labels (see module docstring).
    cost_derivatives : callable, optional
        ``(t, x, u) -> (c, cx, cu, cxx, cxu, cuu)`` (and ``(T, x, None)`` for the terminal cost): the
        known cost derivatives that the GPS baseline uses. :meth:`from_problem` provides them.
    """

    def __init__(
        self,
        step: Callable[[int, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
        x0_mean: Sequence[float] | np.ndarray,
        x0_cov: np.ndarray,
        horizon: int,
        nu: int,
        final_cost: Callable[[np.ndarray], np.ndarray] | None = None,
        stages: Sequence | None = None,
        cost_derivatives: Callable | None = None,
        name: str = "task",
    ):
        if not callable(step):
            raise ValueError(f"step: expected a callable step(t, X, U) -> (X_next, costs), got {type(step).__name__}")
        horizon, nu = integer(horizon, "horizon", 1), integer(nu, "nu", 1)
        self.x0_mean = as_vector(x0_mean, "x0_mean")
        self.nx, self.nu, self.T, self.name = self.x0_mean.size, nu, horizon, name
        cov = np.asarray(x0_cov, dtype=float)
        if cov.shape != (self.nx, self.nx) or not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T):
            raise ValueError(f"x0_cov: expected a finite symmetric ({self.nx}, {self.nx}) matrix, got shape {cov.shape}")
        if np.min(np.linalg.eigvalsh(cov)) < -1e-12:
            raise ValueError(f"x0_cov: expected a positive semi-definite matrix, got eigenvalues {np.linalg.eigvalsh(cov)}")
        self.x0_cov = cov
        self._x0_factor = _psd_factor(cov)
        self._step, self._final = step, final_cost
        if stages is None:
            stages = list(range(horizon))
        stages = list(stages)
        if len(stages) != horizon:
            raise ValueError(f"stages: expected {horizon} labels (one per step), got {len(stages)}")
        labels = {s: i for i, s in enumerate(dict.fromkeys(stages))}
        self.stages = np.array([labels[s] for s in stages])
        self.cost_derivatives = cost_derivatives
        self._check_step()

    # ---- constructors -------------------------------------------------------------------------
    @classmethod
    def from_problem(cls, problem: ShootingProblem, x0_cov: np.ndarray, name: str = "problem") -> "Task":
        """The task of a crocas :class:`~crocas.ocp.ShootingProblem`: node t's ``calc_fn`` (mapped
        over the M samples, one CasADi call per step), x0 mean ``problem.x0``, the terminal
        model's cost as final cost; nodes sharing a model form one stage. No derivatives are used
        by MOTO; ``cost_derivatives`` (for GPS) come from the models' ``diff_fn``. Each node is
        evaluated with the problem's current parameter values (``problem.set_parameter``)."""
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        if not problem.uniform_nu:
            raise ValueError(f"problem: MOTO's linear-Gaussian policies need the same nu at every node, got nus from "
                             f"{min(problem.nus)} to {problem.nu}")
        models = problem.running_models
        maps: dict = {}

        def mapped(model, M):
            key = (id(model), M)
            if key not in maps:
                maps[key] = model.calc_fn.map(M)
            return maps[key]

        def step(t, X, U):
            xn, c = mapped(models[t], X.shape[0])(X.T, U.T, problem.node_parameters(t))
            return np.asarray(xn).T, np.asarray(c).ravel()

        term = problem.terminal_model

        def final_cost(X):
            _, c = mapped(term, X.shape[0])(X.T, np.zeros((term.nu, X.shape[0])), problem.node_parameters(problem.T))
            return np.asarray(c).ravel()

        def cost_derivatives(t, x, u):
            m = term if t == problem.T else models[t]
            uu = np.zeros(m.nu) if u is None else u
            out = m.diff_fn.call({"x": x, "u": uu, "p": problem.node_parameters(t)})
            c, Lx, Lu, Lxx, Lxu, Luu = (np.asarray(out[k]) for k in ("cost", "Lx", "Lu", "Lxx", "Lxu", "Luu"))
            return c.item(), Lx.ravel(), Lu.ravel(), Lxx, Lxu, Luu

        return cls(step, problem.x0, x0_cov, problem.T, problem.nu, final_cost, stages=[id(m) for m in models],
                   cost_derivatives=cost_derivatives, name=name)

    @classmethod
    def from_function(
        cls, fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, float]], x0_mean, x0_cov, horizon: int, nu: int,
        final_cost: Callable[[np.ndarray], float] | None = None, time_invariant: bool = True, name: str = "function",
    ) -> "Task":
        """A task from a plain per-sample ``fn(x, u) -> (x_next, cost)`` (a simulator, any Python
        code), applied row by row; ``time_invariant`` makes all steps one stage."""
        def step(t, X, U):
            out = [fn(x, u) for x, u in zip(X, U)]
            return np.array([np.asarray(o[0], dtype=float).ravel() for o in out]), np.array([float(o[1]) for o in out])

        fc = None if final_cost is None else (lambda X: np.array([float(final_cost(x)) for x in X]))
        return cls(step, x0_mean, x0_cov, horizon, nu, fc, stages=[0] * horizon if time_invariant else None, name=name)

    # ---- rollouts -----------------------------------------------------------------------------
    def _check_step(self) -> None:
        X = np.tile(self.x0_mean, (2, 1))
        U = np.zeros((2, self.nu))
        out = self._step(0, X, U)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise ValueError(f"step: expected a pair (X_next, costs), got {type(out).__name__}")
        Xn, c = np.asarray(out[0], dtype=float), np.asarray(out[1], dtype=float)
        if Xn.shape != (2, self.nx):
            raise ValueError(f"step: expected X_next of shape (M, nx) = (2, {self.nx}) for M = 2, got {Xn.shape}")
        if c.shape != (2,):
            raise ValueError(f"step: expected costs of shape (M,) = (2,) for M = 2, got {c.shape}")
        if not (np.all(np.isfinite(Xn)) and np.all(np.isfinite(c))):
            raise ValueError(f"step: returned non-finite values at x0_mean with zero action: X_next {Xn[0]}, cost {c[0]}")
        if self._final is not None:
            cf = np.asarray(self._final(X), dtype=float)
            if cf.shape != (2,) or not np.all(np.isfinite(cf)):
                raise ValueError(f"final_cost: expected finite costs of shape (2,) for M = 2, got {cf}")

    def sample_x0(self, M: int, rng: np.random.Generator) -> np.ndarray:
        return self.x0_mean + rng.standard_normal((M, self.nx)) @ self._x0_factor.T

    def evaluate(self, policy, n: int, rng: np.random.Generator, noise: bool = False) -> dict:
        """``n`` episodes of ``policy`` (its mean unless ``noise``): ``costs (n,)``, ``final_states
        (n, nx)``, ``states (n, T+1, nx)``, ``actions (n, T, nu)``, ``diverged (n,)``."""
        ro = self.rollout(policy, n, rng, noise=noise)
        return {"costs": ro.returns(), "final_states": ro.X[:, -1], "states": ro.X, "actions": ro.U, "diverged": ro.diverged}

    def rollout(self, policy, M: int, rng: np.random.Generator, noise: bool = True, X0: np.ndarray | None = None) -> Rollouts:
        """``M`` episodes of ``policy`` (``act(t, X, noise, rng)``), all samples per step in one call."""
        T = self.T
        X = np.full((M, T + 1, self.nx), np.nan)
        U = np.full((M, T, self.nu), np.nan)
        C = np.full((M, T + 1), np.nan)
        X[:, 0] = self.sample_x0(M, rng) if X0 is None else X0
        alive = np.ones(M, dtype=bool)
        for t in range(T):
            idx = np.flatnonzero(alive)
            if idx.size == 0:
                break
            A = policy.act(t, X[idx, t], noise=noise, rng=rng)
            U[idx, t] = A
            Xn, c = self._step(t, X[idx, t], A)
            Xn, c = np.asarray(Xn, dtype=float).reshape(idx.size, self.nx), np.asarray(c, dtype=float).reshape(idx.size)
            ok = np.all(np.isfinite(Xn), axis=1) & np.isfinite(c)
            X[idx[ok], t + 1], C[idx[ok], t] = Xn[ok], c[ok]
            alive[idx[~ok]] = False
        idx = np.flatnonzero(alive)
        if idx.size:
            cf = np.zeros(idx.size) if self._final is None else np.asarray(self._final(X[idx, T]), dtype=float)
            ok = np.isfinite(cf)
            C[idx[ok], T] = cf[ok]
            alive[idx[~ok]] = False
        return Rollouts(X, U, C, ~alive)


def _psd_factor(cov: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(cov)
    return V * np.sqrt(np.clip(w, 0.0, None))
