"""The core of crocas: states, action models, residuals, activations, costs, problem and solvers.

Depends on CasADi and NumPy only (nothing that needs Pinocchio lives here).
"""

from .actions import (
    LQ,
    ActionData,
    ActionModel,
    ActionModelAbstract,
    DifferentialActionData,
    DifferentialActionModel,
    Dynamics,
    DynamicsAbstract,
    IntegratedActionModel,
    ModelEvaluationError,
    NumericActionModel,
    SymbolicActionModel,
)
from .activations import ActivationAbstract, Quadratic, QuadraticBarrier, Smooth1Norm, WeightedQuadratic
from .callbacks import CallbackLogger, CallbackVerbose, CallbackVerboseCSQP
from .constraints import ConstraintItem, Constraints
from .costs import CostItem, Costs, ScalarCost
from .integrators import INTEGRATORS, euler, rk2, rk3, rk4, semi_implicit_euler
from .parameters import Parameter
from .problem import ShootingProblem
from .sensitivities import SensitivityError, Sensitivities, SolutionJacobian
from .residuals import ControlResidual, ExpressionResidual, ResidualAbstract, StateResidual
from .solvers import (
    MPC,
    Backtracking,
    CSQPOptions,
    Interpolation,
    IntroOptions,
    IpoptOptions,
    LineSearchAbstract,
    SolveResult,
    SolverBoxDDP,
    SolverBoxFDDP,
    SolverCSQP,
    SolverDDP,
    SolverFDDP,
    SolverIntro,
    SolverIpopt,
    SolverOptions,
    SolverStatus,
)
from .states import StateAbstract, StateVector

__all__ = [
    "Backtracking", "Interpolation", "LineSearchAbstract", "LQ", "ActionData", "ActionModel", "ActionModelAbstract", "ActivationAbstract", "CallbackLogger",
    "CallbackVerbose", "CallbackVerboseCSQP", "CSQPOptions", "ConstraintItem", "Constraints", "ControlResidual", "CostItem", "Costs", "DifferentialActionData", "DifferentialActionModel", "Dynamics", "DynamicsAbstract",
    "ExpressionResidual", "INTEGRATORS", "IntegratedActionModel", "IntroOptions", "IpoptOptions", "MPC", "ModelEvaluationError", "NumericActionModel", "Parameter", "Quadratic", "QuadraticBarrier", "ResidualAbstract", "ScalarCost",
    "SensitivityError", "Sensitivities", "ShootingProblem", "Smooth1Norm", "SolutionJacobian", "SolveResult", "SolverBoxDDP", "SolverBoxFDDP", "SolverCSQP", "SolverDDP", "SolverFDDP", "SolverIntro", "SolverIpopt", "SolverOptions",
    "SolverStatus", "StateAbstract", "StateResidual", "StateVector", "SymbolicActionModel", "WeightedQuadratic",
    "euler", "rk2", "rk3", "rk4", "semi_implicit_euler",
]
