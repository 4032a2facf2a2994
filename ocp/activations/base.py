"""Activations ``a(r)``: scalar functions of a residual, with derivatives by CasADi AD."""

from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca


class ActivationAbstract(ABC):
    r"""An activation ``a: ℝⁿʳ → ℝ`` applied to a residual.

    Subclasses define :meth:`value`; :meth:`derivatives` returns ``(a, Ar, Arr)`` with
    ``Ar = ∂a/∂r`` (nr,) and ``Arr = ∂²a/∂r²`` (nr, nr), obtained exactly by CasADi AD.
    ``nr`` is None when the activation accepts any residual size.
    """

    nr: int | None = None

    @abstractmethod
    def value(self, r: ca.SX) -> ca.SX:
        """``a(r)`` as a scalar SX expression."""

    def derivatives(self, r: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(a, Ar, Arr)`` at the expression ``r``."""
        s = ca.SX.sym("r", r.size1())
        a = self.value(s)
        Arr, Ar = ca.hessian(a, s)
        # substituted, not wrapped in a Function of s: the activation may hold Parameters (weights, bounds)
        return tuple(ca.substitute([a, Ar, Arr], [s], [r]))  # type: ignore[return-value]

    def check_size(self, nr: int, name: str) -> None:
        if self.nr is not None and self.nr != nr:
            raise ValueError(f"{name}: activation expects a residual of size {self.nr}, got size {nr}")
