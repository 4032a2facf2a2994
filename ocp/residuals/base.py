"""Residuals ``r(x, u)``: the vector-valued functions that costs activate."""

from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca

from ..parameters import depends_only_on
from ..validation import column, distinct_symbols, symbol


class ResidualAbstract(ABC):
    r"""A residual ``r(x, u) ∈ ℝⁿʳ`` written as a CasADi expression.

    ``nx`` / ``nu`` are the sizes it expects (None: it does not constrain that size, e.g. a
    control residual does not care about ``nx``). Its derivatives ``Rx`` (tangent) and ``Ru``
    are taken by the action model that uses it.
    """

    nr: int
    nx: int | None = None
    nu: int | None = None
    #: The run-time parameters the residual owns (its targets); ``auto`` ones are named after the
    #: cost or constraint item the residual is first added to.
    parameters: tuple = ()
    #: The dynamics whose named intermediate expressions (contact forces, constrained accelerations)
    #: the residual reads, or None; an action model refuses a residual that reads another model's.
    dynamics = None
    #: What the residual reads the control as (``"actuation"``: an actuation model's input, e.g. torques), or None
    #: (nothing particular); refused on dynamics whose ``controls`` is another specific kind.
    controls: str | None = None

    @abstractmethod
    def expr(self, x: ca.SX, u: ca.SX) -> ca.SX:
        """``r(x, u)`` as an SX column of size ``nr``."""


class ExpressionResidual(ResidualAbstract):
    """A residual given as a raw CasADi expression of the symbols ``x`` and ``u`` (and of any
    :class:`~crocas.ocp.Parameter`).

    >>> x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    >>> ExpressionResidual(x, u, ca.vertcat(x[0] * u, x[1])).nr
    2
    """

    def __init__(self, x: ca.SX, u: ca.SX, r: ca.SX, name: str = "residual"):
        self._x = symbol(x, "x")
        self._u = symbol(u, "u")
        distinct_symbols(self._x, self._u)
        r = column(r, name)
        depends_only_on(r, [self._x, self._u], name)
        self._r = r
        self.nr = r.size1()
        self.nx = self._x.size1()
        self.nu = self._u.size1()
        self._fn = ca.Function(name, [self._x, self._u], [r], {"allow_free": True})  # parameters stay symbols

    def expr(self, x: ca.SX, u: ca.SX) -> ca.SX:
        return self._fn(x, u)
