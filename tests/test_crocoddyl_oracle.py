"""Crocoddyl 3.2.1 as oracle: the same OCP declared in crocas and in crocoddyl gives the same
iterates, cost, iteration count and gains, for DDP and FDDP, from the same warm starts."""

from __future__ import annotations

import crocoddyl
import numpy as np
import pytest
from oracle import crocoddyl_problem

from crocas import models, ocp

SOLVERS = {"ddp": (ocp.SolverDDP, crocoddyl.SolverDDP), "fddp": (ocp.SolverFDDP, crocoddyl.SolverFDDP)}


def warm_start(kind, problem, rng):
    T, nx, nu = problem.T, problem.nx, problem.nu
    if kind == "default":
        return None, None, False
    if kind == "random_infeasible":
        return list(rng.uniform(-1, 1, (T + 1, nx))), list(rng.uniform(-1, 1, (T, nu))), False
    us = list(0.1 * rng.standard_normal((T, nu)))
    return problem.rollout(us), us, True


def compare(problem, cproblem, solver, warm, maxiter=200, rng_seed=0, codegen=None):
    ours_cls, theirs_cls = SOLVERS[solver]
    xs, us, feasible = warm_start(warm, problem, np.random.default_rng(rng_seed))
    ours, theirs = ours_cls(problem, codegen=codegen), theirs_cls(cproblem)
    res = ours.solve(xs, us, maxiter=maxiter, is_feasible=feasible)
    ok = theirs.solve([] if xs is None else xs, [] if us is None else us, maxiter, feasible)
    assert res.converged == ok
    assert res.iterations == theirs.iter
    assert res.cost == pytest.approx(theirs.cost, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(res.xs, np.array(theirs.xs), atol=1e-8)
    np.testing.assert_allclose(res.us, np.array(theirs.us), atol=1e-8)
    # intermediate quantities of the last backward pass
    np.testing.assert_allclose(np.array(ours.k), np.array(theirs.k), atol=1e-7)
    np.testing.assert_allclose(np.array(ours.K), np.array(theirs.K), atol=1e-7)
    np.testing.assert_allclose(np.array(ours.Vx), np.array(theirs.Vx), atol=1e-7)
    np.testing.assert_allclose(np.array(ours.Vxx), np.array(theirs.Vxx), atol=1e-7)
    for q in ("Qx", "Qu", "Qxx", "Qxu", "Quu"):
        np.testing.assert_allclose(np.array(getattr(ours, q)), np.array(getattr(theirs, q)), atol=1e-7, err_msg=q)
    assert ours.stop == pytest.approx(theirs.stop, rel=1e-6, abs=1e-12)
    return res


@pytest.mark.parametrize("T", [20, 200])
@pytest.mark.parametrize("solver", ["ddp", "fddp"])
@pytest.mark.parametrize("warm", ["default", "random_infeasible", "feasible_rollout"])
def test_unicycle_matches_crocoddyl(T, solver, warm, codegen):
    x0 = np.array([-1.0, -1.0, 1.0])
    problem = ocp.ShootingProblem(x0, [models.unicycle()] * T, models.unicycle(terminal=True))
    cproblem = crocoddyl.ShootingProblem(x0, [crocoddyl.ActionModelUnicycle()] * T, crocoddyl.ActionModelUnicycle())
    res = compare(problem, cproblem, solver, warm, rng_seed=T, codegen=codegen)
    assert res.converged


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("solver", ["ddp", "fddp"])
@pytest.mark.parametrize("warm", ["default", "random_infeasible"])
def test_random_lqr_matches_crocoddyl(seed, solver, warm, codegen):
    rng = np.random.default_rng(seed)
    nx, nu, T = int(rng.integers(2, 8)), int(rng.integers(1, 5)), 30
    d = models.random_lqr(nx, nu, rng)
    x0 = rng.standard_normal(nx)
    problem = ocp.ShootingProblem(x0, [models.lqr(d)] * T, models.lqr(d, terminal=True))
    c = crocoddyl.ActionModelLQR(d.A, d.B, d.Q, d.R, d.N, d.f, d.q, d.r)
    cproblem = crocoddyl.ShootingProblem(x0, [c] * T, c)
    res = compare(problem, cproblem, solver, warm, rng_seed=seed, codegen=codegen)
    assert res.converged and res.iterations <= 2


@pytest.mark.parametrize("solver", ["ddp", "fddp"])
def test_nonlinear_cartpole_matches_crocoddyl_solver_on_wrapped_models(solver):
    """Crocoddyl's C++ solvers running on crocas' cart-pole (numeric protocol) give the same iterates."""
    problem = models.cartpole_problem(T=60)
    us = [np.zeros(1)] * problem.T
    xs = problem.rollout(us)
    ours_cls, theirs_cls = SOLVERS[solver]
    ours, theirs = ours_cls(problem), theirs_cls(crocoddyl_problem(problem))
    res = ours.solve(xs, us, maxiter=25, is_feasible=True)
    theirs.solve(xs, us, 25, True)
    assert res.iterations == theirs.iter
    assert res.cost == pytest.approx(theirs.cost, rel=1e-9)
    np.testing.assert_allclose(res.xs, np.array(theirs.xs), atol=1e-8)
    np.testing.assert_allclose(res.us, np.array(theirs.us), atol=1e-8)
