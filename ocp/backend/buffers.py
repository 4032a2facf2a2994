r"""CasADi Functions evaluated in place, on persistent NumPy arrays (the solvers' hot path).

``fn.call(...)`` builds a ``DM`` for every input and output on every call: converting NumPy to DM
and back goes element by element through SWIG, and fresh outputs of a few MB per call (the stacked
``Fx``, ``Vxx``, ``Qxx`` of a legged robot's horizon) cost about as much as the backward pass itself. :class:`BufferedFunction` wraps CasADi's
``Function.buffer()``: every input and output is a flat ``float64`` array of the Function's
nonzeros (column-major), read and written by CasADi directly; one Function's output arrays can be
another's inputs (the backward pass reads the derivative kernel's output arrays).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """``fn`` (dense inputs and outputs) evaluated in place.

    ``inputs[name]`` are arrays owned by this object, to be filled before a call (or replaced by
    :meth:`bind`); ``outputs[name]`` the arrays of the last call, as ``(rows, cols)`` column-major
    views. ``allocate_outputs()`` makes another set of output arrays and ``call(into=...)`` writes
    into it, so that a caller can keep the previous results (double buffering). Each output set
    evaluated gets its own CasADi buffer (up to :attr:`MAX_SETS`), so alternating between sets
    rebinds nothing.

    ``fixed``: values of inputs the Function is always evaluated with (a size-generic library's ``T``), filled
    into their ``inputs`` arrays once. Evaluating a loaded library this way copies nothing; the Function
    :func:`~crocas.ocp.backend.compiled.codegen.with_fixed_inputs` makes of it instead (an MX wrapper) copies
    every input and output at every call — megabytes per backward pass for a legged robot's horizon.
    """

    #: Output sets with a buffer of their own; a further set rebinds the current buffer.
    MAX_SETS = 4

    def __init__(self, fn: ca.Function, fixed: dict | None = None):
        self.fn = fn
        self.name_in, self.name_out = list(fn.name_in()), list(fn.name_out())
        for kind, names, sparsity in (("input", self.name_in, fn.sparsity_in), ("output", self.name_out, fn.sparsity_out)):
            for i, name in enumerate(names):
                if not sparsity(i).is_dense():
                    raise ValueError(f"fn: expected dense inputs and outputs, got a sparse {kind} {name!r} "
                                     f"({sparsity(i).nnz()} of {sparsity(i).numel()} entries) in {fn.name()}")
        self._shape_in = {n: fn.sparsity_in(i).shape for i, n in enumerate(self.name_in)}
        self._shape_out = {n: fn.sparsity_out(i).shape for i, n in enumerate(self.name_out)}
        self._index_in = {n: i for i, n in enumerate(self.name_in)}
        # one (buffer, evaluate, the output arrays it writes) per output set; the first is current
        self._slots: list[list] = [[*fn.buffer(), None]]
        self._buffer, self._evaluate = self._slots[0][0], self._slots[0][1]
        self._bound: dict[str, np.ndarray] = {}   # name -> the array CasADi reads (kept alive here)
        self._recent: dict[str, list] = {}
        self.inputs = {n: np.zeros(self._shape_in[n], order="F") for n in self.name_in}
        for n, a in self.inputs.items():
            self.bind(n, a)
        for n, value in (fixed or {}).items():
            if n not in self.inputs:
                raise ValueError(f"fixed: expected input names of {fn.name()} ({self.name_in}), got {n!r}")
            self.inputs[n][...] = np.reshape(np.asarray(value, dtype=float), self._shape_in[n], order="F")
        self.outputs: dict[str, np.ndarray] = {}
        self._fresh = True   # no call yet: outputs redirected before the first call rebind this set's buffer
        self.bind_outputs(self.allocate_outputs())

    def allocate_outputs(self) -> dict[str, np.ndarray]:
        """A fresh set of output arrays (zeros), ``name -> (rows, cols)`` column-major."""
        return {n: np.zeros(self._shape_out[n], order="F") for n in self.name_out}

    def _check_outputs(self, arrays: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        for n in self.name_out:
            a = arrays[n]
            if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.f_contiguous
                    and a.shape == self._shape_out[n]):
                raise ValueError(f"{n}: expected a column-major contiguous float64 array of shape {self._shape_out[n]}, "
                                 f"got {type(a).__name__} {getattr(a, 'dtype', '')} {getattr(a, 'shape', '')}")
        return tuple(arrays[n] for n in self.name_out)

    def _set_outputs(self, slot: list, arrays: tuple[np.ndarray, ...]) -> None:
        for i, a in enumerate(arrays):
            if a.size:
                slot[0].set_res(i, memoryview(a.reshape(-1, order="F")))
        slot[2] = arrays

    def _select(self, slot: list, arrays: dict[str, np.ndarray]) -> None:
        self._buffer, self._evaluate = slot[0], slot[1]
        self.outputs = arrays

    def bind_outputs(self, arrays: dict[str, np.ndarray]) -> None:
        """Write the outputs into ``arrays`` (every output name -> a column-major float64 array of
        its shape, e.g. a column block of a larger array) from the next call on."""
        for slot in self._slots:   # a set already bound (the same arrays): its buffer
            if slot[2] is not None and all(arrays.get(n) is a for n, a in zip(self.name_out, slot[2])):
                return self._select(slot, arrays)
        held = self._check_outputs(arrays)
        # a new buffer for a new set, unless no call has written the current one yet (the set __init__ binds, or
        # a caller redirecting the outputs before any call): that buffer is rebound
        if not self._fresh and len(self._slots) < self.MAX_SETS:
            slot = [*self.fn.buffer(), None]
            for name, a in self._bound.items():
                if a.size:
                    slot[0].set_arg(self._index_in[name], memoryview(a.reshape(-1, order="F")))
            self._slots.append(slot)
        else:
            slot = next(s for s in self._slots if s[0] is self._buffer)
        self._set_outputs(slot, held)
        self._select(slot, arrays)

    def bind(self, name: str, array: np.ndarray) -> None:
        """Let input ``name`` read ``array`` (no copy; it must stay unchanged until the call):
        float64, column-major contiguous, of the input's shape (or its number of entries, flat)."""
        a = array
        if self._bound.get(name) is a:
            return
        recent = self._recent.setdefault(name, [])   # (array, view) of the last arrays bound here: a solver alternates two
        for held, view in recent:
            if held is a:
                for slot in self._slots:
                    slot[0].set_arg(self._index_in[name], view)
                self._bound[name] = a
                return
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.f_contiguous):
            raise ValueError(f"{name}: expected a column-major contiguous float64 array, got "
                             f"{type(a).__name__} {getattr(a, 'dtype', '')}")
        rows, cols = self._shape_in[name]
        if a.shape not in ((rows, cols), (rows * cols,)) and not (cols == 1 and a.shape == (rows,)):
            raise ValueError(f"{name}: expected an array of shape {(rows, cols)}, got {a.shape}")
        if a.size:
            view = memoryview(a.reshape(-1, order="F"))
            for slot in self._slots:
                slot[0].set_arg(self._index_in[name], view)
            recent.append((a, view))
            if len(recent) > 2:
                del recent[0]
        self._bound[name] = a

    def call(self, into: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Evaluate on the bound inputs; the outputs (``into``, if given, else the current set)."""
        if into is not None and into is not self.outputs:
            self.bind_outputs(into)
        self._fresh = False
        self._evaluate()
        if self._buffer.ret() != 0:
            raise RuntimeError(f"{self.fn.name()}: evaluation failed (status {self._buffer.ret()})")
        return self.outputs
