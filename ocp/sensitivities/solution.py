r"""Sensitivities of an OCP's solution to its run-time parameters and its initial state, and the adjoint
gradient of a loss of the solution.

At a strict local minimum ``(x̄, ū)`` of a :class:`~crocas.ocp.ShootingProblem` with parameters ``p̄``,
the implicit function theorem applied to the optimality conditions — the dynamics, the costate recursion
``λₜ = Lxₜ + Fxₜᵀλₜ₊₁``, ``λ_T = Lx_T``, and stationarity ``Luₜ + Fuₜᵀλₜ₊₁ = 0`` — gives the derivative of
the solution along a direction ``θ`` of the parameters (or of ``x0``) as the solution of one
equality-constrained LQ problem, in the tangent space of the solution's states (:mod:`crocas.ocp.sensitivities.kernels` for the
terms: the exact Hessians of the nodes' Lagrangians, not Gauss-Newton, and their parameter derivatives)::

    min  Σₜ ½[δx; δu]ₜᵀ [Hxx Hxu; Hxuᵀ Huu]ₜ [δx; δu]ₜ + δxₜᵀqxₜ + δuₜᵀquₜ  +  ½δx_TᵀH_Tδx_T + δx_Tᵀq_T
    s.t. δx₀ = e,   δxₜ₊₁ = Fxₜδxₜ + Fuₜδuₜ + cₜ

with ``q = Hxp·θ, Hup·θ``, ``c = Fp·θ``, ``e`` the direction of ``x0``. Its matrices are factorised once, when the
object is built, by the solvers' own Riccati pass (:mod:`crocas.ocp.backend`, compiled or interpreted) with these
Hessians and no regularisation; each solve is then the vector half of that pass on the kept ``K, Vxx`` and ``Quu``'s
Cholesky factors
(:func:`~crocas.ocp.sensitivities.kernels.value_gradients`: the linear terms as ``Lx, Lu``, the offsets as the gaps
``fs``), then one linear rollout
``δu = −k − Kδx``, ``δx′ = Fxδx + Fuδu + c``. It has a unique solution exactly when every ``Quu`` of that
pass is positive definite — the second-order sufficient condition of a strict minimum along the dynamics.

- **Forward** (:meth:`Sensitivities.jacobian`): ``dxs/dθ, dus/dθ`` for the entries of one named parameter
  (moved together at the nodes that hold it, or at chosen ones) or of ``x0``: one LQ solve per entry.
- **Adjoint** (:meth:`Sensitivities.gradient`): for a scalar loss ``L(xs, us)`` with gradients ``∂L/∂z`` at
  the solution, ``dL/dp`` of every parameter at every node and ``dL/dx0`` from one LQ solve — linear terms
  ``−∂L/∂z``, no offsets — whose solution ``w`` and multipliers ``μₜ = −(Vxxₜwₜ + Vxₜ)`` give
  ``dL/dpₜ = −Hxpₜᵀwxₜ − Hupₜᵀwuₜ + Fpₜᵀμₜ₊₁``, ``dL/dp_T = −Hxp_Tᵀwx_T``, ``dL/dx0 = μ₀``.

A box solver's controls at their bounds stay there (strict complementarity): they are removed from the LQ
(their ``Fu, Hxu`` columns and ``Hup`` rows zeroed, ``Huu`` the identity there, like a problem's padding).

When the sensitivities do not exist they are refused (:class:`SensitivityError`), never returned wrong: a
solve that did not converge, a stationarity residual or gap above ``tol``, a ``Quu`` that is not positive
definite, a control at a bound whose multiplier vanishes (a degenerate active set: the solution map has a
kink there), a node on a kink of its cost or dynamics (a barrier exactly at its bound, a clamp at its limit:
:func:`crocas.ocp.sensitivities.kernels.kink_margins`), numeric (callback) models (no second derivatives) and path constraints (no
solver of this problem gives their multipliers yet).
"""

from __future__ import annotations

import sys
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..actions.lq import difference_jacobian, integrate_jacobian
from ..backend import resolve_backend
from ..backend.buffers import BufferedFunction
from ..backend.steps import all_below, state_functions
from ..problem import ShootingProblem
from ..solvers.base import SolverStatus
from . import kernels


class SensitivityError(ValueError):
    """The sensitivities do not exist at this point (or it is not a solution): raised, never a wrong answer."""


@dataclass
class SolutionJacobian:
    """``xs`` (T+1, ndx, m) and ``us`` (T, nu, m): the derivatives of the solution's states (tangent, or their
    nx coordinates when ``coordinates``) and controls with respect to the ``m`` entries of ``wrt``."""

    wrt: str
    xs: np.ndarray
    us: np.ndarray
    coordinates: bool = False


def _layout(problem: ShootingProblem) -> tuple:
    """What the kernels' arrays and the adjoint's parameter blocks depend on: the runs of node models, their names
    and parameter counts."""
    return tuple((g.start, g.stop, g.node.name, g.model.nparam) for g in problem.groups) + (problem.terminal_model.name,)


def _shared_copies(state: dict) -> dict:
    """Copies of the entries of ``state`` (an object's ``__dict__``) that may be views of a problem's kernel arrays:
    its LQ terms and their factorisation (see :meth:`HorizonKernels.claim`)."""
    return {name: {k: v.copy(order="F") for k, v in state[name].items()} for name in ("terms", "_factor") if name in state}


def _max_abs(a: np.ndarray) -> float:
    """``‖a‖∞`` (0 for an empty array)."""
    return float(np.abs(a).max()) if a.size else 0.0


def _F(rows: int, cols: int) -> np.ndarray:
    return np.zeros((rows, cols), order="F")


#: Running terms per node (name, rows, columns per node) and terminal terms (name, rows, columns); the
#: parameter blocks are as wide as each node's parameters.
_RUNNING = (("Fx", "ndx", "ndx"), ("Fu", "ndx", "nu"), ("Lx", "ndx", 1), ("Lu", "nu", 1), ("gap", "ndx", 1),
            ("Hxx", "ndx", "ndx"), ("Hxu", "ndx", "nu"), ("Huu", "nu", "nu"))
_PARAMETRIC = (("Hxp", "ndx"), ("Hup", "nu"), ("Fp", "ndx"))
#: The LQ's terms a :class:`Sensitivities` keeps.
_TERMS = ("Fx", "Fu", "Hxx", "Hxu", "Huu", "Hxp", "Hup", "Fp", "Hxx_T", "Hxp_T")


