r"""The constraint pass of the constrained solvers: every node's constraint rows, their values and tangent
Jacobians over the whole horizon, in place on stacked arrays.

A node's **rows** are its path constraints ``g_lb ≤ g(x, u) ≤ g_ub`` (``model.constraint_fn``) followed, on
running nodes, by its control box ``u_lb ≤ u ≤ u_ub``, one row per control that has a finite bound (padding
controls and unbounded ones have no row; the terminal node, evaluated at ``u = 0``, has no box rows). Each row ``i`` of node ``t`` is ``lbᵢ ≤ cᵢ(xₜ, uₜ) ≤ ubᵢ`` with the
Jacobians ``Gx = ∂c/∂δx`` (in the tangent of ``x``, as Crocoddyl's ``Gx``) and ``Gu = ∂c/∂u``.

Stacked layout (``nc`` rows per node: the largest count of any node, running or terminal; a node with
fewer rows is padded with inert rows ``-∞ ≤ 0 ≤ +∞``, zero Jacobians): ``g`` (nc, T+1), ``Gx``
(nc, (T+1)·ndx), ``Gu`` (nc, T·nu), and the bounds ``lb, ub`` (nc, T+1). Column ``T`` is the terminal
node (no ``Gu``).

Three builds, as the backends': ``"compiled"`` (each distinct node model's kernel compiled with a loop
over its nodes, :func:`~crocas.ocp.backend.compiled.codegen.compile_batched`), ``"interpreted"`` (the
same kernels ``map``-ped in CasADi's virtual machine) and ``"reference"`` (each node's kernel called
node by node).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .buffers import BufferedFunction


def box_rows(node, terminal: bool = False) -> np.ndarray:
    """The controls of ``node`` with a finite bound (the control box's rows), in order; none on the terminal node
    (evaluated at ``u = 0``: a box there would be a row on a constant)."""
    if terminal:
        return np.zeros(0, dtype=int)
    return np.nonzero(np.isfinite(node.u_lb) | np.isfinite(node.u_ub))[0]


def node_rows(node, terminal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(lb, ub)`` of every constraint row of ``node``: path constraints, then the bounded controls (running nodes)."""
    rows = box_rows(node, terminal)
    return np.concatenate([node.g_lb, node.u_lb[rows]]), np.concatenate([node.g_ub, node.u_ub[rows]])


def constraint_kernel(node, nc: int, terminal: bool = False, name: str | None = None) -> ca.Function:
    r"""``(x, u, p) -> (g, Gx, Gu)`` of ``node``'s rows padded to ``nc``: ``g`` (nc, 1), ``Gx`` (nc, ndx)
    in the tangent of ``x``, ``Gu`` (nc, nu); dense outputs."""
    S = ca.MX if node.is_numeric else ca.SX
    x, u, p = S.sym("x", node.nx), S.sym("u", node.nu), S.sym("p", node.nparam)
    rows = box_rows(node, terminal)
    d = node.constraint_diff_fn(x=x, u=u, p=p)   # the model's Jacobians (through its intermediates' derivatives)
    c = ca.vertcat(d["g"], *[u[int(i)] for i in rows])
    n = c.size1()
    if n > nc:
        raise ValueError(f"nc: expected at least the node's {n} constraint rows, got {nc}")
    unit = ca.DM.eye(node.nu)
    Gx = ca.vertcat(d["Gx"], S.zeros(len(rows), node.ndx))
    Gu = ca.vertcat(d["Gu"], *[unit[int(i), :] for i in rows])
    pad = nc - n
    g = ca.vertcat(c, S.zeros(pad, 1))
    Gx, Gu = ca.vertcat(Gx, S.zeros(pad, node.ndx)), ca.vertcat(Gu, S.zeros(pad, node.nu))
    outs = [ca.densify(e) for e in (g, Gx, Gu)]
    tag = "T" if terminal else ""
    return ca.Function(name or f"{node.name}_cons{tag}{nc}", [x, u, p], outs, ["x", "u", "p"], ["g", "Gx", "Gu"])


def value_kernel(node, nc: int, terminal: bool = False, name: str | None = None) -> ca.Function:
    """``(x, u, p) -> (xnext, cost, g)`` of ``node``: its transition and cost (``calc_fn``) and its rows padded to
    ``nc`` (as :func:`constraint_kernel`'s ``g``), without any derivative: a line-search trial's evaluation."""
    S = ca.MX if node.is_numeric else ca.SX
    x, u, p = S.sym("x", node.nx), S.sym("u", node.nu), S.sym("p", node.nparam)
    rows = box_rows(node, terminal)
    c = ca.vertcat(node.constraint_fn(x=x, u=u, p=p)["g"], *[u[int(i)] for i in rows])
    out = node.calc_fn(x=x, u=u, p=p)
    g = ca.vertcat(c, S.zeros(nc - c.size1(), 1))
    outs = [ca.densify(e) for e in (out["xnext"], out["cost"], g)]
    tag = "T" if terminal else ""
    return ca.Function(name or f"{node.name}_values{tag}{nc}", [x, u, p], outs, ["x", "u", "p"], ["xnext", "cost", "g"])


def row_kernel(node, nc: int, terminal: bool = False, name: str | None = None) -> ca.Function:
    """``(x, u, p) -> g`` of ``node``'s rows padded to ``nc`` (as :func:`constraint_kernel`'s), nothing else: the
    feasibility of a trial whose transition and cost the forward pass already evaluated."""
    S = ca.MX if node.is_numeric else ca.SX
    x, u, p = S.sym("x", node.nx), S.sym("u", node.nu), S.sym("p", node.nparam)
    rows = box_rows(node, terminal)
    c = ca.vertcat(node.constraint_fn(x=x, u=u, p=p)["g"], *[u[int(i)] for i in rows])
    g = ca.densify(ca.vertcat(c, S.zeros(nc - c.size1(), 1)))
    tag = "T" if terminal else ""
    return ca.Function(name or f"{node.name}_rows{tag}{nc}", [x, u, p], [g], ["x", "u", "p"], ["g"])


def constraint_count(problem) -> int:
    """``nc``: the largest number of constraint rows of any node of ``problem`` (at least 1: a problem without
    any has one inert padding row, so that the arrays and the C never have zero rows)."""
    counts = [len(node_rows(g.node)[0]) for g in problem.groups] + [len(node_rows(problem.terminal_model, True)[0])]
    return max(1, max(counts))


class ConstraintPass:
    """The rows of every node of ``problem`` at the stacked ``(xs, us)``, in place (see the module docstring).

    ``kernel(fn, n)``: ``fn`` (a :func:`constraint_kernel`) over ``n`` column blocks as ``(Function, fixed
    inputs)`` — ``(fn.map(n), None)``, or its compiled counterpart with its ``n`` and ``threads``; ``None``: the
    former. After :meth:`call`, ``outputs`` holds
    ``g, Gx, Gu``; ``lb, ub`` are the rows' bounds.
    """

    def __init__(self, problem, build: str = "interpreted", kernel=None):
        p = self.problem = problem
        T, ndx, nu = p.T, p.ndx, p.nu
        self.nc = nc = constraint_count(p)
        F = lambda r, c: np.zeros((r, c), order="F")  # noqa: E731
        self.outputs = {"g": F(nc, T + 1), "Gx": F(nc, (T + 1) * ndx), "Gu": F(nc, T * nu)}
        self.lb, self.ub = np.full((nc, T + 1), -np.inf, order="F"), np.full((nc, T + 1), np.inf, order="F")
        #: the rows a node has (not padding), (nc, T+1)
        self.real = np.zeros((nc, T + 1), bool, order="F")
        spans = [(g.node, False, slice(g.start, g.stop)) for g in p.groups] + [(p.terminal_model, True, slice(T, T + 1))]
        for node, terminal, cols in spans:
            lb, ub = node_rows(node, terminal)
            self.lb[: lb.size, cols], self.ub[: ub.size, cols], self.real[: lb.size, cols] = lb[:, None], ub[:, None], True
        self._build = build
        self.inputs = {"xs": F(p.nx, T + 1), "us": F(nu, T), "ps": F(int(p._p_offset[-1]), 1)}
        # keyed by (model, terminal?): a model used at running nodes and as the terminal one has two kernels
        self._kernels: dict[tuple[int, bool], ca.Function] = {}
        self._values: dict[tuple[int, bool], ca.Function] = {}
        self._rows: dict[tuple[int, bool], ca.Function] = {}
        for node, terminal, _ in spans:
            if (id(node), terminal) not in self._kernels:
                self._kernels[id(node), terminal] = constraint_kernel(node, nc, terminal)
                self._values[id(node), terminal] = value_kernel(node, nc, terminal)
                self._rows[id(node), terminal] = row_kernel(node, nc, terminal)
        #: the last :meth:`values`: next states (column 0: x0), node costs
        self.xnext, self.costs = F(p.nx, T + 1), F(1, T + 1)
        self._calls = self._value_calls = self._row_calls = ()   # the reference build calls node by node
        if build == "reference":
            return
        out = self.outputs
        self._calls = self._bind(kernel, self._kernels, lambda a, b: {
            "g": out["g"][:, a:b], "Gx": out["Gx"][:, a * ndx : b * ndx], "Gu": out["Gu"][:, a * nu : b * nu]}, rows_only=True)
        self._value_calls = self._bind(kernel, self._values, lambda a, b: {
            "xnext": self.xnext[:, a + 1 : b + 1], "cost": self.costs[:, a:b], "g": out["g"][:, a:b]})
        self._row_calls = self._bind(kernel, self._rows, lambda a, b: {"g": out["g"][:, a:b]}, rows_only=True)

    def _bind(self, kernel, kernels: dict, outputs, rows_only: bool = False) -> list[BufferedFunction]:
        """Each group's kernel (``kernel(fn, n)``: over its ``n`` nodes, ``(Function, fixed inputs)`` for
        :class:`BufferedFunction`; default CasADi's ``map``) and the terminal node's, on the stacked inputs, writing
        ``outputs(a, b)`` (the column blocks of nodes ``a … b−1``; the terminal node's without its control outputs).
        ``rows_only``: the kernels compute rows and their Jacobians only, so a node without rows is not called (its
        outputs are the zeros they were allocated with)."""
        p, T = self.problem, self.problem.T
        kernel = kernel or (lambda fn, n: (fn if n == 1 else fn.map(n), None))
        xs, us, ps = self.inputs["xs"], self.inputs["us"], self.inputs["ps"][:, 0]
        calls = []
        for g in p.groups:
            a, b = g.start, g.stop
            if rows_only and not node_rows(g.node)[0].size:
                continue
            ev = BufferedFunction(*kernel(kernels[id(g.node), False], g.size))
            ev.bind("x", xs[:, a:b])
            ev.bind("u", us[:, a:b])
            ev.bind("p", ps[p._p_offset[a] : p._p_offset[b]])
            ev.bind_outputs(outputs(a, b))
            calls.append(ev)
        if rows_only and not node_rows(p.terminal_model, True)[0].size:
            return calls
        ev = BufferedFunction(*kernel(kernels[id(p.terminal_model), True], 1))
        ev.bind("x", xs[:, T : T + 1])
        ev.inputs["u"][:] = 0.0
        ev.bind("p", ps[p._p_offset[T] :])
        mine = {k: v for k, v in outputs(T, T + 1).items() if k in ev.outputs and k not in ("Gu", "xnext")}
        ev.bind_outputs({**ev.allocate_outputs(), **mine})
        calls.append(ev)
        return calls

    def _each_node(self, kernels: dict, xs: np.ndarray, us: np.ndarray):
        """The reference build: ``(t, outputs)`` of ``kernels`` at every node, one call each (the terminal node's at
        ``u = 0``)."""
        p, T = self.problem, self.problem.T
        nodes = [(g.node, t) for g in p.groups for t in range(g.start, g.stop)] + [(p.terminal_model, T)]
        for node, t in nodes:
            u = us[:, t] if t < T else np.zeros(node.nu)
            yield t, kernels[id(node), t == T](xs[:, t], u, p.node_parameters(t))

    def _evaluate(self, calls, kernels: dict, xs: np.ndarray, us: np.ndarray):
        """Load the stacked ``(xs, us)`` and the problem's current parameters and run the batched ``calls`` (writing
        in place); the reference build instead yields each node's ``(t, outputs)`` of ``kernels`` for the caller
        to write."""
        self.inputs["xs"][:], self.inputs["us"][:], self.inputs["ps"][:, 0] = xs, us, self.problem.ps_view
        for ev in calls:
            ev.call()
        return self._each_node(kernels, xs, us) if self._build == "reference" else ()

    def call(self, xs: np.ndarray, us: np.ndarray) -> dict[str, np.ndarray]:
        """The rows at the stacked ``xs`` (nx, T+1), ``us`` (nu, T) and the problem's current parameters."""
        p, out = self.problem, self.outputs
        ndx, nu, T = p.ndx, p.nu, p.T
        for t, r in self._evaluate(self._calls, self._kernels, xs, us):
            out["g"][:, t] = np.asarray(r[0]).ravel()
            out["Gx"][:, t * ndx : (t + 1) * ndx] = np.asarray(r[1])
            if t < T:
                out["Gu"][:, t * nu : (t + 1) * nu] = np.asarray(r[2])
        return out

    def values(self, xs: np.ndarray, us: np.ndarray) -> float:
        """At the stacked ``(xs, us)``: every node's next state (``xnext``, column t + 1 for node t), cost (``costs``)
        and rows (``outputs["g"]``; the Jacobians are left as they were); returns the total cost."""
        p, out = self.problem, self.outputs
        for t, r in self._evaluate(self._value_calls, self._values, xs, us):
            if t < p.T:
                self.xnext[:, t + 1] = np.asarray(r[0]).ravel()
            self.costs[0, t] = float(r[1])
            out["g"][:, t] = np.asarray(r[2]).ravel()
        self.xnext[:, 0] = p.x0
        return float(self.costs.sum())

    def rows(self, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        """Only the rows ``outputs["g"]`` at the stacked ``(xs, us)`` (the Jacobians are left as they were)."""
        out = self.outputs
        for t, r in self._evaluate(self._row_calls, self._rows, xs, us):
            out["g"][:, t] = np.asarray(r).ravel()
        return out["g"]

    def violation(self, g: np.ndarray | None = None) -> tuple[float, float]:
        """``(1-norm, ∞-norm)`` of the rows' violations ``max(lb − g, 0) + max(g − ub, 0)`` (mim-solvers'
        ``constraint_norm`` is the first)."""
        g = self.outputs["g"] if g is None else g
        v = np.maximum(self.lb - g, 0.0) + np.maximum(g - self.ub, 0.0)
        return float(v.sum()), float(v.max()) if v.size else 0.0
