"""Residuals r(x, u)."""

from .base import ExpressionResidual, ResidualAbstract
from .control import ControlResidual
from .state import StateResidual

__all__ = ["ControlResidual", "ExpressionResidual", "ResidualAbstract", "StateResidual"]
