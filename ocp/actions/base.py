r"""Action models: the discrete-time building block of an optimal control problem.

An action model describes one node of the horizon: the transition and the cost

.. math::  x' = f(x, u), \qquad \ell(x, u)

and, through :meth:`ActionModelAbstract.calc_diff`, their linear-quadratic approximation at
``(x, u)``, written in Crocoddyl's symbols (tangent perturbations ``δx ∈ ℝⁿᵈˣ``, ``δu ∈ ℝⁿᵘ``)::

    f(x ⊕ δx, u + δu) ⊖ f(x, u) ≈ Fx δx + Fu δu                  Fx: (ndx, ndx), Fu: (ndx, nu)
    ℓ(x ⊕ δx, u + δu) ≈ ℓ + Lxᵀδx + Luᵀδu
                        + ½ δxᵀ Lxx δx + δxᵀ Lxu δu + ½ δuᵀ Luu δu    Lx: (ndx,), Lu: (nu,),
                                                                      Lxx: (ndx, ndx), Lxu: (ndx, nu),
                                                                      Luu: (nu, nu)

``xnext`` is ``f(x, u)`` (nx,) and ``cost`` is ``ℓ(x, u)``. For a cost that is a weighted residual,
``Lxx, Lxu, Luu`` are the Gauss-Newton terms ``Rᵀ W R``.

A *terminal* model is an action model whose control is ignored: either ``nu == 0``, or an
integrated model with ``dt = 0`` evaluated at ``u = 0``; solvers use only ``cost, Lx, Lxx`` there.

Numeric protocol (every model, symbolic or not): ``calc(x, u) -> (xnext, cost)`` and
``calc_diff(x, u) -> ActionData`` on NumPy arrays. Both accept an optional ``data`` created by
:meth:`create_data`, into which the results are written in place; ``calc_diff`` computes everything
from ``(x, u)`` itself and never relies on state left elsewhere.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from .._validation import as_vector
from ..states import StateAbstract


@dataclass
class ActionData:
    """Mutable buffers of one node, sized from the model (see the module docstring for the maths)."""

    nx: int
    ndx: int
    nu: int
    xnext: np.ndarray = field(init=False)
    cost: float = field(init=False, default=0.0)
    Fx: np.ndarray = field(init=False)
    Fu: np.ndarray = field(init=False)
    Lx: np.ndarray = field(init=False)
    Lu: np.ndarray = field(init=False)
    Lxx: np.ndarray = field(init=False)
    Lxu: np.ndarray = field(init=False)
    Luu: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        nx, ndx, nu = self.nx, self.ndx, self.nu
        self.xnext = np.zeros(nx)
        self.Fx, self.Fu = np.zeros((ndx, ndx)), np.zeros((ndx, nu))
        self.Lx, self.Lu = np.zeros(ndx), np.zeros(nu)
        self.Lxx, self.Lxu, self.Luu = np.zeros((ndx, ndx)), np.zeros((ndx, nu)), np.zeros((nu, nu))


class ActionModelAbstract(ABC):
    """Base class of action models: a state space, a control size and the numeric protocol."""

    state: StateAbstract
    nu: int
    name: str = "action"

    @property
    def nx(self) -> int:
        return self.state.nx

    @property
    def ndx(self) -> int:
        return self.state.ndx

    def create_data(self) -> ActionData:
        """A fresh :class:`ActionData` sized for this model."""
        return ActionData(self.nx, self.ndx, self.nu)

    def _check_xu(self, x: np.ndarray, u: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        x = as_vector(x, "x", size=self.nx, finite=False)
        u = np.zeros(self.nu) if u is None else as_vector(u, "u", size=self.nu, finite=False)
        return x, u

    @abstractmethod
    def calc(
        self, x: np.ndarray, u: np.ndarray | None = None, data: ActionData | None = None
    ) -> tuple[np.ndarray, float]:
        """Next state (nx,) and cost at ``(x, u)``; ``u=None`` means zero control (terminal use)."""

    @abstractmethod
    def calc_diff(
        self, x: np.ndarray, u: np.ndarray | None = None, data: ActionData | None = None
    ) -> ActionData:
        """All of ``xnext, cost, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu`` at ``(x, u)``."""
