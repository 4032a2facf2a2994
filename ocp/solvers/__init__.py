"""DDP-family solvers."""

from .base import SolveResult, SolverOptions, SolverStatus
from .ddp import SolverDDP
from .fddp import SolverFDDP

__all__ = ["SolveResult", "SolverDDP", "SolverFDDP", "SolverOptions", "SolverStatus"]
