"""Bad input raises a clear ValueError at declaration; a NaN-producing solve reports it."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp


def syms(nx=2, nu=1):
    return ca.SX.sym("x", nx), ca.SX.sym("u", nu)


def test_next_state_of_wrong_size():
    x, u = syms()
    with pytest.raises(ValueError, match=r"next_state: expected size nx = 2, got size 3"):
        ocp.ActionModel(x, u, next_state=ca.vertcat(x, u))


def test_residual_and_weights_of_different_sizes():
    x, u = syms()
    with pytest.raises(ValueError, match=r"weights: expected size 3 \(the residual's\), got size 2"):
        ocp.ActionModel(x, u, next_state=x, residual=ca.vertcat(x, u), weights=[1.0, 2.0])


def test_negative_weights():
    x, u = syms()
    with pytest.raises(ValueError, match=r"weights: expected non-negative values"):
        ocp.ActionModel(x, u, next_state=x, residual=x, weights=[1.0, -2.0])


def test_expression_with_unknown_symbol():
    x, u = syms()
    z = ca.SX.sym("z")
    with pytest.raises(ValueError, match=r"next_state: expression depends on symbols other than .*z"):
        ocp.ActionModel(x, u, next_state=x * z)
    with pytest.raises(ValueError, match=r"residual.*z"):
        ocp.ExpressionResidual(x, u, x * z)


def test_costs_for_another_state_size():
    x, u = syms()
    costs = ocp.Costs().add("x", ocp.StateResidual(ocp.StateVector(3)))
    with pytest.raises(ValueError, match=r"costs: expected residuals of a state of size nx = 2, got nx = 3"):
        ocp.ActionModel(x, u, next_state=x, costs=costs)
    with pytest.raises(ValueError, match=r"residual of cost 'u': expected nx = 3"):
        costs.add("u", ocp.StateResidual(ocp.StateVector(4)))


def test_activation_of_wrong_size():
    with pytest.raises(ValueError, match=r"activation of cost 'u': activation expects a residual of size 3, got size 2"):
        ocp.Costs().add("u", ocp.ControlResidual(2), activation=ocp.WeightedQuadratic([1.0, 1.0, 1.0]))


def test_barrier_bounds():
    with pytest.raises(ValueError, match=r"lb, ub: expected lb <= ub, got lb > ub at indices \[1\]"):
        ocp.QuadraticBarrier([0.0, 1.0], [1.0, 0.0])
    with pytest.raises(ValueError, match=r"ub: expected a vector of size 2, got size 3"):
        ocp.QuadraticBarrier([0.0, 1.0], [1.0, 2.0, 3.0])


def test_unknown_cost_name_lists_close_matches():
    costs = ocp.Costs().add("x_reg", ocp.StateResidual(ocp.StateVector(2))).add("u_reg", ocp.ControlResidual(1))
    with pytest.raises(ValueError, match=r"no cost called 'x_rge'.*did you mean \['x_reg'"):
        costs.set_active("x_rge", False)
    with pytest.raises(ValueError, match=r"a cost called 'u_reg' already exists"):
        costs.add("u_reg", ocp.ControlResidual(1))


@pytest.mark.parametrize("dt", [-0.01, float("nan"), float("inf"), "fast"])
def test_bad_time_step(dt):
    with pytest.raises(ValueError, match=r"dt: expected"):
        ocp.IntegratedActionModel(models.PendulumDynamics(), ocp.Costs(), dt=dt)


def test_unknown_integrator():
    with pytest.raises(ValueError, match=r"integrator: expected one of \['euler', 'rk2', 'rk3', 'rk4', 'semi_implicit_euler'\], got 'rk45'"):
        ocp.IntegratedActionModel(models.PendulumDynamics(), ocp.Costs(), dt=0.1, integrator="rk45")


@pytest.mark.parametrize("x0,msg", [([np.nan, 0.0, 0.0], "x0: expected finite values"), ([0.0, 0.0], "x0: expected a vector of size 3, got size 2")])
def test_bad_initial_state(x0, msg):
    with pytest.raises(ValueError, match=msg):
        ocp.ShootingProblem(x0, [models.unicycle()] * 3, models.unicycle(terminal=True))


def test_problem_with_mismatched_models():
    with pytest.raises(ValueError, match=r"terminal_model: expected state sizes \(nx, ndx\) = \(3, 3\), got \(2, 2\)"):
        ocp.ShootingProblem(np.zeros(3), [models.unicycle()] * 3, models.pendulum_problem(T=1).terminal_model)
    with pytest.raises(ValueError, match=r"running_models: expected at least one"):
        ocp.ShootingProblem(np.zeros(3), [], models.unicycle(terminal=True))


def test_warm_start_of_wrong_shape_and_values():
    problem = ocp.ShootingProblem(np.zeros(3), [models.unicycle()] * 4, models.unicycle(terminal=True))
    solver = ocp.SolverFDDP(problem)
    with pytest.raises(ValueError, match=r"xs: expected 5 states of size 3, got an array of shape \(4, 3\)"):
        solver.solve([np.zeros(3)] * 4, [np.zeros(2)] * 4)
    with pytest.raises(ValueError, match=r"xs_init: expected finite values"):
        solver.solve([np.full(3, np.nan)] * 5, [np.zeros(2)] * 4)


def test_bad_solver_options():
    with pytest.raises(ValueError, match=r"th_stop: expected a finite number > 0, got -1"):
        ocp.SolverOptions(th_stop=-1)
    with pytest.raises(ValueError, match=r"alphas: expected a non-empty sequence of step lengths in \(0, 1\]"):
        ocp.SolverOptions(alphas=(1.0, 2.0))


def test_solve_that_produces_nan_stops_with_a_status():
    """log(x) of a state that the warm start makes negative: the solver reports NON_FINITE and never
    returns non-finite trajectories as if converged."""
    x, u = syms(1, 1)
    model = ocp.ActionModel(x, u, next_state=x + 0.1 * u, cost=ca.log(x[0]) ** 2 + u[0] ** 2)
    terminal = ocp.ActionModel(x, ca.SX.sym("u", 0), next_state=x, cost=ca.log(x[0]) ** 2)
    problem = ocp.ShootingProblem([1.0], [model] * 5, terminal)
    res = ocp.SolverFDDP(problem).solve([np.array([-1.0])] * 6, [np.zeros(1)] * 5)
    assert res.status is ocp.SolverStatus.NON_FINITE
    assert not res.converged
    assert np.all(np.isfinite(res.xs)) and np.all(np.isfinite(res.us))


def test_line_search_rejects_non_finite_trials():
    """A log barrier on x < 2.5 and a warm start whose first full steps overshoot it: those trials
    have NaN costs and are skipped (counted here), and the solve still converges to the interior
    optimum, finite."""
    x, u = syms(1, 1)
    model = ocp.ActionModel(x, u, next_state=x + u, cost=(u[0] - 1.0) ** 2 - 0.1 * ca.log(2.5 - x[0]))
    terminal = ocp.ActionModel(x, ca.SX.sym("u", 0), next_state=x, cost=-0.1 * ca.log(2.5 - x[0]))
    problem = ocp.ShootingProblem([0.0], [model] * 3, terminal)
    solver = ocp.SolverDDP(problem)
    trials = []
    forward = solver.forward_pass
    solver.forward_pass = lambda alpha: trials.append(forward(alpha)) or trials[-1]
    res = solver.solve([np.zeros(1)] * 4, [np.array([2.0])] * 3, maxiter=100)
    assert res.converged
    assert trials.count(False) >= 1                        # some trials were non-finite and skipped
    assert np.all(np.isfinite(res.xs)) and np.isfinite(res.cost) and res.xs[-1, 0] < 2.5
    # the optimum: stationarity of the barrier problem, checked on the solution itself
    assert np.max(np.abs(np.asarray(solver.Qu))) < 1e-4


@pytest.mark.parametrize("codegen", [False, True])
def test_a_non_finite_derivative_alone_is_reported(codegen, tmp_path, monkeypatch):
    """sqrt|x| is finite at x = 0 and its derivatives are not: the derivative pass reports it (status
    NON_FINITE) though every cost is finite; derivatives of 1e200 are finite and pass."""
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    x, u = syms(1, 1)
    model = ocp.ActionModel(x, u, next_state=x + 0.1 * u, cost=ca.sqrt(ca.fabs(x[0])) + 1e200 * u[0] ** 2)
    terminal = ocp.ActionModel(x, ca.SX.sym("u", 0), next_state=x, cost=x[0] ** 2)
    problem = ocp.ShootingProblem([1.0], [model] * 5, terminal)
    solver = ocp.SolverFDDP(problem, codegen=codegen)
    us = [np.full(1, 0.5)] * 5
    xs = [np.array([1.0])] * 6
    assert solver.solve(xs, us, maxiter=0).status is ocp.SolverStatus.MAX_ITER
    assert np.isfinite(solver.cost) and solver.cost > 1e199
    xs[2] = np.array([0.0])
    res = solver.solve(xs, us, maxiter=0)
    assert np.isfinite(solver.cost) and res.status is ocp.SolverStatus.NON_FINITE
