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
