"""Problem-level batching, cost switching, callbacks, warm starts and code generation."""

from __future__ import annotations

import io

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp


def mixed_problem():
    return models.nlink_swingup_problem(2, T=12, final_steps=5, torque_limits=[25.0, 10.0])


def test_groups_follow_consecutive_shared_models():
    p = mixed_problem()
    assert [(g.start, g.stop) for g in p.groups] == [(0, 7), (7, 12)]
    assert p.groups[0].model is p.running_models[0] and p.groups[1].model is p.running_models[-1]


def test_batched_calc_diff_equals_node_by_node_protocol():
    p = mixed_problem()
    rng = np.random.default_rng(0)
    xs, us = rng.uniform(-1, 1, (p.T + 1, p.nx)), rng.uniform(-1, 1, (p.T, p.nu))
    batched = p.calc_diff(xs, us)
    total = 0.0
    for t, m in enumerate(p.running_models):
        d = m.calc_diff(xs[t], us[t])
        total += d.cost
        np.testing.assert_allclose(batched["Fx"][:, t * p.ndx : (t + 1) * p.ndx], d.Fx, atol=1e-13)
        np.testing.assert_allclose(batched["Fu"][:, t * p.nu : (t + 1) * p.nu], d.Fu, atol=1e-13)
        np.testing.assert_allclose(batched["Lx"][:, t], d.Lx, atol=1e-13)
        np.testing.assert_allclose(batched["Luu"][:, t * p.nu : (t + 1) * p.nu], d.Luu, atol=1e-13)
        np.testing.assert_allclose(batched["xnext"][:, t], d.xnext, atol=1e-13)
    dT = p.terminal_model.calc_diff(xs[-1])
    np.testing.assert_allclose(batched["Lxx_T"], dT.Lxx, atol=1e-13)
    assert p.calc(xs, us) == pytest.approx(total + dT.cost, rel=1e-13)


def test_switching_costs_off_and_on():
    st = ocp.StateVector(2)
    costs = ocp.Costs().add("x", ocp.StateResidual(st, [1.0, 0.0]), 2.0).add("u", ocp.ControlResidual(1), 0.5)
    dyn = models.PendulumDynamics()
    x, u = np.array([0.3, -0.2]), np.array([0.7])
    both = ocp.IntegratedActionModel(dyn, costs, dt=0.0).calc(x, u)[1]
    costs.set_active("u", False)
    only_x = ocp.IntegratedActionModel(dyn, costs, dt=0.0)
    costs.set_active("u", True)
    assert only_x.calc(x, u)[1] == pytest.approx(2.0 * 0.5 * ((0.3 - 1.0) ** 2 + 0.2**2))
    assert both == pytest.approx(only_x.calc(x, u)[1] + 0.5 * 0.5 * 0.7**2)
    # a model keeps the snapshot it was built from
    assert ocp.IntegratedActionModel(dyn, costs, dt=0.0).calc(x, u)[1] == pytest.approx(both)
    assert only_x.calc(x, u)[1] < both
    costs.remove("u")
    assert "u" not in costs and len(costs) == 1


def test_callbacks_print_a_table_and_log_history():
    p = ocp.ShootingProblem(np.array([-1.0, -1.0, 1.0]), [models.unicycle()] * 20, models.unicycle(terminal=True))
    buf, log = io.StringIO(), ocp.CallbackLogger()
    res = ocp.SolverFDDP(p, callbacks=[ocp.CallbackVerbose(buf), log]).solve(maxiter=50)
    assert res.converged
    lines = buf.getvalue().splitlines()
    assert lines[0].split()[:4] == ["iter", "cost", "stop", "|grad|"]
    rows = [ln for ln in lines if not ln.startswith("iter")]
    assert len(rows) == res.iterations + 1 == len(log.costs)
    assert float(rows[-1].split()[1]) == pytest.approx(res.cost, rel=1e-5)
    assert log.costs[-1] == pytest.approx(res.cost) and log.stops[-1] < 1e-9
    assert all(a >= b - 1e-12 for a, b in zip(log.costs, log.costs[1:]))  # feasible DDP descends


