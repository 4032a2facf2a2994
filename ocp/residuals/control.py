"""Control residual ``r = u − uref``."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .._validation import as_vector, integer
from .base import ResidualAbstract


class ControlResidual(ResidualAbstract):
    r"""``r(x, u) = u − uref`` (size ``nu``); ``uref`` defaults to zero."""

    def __init__(self, nu: int, uref: Sequence[float] | np.ndarray | None = None):
        nu = integer(nu, "nu", 1)
        self.nu = nu
        self.nr = nu
        self.uref = np.zeros(nu) if uref is None else as_vector(uref, "uref", size=nu)

    def expr(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return u - ca.DM(self.uref)

    def __repr__(self) -> str:
        return f"ControlResidual({self.nu}, uref={self.uref.tolist()})"
