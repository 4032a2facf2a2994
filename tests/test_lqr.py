"""LQR: DDP reaches the optimum of the equality-constrained QP in one step (closed-form reference)."""

from __future__ import annotations

import numpy as np
import pytest

from crocas import models, ocp


def qp_solution(d, x0, T):
    """Solve min Σ ℓ(xₜ,uₜ) + ℓ_T(x_T) s.t. x_{t+1} = A xₜ + B uₜ + f as one KKT system (NumPy)."""
    nx, nu = d.nx, d.nu
    nz = T * nu + T * nx  # z = (u_0..u_{T-1}, x_1..x_T)
    Hm, g = np.zeros((nz, nz)), np.zeros(nz)
    ui = lambda t: slice(t * nu, (t + 1) * nu)  # noqa: E731
    xi = lambda t: slice(T * nu + (t - 1) * nx, T * nu + t * nx)  # noqa: E731 (t = 1..T)
    for t in range(T):
        Hm[ui(t), ui(t)] += d.R
        g[ui(t)] += d.r
        if t == 0:
            g[ui(0)] += d.N.T @ x0
        else:
            Hm[xi(t), xi(t)] += d.Q
            Hm[xi(t), ui(t)] += d.N
            Hm[ui(t), xi(t)] += d.N.T
            g[xi(t)] += d.q
    Hm[xi(T), xi(T)] += d.Q
    g[xi(T)] += d.q
    Aeq, beq = np.zeros((T * nx, nz)), np.zeros(T * nx)
    for t in range(T):
        rows = slice(t * nx, (t + 1) * nx)
        Aeq[rows, xi(t + 1)] = np.eye(nx)
        Aeq[rows, ui(t)] = -d.B
        if t == 0:
            beq[rows] = d.A @ x0 + d.f
        else:
            Aeq[rows, xi(t)] = -d.A
            beq[rows] = d.f
    K = np.block([[Hm, Aeq.T], [Aeq, np.zeros((T * nx, T * nx))]])
    sol = np.linalg.solve(K, np.concatenate([-g, beq]))[:nz]
    us = sol[: T * nu].reshape(T, nu)
    xs = np.vstack([x0, sol[T * nu :].reshape(T, nx)])
    return xs, us


@pytest.mark.parametrize("solver_cls", [ocp.SolverDDP, ocp.SolverFDDP])
@pytest.mark.parametrize("seed", [3, 4])
def test_ddp_solves_lqr_in_one_step(solver_cls, seed, codegen):
    rng = np.random.default_rng(seed)
    d = models.random_lqr(5, 3, rng)
    x0, T = rng.standard_normal(5), 25
    problem = ocp.ShootingProblem(x0, [models.lqr(d)] * T, models.lqr(d, terminal=True))
    xs_ref, us_ref = qp_solution(d, x0, T)
    solver = solver_cls(problem, codegen=codegen)
    one = solver.solve(maxiter=1)
    np.testing.assert_allclose(one.xs, xs_ref, atol=1e-9)
    np.testing.assert_allclose(one.us, us_ref, atol=1e-9)
    assert solver.steplength == 1.0
    full = solver.solve(maxiter=10)
    assert full.converged and full.iterations == 1
    np.testing.assert_allclose(full.us, us_ref, atol=1e-9)
    # the solver's final cost is the QP optimum's cost
    assert problem.calc(xs_ref, us_ref) == pytest.approx(full.cost, rel=1e-10)


def test_value_gradient_equals_sensitivity_of_optimal_cost(codegen):
    rng = np.random.default_rng(7)
    d = models.random_lqr(3, 2, rng)
    x0, T = rng.standard_normal(3), 15

    def optimal_cost(x):
        xs, us = qp_solution(d, x, T)
        p = ocp.ShootingProblem(x, [models.lqr(d)] * T, models.lqr(d, terminal=True))
        return p.calc(xs, us)

    problem = ocp.ShootingProblem(x0, [models.lqr(d)] * T, models.lqr(d, terminal=True))
    solver = ocp.SolverDDP(problem, codegen=codegen)
    solver.solve(maxiter=10)
    grad = np.array([(optimal_cost(x0 + e) - optimal_cost(x0 - e)) / 2e-6 for e in 1e-6 * np.eye(3)])
    np.testing.assert_allclose(solver.Vx[0], grad, rtol=1e-5, atol=1e-6)


def numpy_riccati(d, T):
    """Finite-horizon discrete Riccati recursion with cross term N and affine terms (f, q, r):
    returns the gains of u = −(K x + k) and the value V(x) = ½xᵀPx + pᵀx + const at each node."""
    P, p = d.Q.copy(), d.q.copy()
    Ks, ks, Ps, ps = [], [], [P], [p]
    for _ in range(T):
        Qxx = d.Q + d.A.T @ P @ d.A
        Quu = d.R + d.B.T @ P @ d.B
        Qxu = d.N + d.A.T @ P @ d.B
        Qx = d.q + d.A.T @ (P @ d.f + p)
        Qu = d.r + d.B.T @ (P @ d.f + p)
        K = np.linalg.solve(Quu, Qxu.T)
        k = np.linalg.solve(Quu, Qu)
        P = Qxx - Qxu @ K
        P = 0.5 * (P + P.T)
        p = Qx - K.T @ Qu
        Ks.insert(0, K)
        ks.insert(0, k)
        Ps.insert(0, P)
        ps.insert(0, p)
    return Ks, ks, Ps, ps


def test_feedback_gains_and_value_match_numpy_riccati(codegen):
    rng = np.random.default_rng(11)
    d = models.random_lqr(4, 2, rng)
    x0, T = rng.standard_normal(4), 20
    problem = ocp.ShootingProblem(x0, [models.lqr(d)] * T, models.lqr(d, terminal=True))
    solver = ocp.SolverDDP(problem, codegen=codegen)
    res = solver.solve(maxiter=10)
    assert res.converged
    Ks, ks, Ps, ps = numpy_riccati(d, T)
    # crocas' K is the gain of the deviation from the current iterate (Crocoddyl's convention)
    np.testing.assert_allclose(np.array(solver.K), np.array(Ks), atol=1e-6)
    # at the optimum the feed-forward step vanishes and Vx(xs) = P xs + p
    np.testing.assert_allclose(np.array(solver.k), 0.0, atol=1e-8)
    for t in range(T + 1):
        np.testing.assert_allclose(solver.Vx[t], Ps[t] @ res.xs[t] + ps[t], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(solver.Vxx[t], Ps[t], rtol=1e-6, atol=1e-6)
    # and the optimal controls are the Riccati feedback law
    for t in range(T):
        np.testing.assert_allclose(res.us[t], -(Ks[t] @ res.xs[t] + ks[t]), atol=1e-7)
