"""Weighted sums of activated residuals and scalar cost terms."""

from .costs import CostItem, Costs
from .scalar import ScalarCost

__all__ = ["CostItem", "Costs", "ScalarCost"]
