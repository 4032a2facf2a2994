r"""The compiled backend (the default): every phase from C, generated from the node models or written by hand.

- derivatives: each distinct node model's ``diff_fn`` code-generated with a loop over any number of nodes
  (:func:`~crocas.ocp.backend.compiled.codegen.compile_batched`, on ``nthreads`` OpenMP threads), writing straight into the stacked
  arrays (:mod:`~crocas.ocp.backend.compiled.derivatives`);
- backward passes: hand-written C per ``(ndx, nu)`` — ``"riccati"`` (:mod:`~crocas.ocp.backend.compiled.riccati`), ``"box"``
  (:mod:`~crocas.ocp.backend.compiled.box`) and ``"intro"`` (:mod:`~crocas.ocp.backend.compiled.intro`, also per row count);
- forward pass: a C loop over the nodes calling each model structure's code-generated rollout step (:mod:`~crocas.ocp.backend.compiled.rollout`).

No library depends on the horizon or on the order of the nodes: another T, or the same models rearranged,
compiles nothing. Missing libraries compile concurrently, one gcc per core, the longest first; a model at no
more than :data:`RARE_NODES` of the nodes (a touch-down, the terminal node) is compiled with
``codegen.CFLAGS_LIGHT`` (a library already cached with the other flags is used as it is); a kernel whose C is
loops over matrices rather than straight-line scalar code (:func:`compact`: a learned terminal's layers) with
``codegen.CFLAGS_LOOPS`` (-O3), as the hand-written kernels. Models of one
structure (the same graph, other default parameters) share their libraries. The size-generic libraries (the
passes, whose horizon is an input) are evaluated directly with their fixed inputs filled once
(``BufferedFunction(fn, fixed)``), not through an MX wrapper, which would copy every input and output per call.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np

from ...problem import ShootingProblem
from ..buffers import BufferedFunction
from ..interpreted import InterpretedBackend
from ..protocol import DERIVATIVES
from ..steps import state_functions
from ..constraints import constraint_count
from .box import box_backward_external
from .codegen import CFLAGS, CFLAGS_LIGHT, CFLAGS_LOOPS, compile_batched, compile_object
from .derivatives import CompiledDerivatives
from .intro import METHODS, intro_backward_external
from .riccati import backward_external
from .rollout import forward_external, forward_steps

#: Share of a problem's nodes (running and terminal) at or below which a model's kernels are compiled
#: with ``codegen.CFLAGS_LIGHT`` (e.g. the touch-down nodes of a gait: 1 node in 108 each).
RARE_NODES = 0.05
#: The most instructions a function called by an MX kernel may have for the kernel to count as :func:`compact`.
COMPACT_CALLEE = 2000


def compact(fn: ca.Function) -> bool:
    """Whether ``fn``'s generated C is loops over matrices, not straight-line scalar code: an MX graph none of whose
    called functions (at any depth) has more than :data:`COMPACT_CALLEE` instructions — e.g. a
    :class:`~crocas.learned_terminal.GaussNewtonTerminal`'s matrix products. Such code is small, compiles at -O3 in
    about a second and runs several times faster there than at -O1 (the Panda's 64-64-64 elu value network: its
    derivative kernel 3.4× faster); straight-line SX code of 10⁴–10⁵ statements is what -O1 is kept for."""
    return fn.is_a("MXFunction") and all(g.n_instructions() <= COMPACT_CALLEE for g in fn.find_functions())


def compiled_kernels(problem: ShootingProblem, clamp: bool = False,
                     nthreads: int = 1) -> tuple[CompiledDerivatives, tuple[ca.Function, dict], tuple[ca.Function, dict]]:
    """The derivative pass, the ``"riccati"`` backward pass and the forward pass of ``problem`` from compiled
    C (see the module docstring), compiled concurrently where missing; the two passes as ``(library Function,
    fixed inputs)`` for :class:`~crocas.ocp.backend.buffers.BufferedFunction`."""
    nodes = list({id(n): n for n in [g.node for g in problem.groups] + [problem.terminal_model]}.values())
    # models whose derivative kernels are one graph (same code, other default parameters) compile it once
    same: dict = {}
    kernel_of = {id(n): same.setdefault(n.diff_fn.serialize(), n) for n in nodes}
    uses = {id(n): 0 for n in same.values()}
    for g in problem.groups:
        uses[id(kernel_of[id(g.node)])] += g.size
    uses[id(kernel_of[id(problem.terminal_model)])] += 1
    steps, distinct, index = forward_steps(problem, clamp)
    step_uses = [0] * len(steps)   # a step serves every model of its structure; the last one is the terminal's
    for g in problem.groups:
        step_uses[index[id(g.node)]] += g.size
    step_uses[-1] += 1
    # (preferred flags, the other ones, whose cached library serves as well: a model compiled once is not
    # compiled again because another problem uses it at a larger or smaller share of its nodes)
    def flags(fn: ca.Function, n_uses: int) -> tuple:
        if compact(fn):
            return CFLAGS_LOOPS, []
        return (CFLAGS_LIGHT, [CFLAGS]) if n_uses <= RARE_NODES * (problem.T + 1) else (CFLAGS, [CFLAGS_LIGHT])

    jobs = [(n.diff_fn.n_instructions(), compile_batched, n.diff_fn, flags(n.diff_fn, uses[id(n)])) for n in same.values()]
    jobs += [(f.n_instructions(), compile_object, f, flags(f, u)) for f, u in zip(steps, step_uses)]
    jobs.sort(key=lambda job: -job[0])
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        done = [pool.submit(fn, arg, *fl) for _, fn, arg, fl in jobs]
        gaps = pool.submit(compile_batched, state_functions(problem.state)[1])
        back = pool.submit(backward_external, problem, True)
        built = {id(arg): job.result() for (_, _, arg, _), job in zip(jobs, done)}
        fwd = pool.submit(forward_external, problem, clamp, (steps, distinct, index), [built[id(f)] for f in steps], True)
        batched = {id(n): built[id(kernel_of[id(n)].diff_fn)] for n in nodes}
        kernel = lambda n, size: batched[id(n)](size, min(nthreads, size), raw=True)  # noqa: E731
        gap = lambda size: gaps.result()(size, raw=True)  # noqa: E731
        return CompiledDerivatives(problem, kernel, gap, nthreads), back.result(), fwd.result()


class CompiledBackend(InterpretedBackend):
    """See the module docstring. The phases are evaluated in place exactly as the interpreted backend's
    (the same buffered-call code); only the Functions differ."""

    name = "compiled"

    def __init__(self, problem, clamp: bool = False, nthreads: int = 1, boxqp: str = "active_set",
                 variants: tuple[str, ...] = ("riccati",)):
        super(InterpretedBackend, self).__init__(problem, clamp, nthreads, boxqp, variants)
        self._diff, f_back, f_fwd = compiled_kernels(problem, clamp, nthreads)
        self._init_passes(BufferedFunction(*f_back), BufferedFunction(*f_fwd))
        if "box" in self.variants:
            ev = self._box = BufferedFunction(*box_backward_external(problem, boxqp, raw=True))
            for name in DERIVATIVES:
                ev.bind(name, self._diff.outputs[name])
            ev.inputs["u_lb"][:], ev.inputs["u_ub"][:] = self._u_lb, self._u_ub
            ev.inputs["limited"][:] = self._limited.astype(float).reshape(1, -1)
            self._box_sets = [ev.outputs, ev.allocate_outputs()]
        if "intro" in self.variants:
            ev = self._intro = BufferedFunction(*intro_backward_external(problem, constraint_count(problem), raw=True))
            for name in DERIVATIVES:
                ev.bind(name, self._diff.outputs[name])
            self._intro_c_sets = [ev.outputs, ev.allocate_outputs()]

    def _intro_backward(self, preg: float, infeas: bool) -> bool:
        """The ``"intro"`` variant in C (:mod:`~crocas.ocp.backend.compiled.intro`); on a rank-deficient ``Hu`` the
        NumPy pass (its rank-revealing decompositions)."""
        ws, ev = self.workspace, self._intro
        eq = ws.eq
        if "h" in eq:   # read in place (the rows' persistent Jacobian arrays: bound once)
            for name in ("h", "Hx", "Hu"):
                ev.bind(name, np.asfortranarray(eq[name]))
        ev.inputs["rows"][:] = eq["rows"] if "h" in eq else 0.0
        ev.bind("fs", ws.fs)
        ev.inputs["preg"][0, 0], ev.inputs["infeas"][0, 0] = preg, 1.0 if infeas else 0.0
        ev.inputs["method"][0, 0] = METHODS[eq["method"]]
        out = ev.call(into=self._spare(self._intro_c_sets))
        if out["ok"].item() == -1:
            return super()._intro_backward(preg, infeas)
        return self._adopt(out)

    def _box_backward(self, preg: float) -> bool:
        ws = self.workspace
        ev = self._box
        ev.bind("us", ws.us)
        ev.inputs["k_prev"][:] = ws.k_prev
        ev.inputs["preg"][0, 0] = preg
        return self._adopt(ev.call(into=self._spare(self._box_sets)))
