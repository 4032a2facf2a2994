"""Ready-made models, all declared through the public ``ocp`` API."""

from .lqr import LQRData, lqr, lqr_data, random_lqr
from .unicycle import unicycle

__all__ = ["LQRData", "lqr", "lqr_data", "random_lqr", "unicycle"]