class HorizonKernels:
    """The sensitivity kernels of every node of ``problem`` (:mod:`crocas.ocp.sensitivities.kernels`), batched over each
    run of nodes — compiled C (cached) or CasADi's virtual machine — and composed with the costate recursion, the
    backend's Riccati pass and the Cholesky factors into one Function (:meth:`evaluate`, :meth:`_composed`) writing
    straight into stacked arrays in the solvers' layout (:mod:`crocas.ocp.backend.protocol`); the LQ's vector passes
    (:attr:`value_gradients`, :attr:`rollout`, :attr:`adjoint`) and the Riccati pass alone (:attr:`riccati`, for terms
    changed after the build). One per problem and backend (:func:`horizon_kernels`); each evaluation overwrites
    :attr:`arrays` and :attr:`factor`."""

    def __init__(self, problem: ShootingProblem, backend: str):
        p = problem   # not kept: this object is the value of a weak mapping keyed by the problem
        self.T = p.T
        self.backend = backend
        T, ndx, nu = p.T, p.ndx, p.nu
        size = {"ndx": ndx, "nu": nu, 1: 1}
        off = p._p_offset
        self.X, self.U = _F(p.nx, T + 1), _F(nu, T)
        self.ps, self.x0 = np.zeros(int(off[-1])), np.zeros(p.nx)
        self.lam, self.Qu = _F(ndx, T + 1), _F(nu, T)
        self.arrays = {k: _F(size[r], T * size[c]) for k, r, c in _RUNNING}
        self.arrays.update({k: _F(size[r], int(off[T])) for k, r in _PARAMETRIC})
        self.arrays.update(Lx_T=_F(ndx, 1), Hxx_T=_F(ndx, ndx), Hxp_T=_F(ndx, int(off[-1] - off[T])))
        #: the Riccati pass's matrices (K, Vxx, Quu, its ok flag) and Quu's Cholesky factors
        self.factor = {"K": _F(nu, T * ndx), "Vxx": _F(ndx, (T + 1) * ndx), "Quu": _F(nu, T * nu), "ok": _F(1, 1),
                       "Quu_chol": _F(nu, T * nu)}
        # the distinct (node, terminal, padding) kernels, built and compiled concurrently
        nodes = {(id(g.node), False): (g.node, False, p.nu - g.model.nu) for g in p.groups}
        nodes[(id(p.terminal_model), True)] = (p.terminal_model, True, 0)
        with ThreadPoolExecutor(max_workers=2) as pool:
            built = dict(zip(nodes, pool.map(lambda args: _node_kernels(*args, backend), nodes.values())))
        #: the controls that are not a node's padding (T, nu)
        self.unpadded = np.ones((T, nu), bool)
        for t, n in enumerate(p.nus):
            self.unpadded[t, n:] = False
        #: the adjoint's totals over the nodes: (the slot of every entry of ps — the last one for discrete parameters',
        #: the number of slots, {continuous parameter: (its slice of the slots, the parameter)})
        where, n = {}, 0
        for name, q in p._params.items():
            if q.allowed is None:
                where[name], n = (slice(n, n + q.size), q), n + q.size
        slot = np.full(self.ps.size, n)
        for name, (s, q) in where.items():
            slot[p._index[name]] = np.arange(s.start, s.stop)
        self.parameter_totals = (slot, n, where)
        #: no control fixed at a bound (T, nu), read-only
        self.unclamped = np.zeros((T, nu), bool)
        self.unpadded.setflags(write=False), self.unclamped.setflags(write=False)
        #: the Sensitivities whose terms are views of :attr:`arrays` (weakly; :meth:`claim`)
        self._owner = None
        # the LQ's passes: the solvers' Riccati pass, the costate recursion, the Cholesky factors, the vector passes
        if backend == "compiled":
            from ..backend.compiled.codegen import CFLAGS_LIGHT, compile_function
            from ..backend.compiled.riccati import backward_external

            riccati, passes = backward_external(p, raw=True), lambda fn: compile_function(fn, CFLAGS_LIGHT)  # noqa: E731
        else:
            from ..backend.interpreted.riccati import backward_function

            riccati, passes = (backward_function(p), None), lambda fn: fn  # noqa: E731
        costate = passes(kernels.costate(ndx, nu, T))
        cholesky = passes(kernels.cholesky_factors(nu, T)) if nu else None
        self._build = self._composed(p, built, riccati, costate, cholesky)
        # the Riccati pass and the factors alone, for an LQ whose terms were changed after the build (fixed controls)
        self.riccati = BufferedFunction(*riccati)
        for name in ("Lx", "Lu", "Lx_T", "preg", "infeas", "fs"):   # the factorisation's: no linear terms, no regularisation
            self.riccati.inputs[name][:] = 0.0
        self.riccati.bind_outputs({**self.riccati.allocate_outputs(), **{n: self.factor[n] for n in ("K", "Vxx", "Quu", "ok")}})
        self.cholesky = None
        if nu:
            self.cholesky = BufferedFunction(cholesky)
            self.cholesky.bind("Quu", self.factor["Quu"])
            self.cholesky.bind_outputs({"L": self.factor["Quu_chol"]})
        self.rollout = BufferedFunction(passes(kernels.linear_rollout(ndx, nu, T)))
        self.value_gradients = BufferedFunction(passes(kernels.value_gradients(ndx, nu, T)))
        blocks = [(g.start, g.stop, g.model.nparam, built[(id(g.node), False)]["second"].nonzeros) for g in p.groups]
        self.adjoint = BufferedFunction(passes(kernels.adjoint(ndx, nu, T, blocks, int(off[-1] - off[T]))))
        # off a vector space: x0 ⊖ x̄₀, and the maps between tangent and coordinates (at every state; at x0)
        if not p.state.is_vector:
            st, x = p.state, ca.SX.sym("x", p.nx)
            # in place on the stacked states (a DM round trip of the (nx, (T+1)·ndx) result costs milliseconds)
            self.tangent_maps = BufferedFunction(ca.Function("tangent_map", [x], [ca.densify(integrate_jacobian(st, x))],
                                                             ["x"], ["J"]).map(T + 1))
            self.tangent_maps.bind("x", self.X)
            self.difference_map = BufferedFunction(ca.Function("difference_map", [x], [ca.densify(difference_jacobian(st, x))],
                                                               ["x"], ["J"]))

    def _composed(self, p: ShootingProblem, built: dict, riccati: tuple, costate: ca.Function,
                  cholesky: ca.Function | None) -> BufferedFunction:
        """The whole evaluation at a point as one CasADi Function of ``(X, U, ps, x0)``, evaluated in one call: each
        run's first-order kernel (with its kink margins and the curvature's ``z, Z``), the costate recursion
        ``λ, Qu``, each run's second-order kernel at ``λ``, the Riccati pass of the LQ (``K, Vxx, Quu``, ``ok``) and
        ``Quu``'s Cholesky factors. Its outputs are written straight into :attr:`arrays` (each group's column block),
        :attr:`lam`, :attr:`Qu` and :attr:`factor`; ``z, Z`` stay inside. And :attr:`checks`, what the caller tests
        before it uses any of them (NaN-aware: CasADi's max and min skip a NaN, its comparisons are false):
        ``[X finite, U finite, ‖Lu‖∞, ‖Qu‖∞ (but the padding), ‖gaps, x0 ⊖ X₀‖∞, the smallest kink margin (inf: none;
        a margin may be infinite — a switch against an infinite bound), λ, Qu — through which every first-order term
        propagates — and the gaps finite, the Cholesky factors finite]``."""
        T, off = p.T, p._p_offset
        X, U, P = ca.MX.sym("X", p.nx, T + 1), ca.MX.sym("U", p.nu, T), ca.MX.sym("ps", self.ps.size)
        x0 = ca.MX.sym("x0", p.nx)
        outs: dict[str, ca.MX] = {}      # output name -> expression
        into: dict[str, np.ndarray] = {}  # output name -> the array it is written into
        self._margins = []

        def emit(name: str, expr: ca.MX, array: np.ndarray | None = None) -> np.ndarray:
            outs[name] = expr
            into[name] = _F(*expr.shape) if array is None else array
            return into[name]

        # the runs (groups of consecutive nodes) of each node model one after the other, not in time order: a legged
        # gait's phases repeat, and each kernel's code (megabytes for a robot's contact dynamics) then stays in cache
        # from one run to the next (ANYmal trot build 0.88–0.92× in time order; one gathered batch per model is no
        # faster, and costs copies)
        runs: dict[int, list] = {}
        for i, g in enumerate(p.groups):
            runs.setdefault(id(g.node), []).append((i, g))
        order = [(key, i, g) for key, gs in runs.items() for i, g in gs]
        blocks: dict[str, dict[int, ca.MX]] = {n: {} for n, _, _ in _RUNNING}   # name -> group -> its block, for the passes

        def ins_of(g, fn):
            rows = fn.size1_in("p") if "p" in fn.name_in() else 0
            return {"x": X[:, g.start : g.stop], "u": U[:, g.start : g.stop], "xref": X[:, g.start + 1 : g.stop + 1],
                    "p": ca.reshape(P[int(off[g.start]) : int(off[g.stop])], rows, g.size)}

        def block(i, g, name, expr, array):
            emit(f"{name}_{i}", expr, array)
            if name in blocks:
                blocks[name][i] = expr

        shared = {}
        for key, i, g in order:
            fn, fixed = _batch(built[(key, False)]["first"], g.size)
            res = fn.call({**{a: v for a, v in ins_of(g, fn).items() if a in fn.name_in()}, **fixed})
            for name in ("Fx", "Fu", "Lx", "Lu", "gap"):
                block(i, g, name, res[name], self._block(name, g.start, g.stop))
            if "m" in res:   # the kink margins, and the node of each column
                self._margins.append((np.arange(g.start, g.stop), emit(f"m_{i}", res["m"])))
            shared[i] = {a: res[a] for a in ("z", "Z") if a in res}

        def stacked(name: str) -> ca.MX:
            """The runs' blocks of ``name`` side by side, in time order (what the horizon's passes read)."""
            b = blocks[name]
            return ca.horzcat(*[b[i] for i in sorted(b)])

        k = built[(id(p.terminal_model), True)]
        fn, fixed = _batch(k["first"], 1)
        res = fn.call({"x": X[:, T], "p": P[int(off[T]):], **fixed})
        emit("Lx_T", res["Lx"], self.arrays["Lx_T"])
        self._terminal_margins = emit("m_T", res["m"]) if "m" in res else None
        # λₜ = Lxₜ + Fxₜᵀλₜ₊₁ and Quₜ = Luₜ + Fuₜᵀλₜ₊₁
        res = costate.call({**{n: stacked(n) for n in ("Fx", "Fu", "Lx", "Lu")}, "Lx_T": outs["Lx_T"]})
        lam = res["lam"]
        emit("lam", lam, self.lam), emit("Qu", res["Qu"], self.Qu)
        for key, i, g in order:
            k = built[(key, False)]
            fn, fixed = _batch(k["second"], g.size)
            available = {**ins_of(g, fn), "lam": lam[:, g.start + 1 : g.stop + 1], **shared[i]}
            for name in fn.name_in():   # z, Z exactly when the first-order kernel gives them (shared_curvature)
                if name not in available and name not in fixed:
                    raise RuntimeError(f"{k['second'].fn.name()}: its input {name!r} has no source among the first-order "
                                       f"kernel's outputs ({sorted(shared[i]) + ['Fx', 'Fu', 'Lx', 'Lu', 'gap']})")
            res = fn.call({**{a: available[a] for a in fn.name_in() if a not in fixed}, **fixed})
            for name in ("Hxx", "Hxu", "Huu"):
                block(i, g, name, res[name], self._block(name, g.start, g.stop))
            for name, _ in _PARAMETRIC:
                block(i, g, name, res[name], self.arrays[name][:, int(off[g.start]) : int(off[g.stop])])
        k = built[(id(p.terminal_model), True)]
        fn, fixed = _batch(k["second"], 1)
        res = fn.call({"x": X[:, T], "p": P[int(off[T]):], **fixed})
        emit("Hxx_T", res["Hxx"], self.arrays["Hxx_T"]), emit("Hxp_T", res["Hxp"], self.arrays["Hxp_T"])
        # the LQ's factorisation: the Riccati pass with these Hessians, no linear terms, no regularisation
        fn, fixed = riccati[0], riccati[1] or {}
        given = {"Fx": stacked("Fx"), "Fu": stacked("Fu"), "Lxx": stacked("Hxx"), "Lxu": stacked("Hxu"),
                 "Luu": stacked("Huu"), "Lxx_T": outs["Hxx_T"], **fixed}
        res = fn.call({n: given.get(n, ca.DM.zeros(fn.sparsity_in(n).shape)) for n in fn.name_in()})
        for n in ("K", "Vxx", "Quu", "ok"):
            emit(n, res[n], self.factor[n])
        if cholesky is not None:   # (from Quu's lower triangle: the pass writes both)
            emit("Quu_chol", cholesky(res["Quu"]), self.factor["Quu_chol"])

        def finite(*es):   # NaN-aware: CasADi's max and min skip a NaN, its comparisons are false
            return all_below(ca.inf, *es)

        def largest(e):
            return ca.mmax(ca.fabs(e)) if e.numel() else ca.DM(0.0)

        g0 = x0 - X[:, 0] if p.state.is_vector else state_functions(p.state)[1](X[:, 0], x0)
        gaps = ca.vertcat(ca.vec(stacked("gap")), g0)
        margins = [ca.vec(outs[n]) for n in outs if n.startswith("m_")]
        m = ca.vertcat(*margins) if margins else ca.DM.zeros(0, 1)
        Lu, Qu = stacked("Lu"), outs["Qu"]
        # the first-order terms through what they make (a NaN propagates: 0·NaN is NaN): λₜ = Lxₜ + Fxₜᵀλₜ₊₁ holds
        # every Lx, Fx; Qu = Lu + Fuᵀλ′ every Lu, Fu (padding columns too) — not the terms themselves, 100 k entries
        # on a legged robot's horizon
        rest = [lam, Qu, gaps]
        #: what the caller tests before it uses the outputs (see above)
        self.checks = emit("checks", ca.vertcat(finite(X), finite(U), largest(Lu), largest(Qu * ca.DM(self.unpadded.T.astype(float))),
                                                largest(gaps), ca.mmin(m) if m.numel() else ca.DM(np.inf), finite(*rest),
                                                finite(outs["Quu_chol"]) if cholesky is not None else ca.DM(1.0)))
        names = list(outs)
        build = BufferedFunction(ca.Function("sensitivities_build", [X, U, P, x0], [outs[n] for n in names],
                                             ["X", "U", "ps", "x0"], names))
        build.bind("X", self.X), build.bind("U", self.U), build.bind("ps", self.ps), build.bind("x0", self.x0)
        build.bind_outputs(into)
        return build

    def _block(self, name: str, a: int, b: int) -> np.ndarray:
        arr = self.arrays[name]
        w = arr.shape[1] // self.T
        return arr[:, a * w : b * w]

    def load(self, X: np.ndarray, U: np.ndarray, ps: np.ndarray, x0: np.ndarray | None = None) -> None:
        """The point the next evaluations are at (copied into the kernels' bound inputs), and the initial state the
        gap ``x0 ⊖ X₀`` is measured from."""
        self.X[:], self.U[:], self.ps[:] = X, U, ps
        if x0 is not None:
            self.x0[:] = x0

    def evaluate(self) -> None:
        """Every term of the sensitivity LQ and its factorisation at the loaded point, in one call (see
        :meth:`_composed`)."""
        self._build.call()

    def claim(self, owner) -> None:
        """The next evaluations overwrite :attr:`arrays`: the object whose terms are views of them (if another)
        copies them first (:meth:`Sensitivities._own_terms`), and ``owner`` is the one from now on."""
        previous = None if self._owner is None else self._owner()
        if previous is not None and previous is not owner:
            previous._own_terms()
        self._owner = weakref.ref(owner)

    def kinks(self, tol: float) -> list[int]:
        """The nodes at which a switch of the cost or dynamics is within ``tol`` of its point (from the margins of
        the last :meth:`evaluate`)."""
        found: set[int] = set()
        for nodes, m in self._margins:
            near = m < tol
            if near.any():
                found.update(int(nodes[j]) for j in np.nonzero(near)[1])
        if self._terminal_margins is not None and np.any(self._terminal_margins < tol):
            found.add(self.T)
        return sorted(found)


