r"""The interpreted backend: each phase one CasADi Function over the horizon, evaluated in CasADi's virtual
machine, in place on the workspace's arrays (:mod:`~crocas.ocp.backend.buffers`). Nothing to compile:
what a solver uses with ``codegen=False``, and what problems with numeric (Python callback) models run on.

Phases: :func:`~crocas.ocp.backend.interpreted.kernels.derivatives_function`, the ``"riccati"`` pass of :mod:`~crocas.ocp.backend.interpreted.riccati` and
:func:`~crocas.ocp.backend.interpreted.kernels.forward_function`; the ``"box"`` pass is the reference backend's NumPy one
(:mod:`crocas.ocp.backend.reference.box`: an iterative box QP per node has no CasADi counterpart).
"""

from __future__ import annotations

import numpy as np

from ..buffers import BufferedFunction
from ..protocol import DERIVATIVES, Backend
from ..reference.box import box_riccati
from ..reference.intro import intro_riccati
from .kernels import derivatives_function, forward_function
from .riccati import backward_function


class InterpretedBackend(Backend):
    """See the module docstring."""

    name = "interpreted"

    def __init__(self, problem, clamp: bool = False, nthreads: int = 1, boxqp: str = "active_set",
                 variants: tuple[str, ...] = ("riccati",)):
        super().__init__(problem, clamp, nthreads, boxqp, variants)
        self._diff = BufferedFunction(derivatives_function(problem, nthreads=nthreads))
        self._init_passes(BufferedFunction(backward_function(problem)), BufferedFunction(forward_function(problem, clamp)))

    def _init_passes(self, back: BufferedFunction, fwd: BufferedFunction) -> None:
        """The backward and forward passes on the derivative pass's output arrays (shared with the compiled
        backend, which builds its own Functions)."""
        self._back, self._fwd = back, fwd
        for name in DERIVATIVES:
            self._back.bind(name, self._diff.outputs[name])
        self._back_sets = [self._back.outputs, self._back.allocate_outputs()]
        self._box_sets = None
        self._intro_sets = None
        self._u_lb, self._u_ub, self._limited = self.limits()

    def _adopt(self, out: dict) -> bool:
        """The outputs of a compiled or CasADi backward pass become the gains if it succeeded (``ok``), its ``k``
        the box QPs' next warm start; a failed pass leaves the previous gains."""
        if not out["ok"].item():
            return False
        self.workspace.back = out
        self.workspace.k_prev[:, :] = out["k"]
        return True

    def _spare(self, sets: list) -> dict:
        """Of two output sets, the one the current gains are not in."""
        return sets[1] if self.workspace.back is sets[0] else sets[0]

    # ---- phases ------------------------------------------------------------------------------
    def derivatives(self) -> bool:
        p, ws, ev = self.problem, self.workspace, self._diff
        ev.inputs["xs"][:], ev.inputs["us"][:], ev.inputs["x0"][:, 0], ev.inputs["ps"][:, 0] = ws.xs, ws.us, p.x0, p.ps_view
        out = ev.call()
        ws.cost, ws.ffeas, ws.fs = out["cost"].item(), out["ffeas"].item(), out["fs"]
        ws.deriv = {k: out[k] for k in DERIVATIVES}
        return bool(out["finite"].item())

    def backward(self, variant: str, preg: float, infeas: bool) -> bool:
        self._check_variant(variant)
        ws = self.workspace
        if variant == "riccati":
            ev = self._back
            ev.bind("fs", ws.fs)
            ev.inputs["preg"][0, 0], ev.inputs["infeas"][0, 0] = preg, 1.0 if infeas else 0.0
            return self._adopt(ev.call(into=self._spare(self._back_sets)))
        if variant == "box":
            return self._box_backward(preg)
        return self._intro_backward(preg, infeas)

    def _intro_backward(self, preg: float, infeas: bool) -> bool:
        """The ``"intro"`` variant: NumPy (:func:`~crocas.ocp.backend.reference.intro.intro_riccati`) on this
        backend's derivatives (the compiled backend runs its C and falls back to this on a rank-deficient ``Hu``)."""
        ws = self.workspace
        if self._intro_sets is None:
            self._intro_sets = [self._back.allocate_outputs(), self._back.allocate_outputs()]
        out = self._spare(self._intro_sets)
        deriv = {k: np.asarray(v) for k, v in ws.deriv.items()}
        if not intro_riccati(deriv, np.asarray(ws.fs), preg, infeas, ws.eq, out):
            return False
        ws.back = out
        return True

    def _box_backward(self, preg: float) -> bool:
        ws = self.workspace
        if self._box_sets is None:
            self._box_sets = [self._back.allocate_outputs(), self._back.allocate_outputs()]
        out = self._spare(self._box_sets)
        deriv = {k: np.asarray(v) for k, v in ws.deriv.items()}
        if not box_riccati(deriv, ws.us, self._u_lb, self._u_ub, self._limited, ws.k_prev, preg, self.boxqp, out):
            return False
        ws.back = out
        return True

    def forward(self, alpha: float, from_x0: bool, infeas: bool) -> bool:
        p, ws, ev = self.problem, self.workspace, self._fwd
        b = ws.back
        for name, value in (("xs", ws.xs), ("us", ws.us), ("K", b["K"]), ("k", b["k"]), ("fs", ws.fs),
                            ("Vxx", b["Vxx"]), ("x0", p.x0), ("ps", p.ps_view)):
            ev.bind(name, value)
        ev.inputs["alpha"][0, 0], ev.inputs["c"][0, 0] = alpha, 0.0 if from_x0 else 1.0
        ev.inputs["infeas"][0, 0] = 1.0 if infeas else 0.0
        out = ev.call()
        ws.xs_try, ws.us_try = out["xs_try"].copy(order="F"), out["us_try"].copy(order="F")
        ws.cost_try, ws.dv = out["cost"].item(), out["dv"].item()
        return bool(out["finite"].item())
