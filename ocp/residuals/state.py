"""State residual ``r = x ⊖ xref``."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .._validation import as_vector
from ..states import StateAbstract
from .base import ResidualAbstract


class StateResidual(ResidualAbstract):
    r"""``r(x, u) = difference(xref, x) = x ⊖ xref`` (size ``ndx``); ``xref`` defaults to ``state.zero()``."""

    def __init__(self, state: StateAbstract, xref: Sequence[float] | np.ndarray | None = None):
        if not isinstance(state, StateAbstract):
            raise ValueError(f"state: expected a StateAbstract, got {type(state).__name__}")
        self.state = state
        self.xref = state.zero() if xref is None else as_vector(xref, "xref", size=state.nx)
        self.nr = state.ndx
        self.nx = state.nx

    def expr(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return self.state.difference(ca.DM(self.xref), x)

    def __repr__(self) -> str:
        return f"StateResidual({self.state!r}, xref={self.xref.tolist()})"