def test_warm_start_is_used():
    """Warm-starting from the solution must converge immediately; ignoring it would not."""
    p = ocp.ShootingProblem(np.array([-1.0, -1.0, 1.0]), [models.unicycle()] * 50, models.unicycle(terminal=True))
    solver = ocp.SolverFDDP(p)
    cold = solver.solve(maxiter=100)
    warm = solver.solve(cold.xs, cold.us, maxiter=100, is_feasible=True)
    assert cold.iterations >= 4 and warm.iterations <= 1
    # th_stop bounds the expected improvement (1e-9), not the distance to the optimum
    assert warm.cost == pytest.approx(cold.cost, rel=1e-9)
    np.testing.assert_allclose(warm.xs, cold.xs, atol=1e-5)


def test_codegen_gives_the_same_iterates(tmp_path, monkeypatch):
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path / "codegen"))
    p = ocp.ShootingProblem(np.array([-1.0, -1.0, 1.0]), [models.unicycle()] * 30, models.unicycle(terminal=True))
    a = ocp.SolverFDDP(p).solve(maxiter=100)
    b = ocp.SolverFDDP(p, codegen=True).solve(maxiter=100)
    libs = sorted((tmp_path / "codegen").glob("*.so"))
    assert len(libs) == 5   # the running and terminal models' derivatives, the gaps, the backward and the forward pass
    c = ocp.SolverFDDP(p, codegen=True).solve(maxiter=100)  # second build reuses the cache
    assert sorted((tmp_path / "codegen").glob("*.so")) == libs
    assert a.iterations == b.iterations == c.iterations
    np.testing.assert_allclose(b.xs, a.xs, atol=1e-12)
    np.testing.assert_allclose(c.us, a.us, atol=1e-12)


@pytest.mark.parametrize("factory", ["pendulum", "cartpole", "double_pendulum"])
def test_classical_models_swing_up(factory):
    if factory == "pendulum":
        p, target = models.pendulum_problem(T=100), np.array([np.pi, 0.0])
    elif factory == "cartpole":
        p, target = models.cartpole_problem(), np.zeros(4)
    else:
        p, target = models.nlink_swingup_problem(2, T=100, torque_limits=[25.0, 10.0]), np.array([np.pi, 0, 0, 0])
    us = [np.zeros(p.nu)] * p.T
    res = ocp.SolverFDDP(p).solve(p.rollout(us), us, maxiter=400, is_feasible=True)
    assert res.converged
    assert np.abs(res.xs[-1] - target).max() < 0.05


