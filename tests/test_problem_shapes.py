"""Problem shapes: running models with different control sizes (nu = 0 mid-horizon) and different
model families in one problem, against a closed-form KKT solution and Crocoddyl's solvers."""

from __future__ import annotations

import casadi as ca
import crocoddyl
import numpy as np
import pytest

from crocas import models, ocp

from oracle import crocoddyl_problem


def lq_nodes(rng, nx=4, nus=(2, 2, 2, 0, 0, 2, 1, 2, 2, 2)):
    """One LQ node per entry of ``nus``: x' = A x + B_t u + f, ℓ = ½xᵀQx + ½uᵀR_t u + qᵀx (nu = 0: no control)."""
    d = models.random_lqr(nx, 2, rng)
    nodes = []
    for n in nus:
        B = d.B[:, :n]
        R = d.R[:n, :n]
        nodes.append((B, R))
    return d, nodes


def lq_model(d, B, R, name):
    x, u = ca.SX.sym("x", d.nx), ca.SX.sym("u", B.shape[1])
    cost = 0.5 * ca.dot(x, ca.mtimes(ca.DM(d.Q), x)) + ca.dot(ca.DM(d.q), x)
    if B.shape[1]:
        cost += 0.5 * ca.dot(u, ca.mtimes(ca.DM(R), u))
    xnext = ca.mtimes(ca.DM(d.A), x) + (ca.mtimes(ca.DM(B), u) if B.shape[1] else 0) + ca.DM(d.f)
    return ocp.ActionModel(x, u, next_state=xnext, cost=cost, name=name)


def kkt_solution(d, nodes, x0):
    """min Σ ℓₜ + ½x_TᵀQx_T + qᵀx_T s.t. the dynamics, as one KKT system over (u_0..u_{T-1}, x_1..x_T)."""
    T, nx = len(nodes), d.nx
    nus = [B.shape[1] for B, _ in nodes]
    uoff = np.cumsum([0] + nus)
    nU = uoff[-1]
    nz = nU + T * nx
    H, g = np.zeros((nz, nz)), np.zeros(nz)
    xi = lambda t: slice(nU + (t - 1) * nx, nU + t * nx)  # noqa: E731 (t = 1..T)
    for t, (B, R) in enumerate(nodes):
        us = slice(uoff[t], uoff[t + 1])
        H[us, us] += R
        if t > 0:
            H[xi(t), xi(t)] += d.Q
            g[xi(t)] += d.q
    H[xi(T), xi(T)] += d.Q
    g[xi(T)] += d.q
    Aeq, beq = np.zeros((T * nx, nz)), np.zeros(T * nx)
    for t, (B, _) in enumerate(nodes):
        rows = slice(t * nx, (t + 1) * nx)
        Aeq[rows, xi(t + 1)] = np.eye(nx)
        Aeq[rows, uoff[t]:uoff[t + 1]] = -B
        beq[rows] = d.f + (d.A @ x0 if t == 0 else 0)
        if t > 0:
            Aeq[rows, xi(t)] = -d.A
    K = np.block([[H, Aeq.T], [Aeq, np.zeros((T * nx, T * nx))]])
    z = np.linalg.solve(K, np.concatenate([-g, beq]))[:nz]
    us = [z[uoff[t]:uoff[t + 1]] for t in range(T)]
    xs = np.vstack([x0, z[nU:].reshape(T, nx)])
    return xs, us


