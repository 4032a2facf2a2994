"""Integration schemes used by IntegratedActionModel."""

from .euler import euler
from .rk4 import rk4

INTEGRATORS = {"euler": euler, "rk4": rk4}

__all__ = ["INTEGRATORS", "euler", "rk4"]