#: Kernels per distinct node model (built once per model and process; compiled C is cached on disk too).
_NODE_KERNELS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: HorizonKernels per problem and backend.
_HORIZONS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


#: Kernels above this many SX instructions are evaluated by CasADi's virtual machine even on the compiled backend:
#: gcc's time grows faster than linearly with the size of straight-line code (a 160 k-instruction kernel takes
#: ~30 s; a legged robot's contact dynamics' exact Hessian by plain AD through the KKT solve — 1.5–3 M — would take very
#: long and a lot of memory; through the dynamics' supplied curvature it is 0.10–0.22 M).
COMPILE_LIMIT = 400_000


@dataclass
class _Kernel:
    """A node Function and whether it is compiled (``fn(n)`` then gives its batch over ``n`` nodes)."""

    fn: object
    compiled: bool
    #: of a running node's second-order kernel: where its Hxp, Hup, Fp can be non-zero
    #: (:func:`~crocas.ocp.sensitivities.kernels.structural_nonzeros`; the adjoint's parameter products skip the rest)
    nonzeros: dict | None = None


def _node_kernels(node, terminal: bool, pad: int, backend: str) -> dict:
    """The sensitivity Functions of one node model (see :mod:`crocas.ocp.sensitivities.kernels`), compiled if
    ``backend`` is and they are below :data:`COMPILE_LIMIT`."""
    key = (terminal, pad, backend)
    per_model = _NODE_KERNELS.setdefault(node, {})
    if key not in per_model:
        # the kink margins (kernels.kink_margins) as outputs of the first-order kernel: one evaluation of the node
        fns = {"first": _with_margins(kernels.first_order(node, terminal), kernels.kink_margins(node, terminal), node.nu),
               "second": kernels.second_order(node, terminal, pad)}
        out: dict = {}
        for name, fn in fns.items():
            if fn is None:
                out[name] = None
            elif backend != "compiled":
                out[name] = _Kernel(fn, False)
            elif fn.n_instructions() > COMPILE_LIMIT:
                sys.stderr.write(f"crocas: {fn.name()} has {fn.n_instructions()} instructions (> {COMPILE_LIMIT}): "
                                 "evaluated by CasADi's virtual machine, not compiled\n")
                out[name] = _Kernel(fn, False)
            else:
                from ..backend.compiled.codegen import compile_batched

                out[name] = _Kernel(compile_batched(fn), True)
        if not terminal:
            out["second"].nonzeros = kernels.structural_nonzeros(fns["second"], ["Hxp", "Hup", "Fp"])
        per_model[key] = out
    return per_model[key]


