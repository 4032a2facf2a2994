"""Path constraints ``lb ≤ g(x, u) ≤ ub`` declared on action models."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..validation import as_vector
from ..parameters import name_auto
from ..residuals import ResidualAbstract


def check_bounds(lb, ub, size: int | None, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Bounds as arrays of ``size`` (±inf allowed, NaN not), with ``lb ≤ ub``; a scalar broadcasts."""
    lb = np.asarray(lb, dtype=float)
    ub = np.asarray(ub, dtype=float)
    if size is not None:
        lb = np.full(size, float(lb)) if lb.ndim == 0 else lb
        ub = np.full(size, float(ub)) if ub.ndim == 0 else ub
    lb = as_vector(lb, f"{name} lower bound", size=size, finite=False)
    ub = as_vector(ub, f"{name} upper bound", size=lb.size, finite=False)
    if np.any(np.isnan(lb)) or np.any(np.isnan(ub)):
        raise ValueError(f"{name}: expected bounds that are numbers or ±inf, got NaN")
    if np.any(lb > ub):
        bad = np.nonzero(lb > ub)[0].tolist()
        raise ValueError(f"{name}: expected lower bound <= upper bound, got lb > ub at indices {bad}")
    empty = np.nonzero((lb == np.inf) | (ub == -np.inf))[0].tolist()
    if empty:   # lb = +inf or ub = -inf: no finite value satisfies it (lb = ub = +inf passes the test above)
        raise ValueError(f"{name}: expected bounds that some finite value satisfies (lb < +inf, ub > -inf), got an "
                         f"empty interval at indices {empty} (lb = {lb[empty].tolist()}, ub = {ub[empty].tolist()})")
    return lb, ub


@dataclass(frozen=True)
class ConstraintItem:
    """``lb ≤ residual(x, u) ≤ ub`` under ``name``."""

    name: str
    residual: ResidualAbstract
    lb: np.ndarray
    ub: np.ndarray


class Constraints:
    r"""A named list of path constraints ``lbᵢ ≤ rᵢ(x, u) ≤ ubᵢ``, each on a residual
    (``StateResidual`` for state bounds, ``ControlResidual``, frame residuals, or any CasADi
    expression through ``ExpressionResidual``). Equalities are ``lb == ub``.

    Transcriptions that enforce them (``SolverIpopt``) stack them as ``g(x, u) = (r₁, r₂, …)``.
    """

    def __init__(self) -> None:
        self._items: dict[str, ConstraintItem] = {}

    def add(self, name: str, residual: ResidualAbstract, lb: Sequence[float] | float, ub: Sequence[float] | float) -> "Constraints":
        if not isinstance(name, str) or not name or name in self._items:
            raise ValueError(f"name: expected a new non-empty name, got {name!r}")
        if not isinstance(residual, ResidualAbstract):
            raise ValueError(f"residual: expected a ResidualAbstract, got {type(residual).__name__}")
        lb, ub = check_bounds(lb, ub, residual.nr, f"constraint {name!r}")
        name_auto(residual.parameters, name)
        self._items[name] = ConstraintItem(name, residual, lb, ub)
        return self

    @property
    def items(self) -> list[ConstraintItem]:
        return list(self._items.values())

    def __len__(self) -> int:
        return len(self._items)

    def __contains__(self, name: str) -> bool:
        return name in self._items

    def snapshot(self) -> "Constraints":
        c = Constraints()
        c._items = dict(self._items)
        return c

    def union(self, other: "Constraints | None", what: str = "constraints") -> "Constraints":
        """A new list with this one's items, then ``other``'s (None: none); a name in both is refused."""
        if other is not None and not isinstance(other, Constraints):
            raise ValueError(f"{what}: expected an ocp.Constraints, got {type(other).__name__}")
        c = self.snapshot()
        for item in ([] if other is None else other.items):
            if item.name in c._items:
                raise ValueError(f"{what}: {item.name!r} is already the name of a constraint the node's dynamics declare, "
                                 f"expected another name (taken: {list(self._items)})")
            c._items[item.name] = item
        return c
