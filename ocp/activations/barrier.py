"""Quadratic barrier on bounds: penalises only the part of ``r`` outside ``[lb, ub]``."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ..validation import as_vector
from ..parameters import Parameter, default_value
from .base import ActivationAbstract


class QuadraticBarrier(ActivationAbstract):
    r"""``a(r) = ½ Σᵢ (rᵢ − clamp(rᵢ, lbᵢ, ubᵢ))²`` (Crocoddyl's ``ActivationModelQuadraticBarrier``).

    Zero inside the box, quadratic outside it; ``Arr`` is the indicator of the entries on or outside a
    bound (``rᵢ ≤ lbᵢ`` or ``rᵢ ≥ ubᵢ``, ties included, as Crocoddyl).
    Infinite bounds are allowed (no limit on that entry); ``lb ≤ ub`` is required. Either bound may
    be an :class:`~crocas.ocp.Parameter` (finite values, changeable at run time).
    """

    def __init__(self, lb: Sequence[float] | np.ndarray | Parameter, ub: Sequence[float] | np.ndarray | Parameter):
        self._lb_param = lb if isinstance(lb, Parameter) else None
        self._ub_param = ub if isinstance(ub, Parameter) else None
        lb = as_vector(default_value(lb), "lb", finite=False)
        ub = as_vector(default_value(ub), "ub", size=lb.size, finite=False)
        if np.any(np.isnan(lb)) or np.any(np.isnan(ub)):
            raise ValueError("lb, ub: expected numbers or ±inf, got NaN")
        if np.any(lb > ub):
            bad = np.nonzero(lb > ub)[0].tolist()
            raise ValueError(f"lb, ub: expected lb <= ub, got lb > ub at indices {bad}")
        empty = np.nonzero((lb == np.inf) | (ub == -np.inf))[0].tolist()
        if empty:
            raise ValueError(f"lb, ub: expected lb < +inf and ub > -inf (a box some finite value is inside), got an "
                             f"empty box at indices {empty}")
        self.lb, self.ub = lb, ub
        self.nr = lb.size

    def value(self, r: ca.SX) -> ca.SX:
        lb = self._lb_param.sym if self._lb_param is not None else ca.DM(np.where(np.isfinite(self.lb), self.lb, -1e300))
        ub = self._ub_param.sym if self._ub_param is not None else ca.DM(np.where(np.isfinite(self.ub), self.ub, 1e300))
        # the violation r - clamp(r, lb, ub), written with if_else so that its derivative is 1 *at* a bound as
        # Crocoddyl's (Arr = 1 where r <= lb or r >= ub): fmin/fmax give CasADi's ½ at a tie (Arr = ¼)
        excess = ca.if_else(r >= ub, r - ub, ca.if_else(r <= lb, r - lb, 0.0))
        return 0.5 * ca.sumsqr(excess)

    def __repr__(self) -> str:
        return f"QuadraticBarrier(lb={self.lb.tolist()}, ub={self.ub.tolist()})"
