"""crocas vs Crocoddyl 3.2.1 from random starts over the whole joint range of four arms.

The same reaching OCP (``models.reaching_problem``) on panda, ur5, kinova (continuous joints) and
talos_arm, each start drawn uniformly over the joint ranges at rest and warm-started by gravity
compensation, solved by crocas (code-generated kernels) and by Crocoddyl's own models and solvers.
For every start: the same status; when both converge, the same iteration count and cost to 1e-6
(or, for at most one start in ten, the same optimum to 1e-8 reached a few iterations apart — see
``arms.classify``); where both fail, any failure status. A start where only one converges is a
failure of the test unless crocas disagrees with itself there once only the round-off changes
(``arms.roundoff_sensitive``: compiled vs interpreted kernels). And never an absurd result
(non-finite, or 1e6 × the warm start's cost) from crocas.

``make test`` runs a seeded subset (20 starts per arm and solver); ``make conformance`` runs the
whole sweep (100 panda starts, 50 for each other arm) — ``benchmarks/robustness.py`` tabulates it.
"""

from __future__ import annotations

import os

import pytest
from arms import ARMS, classify, roundoff_sensitive, solve_both, starts

FULL = os.environ.get("CROCAS_CONFORMANCE") == "full"
COUNTS = {"panda": 100, "ur5": 50, "kinova": 50, "talos_arm": 50} if FULL else dict.fromkeys(ARMS, 20)


@pytest.mark.parametrize("solver", ["fddp", "ddp"])
@pytest.mark.parametrize("robot", sorted(ARMS))
def test_random_starts_agree_with_crocoddyl(robot, solver):
    rows = [solve_both(robot, solver, x0) for x0 in starts(robot, COUNTS[robot])]
    absurd = [i for i, r in enumerate(rows) if r["crocas"]["absurd"]]
    assert not absurd, f"absurd crocas results at starts {absurd}: {[rows[i]['crocas'] for i in absurd]}"
    kinds = [classify(r) for r in rows]
    # a disagreement counts against crocas unless crocas disagrees with itself there (round-off decides)
    differ = [(i, r["crocas"], r["crocoddyl"]) for i, (r, k) in enumerate(zip(rows, kinds))
              if k == "disagree" and not roundoff_sensitive(r)]
    assert not differ, f"{len(differ)} of {len(rows)} starts disagree with Crocoddyl: {differ}"
    tails = [(i, r["crocas"]["iterations"], r["crocoddyl"]["iterations"]) for i, (r, k) in enumerate(zip(rows, kinds)) if k == "tail"]
    # the same optimum, stopped a few iterations apart by round-off in the convergence tail: allowed
    # for at most one start in ten (reported), never for a different status or optimum
    assert len(tails) <= len(rows) // 10, f"too many convergence-tail iteration differences (start, ours, theirs): {tails}"


def test_sensitivities_from_random_starts_equal_central_differences_of_resolves():
    """Solution sensitivities (compiled, the default) on starts drawn over kinova's whole joint range (continuous
    joints: ``nx = 15``, ``ndx = 12``), T = 40: where FDDP converges, ``∂(xs, us)/∂target`` and ``∂(xs, us)/∂x0`` (the
    tangent directions) equal central differences of re-solves warm-started at the solution (h = 1e-4, th_stop
    1e-24; the difference's own truncation error is ~1e-8 relative here, ~1e-5 at h = 1e-3); where it stops at its
    iteration limit, the sensitivities are refused, naming the status."""
    import casadi as ca
    import numpy as np
    from arms import DT, robot_of

    from crocas import models, ocp
    from crocas.ocp.sensitivities import SensitivityError

    arm, robot = ARMS["kinova"], robot_of("kinova")
    problem = models.reaching_problem(robot, arm.frame, arm.target, T=40, dt=DT)
    solver = ocp.SolverFDDP(problem, th_stop=1e-24)
    state = problem.state
    x, d = ca.SX.sym("x", state.nx), ca.SX.sym("d", state.ndx)
    integrate = ca.Function("integrate", [x, d], [state.integrate(x, d)])
    target, h, converged = np.array(arm.target), 1e-4, 0
    for x0 in starts("kinova", 4, seed=11):
        problem.x0 = x0
        res = solver.solve(*models.gravity_compensation(problem), maxiter=500)
        if res.status != ocp.SolverStatus.CONVERGED:
            with pytest.raises(SensitivityError, match=f"status: the solve ended with {res.status.name}"):
                solver.sensitivities()
            continue
        converged += 1
        S = solver.sensitivities()
        warm = (list(res.xs), list(res.us))

        def resolve(x0_, target_):
            problem.x0 = x0_
            problem.set_parameter("reach.target", target_)
            r = solver.solve(*warm, maxiter=500)
            assert r.status == ocp.SolverStatus.CONVERGED
            return np.array(r.xs), np.array(r.us)

        for wrt, shifted in (("x0", lambda e: (np.asarray(integrate(x0, e)).ravel(), target)),
                             ("reach.target", lambda e: (x0, target + e))):
            J = S.jacobian(wrt, coordinates=True)
            for j in range(J.xs.shape[-1]):
                e = np.zeros(J.xs.shape[-1])
                e[j] = h
                (xp, up), (xm, um) = resolve(*shifted(e)), resolve(*shifted(-e))
                scale = max(np.abs(J.xs[..., j]).max(), np.abs(J.us[..., j]).max())
                np.testing.assert_allclose((xp - xm) / (2 * h), J.xs[..., j], rtol=0, atol=1e-6 * scale, err_msg=f"{wrt}[{j}]")
                np.testing.assert_allclose((up - um) / (2 * h), J.us[..., j], rtol=0, atol=1e-6 * scale, err_msg=f"{wrt}[{j}]")
        problem.set_parameter("reach.target", target)
    assert converged >= 2, f"only {converged} of 4 starts converged"