def _with_margins(first: ca.Function, margins: ca.Function | None, nu: int) -> ca.Function:
    """``first`` with the output ``m`` of ``margins(x, u, p)`` added (``u = 0`` for a terminal node's)."""
    if margins is None:
        return first
    ins = first.sx_in()
    args = dict(zip(first.name_in(), ins))
    m = margins(x=args["x"], u=args.get("u", ca.DM.zeros(nu)), p=args["p"])["m"]
    return ca.Function(first.name(), ins, first.call(ins) + [m], first.name_in(), first.name_out() + ["m"])


def _batch(kernel: _Kernel, n: int) -> tuple[ca.Function, dict]:
    """``kernel`` over ``n`` column blocks and the values of its fixed inputs: its compiled batch (the library's own
    Function, no copies: :func:`~crocas.ocp.backend.compiled.codegen.compile_batched`), or CasADi's ``map`` (dense
    outputs)."""
    if kernel.compiled:
        return kernel.fn(n, raw=True), {"n": n, "threads": 1}
    from ..backend.compiled.codegen import dense_outputs

    return dense_outputs(kernel.fn if n == 1 else kernel.fn.map(n)), {}


def horizon_kernels(problem: ShootingProblem, backend: str) -> HorizonKernels:
    """The :class:`HorizonKernels` of ``problem`` on ``backend`` (built on first use, then reused)."""
    per_problem = _HORIZONS.setdefault(problem, {})
    if backend not in per_problem:
        per_problem[backend] = HorizonKernels(problem, backend)
    return per_problem[backend]