@pytest.mark.parametrize("solver", [ocp.SolverDDP, ocp.SolverFDDP, ocp.SolverBoxFDDP])
def test_nu_zero_nodes_mid_horizon_match_the_kkt_solution(solver):
    rng = np.random.default_rng(7)
    d, nodes = lq_nodes(rng)
    models_ = [lq_model(d, B, R, f"lq{B.shape[1]}") for B, R in nodes]
    x, u0 = ca.SX.sym("x", d.nx), ca.SX.sym("u", 0)
    terminal = ocp.ActionModel(x, u0, next_state=x, cost=0.5 * ca.dot(x, ca.mtimes(ca.DM(d.Q), x)) + ca.dot(ca.DM(d.q), x))
    x0 = rng.normal(size=d.nx)
    problem = ocp.ShootingProblem(x0, models_, terminal)
    assert problem.nus == (2, 2, 2, 0, 0, 2, 1, 2, 2, 2) and problem.nu == 2 and not problem.uniform_nu
    res = solver(problem).solve(maxiter=10)
    xs, us = kkt_solution(d, nodes, x0)
    assert res.converged
    np.testing.assert_allclose(res.xs, xs, rtol=0, atol=1e-9)
    assert [u.size for u in res.us] == list(problem.nus)
    for a, b in zip(res.us, us):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    ipopt = ocp.SolverIpopt(problem).solve()
    np.testing.assert_allclose(ipopt.xs, xs, rtol=0, atol=1e-7)
    for a, b in zip(ipopt.us, us):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-7)


class Coast(ocp.NumericActionModel):
    """The unicycle coasting (no control, nu = 0) for one step, written numerically (NumPy)."""

    def __init__(self, dt=0.1, v=0.5):
        super().__init__(ocp.StateVector(3), 0, name="coast")
        self.dt, self.v = dt, v

    def calc(self, x, u=None, data=None, p=None):
        x = np.asarray(x, float)
        return x + self.dt * np.array([self.v * np.cos(x[2]), self.v * np.sin(x[2]), 0.0]), 50.0 * float(x @ x) * self.dt

    def calc_diff(self, x, u=None, data=None, p=None):
        data = self.create_data() if data is None else data
        data.xnext[:], data.cost = self.calc(x)
        data.Fx[:, :] = np.eye(3) + self.dt * np.array([[0, 0, -self.v * np.sin(x[2])], [0, 0, self.v * np.cos(x[2])], [0, 0, 0]])
        data.Lx[:] = 100.0 * self.dt * np.asarray(x, float)
        data.Lxx[:, :] = 100.0 * self.dt * np.eye(3)
        return data


@pytest.mark.parametrize("solver", ["ddp", "fddp"])
def test_mixed_families_and_sizes_match_crocoddyl(solver):
    """Unicycle nodes (symbolic, nu = 2) with coasting nodes (numeric, nu = 0) at t = 5 and 6 and a
    one-control node (symbolic, nu = 1: turning only) at t = 12: Crocoddyl's own solver on the same
    models (wrapped) gives the same iterates."""
    uni = models.unicycle()
    x, w = ca.SX.sym("x", 3), ca.SX.sym("w", 1)
    turn = ocp.ActionModel(x, w, next_state=x + 0.1 * ca.vertcat(0, 0, w), residual=ca.vertcat(10 * x, w), name="turn")
    coast = Coast()
    running = [uni] * 5 + [coast, coast] + [uni] * 5 + [turn] + [uni] * 7
    problem = ocp.ShootingProblem(np.array([1.0, -0.5, 0.4]), running, models.unicycle(terminal=True))
    ours_cls, theirs_cls = {"ddp": (ocp.SolverDDP, crocoddyl.SolverDDP), "fddp": (ocp.SolverFDDP, crocoddyl.SolverFDDP)}[solver]
    log = ocp.CallbackLogger()
    res = ours_cls(problem, callbacks=[log]).solve(maxiter=100)
    theirs = theirs_cls(crocoddyl_problem(problem))
    clog = crocoddyl.CallbackLogger()
    theirs.setCallbacks([clog])
    theirs.solve([], [], 100, False)
    assert res.converged and res.iterations == theirs.iter
    np.testing.assert_allclose(log.costs, clog.costs, rtol=1e-10)
    np.testing.assert_allclose(res.xs, np.array(theirs.xs), rtol=0, atol=1e-10)
    for a, b in zip(res.us, theirs.us):
        np.testing.assert_allclose(a, np.array(b), rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="needs the same nu at every node"):
        ocp.MPC(problem)
    with pytest.raises(ValueError, match=r"us\[5\]: expected a control of size 0 \(node 5's\), got size 1"):
        problem.stack(res.xs, [np.zeros(2)] * 5 + [np.zeros(1)] + [np.zeros(n) for n in problem.nus[6:]])
