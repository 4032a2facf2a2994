"""Action models."""

from .base import ActionData, ActionModelAbstract
from .differential import DifferentialActionModel, Dynamics
from .integrated import IntegratedActionModel
from .lq import LQ
from .numeric import ModelEvaluationError, NumericActionModel
from .symbolic import ActionModel, SymbolicActionModel

__all__ = [
    "LQ",
    "ActionData",
    "ActionModel",
    "ActionModelAbstract",
    "DifferentialActionModel",
    "Dynamics",
    "IntegratedActionModel",
    "ModelEvaluationError",
    "NumericActionModel",
    "SymbolicActionModel",
]
