"""State residual ``r = x ⊖ xref``."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ..parameters import Parameter, target_parameter
from ..states import StateAbstract
from .base import ResidualAbstract


class StateResidual(ResidualAbstract):
    r"""``r(x, u) = difference(xref, x) = x ⊖ xref`` (size ``ndx``); ``xref`` defaults to ``state.zero()``.

    ``xref`` is a run-time :class:`~crocas.ocp.Parameter` (``self.xref``): the one given, or one
    made from the given numbers and named ``"<cost>.xref"`` after the cost it is added to.
    """

    def __init__(self, state: StateAbstract, xref: Sequence[float] | np.ndarray | Parameter | None = None):
        if not isinstance(state, StateAbstract):
            raise ValueError(f"state: expected a StateAbstract, got {type(state).__name__}")
        self.state = state
        self.xref = target_parameter(state.zero() if xref is None else xref, "xref", (state.nx, 1))
        self.parameters = (self.xref,)
        self.nr = state.ndx
        self.nx = state.nx

    def expr(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return self.state.difference(self.xref.sym, x)

    def __repr__(self) -> str:
        return f"StateResidual({self.state!r}, xref={self.xref!r})"
