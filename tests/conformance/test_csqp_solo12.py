"""mim-solvers' ``examples/solo12.py`` (the CoM on a circle, the exact friction cone ``μF_z − ‖F_t‖ ≥ 0`` of the four
feet, N = 40 instead of its 250) re-declared in crocas and solved by both CSQPs with the example's options (merit line
search with the multipliers' norm, QP tolerances 1e-6): the same iterates. In the conformance suite because the
Solo12 contact kernels take about a minute to compile cold (it runs in ``make test`` too)."""

from __future__ import annotations

import numpy as np
import pytest
from csqp_oracle import MU, SOLO_FEET, SOLO_OPTIONS, crocas_solo12, mim_solo12, solo12_warm_start   # (crocoddyl before mim_solvers)

import mim_solvers

from crocas import ocp


@pytest.mark.parametrize("mu", [MU, 0.45], ids=["mu=0.8 (the example: the cones do not bind)", "mu=0.45 (they bind)"])
def test_csqp_reproduces_mim_solvers_on_solo12_with_friction_cones(mu):
    pm, pc = mim_solo12(mu=mu), crocas_solo12(mu=mu)
    xs, us = solo12_warm_start(pc)
    np.testing.assert_allclose(np.array(pm.quasiStatic([pm.x0] * pm.T)), np.array(us), atol=1e-10)
    options = dict(SOLO_OPTIONS)
    s = ocp.SolverCSQP(pc, termination_tol=options.pop("termination_tolerance"), **options)
    for maxiter in (1, 3, 50):
        m = mim_solvers.SolverCSQP(pm)
        for k, v in SOLO_OPTIONS.items():
            setattr(m, k, v)
        m.solve(xs, us, maxiter)
        s.reset_duals()
        r = s.solve(xs, us, maxiter)
        assert (s.iter, s.qp_iters) == (m.iter, int(m.qp_iters)), maxiter
        np.testing.assert_allclose(s.KKT, m.KKT, rtol=1e-5, atol=1e-9)   # (near convergence: round-off of ~1e-10)
        np.testing.assert_allclose(np.array(s.xs), np.array(m.xs), atol=1e-8)
    assert r.converged
    # every foot's force in the cone: the margins are the first rows of each running node
    margins = np.array([s.constraints.outputs["g"][:4, t] for t in range(pc.T)])
    assert margins.min() >= -1e-6
    y = np.array(s.multipliers[:-1])                      # (T, 4): ≤ 0 (lower bounds), non-zero only on the cone
    assert y.max() <= 1e-9 and np.abs(y[margins > 1e-3]).max(initial=0.0) < 1e-6
    assert (margins.min() < 1e-5 and y.min() < -1e-7) == (mu < MU)   # the tighter cone binds, the example's does not
    dyn = pc.running_models[0].differential.dynamics
    f = np.array([[dyn.forces(x, u)[foot] for foot in SOLO_FEET] for x, u in zip(r.xs[:-1], r.us)])   # (T, 4, 3)
    np.testing.assert_allclose(mu * f[..., 2] - np.linalg.norm(f[..., :2], axis=-1), margins, atol=1e-6)
