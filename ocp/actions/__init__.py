"""Action models."""

from .base import ActionData, ActionModelAbstract
from .differential import DifferentialActionData, DifferentialActionModel, Dynamics, DynamicsAbstract
from .protocol import DIFFERENTIAL_OUTPUTS, check_node_model
from .integrated import IntegratedActionModel
from .lq import LQ
from .numeric import ModelEvaluationError, NumericActionModel
from .symbolic import ActionModel, SymbolicActionModel

__all__ = [
    "LQ",
    "ActionData",
    "ActionModel",
    "ActionModelAbstract",
    "DIFFERENTIAL_OUTPUTS",
    "DifferentialActionData",
    "DifferentialActionModel",
    "Dynamics",
    "DynamicsAbstract",
    "IntegratedActionModel",
    "ModelEvaluationError",
    "NumericActionModel",
    "SymbolicActionModel",
    "check_node_model",
]
