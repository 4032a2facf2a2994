"""Path constraints and bounds."""

from .constraints import ConstraintItem, Constraints, check_bounds

__all__ = ["ConstraintItem", "Constraints", "check_bounds"]