class Sensitivities:
    r"""The sensitivities of the solution ``(xs, us)`` of ``problem`` at its current parameters and ``x0``
    (see the module docstring for the maths and when they do not exist).

    Build it from a solver after a converged solve (``solver.sensitivities()`` or ``Sensitivities.of(solver)``)
    or from a problem and a solution. Building evaluates the node kernels once (the exact second derivatives:
    the costly part) and factorises the LQ; :meth:`jacobian` and :meth:`gradient` then cost vector passes (matrix–vector
    products) and linear rollouts.

    Parameters
    ----------
    problem
        the problem (its current ``x0`` and parameter values are those of the solution).
    xs, us
        the solution, (T+1, nx) and T controls.
    control_limits
        whether the solution respects the models' control boxes as constraints (a box solver's): controls at a
        bound are then fixed there; otherwise the boxes are ignored, as the solver did.
    status
        the solver's status: anything but ``CONVERGED`` is refused (None: not checked; the residuals are).
    tol
        the largest stationarity residual ``‖Lu + Fuᵀλ′‖∞`` (relative to ``1 + ‖Lu‖∞``) and gap accepted; also
        the smallest multiplier of an active bound.
    kink_tol
        a switch of a node's cost or dynamics this close to its point (relative) is a kink: refused.
    backend
        ``"compiled"`` or ``"interpreted"``; default as the solvers' (compiled unless ``CROCAS_CODEGEN=0``).

    Attributes: ``residual`` and ``gap`` (the optimality residuals measured), ``lam`` (T+1, ndx) the costates,
    ``free`` (T, nu) the controls that move (False at an active bound and on a node's padding). The LQ's terms
    (``terms``) of the newest object on a problem are views of the problem's kernel arrays; an older object copies its
    own out before a newer one is evaluated, so hold a copy of an array of ``terms``, not the array itself.
    """

    def __init__(self, problem: ShootingProblem, xs, us, *, control_limits: bool = False, status=None,
                 tol: float = 1e-6, kink_tol: float = 1e-9, backend: str | None = None):
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        for name, v in (("tol", tol), ("kink_tol", kink_tol)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not 0 < v < 1:
                raise ValueError(f"{name}: expected a number in (0, 1), got {v!r}")
        if status is not None and not isinstance(status, SolverStatus):
            raise ValueError(f"status: expected None or an ocp.SolverStatus, got {status!r}")
        if status is not None and status is not SolverStatus.CONVERGED:
            raise SensitivityError(f"status: the solve ended with {getattr(status, 'name', status)}, not CONVERGED: a point "
                                   "that is not a solution has no solution sensitivities")
        if problem.has_callbacks:
            raise SensitivityError("problem: it has numeric (callback) action models, whose second derivatives CasADi "
                                   "cannot form; sensitivities need symbolic models")
        models = problem.distinct_models
        if any(m.ng for m in models):
            names = sorted({it.name for m in models for it in m.constraints.items})
            raise SensitivityError(f"problem: it has path constraints {names}; the sensitivities of a path-constrained "
                                   "solution need its constraint multipliers, which no solver of this problem gives yet")
        backend = resolve_backend(backend, None, problem)
        self.problem = p = problem
        self.backend = "interpreted" if backend == "reference" else backend
        X, U = p.stack(xs, us)   # (their finiteness: the build's first checks)
        self.X, self.U, self.x0, self.ps = X, U, p.x0.copy(), p.ps
        self.control_limits = bool(control_limits)
        self._tangents = None   # ∂(x̄ ⊕ δx)/∂δx at the states, when first needed
        self._kernels = horizon_kernels(p, self.backend)
        self._layout = _layout(p)
        self._evaluate(float(tol), float(kink_tol))

    def __getstate__(self) -> dict:
        """Pickled without the problem and its kernels (a worker process sends its sensitivities back to a
        driver that holds the same problem): :meth:`attach` them again after unpickling. The terms are copies (the
        live ones may be views of the problem's kernel arrays, which the next evaluation overwrites)."""
        state = {k: v for k, v in self.__dict__.items() if k not in ("problem", "_kernels")}
        return {**state, **_shared_copies(state)}

    def attach(self, problem: ShootingProblem) -> "Sensitivities":
        """Re-attach an unpickled object to ``problem`` (the one it was computed on, in another process)."""
        if not isinstance(problem, ShootingProblem) or (problem.T, problem.nx, problem.nu, problem.ps.size) != \
                (self.X.shape[1] - 1, self.X.shape[0], self.U.shape[0], self.ps.size):
            raise ValueError("problem: expected the problem these sensitivities were computed on (same T, nx, nu, "
                             f"parameters), got {problem!r}")
        if _layout(problem) != self._layout:
            raise ValueError("problem: expected the problem these sensitivities were computed on (the same node models in "
                             f"the same order), got one whose nodes differ: {problem!r}")
        self.problem, self._kernels = problem, horizon_kernels(problem, self.backend)
        return self

    @classmethod
    def of(cls, solver, **kwargs) -> "Sensitivities":
        """The sensitivities at ``solver``'s last solution (a DDP-family solver or ``SolverIpopt`` after ``solve``):
        its problem, iterate and status; the active bounds of a solver that enforces the control boxes are fixed."""
        if getattr(solver, "status", None) is None:
            raise SensitivityError("solver: it has not solved yet (call solve() first)")
        from ..solvers.ipopt import SolverIpopt

        # what the solver enforced: IPOPT every constraint (its path constraints are refused in __init__)
        enforces = ("control_limits",) if isinstance(solver, SolverIpopt) else getattr(solver, "ENFORCES", ())
        return cls(solver.problem, solver.xs, solver.us, control_limits="control_limits" in enforces,
                   status=solver.status, **kwargs)

    # ---- evaluation at the solution -------------------------------------------------------------
    def _evaluate(self, tol: float, kink_tol: float) -> None:
        p, hk = self.problem, self._kernels
        nu = p.nu
        hk.claim(self)
        hk.load(self.X, self.U, self.ps, self.x0)
        hk.evaluate()   # every term and the factorisation in one call: each is checked here before it is used
        x_finite, u_finite, lu_max, qu_max, gap_max, margin_min, terms_finite, _ = hk.checks[:, 0].tolist()
        for what, ok in (("xs", x_finite), ("us", u_finite)):
            if ok != 1.0:
                raise ValueError(f"{what}: expected finite values, got NaN or inf entries")
        kinks = hk.kinks(kink_tol) if margin_min < kink_tol else []
        if kinks:
            raise SensitivityError(f"xs, us: the solution sits on a kink of the cost or dynamics (a switch — fmax/fmin, "
                                   f"if_else, fabs — within {kink_tol:g} of its point) at node(s) {kinks[:10]}: it is not "
                                   "differentiable there")
        if terms_finite != 1.0:
            raise SensitivityError("xs, us: the first derivatives of the cost or the dynamics, or the costates, are not "
                                   "finite (NaN or inf) at this point: it is not a solution")
        lam, Qu = hk.lam.T.copy(), hk.Qu.T   # λₜ = Lxₜ + Fxₜᵀλₜ₊₁ and Quₜ = Luₜ + Fuₜᵀλₜ₊₁
        free = hk.unpadded   # not the padding of a node with fewer controls
        scale = 1.0 + lu_max
        clamped = None
        if self.control_limits:
            lb = np.array([np.concatenate([m.u_lb, np.full(p.nu - m.nu, -np.inf)]) for m in p.running_models])
            ub = np.array([np.concatenate([m.u_ub, np.full(p.nu - m.nu, np.inf)]) for m in p.running_models])
            # at a bound: exactly (a box solver's clamped rollout) or within round-off (an interior point's solution)
            # (an infinite bound is never near: |u − ∞| ≤ 1e-9·∞ would hold)
            near = lambda b: np.isfinite(b) & (np.abs(self.U.T - b) <= 1e-9 * np.maximum(1.0, np.abs(b)))  # noqa: E731
            at_lb = ((self.U.T <= lb) | (near(lb) & (Qu > 0))) & free
            at_ub = ((self.U.T >= ub) | (near(ub) & (Qu < 0))) & free
            # the multiplier of an active lower bound is Qu (≥ 0), of an upper one −Qu
            weak = (at_lb & (Qu < tol * scale)) | (at_ub & (-Qu < tol * scale))
            if weak.any():
                t, i = (int(v[0]) for v in np.nonzero(weak))
                raise SensitivityError(
                    f"us: control {i} of node {t} is at its bound with multiplier {Qu[t, i] if at_lb[t, i] else -Qu[t, i]:.3e}, "
                    f"not above tol = {tol:g} (x (1 + ‖Lu‖∞)): the active set is degenerate there (or the bound is not "
                    "optimal) and the solution map has a kink: its sensitivities do not exist")
            clamped = at_lb | at_ub
            free = free & ~clamped
            qu_max = _max_abs(Qu[free])
        self.free, self.lam = free.copy(), lam
        self.residual, self.gap = qu_max / scale, gap_max
        if not (self.residual <= tol and self.gap <= tol):   # (NaN fails)
            raise SensitivityError(f"xs, us: not a solution to tol = {tol:g}: stationarity residual ‖Lu + Fuᵀλ′‖∞ = "
                                   f"{self.residual:.3e} (relative), largest gap {self.gap:.3e}; solve to a tighter "
                                   "th_stop first")
        a = hk.arrays
        self.terms = {k: a[k] for k in _TERMS}   # views, until another evaluation on the problem's kernels (claim)
        refactor = clamped is not None and bool(clamped.any())
        if refactor:   # fixed controls: inert, like a padding
            m = self.terms
            for t, i in zip(*np.nonzero(clamped)):
                c = t * nu + i
                m["Fu"][:, c] = 0.0
                m["Hxu"][:, c] = 0.0
                m["Huu"][i, t * nu : (t + 1) * nu] = 0.0
                m["Huu"][:, c] = 0.0
                m["Huu"][i, c] = 1.0
                m["Hup"][i, int(p._p_offset[t]) : int(p._p_offset[t + 1])] = 0.0
        self._clamped = clamped if refactor else hk.unclamped
        self._any_clamped = refactor
        # the factorisation exists (every Quu positive definite), or these sensitivities do not; its matrices are kept:
        # each LQ solve after is the vector half of the pass (kernels.value_gradients)
        self._factor = self._factorisation(refactor)

    def _own_terms(self) -> None:
        """Copy the terms and the factorisation out of the problem's shared kernel arrays (another evaluation is
        about to overwrite them)."""
        self.__dict__.update(_shared_copies(self.__dict__))

    # ---- the LQ solve ---------------------------------------------------------------------------
    def _factorisation(self, refactor: bool) -> dict:
        """The Riccati pass of the sensitivities' LQ (its matrices: ``K``, ``Vxx``, and the Cholesky factor of each
        ``Quu``): the build's, or run again on the terms (``refactor``: they were changed after the build); raises
        :class:`SensitivityError` where a ``Quu`` is not positive definite."""
        hk = self._kernels
        f = hk.factor
        if refactor:
            ev, m = hk.riccati, self.terms
            for name, key in (("Fx", "Fx"), ("Fu", "Fu"), ("Lxx", "Hxx"), ("Lxu", "Hxu"), ("Luu", "Huu"), ("Lxx_T", "Hxx_T")):
                ev.bind(name, m[key])
            ev.call()
            if hk.cholesky is not None:
                hk.cholesky.call()
        finite = np.all(np.isfinite(f["Quu_chol"])) if refactor else hk.checks[-1, 0] == 1.0   # (the build's: its check)
        if f["ok"][0, 0] != 1.0 or not finite:
            raise SensitivityError(self._not_positive_definite(f["Quu"]))
        # views of the passes' outputs, as the terms (HorizonKernels.claim)
        return {n: f[n] for n in ("K", "Vxx", "Quu_chol")}

    def _riccati(self, qx: np.ndarray, qu: np.ndarray, qT: np.ndarray, fs: np.ndarray | None) -> dict:
        """The LQ's Riccati pass for linear terms ``qx (ndx, T)``, ``qu (nu, T)``, ``qT (ndx,)`` and offsets ``fs``
        (ndx, T+1): ``fs₀ = e``, ``fsₜ₊₁ = cₜ`` (None: zero) — the vector half on the kept factorisation."""
        ev, m, f = self._kernels.value_gradients, self.terms, self._factor
        ev.bind("Fx", m["Fx"]), ev.bind("Fu", m["Fu"])
        for name in ("K", "Quu_chol", "Vxx"):
            ev.bind(name, f[name])
        ev.inputs["qx"][:], ev.inputs["qu"][:], ev.inputs["qT"][:, 0] = qx, qu, qT
        ev.inputs["fs"][:] = 0.0 if fs is None else fs
        out = ev.call()
        if not (np.all(np.isfinite(out["k"])) and np.all(np.isfinite(out["Vx"]))):
            raise SensitivityError("the sensitivity LQ's solve gave non-finite values (its factorisation is too badly "
                                   "conditioned for these linear terms)")
        return {"K": f["K"], "Vxx": f["Vxx"], "k": out["k"].copy(order="F"), "Vx": out["Vx"].copy(order="F")}

    def _not_positive_definite(self, Quu: np.ndarray) -> str:
        p = self.problem
        for t in range(p.T - 1, -1, -1):
            f = np.flatnonzero(self.free[t] | self._clamped[t])
            Q = Quu[:, t * p.nu : (t + 1) * p.nu][np.ix_(f, f)]
            ev = np.linalg.eigvalsh(0.5 * (Q + Q.T)) if f.size else np.ones(1)
            if ev.min() <= 0 or not np.all(np.isfinite(ev)):
                return (f"node {t}: the reduced Hessian Quu is not positive definite (smallest eigenvalue {ev.min():.3e}): "
                        "the solution is not a strict local minimum along the dynamics, so its sensitivities do not exist")
        return "the LQ of the sensitivities has no finite solution (a value reached the blow-up bound)"

    def _rollout(self, gains: list[dict], fs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``δx (T+1, ndx, m)``, ``δu (T, nu, m)`` of the linear rollout (:func:`crocas.ocp.sensitivities.kernels.linear_rollout`), one
        column per pass of ``gains`` (the same ``K``), from ``fs (ndx, T+1, m)``: ``δx₀ = fs₀``, ``cₜ = fsₜ₊₁``."""
        p, ev = self.problem, self._kernels.rollout
        ev.bind("Fx", self.terms["Fx"])
        ev.bind("Fu", self.terms["Fu"])
        ev.bind("K", gains[0]["K"])
        dx = np.zeros((p.T + 1, p.ndx, len(gains)))
        du = np.zeros((p.T, p.nu, len(gains)))
        for i, g in enumerate(gains):
            ev.inputs["dx0"][:, 0] = fs[:, 0, i]
            ev.inputs["c"][:] = fs[:, 1:, i]
            ev.bind("k", g["k"])
            out = ev.call()
            dx[:, :, i], du[:, :, i] = out["dx"].T, out["du"].T
        return dx, du

    # ---- forward sensitivities ------------------------------------------------------------------
    def jacobian(self, wrt: str, nodes=None, coordinates: bool = False, direction=None) -> SolutionJacobian:
        """``dxs/dθ, dus/dθ`` for ``θ`` the entries of parameter ``wrt`` (its value at ``nodes`` — default every
        node that has it — moved together; column-major for a matrix parameter), or ``wrt="x0"`` (its tangent
        directions). ``coordinates``: the states' rows in their nx coordinates instead of the tangent.

        ``direction`` (``(len(nodes), size)``: one change of the parameter per node, e.g. a step height scaling
        the swing-foot targets of a gait node by node): the one derivative of the solution along it (m = 1)."""
        p, T, ndx, nu = self.problem, self.problem.T, self.problem.ndx, self.problem.nu
        if not isinstance(wrt, str):
            raise ValueError(f"wrt: expected a parameter name or 'x0', got {wrt!r}")
        off = p._p_offset
        if wrt == "x0":
            if nodes is not None or direction is not None:
                raise ValueError(f"nodes, direction: x0 is no node parameter, expected None, got {nodes!r}, {direction!r}")
            n = ndx
            columns = [(np.zeros((ndx, T)), np.zeros((nu, T)), np.zeros(ndx), np.eye(ndx)[:, [i]]
                        @ np.eye(1, T + 1)) for i in range(n)]
        else:
            q, ts = p._parameter_nodes(wrt, nodes)
            if q.allowed is not None:
                raise SensitivityError(f"wrt: {wrt!r} is a discrete parameter (its values are {list(q.allowed)}, e.g. a "
                                       "contact's status): the solution has no derivative with respect to it")
            where = [p._index[wrt][p._row[wrt][t]] for t in ts]   # the positions in ps of each node's value
            if direction is None:   # one column per entry, moving it at every node of ts
                D = np.zeros((self.ps.size, q.size))
                for i in where:
                    D[i, np.arange(q.size)] = 1.0
            else:                   # one column: the given change at each node
                d = np.asarray(direction, dtype=float)
                if d.shape != (len(ts), q.size) or not np.all(np.isfinite(d)):
                    raise ValueError(f"direction: expected finite values of shape {(len(ts), q.size)} (nodes, the "
                                     f"parameter's size), got {d.shape}")
                D = np.zeros((self.ps.size, 1))
                for i, row in zip(where, d):
                    D[i, 0] = row
            n = D.shape[1]
            m, nT = self.terms, int(off[T])
            qx, qu, c = np.zeros((n, ndx, T)), np.zeros((n, nu, T)), np.zeros((n, ndx, T))
            for t in range(T):
                a, b = int(off[t]), int(off[t + 1])
                if b > a:
                    Dt = D[a:b]
                    qx[:, :, t], qu[:, :, t], c[:, :, t] = (m["Hxp"][:, a:b] @ Dt).T, (m["Hup"][:, a:b] @ Dt).T, (m["Fp"][:, a:b] @ Dt).T
            qT = (m["Hxp_T"] @ D[nT:]).T
            columns = [(qx[i], qu[i], qT[i], np.hstack([np.zeros((ndx, 1)), c[i]])) for i in range(n)]
        gains = [self._riccati(np.asfortranarray(a), np.asfortranarray(b), c, np.asfortranarray(fs)) for a, b, c, fs in columns]
        dx, du = self._rollout(gains, np.stack([col[3] for col in columns], axis=-1))
        if coordinates:
            dx = np.einsum("tij,tjm->tim", self._tangent_maps(), dx)
        return SolutionJacobian(wrt, dx, du, bool(coordinates))

    def _tangent_maps(self) -> np.ndarray:
        """``∂(x̄ₜ ⊕ δx)/∂δx`` at every state, (T+1, nx, ndx)."""
        st, T = self.problem.state, self.problem.T
        if st.is_vector:
            return np.broadcast_to(np.eye(st.nx), (T + 1, st.nx, st.ndx))
        if self._tangents is None:   # the states are the solution's: once per object
            self._kernels.load(self.X, self.U, self.ps)
            self._tangents = self._kernels.tangent_maps.call()["J"].reshape(st.nx, T + 1, st.ndx).transpose(1, 0, 2).copy()
        return self._tangents

    # ---- adjoint --------------------------------------------------------------------------------
    def gradient(self, dxs, dus, coordinates: bool = True, per_node: bool = False) -> dict[str, np.ndarray]:
        """The gradient of a scalar loss ``L(xs, us)`` of the solution with respect to every parameter and
        ``x0``, from ``dxs = ∂L/∂xs`` (T+1, nx) — in the states' coordinates; (T+1, ndx) in the tangent with
        ``coordinates=False`` — and ``dus = ∂L/∂us`` (T controls): one vector pass on the factorisation and one linear rollout.

        Returns ``{name: dL/dvalue}`` for every continuous parameter (discrete ones — ``allowed`` values, e.g. a
        contact's status — have no derivative and no entry) (of the parameter's shape: the total over the nodes that
        hold it, as when one value is set at all of them; ``per_node=True``: one per node, stacked in node order) and ``"x0"``:
        ``dL/dx0`` — with respect to its coordinates (nx) when ``coordinates``, else its tangent (ndx)."""
        p, T, ndx = self.problem, self.problem.T, self.problem.ndx
        rows = p.nx if coordinates else ndx
        gx = np.asarray(dxs, dtype=float)
        if gx.shape != (T + 1, rows):
            raise ValueError(f"dxs: expected shape {(T + 1, rows)} (∂L/∂xs{'' if coordinates else ' in the tangent'}), "
                             f"got {gx.shape}")
        try:
            gu = p.stack_controls(dus)
        except ValueError as e:
            raise ValueError(f"dus: {e}") from None
        hk = self._kernels
        clamped = self._any_clamped
        if clamped and not (np.all(np.isfinite(gx)) and np.all(np.isfinite(gu))):   # (else checked by the kernel)
            raise ValueError("dxs, dus: expected finite values, got NaN or inf entries")
        if coordinates and not p.state.is_vector:
            gx = np.matmul(gx[:, None, :], self._tangent_maps())[:, 0, :]
        if clamped:
            gu = np.where(self._clamped.T, 0.0, gu)
        ev, m, f = hk.adjoint, self.terms, self._factor
        for name, arr in (("Fx", m["Fx"]), ("Fu", m["Fu"]), ("K", f["K"]), ("Quu_chol", f["Quu_chol"]), ("Vxx", f["Vxx"]),
                          ("Hxp", m["Hxp"]), ("Hup", m["Hup"]), ("Fp", m["Fp"]), ("Hxp_T", m["Hxp_T"])):
            ev.bind(name, arr)
        ev.inputs["gx"][:], ev.inputs["gu"][:] = gx.T, gu
        res = ev.call()
        inputs_finite, outputs_finite = res["finite"][:, 0].tolist()
        if inputs_finite != 1.0:
            if np.all(np.isfinite(dxs)) and np.all(np.isfinite(gu)):   # finite, but not once in the tangent
                raise SensitivityError("dxs: its tangent components overflowed (∂L/∂xs times the tangent map is not "
                                       "finite): scale the loss down")
            raise ValueError("dxs, dus: expected finite values, got NaN or inf entries")
        if outputs_finite != 1.0:
            raise SensitivityError("the sensitivity LQ's solve gave non-finite values (its factorisation is too badly "
                                   "conditioned for these linear terms)")
        grad, mu0 = res["grad"][:, 0], res["mu0"][:, 0]
        out: dict[str, np.ndarray] = {}
        if per_node:
            for name, q in p._params.items():
                if q.allowed is None:
                    out[name] = np.array([q.unflat(r) for r in grad[p._index[name]]])   # (nodes that hold it, size)
        else:   # the totals over the nodes of every parameter at once
            slot, n, where = hk.parameter_totals
            totals = np.bincount(slot, weights=grad, minlength=n + 1)
            out.update((name, q.unflat(totals[s])) for name, (s, q) in where.items())
        out["x0"] = mu0.copy()
        if coordinates and not p.state.is_vector:
            dmap = self._kernels.difference_map
            dmap.inputs["x"][:, 0] = self.x0
            out["x0"] = dmap.call()["J"].T @ mu0
        return out