def test_assigning_x0_is_seen_by_ddp_solvers_and_by_ipopt():
    run, term = models.unicycle(), models.unicycle(terminal=True)
    problem = ocp.ShootingProblem([1.0, 1.0, 0.5], [run] * 20, term)
    solver = ocp.SolverFDDP(problem)
    ipopt = ocp.SolverIpopt(problem)
    solver.solve(maxiter=200)
    ipopt.solve()
    problem.x0 = [0.3, -1.0, 0.2]
    reused = solver.solve(maxiter=200)
    fresh = ocp.SolverFDDP(ocp.ShootingProblem([0.3, -1.0, 0.2], [run] * 20, term)).solve(maxiter=200)
    assert reused.iterations == fresh.iterations
    np.testing.assert_allclose(reused.xs, fresh.xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(reused.xs[0], [0.3, -1.0, 0.2])
    with pytest.raises(ValueError, match="x0"):
        problem.x0 = [1.0, 2.0]
    # x0 is a parameter of the NLP: the same transcription solves the new OCP
    reused_ipopt = ipopt.solve()
    fresh_ipopt = ocp.SolverIpopt(ocp.ShootingProblem([0.3, -1.0, 0.2], [run] * 20, term)).solve()
    assert reused_ipopt.converged and reused_ipopt.iterations == fresh_ipopt.iterations
    np.testing.assert_allclose(reused_ipopt.xs, fresh_ipopt.xs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(reused_ipopt.xs, fresh.xs, rtol=0, atol=1e-5)


def test_scalar_cost_has_its_exact_hessian_and_given_blocks_replace_it():
    """``ScalarCost``: Lx and Lxx against closed-form derivatives of ℓ = (1 − cos θ) + ½ θ̇² u² (the
    Gauss-Newton Hessian of a residual form would differ); Hessian blocks given explicitly replace them."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    cost = (1 - ca.cos(x[0])) + 0.5 * x[1] ** 2 * u[0] ** 2
    model = ocp.ActionModel(x, u, next_state=x, costs=ocp.Costs().add("c", ocp.ScalarCost(x, u, cost), 2.0))
    th, w, uu = 0.7, -0.4, 1.5
    d = model.calc_diff([th, w], [uu])
    np.testing.assert_allclose(d.Lx, 2.0 * np.array([np.sin(th), w * uu**2]), rtol=1e-14)
    np.testing.assert_allclose(d.Lxx, 2.0 * np.array([[np.cos(th), 0.0], [0.0, uu**2]]), rtol=1e-14)
    np.testing.assert_allclose(d.Lxu, 2.0 * np.array([[0.0], [2 * w * uu]]), rtol=1e-14)
    np.testing.assert_allclose(d.Luu, 2.0 * np.array([[w**2]]), rtol=1e-14)
    given = ocp.ScalarCost(x, u, cost, Lxx=ca.diag(ca.vertcat(1.0, u[0] ** 2)), Luu=ca.DM([[0.0]]))
    d2 = ocp.ActionModel(x, u, next_state=x, costs=ocp.Costs().add("c", given)).calc_diff([th, w], [uu])
    np.testing.assert_allclose(d2.Lxx, np.diag([1.0, uu**2]), rtol=1e-14)
    np.testing.assert_allclose(d2.Luu, [[0.0]], atol=0)
    np.testing.assert_allclose(d2.Lxu, [[0.0], [2 * w * uu]], rtol=1e-14)   # not given: exact
    with pytest.raises(ValueError, match="activation of cost 'c': expected None for a ScalarCost"):
        ocp.Costs().add("c", ocp.ScalarCost(x, u, cost), 1.0, ocp.Quadratic())
    with pytest.raises(ValueError, match=r"cost: expected a scalar expression, got shape \(2, 1\)"):
        ocp.ScalarCost(x, u, x)
    with pytest.raises(ValueError, match=r"Lxx of cost 'bad': expected shape \(2, 2\), got \(1, 1\)"):
        ocp.ActionModel(x, u, next_state=x, costs=ocp.Costs().add("c", ocp.ScalarCost(x, u, cost, Lxx=ca.DM(1.0), name="bad")))


def test_dynamics_contract_abstract_base_and_expression_class():
    """A ``DynamicsAbstract`` subclass only writes ``xdot``; the differential model reports ẋ in
    ``xout`` and refuses anything that is not dynamics."""

    class Damped(ocp.DynamicsAbstract):
        state, nu = ocp.StateVector(2), 1

        def xdot(self, x, u):
            return ca.vertcat(x[1], u[0] - 0.5 * x[1])

    dam = ocp.DifferentialActionModel(Damped(), ocp.Costs().add("u", ocp.ControlResidual(1), 2.0))
    d = dam.calc_diff([0.3, 1.0], [0.2])
    np.testing.assert_allclose(d.xout, [1.0, 0.2 - 0.5], rtol=1e-15)
    np.testing.assert_allclose(d.Fx, [[0.0, 1.0], [0.0, -0.5]], rtol=1e-15)
    assert dam.calc([0.3, 1.0], [0.2])[1] == pytest.approx(0.5 * 2.0 * 0.2**2, rel=1e-15)
    with pytest.raises(ValueError, match="dynamics: expected an ocp.DynamicsAbstract"):
        ocp.DifferentialActionModel(lambda x, u: x)
    with pytest.raises(TypeError):
        ocp.DynamicsAbstract()
