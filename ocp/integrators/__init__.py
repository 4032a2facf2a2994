"""Integration schemes used by IntegratedActionModel."""

from .euler import euler
from .rk4 import rk4
from .semi_implicit_euler import semi_implicit_euler

INTEGRATORS = {"euler": euler, "rk4": rk4, "semi_implicit_euler": semi_implicit_euler}

__all__ = ["INTEGRATORS", "euler", "rk4", "semi_implicit_euler"]
