"""The shooting problem: initial state, running models and a terminal model over a horizon T."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from .validation import as_vector, casadi_name, dense_dm, integer
from .actions import ActionModelAbstract, IntegratedActionModel, NumericActionModel, SymbolicActionModel
from .actions.base import FunctionProtocol
from .actions.protocol import CALC_OUTPUTS, DIFF_OUTPUTS, NODE_INPUTS, check_node_model
from .actions.numeric import numeric_errors
from .parameters import Parameter


class PaddedNode(FunctionProtocol, ActionModelAbstract):
    r"""A running model seen through the problem's stacked control layout of width ``nu_max``: its
    Functions take ``u ∈ ℝⁿᵘ_ᵐᵃˣ`` and use the first ``model.nu`` entries. The padding is inert in
    the solvers: ``Fu, Lu, Lxu`` get zero columns and ``Luu`` an identity block, so that the padded
    entries of ``k, K`` are exactly zero and the others are those of the unpadded node (the Riccati
    step's Cholesky factor is block diagonal). A problem whose running models all have the same nu
    uses the models themselves."""

    def __init__(self, model: ActionModelAbstract, nu_max: int):
        self.model, self.state, self.nu, self.name = model, model.state, nu_max, casadi_name(f"{model.name}_pad{nu_max}")
        self.parameters, self.p_default = model.parameters, model.p_default
        pad = nu_max - model.nu
        self.u_lb = np.concatenate([model.u_lb, np.full(pad, -np.inf)])
        self.u_ub = np.concatenate([model.u_ub, np.full(pad, np.inf)])
        self.has_control_limits, self.ng, self.g_lb, self.g_ub = model.has_control_limits, model.ng, model.g_lb, model.g_ub
        self.constraints = model.constraints
        self.is_numeric = model.is_numeric
        S = ca.MX if self.is_numeric else ca.SX   # callbacks take MX only; SX inlines the model
        x, u, p = S.sym("x", model.nx), S.sym("u", nu_max), S.sym("p", model.nparam)
        ui = u[: model.nu]
        c = model.calc_fn(x=x, u=ui, p=p)
        d = model.diff_fn(x=x, u=ui, p=p)
        ndx = model.ndx
        d["Fu"] = ca.horzcat(d["Fu"], S.zeros(ndx, pad))
        d["Lu"] = ca.vertcat(d["Lu"], S.zeros(pad, 1))
        d["Lxu"] = ca.horzcat(d["Lxu"], S.zeros(ndx, pad))
        d["Luu"] = ca.diagcat(d["Luu"], S.eye(pad))
        names = list(NODE_INPUTS)
        self.calc_fn = ca.Function(f"{self.name}_calc", [x, u, p], [c[k] for k in CALC_OUTPUTS], names, list(CALC_OUTPUTS))
        self.diff_fn = ca.Function(f"{self.name}_diff", [x, u, p], [d[k] for k in DIFF_OUTPUTS], names, list(DIFF_OUTPUTS))
        g = model.constraint_fn(x=x, u=ui, p=p)["g"]
        self.constraint_fn = ca.Function(f"{self.name}_constraints", [x, u, p], [g], names, ["g"])
        c = model.constraint_diff_fn(x=x, u=ui, p=p)
        self.constraint_diff_fn = ca.Function(f"{self.name}_constraints_diff", [x, u, p],
                                              [c["g"], c["Gx"], ca.horzcat(c["Gu"], S.zeros(model.ng, pad))], names, ["g", "Gx", "Gu"])


@dataclass(frozen=True)
class NodeGroup:
    """Consecutive running nodes ``start <= t < stop`` that share one model; ``node`` is what the
    batched Functions evaluate: the model itself, or a :class:`PaddedNode` of it when the problem's
    running models have different control sizes."""

    model: SymbolicActionModel | NumericActionModel
    start: int
    stop: int
    node: ActionModelAbstract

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

    **Per-node control sizes.** Running models may have different ``nu`` (``nus``; e.g. nu = 0 at an
    impulse node mid-horizon). The stacked layout is then ``nu = max(nus)`` wide and each node is
    evaluated through a :class:`PaddedNode` (inert padding, see there); solvers return each node's
    own controls (``SolveResult.us`` is then a list of vectors of sizes ``nus``).

    **Run-time parameters.** The problem holds one value of every :class:`~crocas.ocp.Parameter`
    of every node (initially the parameter's default), stacked node after node into ``ps``
    (node t's slice is its model's ``p``). :meth:`set_parameter` changes them — one value for all
    nodes, or one per node (a reference moving along the horizon) — and the batched Functions take
    ``ps`` as an input, so a new value reaches solvers built on this problem at their next call
    without rebuilding or recompiling anything (like ``x0``). Parameters are known by name; models
    of different nodes that declare the same name share it, with the same shape.
    """

    def __init__(self, x0: Sequence[float] | np.ndarray, running_models: Sequence[ActionModelAbstract], terminal_model: ActionModelAbstract):
        running_models = list(running_models)
        if not running_models:
            raise ValueError("running_models: expected at least one running model, got an empty list")
        checked: set[int] = set()
        for t, m in enumerate(running_models + [terminal_model]):
            where = "terminal_model" if t == len(running_models) else f"running_models[{t}]"
            if not isinstance(m, (SymbolicActionModel, NumericActionModel)):
                raise ValueError(
                    f"{where}: expected a symbolic (CasADi) or numeric (callback) action model, got {type(m).__name__}"
                )
            if id(m) not in checked:   # the node contract (ocp/actions/protocol.py), once per model
                check_node_model(m, where)
                checked.add(id(m))
        m0 = running_models[0]
        self.nx, self.ndx = m0.nx, m0.ndx
        #: Control size of every running node, and the width of the stacked control layout (their maximum).
        self.nus: tuple[int, ...] = tuple(m.nu for m in running_models)
        self.nu = max(self.nus)
        self.uniform_nu = len(set(self.nus)) == 1
        for t, m in enumerate(running_models):
            if (m.nx, m.ndx) != (self.nx, self.ndx):
                raise ValueError(
                    f"running_models[{t}]: expected state sizes (nx, ndx) = {(self.nx, self.ndx)} like node 0, got {(m.nx, m.ndx)}"
                )
            if isinstance(m, IntegratedActionModel) and m.dt == 0:
                raise ValueError(
                    f"running_models[{t}]: expected an integrated model with dt > 0, got dt = 0 "
                    "(a dt = 0 model is a terminal model: its state never moves)"
                )
        if (terminal_model.nx, terminal_model.ndx) != (self.nx, self.ndx):
            raise ValueError(
                f"terminal_model: expected state sizes (nx, ndx) = {(self.nx, self.ndx)}, got {(terminal_model.nx, terminal_model.ndx)}"
            )
        self.x0 = x0
        self.running_models = running_models
        if isinstance(terminal_model, IntegratedActionModel):
            terminal_model = terminal_model.as_terminal()
        self.terminal_model = terminal_model
        self.T = len(running_models)
        self.state = m0.state
        self.groups: list[NodeGroup] = []
        padded: dict[int, ActionModelAbstract] = {}
        start = 0
        for t in range(1, self.T + 1):
            if t == self.T or running_models[t] is not running_models[start]:
                m = running_models[start]
                if id(m) not in padded:
                    padded[id(m)] = m if m.nu == self.nu else PaddedNode(m, self.nu)
                self.groups.append(NodeGroup(m, start, t, padded[id(m)]))
                start = t
        #: Each distinct model of the problem once (running models in node order, then the terminal one).
        self.distinct_models: tuple[ActionModelAbstract, ...] = tuple({id(m): m for m in running_models + [terminal_model]}.values())
        #: The NumericActionModels among them (Python callbacks: no code generation).
        self.numeric_models = tuple(m for m in self.distinct_models if isinstance(m, NumericActionModel))
        self.has_callbacks = bool(self.numeric_models)
        self._declare_parameters()
        self._diff_fn: ca.Function | None = None
        self._calc_fn: ca.Function | None = None

    # ---- run-time parameters ----------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        """Node offsets into ``ps`` and, per parameter name, its shape and the node slices holding it."""
        nodes = self.running_models + [self.terminal_model]
        self._p_offset = np.cumsum([0] + [m.nparam for m in nodes])
        self._ps = np.concatenate([m.p_default for m in nodes]) if nodes else np.zeros(0)
        self._ps_ro = None   # the read-only view of ``_ps`` solvers bind to (ps_view)
        self._ps_dm: ca.DM | None = None
        self._params: dict[str, Parameter] = {}
        offsets: dict[str, dict[int, int]] = {}   # name -> {node: offset of its value in ps}
        for m in self.distinct_models:
            where = [t for t, n in enumerate(nodes) if n is m]
            start = 0
            for q in m.parameters:
                known = self._params.get(q.name)
                if known is not None and known.shape != q.shape:
                    raise ValueError(
                        f"parameter {q.name!r}: model {m.name!r} declares it with shape {q._shape_text()}, another "
                        f"model of the problem with shape {known._shape_text()} (give one of them another name)"
                    )
                self._params.setdefault(q.name, q)
                offsets.setdefault(q.name, {}).update({t: int(self._p_offset[t]) + start for t in where})
                start += q.size
        #: per name: the nodes that have it (in order) -> row, and the positions in ``ps`` of its
        #: entries, one row per such node
        self._row = {k: {t: i for i, t in enumerate(sorted(v))} for k, v in offsets.items()}
        self._index = {k: np.array([np.arange(v[t], v[t] + self._params[k].size) for t in sorted(v)])
                       for k, v in offsets.items()}

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the run-time parameters of the problem's models."""
        return tuple(self._params)

    @property
    def ps(self) -> np.ndarray:
        """Every node's parameter vector, stacked node after node (a copy; size ``Σₜ nparamₜ``)."""
        return self._ps.copy()

    @ps.setter
    def ps(self, value) -> None:
        """Every node's parameters at once (the layout of :attr:`ps`), checked as :meth:`set_parameter` checks
        one: finite, and switches (``Parameter.allowed``) at their values only."""
        ps = as_vector(value, "ps", size=self._ps.size)
        for name, q in self._params.items():
            if q.allowed is not None:
                bad = ~np.isin(ps[self._index[name]], q.allowed)
                if bad.any():
                    t = sorted(self._row[name])[int(np.argmax(bad.any(axis=1)))]
                    raise ValueError(f"ps: the entries of parameter {name!r} at node {t} must each be one of "
                                     f"{list(q.allowed)}, got {ps[self._index[name][self._row[name][t]]].tolist()}")
        self._ps[:] = ps
        self._ps_dm = None

    @property
    def ps_view(self) -> np.ndarray:
        """``ps`` without a copy, read-only: the array solvers bind their kernels to (it follows
        :meth:`set_parameter`)."""
        view = getattr(self, "_ps_ro", None)
        if view is None or view.base is not self._ps:   # made once (again in a deep copy)
            view = self._ps_ro = self._ps.view()
            view.flags.writeable = False
        return view

    @property
    def ps_dm(self) -> ca.DM:
        """``ps`` as a DM, converted once per change (for :meth:`calc` and :meth:`calc_diff`)."""
        if self._ps_dm is None:
            self._ps_dm = dense_dm(self._ps)
        return self._ps_dm

    def node_parameters(self, t: int) -> np.ndarray:
        """Node ``t``'s parameter vector ``p`` (``t = T``: the terminal node)."""
        t = self._node(t, "t")
        return self._ps[self._p_offset[t] : self._p_offset[t + 1]].copy()

    def _node(self, t, name: str) -> int:
        t = integer(t, name)
        if not -(self.T + 1) <= t <= self.T:
            raise ValueError(f"{name}: expected a node index in [0, T = {self.T}] (or negative from the end), got {t}")
        return t % (self.T + 1)

    def _parameter_nodes(self, name: str, nodes) -> tuple[Parameter, list[int]]:
        if not isinstance(name, str) or name not in self._params:
            import difflib

            close = difflib.get_close_matches(str(name), list(self._params), n=3)
            raise ValueError(f"name: the problem has no parameter {name!r} (its parameters: {list(self._params)})"
                             + (f"; did you mean {close}?" if close else ""))
        rows = self._row[name]
        if nodes is None:
            return self._params[name], list(rows)
        if isinstance(nodes, (int, np.integer)) and not isinstance(nodes, bool):
            nodes = [nodes]
        elif isinstance(nodes, slice):
            nodes = range(self.T + 1)[nodes]
        elif isinstance(nodes, (str, bytes, bool, float, np.floating)) or not hasattr(nodes, "__iter__"):
            raise ValueError(f"nodes: expected None, a node index, a slice or a sequence of node indices, got {nodes!r}")
        ts = [self._node(t, "nodes") for t in nodes]
        if not ts:
            raise ValueError(f"nodes: expected at least one node index (None: every node that has {name!r}), got an empty selection {nodes!r}")
        repeated = sorted({t for t in ts if ts.count(t) > 1})
        if repeated:
            raise ValueError(f"nodes: expected distinct nodes, got node(s) {repeated} more than once in {list(nodes)!r}")
        missing = [t for t in ts if t not in rows]
        if missing:
            raise ValueError(f"nodes: parameter {name!r} is not used at node(s) {missing} (it is at {list(rows)})")
        return self._params[name], ts

    def _parameter_update(self, name: str, value, nodes=None) -> tuple[np.ndarray, np.ndarray]:
        """The positions in ``ps`` and the values :meth:`set_parameter` would write (validated, nothing written)."""
        q, ts = self._parameter_nodes(name, nodes)
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"value of parameter {name!r}: expected numbers of shape {q._shape_text()}, got {value!r}") from exc
        if q.shape[1] == 1:   # a vector: one value (any 1-D or column layout), or (len(nodes), size) one per node
            per_node = arr.ndim == 2 and not (q.size > 1 and arr.shape == (q.size, 1))
            want = (len(ts), q.size)
        else:
            per_node = arr.ndim == 3
            want = (len(ts),) + q.shape
        if per_node:   # one value per node, checked and flattened at once (an MPC sets T+1 of them per step)
            if arr.shape != want:
                raise ValueError(f"value of parameter {name!r}: expected one value of shape {q._shape_text()} for all "
                                 f"{len(ts)} nodes, or one per node as an array of shape {want} (nodes first), got shape {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"value of parameter {name!r}: expected finite values, got NaN or inf entries")
            if q.allowed is not None:   # what check_value adds to the checks above, for all nodes at once
                bad = ~np.isin(arr, q.allowed).reshape(len(ts), -1).all(axis=1)
                if bad.any():
                    i = int(np.argmax(bad))
                    raise ValueError(f"value of parameter {name!r} at node {ts[i]}: expected each entry to be one of "
                                     f"{list(q.allowed)}, got {arr[i].reshape(-1).tolist()}")
            flat = arr.reshape(len(ts), -1) if q.shape[1] == 1 else arr.transpose(0, 2, 1).reshape(len(ts), -1)
        else:
            flat = q.flat(q.check_value(arr, f"value of parameter {name!r}"))[None, :]
        index = self._index[name] if nodes is None else self._index[name][[self._row[name][t] for t in ts]]
        return index, flat

    def set_parameter(self, name: str, value, nodes=None) -> None:
        """Set the parameter ``name`` at ``nodes`` (default: every node whose model has it; an int,
        a slice or a sequence of distinct node indices, ``T`` or ``-1`` for the terminal node).

        ``value`` is one value of the parameter's shape (the same at every node) or one per node
        (leading dimension ``len(nodes)``), e.g. a target moving along the horizon. Nothing is
        rebuilt or recompiled: solvers on this problem use it from their next call.
        """
        index, flat = self._parameter_update(name, value, nodes)
        self._ps[index] = flat
        self._ps_dm = None

    def set_parameters(self, values: "Mapping[str, Any]") -> None:
        """:meth:`set_parameter` for every ``name -> value`` of ``values`` (all nodes of each), atomically:
        every value is validated before any is written, so a bad one leaves the problem unchanged."""
        if not isinstance(values, Mapping):
            raise ValueError(f"values: expected a mapping name -> value, got {type(values).__name__}")
        updates = [self._parameter_update(name, value) for name, value in values.items()]
        for index, flat in updates:
            self._ps[index] = flat
        self._ps_dm = None

    def get_parameter(self, name: str, nodes=None) -> np.ndarray:
        """The values of parameter ``name`` at ``nodes`` (default: every node that has it), stacked
        along a leading node axis; an int ``nodes`` gives one value."""
        q, ts = self._parameter_nodes(name, nodes)
        index, rows = self._index[name], self._row[name]
        values = np.array([q.unflat(self._ps[index[rows[t]]]) for t in ts])
        return values[0] if isinstance(nodes, (int, np.integer)) else values

    @property
    def x0(self) -> np.ndarray:
        """The initial state (nx,), read-only. Assignable (as in Crocoddyl): DDP-family solvers built
        on this problem read it at every iteration, so one solver serves many initial states."""
        return self._x0

    @x0.setter
    def x0(self, value: Sequence[float] | np.ndarray) -> None:
        x0 = as_vector(value, "x0", size=self.nx).copy()
        x0.flags.writeable = False   # assign a new x0 instead: solvers read this array in place
        self._x0 = x0

    # ---- batched CasADi functions ---------------------------------------------------------------
    def _symbols(self) -> tuple[ca.MX, ca.MX, ca.MX]:
        return (ca.MX.sym("xs", self.nx, self.T + 1), ca.MX.sym("us", self.nu, self.T),
                ca.MX.sym("ps", int(self._p_offset[-1])))

    def group_parameters(self, ps: ca.MX, g: NodeGroup) -> ca.MX:
        """The parameters of the nodes of group ``g`` as a (nparam, size) block of ``ps``."""
        a, b = int(self._p_offset[g.start]), int(self._p_offset[g.stop])
        return ca.reshape(ps[a:b], g.model.nparam, g.size)

    def terminal_parameters(self, ps: ca.MX) -> ca.MX:
        """The terminal node's slice of ``ps``."""
        return ps[int(self._p_offset[self.T]) :]

    @property
    def calc_fn(self) -> ca.Function:
        """``(xs, us, ps) -> (xnext (nx, T), costs (1, T), cost_T, total)``: every node in batched calls."""
        if self._calc_fn is None:
            xs, us, ps = self._symbols()
            xn, cs = [], []
            for g in self.groups:
                fn = g.node.calc_fn if g.size == 1 else g.node.calc_fn.map(g.size)
                out = fn(x=xs[:, g.start : g.stop], u=us[:, g.start : g.stop], p=self.group_parameters(ps, g))
                xn.append(out["xnext"])
                cs.append(out["cost"])
            term = self.terminal_model
            cT = term.calc_fn(x=xs[:, self.T], u=ca.DM.zeros(term.nu), p=self.terminal_parameters(ps))["cost"]
            costs = ca.horzcat(*cs)
            self._calc_fn = ca.Function(
                "problem_calc", [xs, us, ps], [ca.horzcat(*xn), costs, cT, ca.sum2(costs) + cT],
                ["xs", "us", "ps"], ["xnext", "costs", "cost_T", "cost"],
            )
        return self._calc_fn

    @property
    def diff_fn(self) -> ca.Function:
        """``(xs, us, ps) -> (xnext, costs, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, cost_T, Lx_T, Lxx_T)`` stacked
        (the running nodes' ``cost`` output is called ``costs`` here)."""
        if self._diff_fn is None:
            self._diff_fn = self.diff_function()
        return self._diff_fn

    def diff_function(self, kernel: Callable[[ActionModelAbstract, int], ca.Function] | None = None,
                      nthreads: int = 1) -> ca.Function:
        """:attr:`diff_fn` evaluating ``kernel(node, n)`` — ``node.diff_fn`` over ``n`` nodes (column
        blocks), as ``node.diff_fn.map(n)`` — for each group of ``n`` nodes instead of that ``map``
        (e.g. a compiled copy: the horizon is then one batched call per group of the per-model
        kernels, for any T). ``node`` is each group's :attr:`NodeGroup.node`, and the terminal model
        with ``n = 1``. Without ``kernel``, ``nthreads > 1`` splits each group's nodes between that
        many threads (CasADi's threaded ``map``)."""
        if kernel is None:
            def kernel(node, n):
                if n == 1:
                    return node.diff_fn
                return node.diff_fn.map(n, "thread", min(nthreads, n)) if nthreads > 1 else node.diff_fn.map(n)
        xs, us, ps = self._symbols()
        parts: dict[str, list[ca.MX]] = {k: [] for k in DIFF_OUTPUTS}
        for g in self.groups:
            fn = kernel(g.node, g.size)
            out = fn(x=xs[:, g.start : g.stop], u=us[:, g.start : g.stop], p=self.group_parameters(ps, g))
            for k in DIFF_OUTPUTS:
                parts[k].append(out[k])
        term = self.terminal_model
        t_out = kernel(term, 1)(x=xs[:, self.T], u=ca.DM.zeros(term.nu), p=self.terminal_parameters(ps))
        stacked = {("costs" if k == "cost" else k): ca.horzcat(*v) for k, v in parts.items()}
        stacked.update(cost_T=t_out["cost"], Lx_T=t_out["Lx"], Lxx_T=t_out["Lxx"])
        return ca.Function("problem_diff", {"xs": xs, "us": us, "ps": ps, **stacked}, ["xs", "us", "ps"], list(stacked))

    # ---- NumPy protocol ---------------------------------------------------------------------------
    def stack(self, xs: Sequence[np.ndarray] | np.ndarray, us: Sequence[np.ndarray] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Check and stack trajectories into ``(nx, T+1)`` and ``(nu, T)`` arrays. With per-node
        control sizes, ``us`` is a sequence of T vectors of sizes ``nus`` (or already padded to
        ``nu``); the padding is zero."""
        X = np.asarray(xs, dtype=float)
        if X.shape != (self.T + 1, self.nx):
            raise ValueError(f"xs: expected {self.T + 1} states of size {self.nx}, got an array of shape {X.shape}")
        return X.T.copy(), self.stack_controls(us)

    def stack_controls(self, us: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
        """The controls of :meth:`stack` alone: ``(nu, T)``."""
        if self.uniform_nu:
            U = np.asarray(us, dtype=float).reshape(self.T, self.nu) if self.nu == 0 else np.asarray(us, dtype=float)
            if U.shape != (self.T, self.nu):
                raise ValueError(f"us: expected {self.T} controls of size {self.nu}, got an array of shape {U.shape}")
            return U.T.copy()
        us = list(us)
        if len(us) != self.T:
            raise ValueError(f"us: expected {self.T} controls (sizes {list(self.nus)}), got {len(us)}")
        U = np.zeros((self.nu, self.T))
        for t, (u, n) in enumerate(zip(us, self.nus)):
            u = np.asarray(u, dtype=float).reshape(-1)
            if u.size not in (n, self.nu):
                raise ValueError(f"us[{t}]: expected a control of size {n} (node {t}'s), got size {u.size}")
            U[:n, t] = u[:n]
        return U

    def controls(self, U: np.ndarray) -> np.ndarray | list[np.ndarray]:
        """Stacked controls ``(nu, T)`` back to the user's layout: a ``(T, nu)`` array when every node
        has the same nu, else a list of T vectors of sizes ``nus``."""
        U = np.asarray(U, dtype=float)
        if self.uniform_nu:
            return U.T.copy()
        return [U[:n, t].copy() for t, n in enumerate(self.nus)]

    def calc(self, xs, us) -> float:
        """Total cost of the trajectory ``(xs, us)`` (the given ``xs``, not a rollout)."""
        X, U = self.stack(xs, us)
        with numeric_errors(self, X):
            return float(self.calc_fn(xs=X, us=U, ps=self.ps_dm)["cost"])

    def calc_diff(self, xs, us) -> dict[str, np.ndarray]:
        """All node derivatives in the stacked layout (see the class docstring), as NumPy arrays."""
        X, U = self.stack(xs, us)
        with numeric_errors(self, X):
            out = self.diff_fn.call({"xs": X, "us": U, "ps": self.ps_dm})
        return {k: np.asarray(v) for k, v in out.items()}

    def quasi_static(self, xs: Sequence[np.ndarray] | np.ndarray) -> list[np.ndarray]:
        """Each running node's quasi-static control at ``xs[t]`` (T states; Crocoddyl's
        ``problem.quasiStatic``): the usual warm start of legged OCPs, ``solver.solve([x0] * (T + 1),
        problem.quasi_static([x0] * T))``."""
        xs = list(xs)
        if len(xs) != self.T:
            raise ValueError(f"xs: expected {self.T} states (one per running node), got {len(xs)}")
        return [m.quasi_static(as_vector(x, f"xs[{t}]", size=self.nx), self.node_parameters(t))
                for t, (m, x) in enumerate(zip(self.running_models, xs))]

    def rollout(self, us: Sequence[np.ndarray] | np.ndarray) -> list[np.ndarray]:
        """States obtained by applying ``us`` from ``x0`` (a Python loop; for warm starts and checks)."""
        _, U = self.stack(np.zeros((self.T + 1, self.nx)), us)
        xs = [self.x0.copy()]
        for t, m in enumerate(self.running_models):
            u = U[: m.nu, t]
            xs.append(m.calc(xs[-1], u, p=self.node_parameters(t))[0])
        return xs

    def __repr__(self) -> str:
        nu = self.nu if self.uniform_nu else f"{min(self.nus)}..{self.nu}"
        return f"ShootingProblem(T={self.T}, nx={self.nx}, ndx={self.ndx}, nu={nu}, groups={len(self.groups)})"
