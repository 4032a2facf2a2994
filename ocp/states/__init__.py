"""State spaces."""

from .base import StateAbstract
from .vector import StateVector

__all__ = ["StateAbstract", "StateVector"]
