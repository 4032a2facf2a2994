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

import casadi as ca
import numpy as np

from ..ocp import ShootingProblem, StateVector
from ..ocp.validation import as_vector, integer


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
    process_noise : array, optional
        ``(nx, nx)`` PSD covariance ``W`` of additive Gaussian process noise: rollouts step
        ``x' = step(t, x, u) + w``, ``w ~ N(0, W)`` (drawn from the rollout's random stream).
    dynamics_derivatives : callable, optional
        ``(t, x, u) -> (x_next, Fx, Fu)`` for one sample, and ``dynamics_curvature``
        ``(t, x, u, λ) -> Σᵢ λᵢ ∇²f_i`` (``(nx+nu, nx+nu)``, z = (x, u)): the known model, used only
        by the diagnostic oracle (:mod:`~crocas.moto.oracle`). :meth:`from_problem` provides both on vector states.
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
        dynamics_derivatives: Callable | None = None,
        dynamics_curvature: Callable | None = None,
        process_noise: np.ndarray | None = None,
    ):
        if not callable(step):
            raise ValueError(f"step: expected a callable step(t, X, U) -> (X_next, costs), got {type(step).__name__}")
        horizon, nu = integer(horizon, "horizon", 1), integer(nu, "nu", 1)
        self.x0_mean = as_vector(x0_mean, "x0_mean")
        self.nx, self.nu, self.T, self.name = self.x0_mean.size, nu, horizon, name
        self.x0_cov = _covariance(x0_cov, self.nx, "x0_cov")
        self._x0_factor = _psd_factor(self.x0_cov)
        self.process_noise = None if process_noise is None else _covariance(process_noise, self.nx, "process_noise")
        self._w_factor = None if process_noise is None else _psd_factor(self.process_noise)
        self._step, self._final = step, final_cost
        if stages is None:
            stages = list(range(horizon))
        stages = list(stages)
        if len(stages) != horizon:
            raise ValueError(f"stages: expected {horizon} labels (one per step), got {len(stages)}")
        labels = {s: i for i, s in enumerate(dict.fromkeys(stages))}
        self.stages = np.array([labels[s] for s in stages])
        self.cost_derivatives = cost_derivatives
        self.dynamics_derivatives, self.dynamics_curvature = dynamics_derivatives, dynamics_curvature
        self._check_step()

    # ---- constructors -------------------------------------------------------------------------
    @classmethod
    def from_problem(cls, problem: ShootingProblem, x0_cov: np.ndarray, name: str = "problem",
                     process_noise: np.ndarray | None = None) -> "Task":
        """The task of a crocas :class:`~crocas.ocp.ShootingProblem`: node t's ``calc_fn`` (mapped
        over the M samples, one CasADi call per step), x0 mean ``problem.x0``, the terminal
        model's cost as final cost; nodes sharing a model form one stage. No derivatives are used
        by MOTO; ``cost_derivatives`` (for GPS) come from the models' ``diff_fn``. Each node is
        evaluated with the problem's current parameter values (``problem.set_parameter``), so a
        time-varying cost weight is one model with a :class:`~crocas.ocp.Parameter` weight set per
        node — nodes that share a model but not their parameter values are separate stages.
        ``process_noise``: see :class:`Task`."""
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

        def dynamics_derivatives(t, x, u):
            out = models[t].diff_fn.call({"x": x, "u": u, "p": problem.node_parameters(t)})
            return np.asarray(out["xnext"]).ravel(), np.asarray(out["Fx"]), np.asarray(out["Fu"])

        curvatures: dict = {}

        def dynamics_curvature(t, x, u, lam):
            m = models[t]
            if id(m) not in curvatures:  # ∇²_z (λᵀ f(z)), built once per model
                xs, us, ps, ls = (ca.MX.sym(n, k) for n, k in (("x", m.nx), ("u", m.nu), ("p", m.calc_fn.size1_in(2)),
                                                                ("lam", m.nx)))
                z = ca.vertcat(xs, us)
                xs2, us2 = z[: m.nx], z[m.nx :]
                H = ca.hessian(ca.dot(ls, m.calc_fn(xs2, us2, ps)[0]), z)[0]
                curvatures[id(m)] = ca.Function(f"{m.name}_curvature", [z, ps, ls], [H])
            return np.asarray(curvatures[id(m)](np.concatenate([x, u]), problem.node_parameters(t), lam))

        vector_state = isinstance(problem.state, StateVector)  # else Fx is in the tangent space, not dx'/dx
        stages = [(id(m), problem.node_parameters(t).tobytes()) for t, m in enumerate(models)]
        return cls(step, problem.x0, x0_cov, problem.T, problem.nu, final_cost, stages=stages, process_noise=process_noise,
                   cost_derivatives=cost_derivatives, name=name,
                   dynamics_derivatives=dynamics_derivatives if vector_state else None,
                   dynamics_curvature=dynamics_curvature if vector_state else None)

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

    def step(self, t: int, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The noise-free step ``(X' (M, nx), costs (M,))`` of time step ``t`` for the rows of
        ``X (M, nx)``, ``U (M, nu)``, all at once (what rollouts call, before process noise)."""
        t = integer(t, "t", 0)
        if t >= self.T:
            raise ValueError(f"t: expected a time step in [0, {self.T}), got {t}")
        X, U = np.atleast_2d(np.asarray(X, dtype=float)), np.atleast_2d(np.asarray(U, dtype=float))
        if X.shape[1:] != (self.nx,) or U.shape != (len(X), self.nu):
            raise ValueError(f"X, U: expected shapes (M, {self.nx}) and (M, {self.nu}), got {X.shape} and {U.shape}")
        Xn, c = self._step(t, X, U)
        return np.asarray(Xn, dtype=float).reshape(len(X), self.nx), np.asarray(c, dtype=float).reshape(len(X))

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
            Xn, c = self.step(t, X[idx, t], A)
            if self._w_factor is not None:
                Xn = Xn + rng.standard_normal(Xn.shape) @ self._w_factor.T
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


def _covariance(cov, n: int, name: str) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (n, n) or not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T):
        raise ValueError(f"{name}: expected a finite symmetric ({n}, {n}) matrix, got shape {cov.shape}")
    if np.min(np.linalg.eigvalsh(cov)) < -1e-12:
        raise ValueError(f"{name}: expected a positive semi-definite matrix, got eigenvalues {np.linalg.eigvalsh(cov)}")
    return cov


def _psd_factor(cov: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(cov)
    return V * np.sqrt(np.clip(w, 0.0, None))
