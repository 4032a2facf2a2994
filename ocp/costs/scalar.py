r"""Cost terms given directly as a scalar expression ``ℓ(x, u)``, with their exact Hessian."""

from __future__ import annotations

import casadi as ca

from ..parameters import depends_only_on
from ..validation import column, distinct_symbols, symbol


class ScalarCost:
    r"""A cost term ``ℓ(x, u)`` written as a scalar CasADi expression of the symbols ``x`` and ``u``
    (and of any :class:`~crocas.ocp.Parameter`), added to a :class:`~crocas.ocp.Costs` sum like a
    residual (``costs.add(name, ScalarCost(...), weight)``, no activation).

    Its derivatives are exact, Hessian included (in the tangent space of the model's state), where a
    residual term gets the Gauss-Newton ``Rᵀ A'' R``. ``Lxx``, ``Lxu``, ``Luu`` (expressions of the
    same symbols, tangent coordinates) replace the corresponding Hessian blocks — what a Crocoddyl
    cost model that writes its own ``calcDiff`` with an approximate Hessian does.
    """

    def __init__(self, x: ca.SX, u: ca.SX, cost: ca.SX, Lxx: ca.SX | None = None, Lxu: ca.SX | None = None,
                 Luu: ca.SX | None = None, name: str = "cost"):
        self._x, self._u = symbol(x, "x"), symbol(u, "u")
        distinct_symbols(self._x, self._u)
        c = column(cost, "cost")
        if c.shape != (1, 1):
            raise ValueError(f"cost: expected a scalar expression, got shape {c.shape}")
        depends_only_on(c, [self._x, self._u], "cost")
        self.nx, self.nu, self.name = self._x.size1(), self._u.size1(), name
        self.nr = 1
        self.parameters: tuple = ()
        self._cost = c
        self._blocks = {}
        for key, block in (("Lxx", Lxx), ("Lxu", Lxu), ("Luu", Luu)):
            if block is None:
                continue
            if not isinstance(block, (ca.SX, ca.DM)):
                block = ca.SX(ca.DM(block))
            depends_only_on(ca.SX(block), [self._x, self._u], key)
            self._blocks[key] = ca.SX(block)

    def expressions(self, x: ca.SX, u: ca.SX) -> tuple[ca.SX, dict[str, ca.SX]]:
        """The cost and the given Hessian blocks at the model's symbols ``(x, u)``."""
        old, new = ca.vertcat(self._x, self._u), ca.vertcat(x, u)
        return ca.substitute(self._cost, old, new), {k: ca.substitute(v, old, new) for k, v in self._blocks.items()}

    def check_hessian_shapes(self, ndx: int, nu: int) -> None:
        want = {"Lxx": (ndx, ndx), "Lxu": (ndx, nu), "Luu": (nu, nu)}
        for key, block in self._blocks.items():
            if block.shape != want[key]:
                raise ValueError(f"{key} of cost {self.name!r}: expected shape {want[key]}, got {block.shape}")

    def __repr__(self) -> str:
        given = f", hessian blocks {sorted(self._blocks)}" if self._blocks else ""
        return f"ScalarCost({self.name!r}, nx={self.nx}, nu={self.nu}{given})"
