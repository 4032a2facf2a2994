"""DDP-family solvers."""

from .base import SolveResult, SolverOptions, SolverStatus
from .box import SolverBoxDDP, SolverBoxFDDP
from .ddp import SolverDDP
from .fddp import SolverFDDP
from .ipopt import IpoptOptions, SolverIpopt

__all__ = ["IpoptOptions", "SolveResult", "SolverBoxDDP", "SolverBoxFDDP", "SolverDDP", "SolverFDDP", "SolverIpopt", "SolverOptions", "SolverStatus"]
