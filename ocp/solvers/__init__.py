"""Solvers on a :class:`~crocas.ocp.ShootingProblem`: the DDP family (DDP, FDDP, their box-constrained
variants, equality-constrained FDDP as Crocoddyl's SolverIntro), a constrained SQP (CSQP), with their options, results and line searches, IPOPT/fatrop on a multiple-shooting transcription,
and receding-horizon control (MPC) on the public solver API."""

from .base import SolveResult, SolverOptions, SolverStatus
from .box import SolverBoxDDP, SolverBoxFDDP
from .csqp import CSQPOptions, SolverCSQP
from .ddp import SolverDDP
from .fddp import SolverFDDP
from .intro import IntroOptions, SolverIntro
from .ipopt import IpoptOptions, SolverIpopt
from .linesearch import Backtracking, Interpolation, LineSearchAbstract, Trial
from .mpc import MPC

__all__ = ["Backtracking", "CSQPOptions", "Interpolation", "IntroOptions", "IpoptOptions", "LineSearchAbstract", "MPC", "SolveResult", "SolverBoxDDP",
           "SolverBoxFDDP", "SolverCSQP", "SolverDDP", "SolverFDDP", "SolverIntro", "SolverIpopt", "SolverOptions", "SolverStatus", "Trial"]
