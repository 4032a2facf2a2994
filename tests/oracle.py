"""Crocoddyl as an oracle: any crocas action model wrapped as a ``crocoddyl.ActionModelAbstract``.

The wrapper only forwards crocas' numeric protocol; the *solver* that runs on it is Crocoddyl's own
C++ DDP/FDDP, so comparing iterates checks crocas' solvers against an independent implementation.
"""

from __future__ import annotations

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
