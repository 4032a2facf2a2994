"""Contact-force residuals: a contact's force (or an impulse) against a target, and friction / wrench cones on it.
They read the forces of the node's own contact (or impulse) dynamics, which they name (``residual.dynamics``)."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .... import ocp
from ....ocp.parameters import Parameter, target_parameter
from ..cones import FrictionCone, WrenchCone
from ..contacts import ForceSource


def _force_source(dynamics, contact: str, what: str):
    """The contact (or impulse) called ``contact`` of ``dynamics`` (a ContactFwdDynamics or an ImpulseDynamics)."""
    if not isinstance(dynamics, ForceSource):   # what ContactFwdDynamics and ImpulseDynamics are
        raise ValueError(f"dynamics: expected a ContactFwdDynamics or an ImpulseDynamics for {what}, got {type(dynamics).__name__}")
    table = dynamics.constraints
    if contact not in table:
        raise ValueError(f"contact: {dynamics!r} has no contact called {contact!r}, expected one of {list(table)}")
    return table[contact]


class _ForceResidual(ocp.ResidualAbstract):
    def __init__(self, dynamics, contact: str, what: str):
        self.constraint = _force_source(dynamics, contact, what)
        self.dynamics, self.contact = dynamics, contact
        self.nx, self.nu = dynamics.state.nx, dynamics.nu

    def _force(self, x, u):
        return self.dynamics.force(x, u, self.contact)


class ContactForce(_ForceResidual):
    r"""``r = λ − λ*`` (nc,): the force (3D) or wrench (6D) of ``contact`` minus a target (a Parameter
    ``"<cost>.target"`` unless given), in the contact's reference. ``dynamics`` is the node's
    :class:`~crocas.models.ContactFwdDynamics` or :class:`~crocas.models.ImpulseDynamics` (then the
    impulse). Crocoddyl: ``ResidualModelContactForce(state, id, fref, nc, nu)``."""

    def __init__(self, dynamics, contact: str, target: Sequence[float] | np.ndarray | Parameter | None = None):
        super().__init__(dynamics, contact, "ContactForce")
        nc = self.constraint.nc
        self.nr = nc
        self.target = target_parameter(np.zeros(nc) if target is None else target, "target", (nc, 1))
        self.parameters = (self.target,)

    def expr(self, x, u):
        return self._force(x, u) - self.target.sym


class ContactFrictionCone(_ForceResidual):
    r"""``r = A λ`` (nf + 1,) for a 3D contact's force and a :class:`~crocas.models.FrictionCone`
    ``cone`` (activate with ``ocp.QuadraticBarrier(cone.lb, cone.ub)``). Crocoddyl:
    ``ResidualModelContactFrictionCone(state, id, cone, nu)``."""

    def __init__(self, dynamics, contact: str, cone):
        super().__init__(dynamics, contact, "ContactFrictionCone")
        if not isinstance(cone, FrictionCone):
            raise ValueError(f"cone: expected a crocas.models.FrictionCone, got {type(cone).__name__}")
        if self.constraint.nc != 3:
            raise ValueError(f"contact: a friction cone needs a 3D contact, {contact!r} has nc = {self.constraint.nc} (use ContactWrenchCone)")
        self.cone, self.nr = cone, cone.nr

    def expr(self, x, u):
        return ca.mtimes(ca.DM(self.cone.A), self._force(x, u))


class ContactWrenchCone(_ForceResidual):
    r"""``r = A w`` (nf + 13,) for a 6D contact's wrench and a :class:`~crocas.models.WrenchCone`
    ``cone``. Crocoddyl: ``ResidualModelContactWrenchCone(state, id, cone, nu)``."""

    def __init__(self, dynamics, contact: str, cone):
        super().__init__(dynamics, contact, "ContactWrenchCone")
        if not isinstance(cone, WrenchCone):
            raise ValueError(f"cone: expected a crocas.models.WrenchCone, got {type(cone).__name__}")
        if self.constraint.nc != 6:
            raise ValueError(f"contact: a wrench cone needs a 6D contact, {contact!r} has nc = {self.constraint.nc}")
        self.cone, self.nr = cone, cone.nr

    def expr(self, x, u):
        return ca.mtimes(ca.DM(self.cone.A), self._force(x, u))


class ContactFrictionConeMargin(_ForceResidual):
    r"""``r = μ λ_z − √(λ_x² + λ_y²)`` (1,): the margin of the exact (second-order) friction cone of a 3D contact's
    force, in the contact's reference — ≥ 0 inside the cone; constrain it with ``lb = 0`` (mim-solvers' Solo12
    example writes it as a Python residual). Not differentiable where the tangential force is exactly zero (its
    Jacobian is not finite there: a solver then reports ``NON_FINITE``); the linearised :class:`ContactFrictionCone`
    has no such point."""

    def __init__(self, dynamics, contact: str, mu: float):
        super().__init__(dynamics, contact, "ContactFrictionConeMargin")
        if self.constraint.nc != 3:
            raise ValueError(f"contact: the cone margin needs a 3D contact, {contact!r} has nc = {self.constraint.nc}")
        mu = float(mu)
        if not (np.isfinite(mu) and mu > 0):
            raise ValueError(f"mu: expected a friction coefficient > 0, got {mu!r}")
        self.mu, self.nr = mu, 1

    def expr(self, x, u):
        f = self._force(x, u)
        return self.mu * f[2] - ca.sqrt(f[0] ** 2 + f[1] ** 2)
