"""State spaces: the manifold on which x lives and its tangent space (``nx`` vs ``ndx``)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca
import numpy as np


class StateAbstract(ABC):
    r"""A state manifold with ``integrate`` and ``difference`` (Crocoddyl's ``diff``).

    ``nx`` is the size of a point ``x``, ``ndx`` the size of a tangent vector ``dx``.
    ``integrate(x, dx) = x ⊕ dx`` and ``difference(x0, x1) = x1 ⊖ x0`` are CasADi expressions,
    so dynamics Jacobians ``Fx`` are taken in the tangent space:
    ``Fx = ∂/∂δx [ difference(f(x, u), f(x ⊕ δx, u)) ]`` at ``δx = 0``.

    ``is_vector`` is True when the manifold is ℝⁿ (``integrate`` is ``x + dx``); then tangent
    derivatives are plain partial derivatives and the symbolic machinery takes a shortcut.
    """

    nx: int
    ndx: int
    is_vector: bool = False

    @abstractmethod
    def integrate(self, x: ca.SX, dx: ca.SX) -> ca.SX:
        """``x ⊕ dx`` (size nx)."""

    @abstractmethod
    def difference(self, x0: ca.SX, x1: ca.SX) -> ca.SX:
        """``x1 ⊖ x0`` (size ndx), Crocoddyl's ``diff(x0, x1)``."""

    def manifold_residual(self, x: ca.SX) -> ca.SX:
        """``c(x)`` (nx − ndx,): zero exactly when the coordinates ``x ∈ ℝⁿˣ`` are a point of the manifold (unit
        quaternions, unit (cos, sin) pairs). A transcription in coordinates (``SolverIpopt``) imposes ``c = 0`` at
        every node — the tangent defects ``x′ ⊖ f(x, u)`` leave those nx − ndx directions free. Vector spaces: none;
        a state with ``nx > ndx`` must say (NotImplementedError otherwise)."""
        if self.nx == self.ndx:
            return ca.SX(0, 1)
        raise NotImplementedError(f"{type(self).__name__}: nx = {self.nx} > ndx = {self.ndx} but no manifold_residual "
                                  "(the equalities that make coordinates a point of the state manifold)")

    def zero(self) -> np.ndarray:
        """The neutral element (shape (nx,))."""
        return np.zeros(self.nx)

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds on the tangent residual ``difference(0, x)`` (default: none)."""
        return -np.inf * np.ones(self.ndx), np.inf * np.ones(self.ndx)

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.__dict__ == other.__dict__

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.nx, self.ndx))
