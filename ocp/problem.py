"""The shooting problem: initial state, running models and a terminal model over a horizon T."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from ._validation import as_vector
from .actions import ActionModelAbstract, IntegratedActionModel, NumericActionModel, SymbolicActionModel
from .actions.numeric import numeric_errors
from .actions.symbolic import DIFF_OUTPUTS


@dataclass(frozen=True)
class NodeGroup:
    """Consecutive running nodes ``start <= t < stop`` that share one model."""

    model: SymbolicActionModel | NumericActionModel
    start: int
    stop: int

    @property
    def size(self) -> int:
        return self.stop - self.start


class ShootingProblem:
    r"""``min Σₜ ℓₜ(xₜ, uₜ) + ℓ_T(x_T)`` s.t. ``x₀ = x0``, ``xₜ₊₁ = fₜ(xₜ, uₜ)``.

    The terminal node contributes ``ℓ_T(x_T)`` only: as in Crocoddyl, an
    :class:`~crocas.ocp.IntegratedActionModel` given as ``terminal_model`` has its ``dt`` ignored
    (its cost is the differential cost at ``x_T``, unscaled; ``terminal_model`` is then its
    ``dt = 0`` counterpart). A running :class:`~crocas.ocp.IntegratedActionModel` must have ``dt > 0``.

    Consecutive nodes that share a model form a :class:`NodeGroup`; each group is evaluated with
    one ``Function.map`` call, so evaluating the horizon costs one CasADi call, not T Python calls.
    The problem knows nothing about solvers; it offers batched ``calc`` / ``calc_diff`` over the
    horizon (NumPy in and out) and the CasADi Functions behind them for solvers to compose.

    Stacked layout (column blocks per node): ``xs`` (nx, T+1), ``us`` (nu, T), ``Fx`` (ndx, T·ndx),
    ``Fu`` (ndx, T·nu), ``Lx`` (ndx, T), ``Lu`` (nu, T), ``Lxx`` (ndx, T·ndx), ``Lxu`` (ndx, T·nu),
    ``Luu`` (nu, T·nu).
    """

    def __init__(self, x0: Sequence[float] | np.ndarray, running_models: Sequence[ActionModelAbstract], terminal_model: ActionModelAbstract):
        running_models = list(running_models)
        if not running_models:
            raise ValueError("running_models: expected at least one running model, got an empty list")
        for t, m in enumerate(running_models + [terminal_model]):
            where = "terminal_model" if t == len(running_models) else f"running_models[{t}]"
            if not isinstance(m, (SymbolicActionModel, NumericActionModel)):
                raise ValueError(
                    f"{where}: expected a symbolic (CasADi) or numeric (callback) action model, got {type(m).__name__}"
                )
        m0 = running_models[0]
        self.nx, self.ndx, self.nu = m0.nx, m0.ndx, m0.nu
        for t, m in enumerate(running_models):
            if (m.nx, m.ndx) != (self.nx, self.ndx):
                raise ValueError(
                    f"running_models[{t}]: expected state sizes (nx, ndx) = {(self.nx, self.ndx)} like node 0, got {(m.nx, m.ndx)}"
                )
            if m.nu != self.nu:
                raise ValueError(f"running_models[{t}]: expected nu = {self.nu} like node 0, got nu = {m.nu}")
            if isinstance(m, IntegratedActionModel) and m.dt == 0:
                raise ValueError(
                    f"running_models[{t}]: expected an integrated model with dt > 0, got dt = 0 "
                    "(a dt = 0 model is a terminal model: its state never moves)"
                )
        if (terminal_model.nx, terminal_model.ndx) != (self.nx, self.ndx):
            raise ValueError(
                f"terminal_model: expected state sizes (nx, ndx) = {(self.nx, self.ndx)}, got {(terminal_model.nx, terminal_model.ndx)}"
            )
        self._x0 = as_vector(x0, "x0", size=self.nx)
        self.running_models = running_models
        if isinstance(terminal_model, IntegratedActionModel):
            terminal_model = terminal_model.as_terminal()
        self.terminal_model = terminal_model
        self.T = len(running_models)
        self.state = m0.state
        self.groups: list[NodeGroup] = []
        start = 0
        for t in range(1, self.T + 1):
            if t == self.T or running_models[t] is not running_models[start]:
                self.groups.append(NodeGroup(running_models[start], start, t))
                start = t
        #: Each distinct model of the problem once (running models in node order, then the terminal one).
        self.distinct_models: tuple[ActionModelAbstract, ...] = tuple({id(m): m for m in running_models + [terminal_model]}.values())
        #: The NumericActionModels among them (Python callbacks: no code generation).
        self.numeric_models = tuple(m for m in self.distinct_models if isinstance(m, NumericActionModel))
        self.has_callbacks = bool(self.numeric_models)
        self._diff_fn: ca.Function | None = None
        self._calc_fn: ca.Function | None = None

    @property
    def x0(self) -> np.ndarray:
        """The initial state (nx,). Assignable (as in Crocoddyl): DDP-family solvers built on this
        problem read it at every iteration, so one solver serves many initial states."""
        return self._x0

    @x0.setter
    def x0(self, value: Sequence[float] | np.ndarray) -> None:
        self._x0 = as_vector(value, "x0", size=self.nx)

    # ---- batched CasADi functions ---------------------------------------------------------------
    def _symbols(self) -> tuple[ca.MX, ca.MX]:
        return ca.MX.sym("xs", self.nx, self.T + 1), ca.MX.sym("us", self.nu, self.T)

    @property
    def calc_fn(self) -> ca.Function:
        """``(xs, us) -> (xnext (nx, T), costs (1, T), cost_T, total)``: every node in batched calls."""
        if self._calc_fn is None:
            xs, us = self._symbols()
            xn, cs = [], []
            for g in self.groups:
                fn = g.model.calc_fn if g.size == 1 else g.model.calc_fn.map(g.size)
                a, b = fn(xs[:, g.start : g.stop], us[:, g.start : g.stop])
                xn.append(a)
                cs.append(b)
            _, cT = self.terminal_model.calc_fn(xs[:, self.T], ca.DM.zeros(self.terminal_model.nu))
            costs = ca.horzcat(*cs)
            self._calc_fn = ca.Function(
                "problem_calc", [xs, us], [ca.horzcat(*xn), costs, cT, ca.sum2(costs) + cT],
                ["xs", "us"], ["xnext", "costs", "cost_T", "cost"],
            )
        return self._calc_fn

    @property
    def diff_fn(self) -> ca.Function:
        """``(xs, us) -> (xnext, costs, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, cost_T, Lx_T, Lxx_T)`` stacked."""
        if self._diff_fn is None:
            xs, us = self._symbols()
            parts: list[list[ca.MX]] = [[] for _ in DIFF_OUTPUTS]
            for g in self.groups:
                fn = g.model.diff_fn if g.size == 1 else g.model.diff_fn.map(g.size)
                for acc, val in zip(parts, fn(xs[:, g.start : g.stop], us[:, g.start : g.stop])):
                    acc.append(val)
            term = self.terminal_model.diff_fn(xs[:, self.T], ca.DM.zeros(self.terminal_model.nu))
            out = [ca.horzcat(*p) for p in parts]
            names = ["xnext", "costs", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "cost_T", "Lx_T", "Lxx_T"]
            self._diff_fn = ca.Function(
                "problem_diff", [xs, us], out + [term[1], term[4], term[6]], ["xs", "us"], names
            )
        return self._diff_fn

    # ---- NumPy protocol ---------------------------------------------------------------------------
    def stack(self, xs: Sequence[np.ndarray] | np.ndarray, us: Sequence[np.ndarray] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Check and stack trajectories into ``(nx, T+1)`` and ``(nu, T)`` arrays."""
        X = np.asarray(xs, dtype=float)
        U = np.asarray(us, dtype=float).reshape(self.T, self.nu) if self.nu == 0 else np.asarray(us, dtype=float)
        if X.shape != (self.T + 1, self.nx):
            raise ValueError(f"xs: expected {self.T + 1} states of size {self.nx}, got an array of shape {X.shape}")
        if U.shape != (self.T, self.nu):
            raise ValueError(f"us: expected {self.T} controls of size {self.nu}, got an array of shape {U.shape}")
        return X.T.copy(), U.T.copy()

    def calc(self, xs, us) -> float:
        """Total cost of the trajectory ``(xs, us)`` (the given ``xs``, not a rollout)."""
        X, U = self.stack(xs, us)
        with numeric_errors(self, X):
            return float(self.calc_fn(X, U)[3])

    def calc_diff(self, xs, us) -> dict[str, np.ndarray]:
        """All node derivatives in the stacked layout (see the class docstring), as NumPy arrays."""
        X, U = self.stack(xs, us)
        with numeric_errors(self, X):
            out = self.diff_fn.call({"xs": X, "us": U})
        return {k: np.asarray(v) for k, v in out.items()}

    def rollout(self, us: Sequence[np.ndarray] | np.ndarray) -> list[np.ndarray]:
        """States obtained by applying ``us`` from ``x0`` (a Python loop; for warm starts and checks)."""
        U = np.asarray(us, dtype=float).reshape(self.T, self.nu)
        xs = [self.x0.copy()]
        for t, m in enumerate(self.running_models):
            xs.append(m.calc(xs[-1], U[t])[0])
        return xs

    def __repr__(self) -> str:
        return f"ShootingProblem(T={self.T}, nx={self.nx}, ndx={self.ndx}, nu={self.nu}, groups={len(self.groups)})"
