"""DDP-family solvers."""

from .base import SolveResult, SolverOptions, SolverStatus
from .box import SolverBoxDDP, SolverBoxFDDP
from .ddp import SolverDDP
from .fddp import SolverFDDP

__all__ = ["SolveResult", "SolverBoxDDP", "SolverBoxFDDP", "SolverDDP", "SolverFDDP", "SolverOptions", "SolverStatus"]
