"""Activations a(r) of residuals."""

from .barrier import QuadraticBarrier
from .base import ActivationAbstract
from .quadratic import Quadratic, WeightedQuadratic
from .smooth1norm import Smooth1Norm

__all__ = ["ActivationAbstract", "Quadratic", "QuadraticBarrier", "Smooth1Norm", "WeightedQuadratic"]
