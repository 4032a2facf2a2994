r"""The derivative pass from the compiled per-model kernels, each writing straight into the stacked arrays.

:func:`~crocas.ocp.backend.interpreted.kernels.derivatives_function` composes the per-group kernels in one MX
Function; evaluated, MX copies every output of every group into its work vector, concatenates,
densifies and copies again, which costs a large fraction of the kernels' own time. Here each
group's compiled kernel (:func:`~crocas.ocp.backend.compiled.codegen.compile_batched`, dense outputs) reads its
column block of ``xs``, ``us``, ``ps`` and writes its block of ``Fx, Fu, Lx, …`` in place (a node
range of a column-major stacked array is one contiguous piece of memory), the next states into the
gap kernel's input; then one compiled loop over the T + 1 gaps::

    fs₀ = x0 ⊖ xs₀,   fsₜ₊₁ = f(xsₜ, usₜ) ⊖ xsₜ₊₁

and, in NumPy, ``cost = Σ costsₜ + cost_T``, ``ffeas = ‖fs‖∞`` and ``finite`` (one sum over ``fs`` and every
derivative: they are views of one block of memory).
Same inputs and outputs as :func:`~crocas.ocp.backend.interpreted.kernels.derivatives_function`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ...problem import ShootingProblem
from ..buffers import BufferedFunction
from ..protocol import DERIVATIVES


class CompiledDerivatives:
    """``(xs, us, x0, ps) -> (cost, fs, ffeas, finite, *DERIVATIVES)`` in place: fill
    ``inputs[name]`` and :meth:`call`; the results are ``outputs[name]`` (persistent arrays).

    ``kernel(node, n)``: the compiled kernel of ``node.diff_fn`` over ``n`` nodes with its ``n`` and
    ``threads`` inputs (``compile_batched(fn)(n, threads, raw=True)``, dense outputs);
    ``gaps(n)``: the state difference ``(x0, x1) -> x1 ⊖ x0`` over ``n`` column pairs, likewise.
    """

    def __init__(self, problem: ShootingProblem, kernel: Callable, gaps: Callable, nthreads: int = 1):
        p = problem
        T, nx, ndx, nu = p.T, p.nx, p.ndx, p.nu
        F = lambda r, c: np.zeros((r, c), order="F")  # noqa: E731
        self.inputs = {"xs": F(nx, T + 1), "us": F(nu, T), "x0": F(nx, 1), "ps": F(int(p._p_offset[-1]), 1)}
        # the arrays the finiteness flag covers are column-major views of one block: one sum checks them all
        shapes = {"fs": (ndx, T + 1), "Fx": (ndx, T * ndx), "Fu": (ndx, T * nu), "Lx": (ndx, T), "Lu": (nu, T),
                  "Lxx": (ndx, T * ndx), "Lxu": (ndx, T * nu), "Luu": (nu, T * nu), "Lx_T": (ndx, 1), "Lxx_T": (ndx, ndx)}
        assert set(shapes) == {"fs", *DERIVATIVES}
        self._block = np.zeros(sum(r * c for r, c in shapes.values()))
        self.outputs = {"cost": F(1, 1), "ffeas": F(1, 1), "finite": F(1, 1)}
        offset = 0
        for name, (r, c) in shapes.items():
            self.outputs[name] = self._block[offset : offset + r * c].reshape((r, c), order="F")
            offset += r * c
        self._costs, self._cost_T = F(1, T), F(1, 1)
        self._next = F(nx, T + 1)   # (x0, f(xs_0, us_0), ..., f(xs_T-1, us_T-1)): the gap kernel's targets
        # the columns per node of each stacked output a node kernel writes (xnext and cost aside)
        width = {"Fx": ndx, "Fu": nu, "Lx": 1, "Lu": 1, "Lxx": ndx, "Lxu": nu, "Luu": nu}
        xs, us, ps = self.inputs["xs"], self.inputs["us"], self.inputs["ps"][:, 0]
        self._calls = []
        for g in p.groups:
            a, b = g.start, g.stop
            ev = BufferedFunction(kernel(g.node, g.size))
            ev.inputs["n"][0, 0], ev.inputs["threads"][0, 0] = g.size, min(nthreads, g.size)
            ev.bind("x", xs[:, a:b])
            ev.bind("u", us[:, a:b])
            ev.bind("p", ps[p._p_offset[a] : p._p_offset[b]])
            into = {"xnext": self._next[:, a + 1 : b + 1], "cost": self._costs[:, a:b]}
            into.update({k: self.outputs[k][:, a * w : b * w] for k, w in width.items()})
            ev.bind_outputs(into)
            self._calls.append(ev)
        ev = BufferedFunction(kernel(p.terminal_model, 1))
        ev.inputs["n"][0, 0] = ev.inputs["threads"][0, 0] = 1
        ev.bind("x", xs[:, T : T + 1])
        ev.bind("p", ps[p._p_offset[T] :])
        ev.bind_outputs({**ev.allocate_outputs(), "cost": self._cost_T, "Lx": self.outputs["Lx_T"], "Lxx": self.outputs["Lxx_T"]})
        self._calls.append(ev)
        self._gaps = BufferedFunction(gaps(T + 1))
        self._gaps.inputs["n"][0, 0], self._gaps.inputs["threads"][0, 0] = T + 1, 1
        self._gaps.bind("x0", xs)
        self._gaps.bind("x1", self._next)
        self._gaps.bind_outputs({"dx": self.outputs["fs"]})

    def call(self) -> dict[str, np.ndarray]:
        for ev in self._calls:
            ev.call()
        self._next[:, 0] = self.inputs["x0"][:, 0]
        self._gaps.call()
        out = self.outputs
        cost = self._costs.sum() + self._cost_T[0, 0]
        out["cost"][0, 0] = cost
        out["ffeas"][0, 0] = np.abs(out["fs"]).max()
        out["finite"][0, 0] = float(np.isfinite(cost + self._block.sum()))
        return out

