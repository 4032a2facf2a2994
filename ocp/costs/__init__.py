"""Weighted sums of activated residuals."""

from .costs import CostItem, Costs

__all__ = ["CostItem", "Costs"]
