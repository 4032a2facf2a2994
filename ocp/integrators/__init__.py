"""Integration schemes used by IntegratedActionModel."""

from .euler import euler
from .rk import rk2, rk3, rk4
from .semi_implicit_euler import semi_implicit_euler

INTEGRATORS = {"euler": euler, "rk2": rk2, "rk3": rk3, "rk4": rk4, "semi_implicit_euler": semi_implicit_euler}

__all__ = ["INTEGRATORS", "euler", "rk2", "rk3", "rk4", "semi_implicit_euler"]
