"""Control residual ``r = u − uref``."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ..validation import integer
from ..parameters import Parameter, target_parameter
from .base import ResidualAbstract


class ControlResidual(ResidualAbstract):
    r"""``r(x, u) = u − uref`` (size ``nu``); ``uref`` defaults to zero.

    ``uref`` is a run-time :class:`~crocas.ocp.Parameter` (``self.uref``): the one given, or one
    made from the given numbers and named ``"<cost>.uref"`` after the cost it is added to.
    """

    def __init__(self, nu: int, uref: Sequence[float] | np.ndarray | Parameter | None = None):
        nu = integer(nu, "nu", 1)
        self.nu = nu
        self.nr = nu
        self.uref = target_parameter(np.zeros(nu) if uref is None else uref, "uref", (nu, 1))
        self.parameters = (self.uref,)

    def expr(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return u - self.uref.sym

    def __repr__(self) -> str:
        return f"ControlResidual({self.nu}, uref={self.uref!r})"
