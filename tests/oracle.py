"""Crocoddyl as an oracle: any crocas action model wrapped as a ``crocoddyl.ActionModelAbstract``.

The wrapper only forwards crocas' numeric protocol; the *solver* that runs on it is Crocoddyl's own
C++ DDP/FDDP, so comparing iterates checks crocas' solvers against an independent implementation.
"""

from __future__ import annotations

import casadi as ca
import crocoddyl
import numpy as np


def crocoddyl_state(state):
    """Crocoddyl's state for a crocas state: ``StateMultibody`` on the same Pinocchio model for a
    multibody state (so Crocoddyl's solver integrates and differences on the manifold), else a vector."""
    from crocas import models

    if isinstance(state, models.StateMultibody):
        return crocoddyl.StateMultibody(state.robot.model)
    return crocoddyl.StateVector(state.nx)


class CrocoddylAction(crocoddyl.ActionModelAbstract):
    def __init__(self, model):
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl_state(model.state), model.nu, 1)
        self.model = model

    def calc(self, data, x, u=None):
        xnext, cost = self.model.calc(x, None if u is None or self.model.nu == 0 else u)
        data.xnext[:] = xnext
        data.cost = cost

    def calcDiff(self, data, x, u=None):
        d = self.model.calc_diff(x, None if u is None or self.model.nu == 0 else u)
        keys = ("Fx", "Lx", "Lxx") + (("Fu", "Lu", "Luu", "Lxu") if self.model.nu > 0 and u is not None else ())
        for key in keys:
            target = getattr(data, key)
            target[:] = getattr(d, key).reshape(target.shape)


def crocoddyl_problem(problem):
    """The same OCP as a ``crocoddyl.ShootingProblem`` built from wrapped crocas models."""
    cache = {}
    running = [cache.setdefault(id(m), CrocoddylAction(m)) for m in problem.running_models]
    return crocoddyl.ShootingProblem(np.array(problem.x0), running, CrocoddylAction(problem.terminal_model))


def manifold_fd(model, x, u, h=1e-6):
    """Fx, Fu by central differences on the manifold: (f(x⊕hε) ⊖ f(x⊕−hε)) / 2h."""
    st = model.state
    xs_, dx_, x1_ = ca.SX.sym("x", st.nx), ca.SX.sym("d", st.ndx), ca.SX.sym("y", st.nx)
    integ = ca.Function("i", [xs_, dx_], [st.integrate(xs_, dx_)])
    diff = ca.Function("d", [xs_, x1_], [st.difference(xs_, x1_)])
    f0 = model.calc(x, u)[0]
    Fx = np.zeros((st.ndx, st.ndx))
    Lx = np.zeros(st.ndx)
    for i in range(st.ndx):
        e = np.zeros(st.ndx)
        e[i] = h
        xp, xm = np.asarray(integ(x, e)).ravel(), np.asarray(integ(x, -e)).ravel()
        Fx[:, i] = (np.asarray(diff(f0, model.calc(xp, u)[0])).ravel() - np.asarray(diff(f0, model.calc(xm, u)[0])).ravel()) / (2 * h)
        Lx[i] = (model.calc(xp, u)[1] - model.calc(xm, u)[1]) / (2 * h)
    Fu = np.zeros((st.ndx, model.nu))
    for i in range(model.nu):
        e = np.zeros(model.nu)
        e[i] = h
        Fu[:, i] = (np.asarray(diff(f0, model.calc(x, u + e)[0])).ravel() - np.asarray(diff(f0, model.calc(x, u - e)[0])).ravel()) / (2 * h)
    return Fx, Fu, Lx
