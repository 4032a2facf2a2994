"""A named, weighted sum of activated residuals (Crocoddyl's ``CostModelSum``)."""

from __future__ import annotations

import difflib
from dataclasses import dataclass

from ..validation import positive
from ..activations import ActivationAbstract, Quadratic
from ..parameters import Parameter, name_auto
from ..residuals import ResidualAbstract
from .scalar import ScalarCost


@dataclass(frozen=True)
class CostItem:
    """One term ``weight · activation(residual(x, u))`` of a :class:`Costs` sum (``weight``: a number
    or a scalar :class:`~crocas.ocp.Parameter`), or ``weight · ℓ(x, u)`` for a :class:`ScalarCost`
    (``activation`` is then None)."""

    name: str
    residual: ResidualAbstract | ScalarCost
    activation: ActivationAbstract | None
    weight: float | Parameter
    active: bool = True


class Costs:
    r"""``ℓ(x, u) = Σᵢ wᵢ · aᵢ(rᵢ(x, u))`` over the *active* items.

    Items are added by name; an item can be switched off and on again with :meth:`set_active`
    (or removed). A :class:`Costs` is a declaration: an action model built from it takes a
    snapshot of the active items at construction, so later changes affect models built
    afterwards, never a model already in use.

    ``nx`` / ``nu`` are learned from the first residual that states them, and every later
    residual must agree (checked when it is added).
    """

    def __init__(self) -> None:
        self._items: dict[str, CostItem] = {}
        self.nx: int | None = None
        self.nu: int | None = None

    def add(
        self,
        name: str,
        residual: ResidualAbstract | ScalarCost,
        weight: float = 1.0,
        activation: ActivationAbstract | None = None,
        active: bool = True,
    ) -> "Costs":
        """Add ``weight · activation(residual)`` under ``name`` (activation default: ½‖r‖²).

        ``residual`` may also be a :class:`ScalarCost` (a scalar expression with its exact Hessian; no
        activation). ``weight`` may be a scalar :class:`~crocas.ocp.Parameter` (changeable at run time). The
        residual's own parameters that were not named by the user (its targets) are named
        ``"<name>.<role>"`` here, e.g. ``"reach.target"``, unless an earlier item named them.
        """
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        if name in self._items:
            raise ValueError(f"name: a cost called {name!r} already exists")
        if isinstance(residual, ScalarCost):
            if activation is not None:
                raise ValueError(f"activation of cost {name!r}: expected None for a ScalarCost (it is its own value), "
                                 f"got {type(activation).__name__}")
        elif not isinstance(residual, ResidualAbstract):
            raise ValueError(f"residual: expected a ResidualAbstract or an ocp.ScalarCost, got {type(residual).__name__}")
        else:
            activation = Quadratic() if activation is None else activation
            if not isinstance(activation, ActivationAbstract):
                raise ValueError(f"activation: expected an ActivationAbstract, got {type(activation).__name__}")
            activation.check_size(residual.nr, f"activation of cost {name!r}")
        if isinstance(weight, Parameter):
            if weight.size != 1 or float(weight.value.reshape(-1)[0]) < 0:
                raise ValueError(f"weight of cost {name!r}: expected a scalar Parameter with a value >= 0, got {weight!r}")
        else:
            weight = positive(weight, f"weight of cost {name!r}", strict=False)
        for dim in ("nx", "nu"):
            have, new = getattr(self, dim), getattr(residual, dim)
            if new is not None:
                if have is not None and have != new:
                    raise ValueError(
                        f"residual of cost {name!r}: expected {dim} = {have} like the other costs, got {new}"
                    )
                setattr(self, dim, new)
        name_auto(residual.parameters, name)
        self._items[name] = CostItem(name, residual, activation, weight, bool(active))
        return self

    def _get(self, name: str) -> CostItem:
        if name not in self._items:
            close = difflib.get_close_matches(name, list(self._items), n=3)
            hint = f"; did you mean {close}?" if close else ""
            raise ValueError(f"name: no cost called {name!r} (known: {list(self._items)}){hint}")
        return self._items[name]

    def set_active(self, name: str, active: bool) -> None:
        """Switch the item ``name`` on or off."""
        item = self._get(name)
        self._items[name] = CostItem(item.name, item.residual, item.activation, item.weight, bool(active))

    def remove(self, name: str) -> None:
        """Remove the item ``name``."""
        self._get(name)
        del self._items[name]

    def __getitem__(self, name: str) -> CostItem:
        return self._get(name)

    def __contains__(self, name: str) -> bool:
        return name in self._items

    def __len__(self) -> int:
        return len(self._items)

    @property
    def items(self) -> list[CostItem]:
        """All items, active or not, in insertion order."""
        return list(self._items.values())

    @property
    def active_items(self) -> list[CostItem]:
        return [it for it in self._items.values() if it.active]

    def snapshot(self) -> "Costs":
        """An independent copy (what an action model keeps)."""
        c = Costs()
        c._items = dict(self._items)
        c.nx, c.nu = self.nx, self.nu
        return c

    def __repr__(self) -> str:
        inner = ", ".join(f"{it.name}{'' if it.active else ' (off)'}: {it.weight}" for it in self._items.values())
        return f"Costs({inner})"
