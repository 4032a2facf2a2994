"""Solution sensitivities (crocas.ocp.sensitivities) against independent references: central finite
differences of re-solves converged to machine precision, CasADi's IPOPT-based parametric sensitivities of the
same NLP, the forward sensitivities contracted with a loss gradient (for the adjoint) — and their refusals
where they do not exist."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp
from crocas.ocp.sensitivities import SensitivityError, Sensitivities

BACKENDS = pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "interpreted"])
GOAL, W, X0 = np.array([1.0, 0.5, 0.0]), np.array([1.0]), np.array([0.0, 0.0, 0.3])


def unicycle(T: int = 20, u_bounds=None) -> ocp.ShootingProblem:
    """A unicycle driven to a parametric goal with a parametric weight and an exact (non Gauss-Newton) cost
    coupling state and control."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    goal, w = ocp.Parameter("goal", 3, GOAL), ocp.Parameter("w", 1, W)
    xn = x + 0.1 * ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1])
    cost = 0.5 * w * ca.sumsqr(x - goal) + 0.05 * ca.sumsqr(u) + 0.1 * ca.sin(x[0]) * u[0]
    run = ocp.ActionModel(x, u, xn, cost=cost, name="sens_uni", u_bounds=u_bounds)
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=50 * ca.sumsqr(x - goal), name="sens_uni_T")
    return ocp.ShootingProblem(X0, [run] * T, term)


def solve(problem, warm=None, compiled=True, box=False):
    """Solved to the round-off floor. A box re-solve from a warm start declares it feasible (the rollout of its
    controls): Crocoddyl 3.2.1's BoxFDDP — and crocas', which follows it — warm-started from its own solution
    as infeasible rejects every step and ends REG_MAX."""
    cls = ocp.SolverBoxFDDP if box else ocp.SolverDDP
    s = cls(problem, th_stop=1e-24, codegen=compiled)
    s.solve(*(warm or ([problem.x0] * (problem.T + 1), None)), maxiter=300, is_feasible=box and warm is not None)
    return s


def converged(solver, tol=1e-11):
    """The re-solves of a finite difference: stationary to ``tol`` (a status floor of th_stop aside)."""
    S = Sensitivities(solver.problem, solver.xs, solver.us, control_limits="control_limits" in solver.ENFORCES, tol=tol)
    return np.asarray(solver.xs), np.asarray(solver.us), S


def finite_differences(problem, name, base, warm, h=1e-5, box=False, compiled=True):
    """Central differences of re-solves in every entry of ``name`` (``x0``: its coordinates)."""
    cols_x, cols_u = [], []
    for i in range(base.size):
        sol = []
        for sign in (1.0, -1.0):
            v = base.copy()
            v[i] += sign * h
            if name == "x0":
                problem.x0 = v
            else:
                problem.set_parameter(name, v)
            xs, us, _ = converged(solve(problem, warm, compiled, box))
            sol.append((xs, us))
        if name == "x0":
            problem.x0 = base
        else:
            problem.set_parameter(name, base)
        cols_x.append((sol[0][0] - sol[1][0]) / (2 * h))
        cols_u.append((sol[0][1] - sol[1][1]) / (2 * h))
    return np.stack(cols_x, -1), np.stack(cols_u, -1)


def close(a, b, rtol):
    scale = max(np.abs(b).max(), 1e-12)
    assert np.abs(a - b).max() <= rtol * scale, f"max error {np.abs(a - b).max():.3e} vs scale {scale:.3e}"


@BACKENDS
def test_unicycle_sensitivities_equal_finite_differences_of_resolves(compiled):
    p = unicycle()
    s = solve(p, compiled=compiled)
    assert s.status is ocp.SolverStatus.CONVERGED
    S = s.sensitivities()
    assert S.residual < 1e-11 and S.gap < 1e-12
    warm = (s.xs, s.us)
    for name, base in (("goal", GOAL), ("w", W), ("x0", X0)):
        J = S.jacobian(name)
        assert J.xs.shape == (21, 3, base.size) and J.us.shape == (20, 2, base.size)
        fx, fu = finite_differences(p, name, base, warm, compiled=compiled)
        close(J.xs, fx, 1e-6)
        close(J.us, fu, 1e-6)
        assert np.abs(J.xs).max() > 0.1   # a real dependence, not two zeros that agree


def test_unicycle_sensitivities_equal_ipopt_parametric_sensitivities():
    p = unicycle()
    s = solve(p)
    S = s.sensitivities()
    ip = ocp.SolverIpopt(p, tol=1e-12, constr_viol_tol=1e-12)
    dX, dU = ip.parameter_jacobian(s.xs, s.us)
    J = S.jacobian("x0")
    close(J.xs, dX[:, :, :3], 1e-8)
    close(J.us, dU[:, :, :3], 1e-8)
    for name in ("goal", "w"):
        cols = 3 + p._index[name]   # (nodes, size): the parameter at every node moved together
        ref_x, ref_u = dX[:, :, cols].sum(axis=2), dU[:, :, cols].sum(axis=2)
        J = S.jacobian(name)
        close(J.xs, ref_x, 1e-8)
        close(J.us, ref_u, 1e-8)
    # one node's copy only: the terminal goal
    J = S.jacobian("goal", nodes=[-1])
    close(J.xs, dX[:, :, 3 + p._index["goal"][-1]], 1e-8)
    # a direction over the nodes (the goal's y moving linearly along the horizon), against IPOPT's forward mode
    ramp = np.zeros((21, 3))
    ramp[:, 1] = np.linspace(0.0, 1.0, 21)
    D = np.zeros((3 + p.ps.size, 1))
    D[3 + p._index["goal"], 0] = ramp
    dXd, dUd = ip.parameter_jacobian(s.xs, s.us, directions=D)
    J = S.jacobian("goal", direction=ramp)
    close(J.xs, dXd, 1e-8)
    close(J.us, dUd, 1e-8)
    # the adjoint against IPOPT's reverse mode
    rng = np.random.default_rng(4)
    gx, gu = rng.standard_normal((21, 3)), rng.standard_normal((20, 2))
    G, ref = S.gradient(gx, gu, per_node=True), ip.parameter_gradient(gx, gu, s.xs, s.us)
    np.testing.assert_allclose(G["x0"], ref[:3], rtol=1e-7)
    np.testing.assert_allclose(G["goal"], ref[3 + p._index["goal"]], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(G["w"], ref[3 + p._index["w"]], rtol=1e-7, atol=1e-9)


@BACKENDS
def test_adjoint_gradient_is_the_forward_sensitivities_contracted(compiled):
    p = unicycle()
    s = solve(p, compiled=compiled)
    S = s.sensitivities()
    rng = np.random.default_rng(0)
    gx, gu = rng.standard_normal((21, 3)), rng.standard_normal((20, 2))
    G = S.gradient(gx, gu)
    assert set(G) == {"goal", "w", "x0"}
    for name in ("goal", "w", "x0"):
        J = S.jacobian(name)
        ref = np.einsum("tim,ti->m", J.xs, gx) + np.einsum("tim,ti->m", J.us, gu)
        np.testing.assert_allclose(np.ravel(G[name]), ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    per = S.gradient(gx, gu, per_node=True)
    assert per["goal"].shape == (21, 3) and per["w"].shape == (20, 1)
    np.testing.assert_allclose(per["goal"].sum(axis=0), G["goal"], rtol=1e-12)
    J = S.jacobian("goal", nodes=[5])
    np.testing.assert_allclose(per["goal"][5], np.einsum("tim,ti->m", J.xs, gx) + np.einsum("tim,ti->m", J.us, gu),
                               rtol=1e-9, atol=1e-12)


def test_panda_target_weights_and_x0_sensitivities_equal_ipopt():
    """The compiled default on a Pinocchio arm (exact second derivatives of ABA and of the frame placement), on the
    inverse-optimal-control example's OCP (its kernels are shared)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("ioc_reaching", Path(__file__).parent.parent / "examples" / "ioc_reaching.py")
    ioc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ioc)
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    p = ioc.make_problem(robot, T=12)
    s = ocp.SolverFDDP(p, th_stop=1e-22)
    s.solve(*models.gravity_compensation(p), maxiter=300, is_feasible=True)
    S = s.sensitivities()
    dX, dU = ocp.SolverIpopt(p, tol=1e-12, constr_viol_tol=1e-12).parameter_jacobian(s.xs, s.us)
    for name in ("reach.target", "w_reach", "w_x_reg"):
        cols = 14 + p._index[name]
        J = S.jacobian(name)
        close(J.xs, dX[:, :, cols].sum(axis=2), 1e-6)
        close(J.us, dU[:, :, cols].sum(axis=2), 1e-6)
    J = S.jacobian("x0")
    close(J.xs, dX[:, :, :14], 1e-6)
    close(J.us, dU[:, :, :14], 1e-6)


class S1Pendulum(ocp.StateAbstract):
    """A pendulum's state on S¹ × ℝ: x = (cos θ, sin θ, ω), tangent (δθ, δω)."""

    nx, ndx = 3, 2

    def integrate(self, x, dx):
        c, s = ca.cos(dx[0]), ca.sin(dx[0])
        return ca.vertcat(c * x[0] - s * x[1], s * x[0] + c * x[1], x[2] + dx[1])

    def difference(self, x0, x1):
        return ca.vertcat(ca.atan2(x0[0] * x1[1] - x0[1] * x1[0], x0[0] * x1[0] + x0[1] * x1[1]), x1[2] - x0[2])


def pendulum_on_the_circle():
    st = S1Pendulum()
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 1)
    top = ocp.Parameter("top", 3, [np.cos(2.5), np.sin(2.5), 0.0])
    dt = 0.05
    acc = -9.81 * x[1] + u[0] - 0.1 * x[2]
    xn = st.integrate(x, ca.vertcat(dt * (x[2] + dt * acc), dt * acc))
    err = st.difference(top, x)
    run = ocp.ActionModel(x, u, xn, cost=0.5 * ca.sumsqr(err) + 0.01 * ca.sumsqr(u), state=st, name="s1_run")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=20 * ca.sumsqr(err), state=st, name="s1_T")
    return ocp.ShootingProblem([1.0, 0.0, 0.0], [run] * 25, term)


def test_manifold_state_sensitivities_in_tangent_and_coordinates():
    """On S¹ the chart matters (integrate/difference are nonlinear): the coordinate Jacobian against finite
    differences of the re-solves' coordinates, the tangent one against the same re-solves seen through the
    state's difference from the solution. (IPOPT's sensitivities do not exist here: its NLP variables are the
    coordinates, whose radial direction the problem leaves free.)"""
    p = pendulum_on_the_circle()
    s = solve(p)
    S = s.sensitivities()
    x, dx, y = ca.SX.sym("x", 3), ca.SX.sym("dx", 2), ca.SX.sym("y", 3)
    integ = ca.Function("integ", [x, dx], [p.state.integrate(x, dx)])
    diff = ca.Function("diff", [x, y], [p.state.difference(x, y)])
    base = np.array(s.xs)
    top = p.get_parameter("top", 0).copy()
    fx, fu = finite_differences(p, "top", top, (s.xs, s.us))
    J = S.jacobian("top", coordinates=True)
    assert J.xs.shape == (26, 3, 3)
    close(J.xs, fx, 1e-6)
    close(J.us, fu, 1e-6)
    # x0 along its tangent (δθ): re-solves from x0 ⊕ ±h, their states compared in the chart of the solution
    h, sols = 1e-5, []
    for sign in (1.0, -1.0):
        p.x0 = np.asarray(integ([1.0, 0.0, 0.0], [sign * h, 0.0])).ravel()
        xs, _, _ = converged(solve(p, (s.xs, s.us)))
        sols.append(np.array([np.asarray(diff(b_, x_)).ravel() for b_, x_ in zip(base, xs)]))
    p.x0 = [1.0, 0.0, 0.0]
    close(S.jacobian("x0").xs[:, :, 0], (sols[0] - sols[1]) / (2 * h), 1e-6)
    # the adjoint in coordinates equals the coordinate Jacobian contracted
    rng = np.random.default_rng(2)
    gx, gu = rng.standard_normal((26, 3)), rng.standard_normal((25, 1))
    G = S.gradient(gx, gu)
    ref = np.einsum("tim,ti->m", J.xs, gx) + np.einsum("tim,ti->m", J.us, gu)
    np.testing.assert_allclose(G["top"], ref, rtol=1e-9)


def test_box_solution_sensitivities_on_the_free_set():
    """BoxFDDP with some controls at their bounds: those stay there (δu = 0), the others move as finite
    differences of box re-solves say."""
    p = unicycle(u_bounds=([-0.6, -0.6], [0.6, 0.6]))
    s = solve(p, box=True)
    assert s.status is ocp.SolverStatus.CONVERGED
    U = np.asarray(s.us)
    at_bound = np.isclose(np.abs(U), 0.6, rtol=0, atol=1e-12)
    assert 3 <= at_bound.sum() < U.size - 10
    S = s.sensitivities()
    assert (~S.free).sum() == at_bound.sum()
    J = S.jacobian("goal")
    assert np.all(J.us[at_bound] == 0.0)
    fx, fu = finite_differences(p, "goal", GOAL, (s.xs, s.us), box=True)
    close(J.xs, fx, 1e-6)
    close(J.us, fu, 1e-6)
    # the same solution seen by a solver that ignores the box is not a stationary point: refused
    with pytest.raises(SensitivityError, match="not a solution"):
        Sensitivities(p, s.xs, s.us)


# ---- refusals -----------------------------------------------------------------------------------
def test_refused_before_a_solve_and_after_a_solve_that_did_not_converge():
    p = unicycle()
    s = ocp.SolverDDP(p)
    with pytest.raises(SensitivityError, match="has not solved"):
        s.sensitivities()
    s.solve(maxiter=2)
    assert s.status is ocp.SolverStatus.MAX_ITER
    with pytest.raises(SensitivityError, match="MAX_ITER"):
        s.sensitivities()
    with pytest.raises(SensitivityError, match="not a solution"):   # the residual, without a status
        Sensitivities(p, s.xs, s.us)


def test_refused_where_the_hessian_is_not_positive_definite():
    """u = 0 is a stationary point of (u² − 1)², a maximum along u."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    run = ocp.ActionModel(x, u, x + u, cost=(u[0] ** 2 - 1) ** 2 + 0.5 * x[0] ** 2, name="saddle")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=0.5 * x[0] ** 2, name="saddle_T")
    p = ocp.ShootingProblem([0.0], [run] * 3, term)
    with pytest.raises(SensitivityError, match="not positive definite"):
        Sensitivities(p, np.zeros((4, 1)), np.zeros((3, 1)))


def test_refused_on_a_kink_and_on_a_degenerate_active_set():
    # |u - a| at its minimum u = a: the cost has a kink at the solution
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    a = ocp.Parameter("a", 1, [0.3])
    run = ocp.ActionModel(x, u, x, cost=ca.fabs(u[0] - a) + 0.5 * x[0] ** 2, name="kink")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=0.5 * x[0] ** 2, name="kink_T")
    p = ocp.ShootingProblem([0.0], [run] * 2, term)
    with pytest.raises(SensitivityError, match="kink"):
        Sensitivities(p, np.zeros((3, 1)), np.full((2, 1), 0.3))
    # the node is named when its model runs twice, apart (each run a call of its own, the two one after the other)
    other = ocp.ActionModel(x, u, x, cost=u[0] ** 2 + 0.5 * x[0] ** 2, name="smooth")
    p = ocp.ShootingProblem([0.0], [run, run, other, run, run], term)
    with pytest.raises(SensitivityError, match=r"node\(s\) \[3\]"):
        Sensitivities(p, np.zeros((6, 1)), np.array([[0.0], [0.1], [0.3], [0.3], [0.2]]))
    # the unconstrained optimum u = 0.5 exactly at the bound 0.5: an active bound with a zero multiplier
    run = ocp.ActionModel(x, u, x, cost=0.5 * (u[0] - 0.5) ** 2 + 0.5 * x[0] ** 2, name="tie", u_bounds=([-0.5], [0.5]))
    p = ocp.ShootingProblem([0.0], [run] * 2, term)
    s = ocp.SolverBoxFDDP(p, th_stop=1e-20)
    s.solve(maxiter=50)
    assert s.status is ocp.SolverStatus.CONVERGED and np.allclose(np.asarray(s.us), 0.5)
    with pytest.raises(SensitivityError, match="degenerate"):
        s.sensitivities()


@pytest.mark.parametrize("backend", ["compiled", "interpreted"])
def test_refused_at_non_finite_points_and_for_non_finite_losses(backend):
    """The build's checks (one call: every term before any is used) and the adjoint's, on both backends: NaN or inf
    in the trajectory, a cost that is NaN at the point (its derivatives too), NaN in a loss's gradient — with and
    without controls fixed at a bound (the gradient's two paths)."""
    p = unicycle(T=5)
    s = solve(p)
    xs, us = np.asarray(s.xs), np.asarray(s.us)
    for bad_xs, bad_us, what in ((xs.copy(), us, "xs"), (xs, us.copy(), "us")):
        (bad_xs if what == "xs" else bad_us)[2, 1] = np.nan if what == "xs" else np.inf
        with pytest.raises(ValueError, match=f"{what}: expected finite values"):
            Sensitivities(p, bad_xs, bad_us, backend=backend)
    # √x₀ at x₀ < 0: the cost and its derivatives are NaN at the point; the residual alone would not say (NaN > tol is
    # false)
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    run = ocp.ActionModel(x, u, x + u, cost=ca.sqrt(x[0]) + u[0] ** 2, name="sqrt_cost")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=x[0] ** 2, name="sqrt_cost_T")
    q = ocp.ShootingProblem([-1.0], [run] * 3, term)
    with pytest.raises(SensitivityError, match="not finite"):
        Sensitivities(q, np.full((4, 1), -1.0), np.zeros((3, 1)), backend=backend)
    S = Sensitivities(p, xs, us, backend=backend)
    box = unicycle(T=20, u_bounds=([-0.6, -0.6], [0.6, 0.6]))
    B = Sensitivities.of(solve(box, box=True), backend=backend)
    assert not B.free.all()
    for sens, prob in ((S, p), (B, box)):
        gx, gu = np.zeros((prob.T + 1, 3)), np.zeros((prob.T, 2))
        assert np.isfinite(sens.gradient(gx, gu)["goal"]).all()
        for arr in (gx, gu):
            arr[1, 0] = np.nan
            with pytest.raises(ValueError, match="dxs, dus: expected finite values"):
                sens.gradient(gx, gu)
            arr[1, 0] = 0.0


def test_an_infinite_bound_is_never_active():
    """With the control boxes as constraints (a box solver's, IPOPT's), a control without a bound (±inf) is free:
    |u − (−∞)| ≤ 1e-9·∞ holds, and took it for one at its bound — the solution refused as a degenerate active set, or a
    point that is not a solution accepted with that control fixed."""
    p = unicycle()   # no bounds: u_lb = −∞, u_ub = +∞
    s = solve(p)
    free, fixed = Sensitivities(p, s.xs, s.us), Sensitivities(p, s.xs, s.us, control_limits=True)
    assert fixed.free.all()
    close(fixed.jacobian("goal").us, free.jacobian("goal").us, 1e-12)
    us = np.asarray(s.us).copy()
    us[3] += 0.05   # not stationary there
    with pytest.raises(SensitivityError, match="not a solution"):
        Sensitivities(p, s.xs, us, control_limits=True)
    # one bounded control, one unbounded: only the bounded one can be fixed
    q = unicycle(u_bounds=([-0.6, -np.inf], [0.6, np.inf]))
    box = solve(q, box=True)
    S = box.sensitivities()
    U = np.asarray(box.us)
    assert S.free[:, 1].all() and not S.free[:, 0].all()
    np.testing.assert_array_equal(~S.free[:, 0], np.isclose(np.abs(U[:, 0]), 0.6, rtol=0, atol=1e-12))
    fx, fu = finite_differences(q, "goal", GOAL, (box.xs, box.us), box=True)
    J = S.jacobian("goal")
    close(J.xs, fx, 1e-6)
    close(J.us, fu, 1e-6)
    # a newer object on the same problem: the older one's refactorised LQ (its fixed controls) is its own
    q.set_parameter("goal", [0.8, -0.2, 0.1])
    newer = solve(q, box=True).sensitivities()
    assert not np.array_equal(newer.free, S.free)
    np.testing.assert_array_equal(S.jacobian("goal").us, J.us)


def test_refused_for_callbacks_and_path_constraints_and_bad_arguments():
    p = unicycle()
    s = solve(p)
    S = s.sensitivities()
    with pytest.raises(ValueError, match="no parameter 'gaol'"):
        S.jacobian("gaol")
    with pytest.raises(ValueError, match=r"dxs: expected shape \(21, 3\)"):
        S.gradient(np.zeros((20, 3)), np.zeros((20, 2)))
    with pytest.raises(ValueError, match="nodes, direction: x0 is no node parameter"):
        S.jacobian("x0", nodes=[1])
    with pytest.raises(ValueError, match="tol: expected a number in"):
        s.sensitivities(tol=0)
    # path constraints
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    cons = ocp.Constraints()
    cons.add("speed", ocp.ControlResidual(2), lb=[-1, -1], ub=[1, 1])
    run = ocp.ActionModel(x, u, x + 0.1 * ca.vertcat(u, 0), cost=ca.sumsqr(u), constraints=cons, name="pc")
    q = ocp.ShootingProblem(X0, [run] * 3, ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=ca.sumsqr(x), name="pc_T"))
    with pytest.raises(SensitivityError, match="path constraints"):
        Sensitivities(q, np.tile(X0, (4, 1)), np.zeros((3, 2)))
    # numeric (callback) models: no second derivatives
    class Decay(ocp.NumericActionModel):
        def calc(self, x, u=None, data=None, p=None):
            return 0.5 * np.asarray(x, dtype=float), float(np.dot(x, x))

        def calc_diff(self, x, u=None, data=None, p=None):
            d = self.create_data()
            d.xnext[:], d.cost, d.Fx[:, :] = 0.5 * np.asarray(x, dtype=float), float(np.dot(x, x)), 0.5 * np.eye(2)
            d.Lx[:], d.Lxx[:, :] = 2 * np.asarray(x, dtype=float), 2 * np.eye(2)
            return d

    m = Decay(ocp.StateVector(2), nu=0, name="decay")
    q = ocp.ShootingProblem([1.0, 0.0], [m] * 2, m)
    with pytest.raises(SensitivityError, match="callback"):
        Sensitivities(q, np.zeros((3, 2)), np.zeros((2, 0)))


# ---- the torch layer ----------------------------------------------------------------------------
def test_ocp_layer_gradients_pass_torch_gradcheck():
    torch = pytest.importorskip("torch")
    from crocas.learned_terminal import OCPLayer

    p = unicycle(T=10)
    layer = OCPLayer(p, ["goal", "w"], solver="ddp", solver_options=ocp.SolverOptions(th_stop=1e-24), maxiter=300)
    goal = torch.tensor([[1.0, 0.5, 0.0], [0.8, -0.3, 0.2]], dtype=torch.float64, requires_grad=True)
    w = torch.tensor([[1.0], [2.0]], dtype=torch.float64, requires_grad=True)
    x0 = torch.tensor([[0.0, 0.0, 0.3], [0.1, -0.2, 0.0]], dtype=torch.float64, requires_grad=True)
    xs, us = layer(goal, w, x0=x0)
    assert xs.shape == (2, 11, 3) and us.shape == (2, 10, 2)
    assert torch.allclose(xs[:, 0], x0)
    before = p.ps.copy()
    assert torch.autograd.gradcheck(lambda g, w_, x: sum(o.sum() * (i + 1) for i, o in enumerate(layer(g, w_, x0=x))) +
                                    (layer(g, w_, x0=x)[0] ** 2).sum(), (goal, w, x0), eps=1e-6, atol=1e-6, rtol=1e-5)
    np.testing.assert_array_equal(p.ps, before)   # the problem's own values are restored
    # two workers give the same solutions and gradients as one process
    pooled = OCPLayer(p, ["goal", "w"], solver="ddp", solver_options=ocp.SolverOptions(th_stop=1e-24), maxiter=300,
                      workers=2)
    try:
        for lay in (layer, pooled):
            goal.grad = None
            xs, us = lay(goal, w, x0=x0)
            (xs.square().sum() + us.sum()).backward()
            if lay is layer:
                ref = (xs.detach().clone(), goal.grad.clone())
        np.testing.assert_allclose(xs.detach().numpy(), ref[0].numpy(), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(goal.grad.numpy(), ref[1].numpy(), rtol=1e-8, atol=1e-10)
    finally:
        pooled.close()


def test_ocp_layer_refuses_bad_inputs_and_unconverged_solves():
    torch = pytest.importorskip("torch")
    from crocas.learned_terminal import OCPLayer

    p = unicycle(T=5)
    with pytest.raises(ValueError, match="no parameter 'gaol'"):
        OCPLayer(p, ["gaol"])
    layer = OCPLayer(p, ["goal"])
    with pytest.raises(ValueError, match=r"goal: expected a tensor of shape \(2, 3\)"):
        layer(torch.zeros(2, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="finite"):
        layer(torch.full((1, 3), float("nan"), dtype=torch.float64))
    stingy = OCPLayer(p, ["goal"], maxiter=1)
    with pytest.raises(SensitivityError, match="MAX_ITER"):
        stingy(torch.tensor([[3.0, 2.0, 1.0]], dtype=torch.float64))
    # a solve from the previous call's solution that fails is retried once from the cold start (and only raises if
    # that fails too): here a warm start whose cost overflows
    goal = torch.tensor([[1.0, 0.5, 0.2]], dtype=torch.float64)
    xs, us = layer(goal)
    layer._warm[0] = ([np.full(3, 1e200)] * 6, [np.full(2, 1e200)] * 5)
    xs2, us2 = layer(goal)
    torch.testing.assert_close(xs2, xs, rtol=1e-9, atol=1e-9)


def _unicycle_recipe():
    return unicycle(T=10)


def test_ocp_layer_on_ray_gives_the_in_process_solutions_and_gradients():
    torch = pytest.importorskip("torch")
    pytest.importorskip("ray")
    import sys

    from ray import cloudpickle

    from crocas import learned_terminal as lt

    cloudpickle.register_pickle_by_value(sys.modules[__name__])   # Ray workers cannot import this test module
    p = unicycle(T=10)
    opts = ocp.SolverOptions(th_stop=1e-24)
    local = lt.OCPLayer(p, ["goal", "w"], solver="ddp", solver_options=opts, maxiter=300)
    remote = lt.OCPLayer(p, ["goal", "w"], solver="ddp", solver_options=opts, maxiter=300,
                         executor=lt.RayExecutor(num_cpus=2, init_kwargs={"object_store_memory": 100 * 2**20}),
                         make_problem=_unicycle_recipe)
    goal = torch.tensor([[1.0, 0.5, 0.0], [0.8, -0.3, 0.2], [0.2, 0.9, -0.4]], dtype=torch.float64, requires_grad=True)
    w = torch.tensor([[1.0], [2.0], [0.5]], dtype=torch.float64)
    try:
        got = []
        for lay in (local, remote):
            goal.grad = None
            xs, us = lay(goal, w)
            (xs.square().sum() + us.sum()).backward()
            got.append((xs.detach().numpy(), goal.grad.numpy().copy()))
        np.testing.assert_allclose(got[1][0], got[0][0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(got[1][1], got[0][1], rtol=1e-8, atol=1e-10)
    finally:
        remote.close()
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    with pytest.raises(ValueError, match="make_problem: a Ray executor needs"):
        lt.OCPLayer(p, ["goal"], executor=lt.RayExecutor(num_cpus=1))


# ---- regressions of the review of the change ------------------------------------------------------
def test_ipopt_oracle_with_bounds_counts_only_the_active_ones_and_of_ipopt_fixes_them():
    """CasADi counts a bound with any non-zero multiplier as active (IPOPT's never are exactly zero): the oracle
    returned du/dθ = 0 for controls far from their bounds. And Sensitivities.of(SolverIpopt) took controls 1e-13
    inside an active bound for free ones, and refused the solution."""
    p = unicycle(u_bounds=([-100, -100], [100, 100]))   # never active
    s = solve(p, box=True)
    J = s.sensitivities().jacobian("goal")
    dX, dU = ocp.SolverIpopt(p, tol=1e-12, constr_viol_tol=1e-12).parameter_jacobian(s.xs, s.us)
    close(J.us, dU[:, :, 3 + p._index["goal"]].sum(axis=2), 1e-8)
    q = unicycle(u_bounds=([-0.6, -0.6], [0.6, 0.6]))   # active at several nodes
    box = solve(q, box=True)
    ip = ocp.SolverIpopt(q, tol=1e-12, constr_viol_tol=1e-12)
    assert ip.solve(box.xs, box.us).converged
    S_ip, S_box = ocp.Sensitivities.of(ip), box.sensitivities()
    np.testing.assert_array_equal(S_ip.free, S_box.free)
    close(S_ip.jacobian("goal").xs, S_box.jacobian("goal").xs, 1e-7)
    dX, dU = ip.parameter_jacobian(box.xs, box.us)
    close(S_box.jacobian("goal").us, dU[:, :, 3 + q._index["goal"]].sum(axis=2), 1e-7)
    with pytest.raises(ValueError, match="IPOPT ended"):
        ocp.SolverIpopt(q, max_iter=2).parameter_jacobian()
    with pytest.raises(ValueError, match=r"directions: expected finite values of shape \("):
        ip.parameter_jacobian(box.xs, box.us, directions=np.zeros((5, 1)))


def test_a_switch_in_a_branch_not_taken_is_no_kink():
    """The n-link pendulum's soft joint limit, if_else(|q| > limit, push(sign(q)), u), at q = 0: sign(q) is in the
    branch not taken and |q| only feeds the comparison; the solution is that of the problem without the limit."""
    from crocas.models.systems.nlink_pendulum import NLinkPendulumDynamics

    sols = []
    for limit in ({"joint_limit": 1.0, "limited_joints": (1,)}, {}):
        dyn = NLinkPendulumDynamics(2, **limit)
        tgt = ocp.Parameter("tgt", 4, [0.3, 0.2, 0.0, 0.0])
        c = lambda w: ocp.Costs().add("x", ocp.StateResidual(dyn.state, tgt), w)  # noqa: E731
        run = ocp.IntegratedActionModel(dyn, c(1.0).add("u", ocp.ControlResidual(2), 1e-2), dt=0.05, name=f"lim{len(limit)}")
        term = ocp.IntegratedActionModel(dyn, c(10.0), dt=0.0, name=f"lim{len(limit)}_T")
        p = ocp.ShootingProblem(np.zeros(4), [run] * 15, term)
        sols.append(solve(p).sensitivities().jacobian("tgt"))
    close(sols[0].xs, sols[1].xs, 1e-12)


def test_layers_with_workers_can_be_replaced_and_are_collected():
    torch = pytest.importorskip("torch")
    import gc
    import weakref

    from crocas.learned_terminal import OCPLayer

    p = unicycle(T=8)
    g = torch.tensor([[1.0, 0.5, 0.0], [0.8, -0.3, 0.2]], dtype=torch.float64)
    refs = []
    for _ in range(2):   # a new layer replacing the previous one (a loop, a notebook cell run again)
        layer = OCPLayer(p, ["goal"], solver="ddp", workers=2)
        xs, _ = layer(g)
        assert xs.shape == (2, 9, 3)
        refs.append(weakref.ref(layer))
    del layer, xs
    gc.collect()
    assert all(r() is None for r in refs)
    with pytest.raises(ValueError, match="goal: expected a torch.Tensor"):
        OCPLayer(p, ["goal"])(np.zeros((1, 3)))


def test_bad_arguments_are_named():
    p = unicycle(T=5)
    s = solve(p)
    S = s.sensitivities()
    with pytest.raises(ValueError, match="dus: "):
        S.gradient(np.zeros((6, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="status: expected None or an ocp.SolverStatus"):
        Sensitivities(p, s.xs, s.us, status="CONVERGED")
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=x[0] ** 2, name="mixed_T")
    mixed = ocp.ShootingProblem([1.0], [ocp.ActionModel(x, u, x + u, cost=u[0] ** 2, name="mixed_u"),
                                        ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=x[0] ** 2, name="mixed_0")], term)
    with pytest.raises(ValueError, match="per-node control sizes"):
        ocp.SolverIpopt(mixed).parameter_jacobian()


def test_kernels_above_the_compile_limit_run_interpreted_with_the_same_results(monkeypatch, capsys):
    """A legged robot's exact Hessians (1.5–3.1 M instructions) are not handed to gcc: above COMPILE_LIMIT a kernel
    runs in CasADi's virtual machine, says so, and gives what the compiled one gives."""
    from crocas.ocp.sensitivities import solution

    p = unicycle()
    S = solve(p).sensitivities()
    J, G = S.jacobian("goal"), S.gradient(np.ones((21, 3)), np.ones((20, 2)))
    q = unicycle()   # new models: new kernels
    monkeypatch.setattr(solution, "COMPILE_LIMIT", 10)
    S2 = solve(q).sensitivities()
    assert "evaluated by CasADi's virtual machine, not compiled" in capsys.readouterr().err
    close(S2.jacobian("goal").xs, J.xs, 1e-12)
    np.testing.assert_allclose(S2.gradient(np.ones((21, 3)), np.ones((20, 2)))["goal"], G["goal"], rtol=1e-12)


def test_sensitivities_of_one_problem_at_two_solutions_keep_their_own_terms():
    """Objects built on the same problem share its kernels' arrays (each evaluation overwrites them; the newest
    object's terms are views of them): an older object copies its terms out before a newer one is evaluated, so its
    jacobian and gradient stay those of its own solution — against an object built alone at the same point."""
    gx, gu = np.ones((21, 3)), np.ones((20, 2))
    p = unicycle()
    first = solve(p).sensitivities()
    J, G = first.jacobian("w"), first.gradient(gx, gu)
    p.set_parameter("goal", [0.5, -0.5, 0.3])
    second = solve(p).sensitivities()    # overwrites the shared arrays
    J2, G2 = second.jacobian("w"), second.gradient(gx, gu)
    assert np.abs(J2.xs - J.xs).max() > 1e-3 and np.abs(G2["goal"] - G["goal"]).max() > 1e-3   # other solutions
    close(first.jacobian("w").xs, J.xs, 1e-14)
    np.testing.assert_allclose(first.gradient(gx, gu)["goal"], G["goal"], rtol=1e-14)
    # a third evaluation that fails half-way (not a solution: refused after its kernels ran) leaves both intact
    xs = np.array(second.X.T)
    xs[5] += 0.1
    with pytest.raises(SensitivityError, match="not a solution"):
        Sensitivities(p, xs, second.U.T)
    close(second.jacobian("w").xs, J2.xs, 1e-14)
    np.testing.assert_allclose(second.gradient(gx, gu)["w"], G2["w"], rtol=1e-14)
    close(first.jacobian("w").xs, J.xs, 1e-14)


def _second_order_both_ways(model, pad=0, terminal=False):
    """The node's second-order sensitivity kernel as built (the chain rule through the dynamics' curvature where it
    applies) and by plain AD through the resolved values; and whether the first is the chain rule's."""
    from crocas.ocp.sensitivities import kernels

    fast = kernels._second_order_through_intermediates(model, pad, "probe", terminal)
    built = kernels.second_order(model, terminal=terminal, pad=pad)
    original = kernels._second_order_through_intermediates
    try:
        kernels._second_order_through_intermediates = lambda *args: None
        plain = kernels.second_order(model, terminal=terminal, pad=pad)
    finally:
        kernels._second_order_through_intermediates = original
    return built, plain, fast is not None


def _random_states(robot, n, rng, center, spread):
    """``n`` states with ``q = center + spread·N(0, 1)`` (a free-flyer's quaternion normalised) and ``v ~ N(0, 1)``."""
    states = []
    for _ in range(n):
        q = np.asarray(center, dtype=float) + spread * rng.standard_normal(robot.nq)
        if robot.has_free_flyer:
            q[3:7] /= np.linalg.norm(q[3:7])
        states.append(np.concatenate([q, rng.standard_normal(robot.nv)]))
    return states


def _first_order_both_ways(model):
    """The node's first-order sensitivity kernel as built (the chain rule through the intermediates' Jacobians) and
    by plain AD through the resolved values (the chart of its calc Function)."""
    from crocas.ocp.sensitivities import kernels

    assert kernels._first_order_through_intermediates(model, False, "probe") is not None
    built = kernels.first_order(model)
    original = kernels._first_order_through_intermediates
    try:
        kernels._first_order_through_intermediates = lambda *args: None
        plain = kernels.first_order(model)
    finally:
        kernels._first_order_through_intermediates = original
    return built, plain


def _assert_same_kernels(model, states, rng, values=None):
    """Both sensitivity kernels of ``model`` equal their plain-AD versions at ``states`` (random controls,
    costates and reference states); the second-order one through the dynamics' curvature and smaller, reading the
    curvature members' values and Jacobians from the first-order one's outputs (``z, Z``: fed here as the horizon
    feeds them) instead of computing them again."""
    from crocas.ocp.problem import PaddedNode

    pad = model.nu - model.model.nu if isinstance(model, PaddedNode) else 0
    built, plain, used = _second_order_both_ways(model, pad)
    assert used and built.n_instructions() < plain.n_instructions()
    first, first_plain = _first_order_both_ways(model)
    assert "z" in built.name_in() and "Z" in first.name_out()
    for x in states:
        xref = np.asarray(model.state.integrate(x, 0.1 * rng.standard_normal(model.ndx))).ravel()
        u = 10 * rng.standard_normal(model.nu)
        pv = model.p_default if values is None else values
        args = (x, u, pv, rng.standard_normal(model.ndx), xref)
        f1 = first(x, u, pv, xref)
        from_first = dict(zip(first.name_out(), f1))
        extra = tuple(from_first[n] for n in ("z", "Z") if n in built.name_in())
        pairs = list(zip(built.name_out(), built(*args, *extra), plain(*args)))
        pairs += [(n, a, b) for n, a, b in zip(first.name_out(), f1, first_plain(x, u, pv, xref)) if n not in ("z", "Z")]
        for name, a, b in pairs:
            a, b = np.asarray(a), np.asarray(b)
            assert np.abs(a - b).max(initial=0.0) <= 1e-10 * (1.0 + np.abs(b).max(initial=0.0)), name


@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "rk4"])
def test_second_order_through_rnea_equals_ad_through_aba(integrator):
    """The exact Hessian of a node's Lagrangian ``ℓ + λᵀφ`` through ABA's accelerations by the RNEA identity
    (``models.FreeFwdDynamics`` supplies ``∇²(wᵀa)``) equals CasADi's AD through ABA itself, at random points far
    from any solution: with armature, a parametric weight, a nonlinear actuation ``τ(x, u)``, on a problem's
    padded view of the node, and on a free-flyer (the chart ``q ⊕ δq`` of a quaternion); RK4 uses it at its first
    stage only; an actuation with a run-time parameter (the parameter derivatives of ``a`` by AD of its value)."""
    from crocas.ocp.problem import PaddedNode

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    frame = "panda_hand"
    xs, us = ca.SX.sym("x", robot.nq + robot.nv), ca.SX.sym("u", robot.nv)
    nonlinear = models.ActuationExpression(robot, xs, us, us + 0.3 * ca.sin(xs[: robot.nv]) * us ** 2)
    rng = np.random.default_rng(3)
    cases = []
    for actuation, armature in (("full", 0.1 * np.ones(robot.nv)), (nonlinear, None)):
        dyn = models.FreeFwdDynamics(robot, armature=armature, actuation=actuation)
        costs = models.reaching_costs(dyn, frame, [0.4, 0.2, 0.5], False, {"reach": ocp.Parameter("w_probe", 1, 3.0)})
        cases.append(ocp.IntegratedActionModel(dyn, costs, dt=0.02, integrator=integrator, name=f"rnea_probe_{integrator}"))
    cases.append(PaddedNode(cases[0], robot.nv + 2))
    for m in cases if integrator != "rk4" else cases[:1]:   # RK4's plain-AD kernel is 3 M instructions: one case
        states = [np.concatenate([robot.q0 + 0.5 * rng.standard_normal(robot.nq), 2 * rng.standard_normal(robot.nv)])
                  for _ in range(3)]
        _assert_same_kernels(m, states, rng)
    if integrator == "rk4":
        return
    # a free-flyer: q ⊕ δq on SE(3), a cost on the base pose
    hector = models.load("hector")
    dyn = models.FreeFwdDynamics(hector, actuation="full")
    costs = ocp.Costs().add("pose", models.FramePlacement(hector, hector.model.frames[-1].name, (np.eye(3), np.ones(3))), 1.0) \
        .add("u", ocp.ControlResidual(dyn.nu), 1e-2)
    m = ocp.IntegratedActionModel(dyn, costs, dt=0.02, integrator=integrator, name=f"rnea_probe_ff_{integrator}")
    _assert_same_kernels(m, _random_states(hector, 3, rng, np.zeros(hector.nq), 1.0), rng)
    # a run-time parameter in τ (a motor constant): Hxp, Hup, Fp through a(p)
    k = ocp.Parameter("motor_k", 1, 2.0)
    dyn = models.FreeFwdDynamics(robot, actuation=models.ActuationExpression(robot, xs, us, k * us + 0.1 * k ** 2 * ca.sin(us)))
    m = ocp.IntegratedActionModel(dyn, models.reaching_costs(dyn, frame, [0.4, 0.2, 0.5], False), dt=0.02, name="rnea_probe_k")
    _assert_same_kernels(m, [np.concatenate([robot.q0, np.ones(robot.nv)])], rng)   # Z depends on p: ∂Z/∂p in Hxp, Hup


@pytest.mark.parametrize("case", ["solo12", "panda"])
def test_second_order_through_the_contact_kkt_equals_ad_through_it(case):
    """The same for rigid-contact dynamics: ``models.ContactFwdDynamics`` supplies ``∇²(w_aᵀa + w_λᵀλ)`` by the
    implicit function theorem on its KKT residual (RNEA, the contact Jacobians and accelerations: a tenth of the code
    of AD through the Schur-complement solve), equal to that AD — Solo12 on two feet (a free-flyer's chart,
    Baumgarte gains on a parametric contact target, damping, a cost on a contact force — on a running and on a terminal
    node) and the Panda with its hand held by a 3D contact (fixed base), also switchable (statuses as run-time
    parameters: the masked KKT rows)."""
    rng = np.random.default_rng(5)
    if case == "solo12":
        robot = models.load("solo12")
        contacts = [models.Contact3D(robot, f, "local_world_aligned", gains=(2.0, 5.0)) for f in ("FL_FOOT", "HR_FOOT")]
        actuation, damping = "floating_base", 1e-3
    else:
        robot = models.load("panda", locked=list(models.PANDA_LOCKED))
        contacts = [models.Contact3D(robot, "panda_hand", "local", gains=(0.0, 3.0), target=(0.3, 0.0, 0.5))]
        actuation, damping = "full", 0.0
    dyn = models.ContactFwdDynamics(robot, contacts, actuation=actuation, damping=damping)
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, np.concatenate([robot.q0, np.zeros(robot.nv)])), 1.0) \
        .add("u", ocp.ControlResidual(dyn.nu), 1e-2) \
        .add("f", models.ContactForce(dyn, contacts[0].name, np.array([0.0, 0.0, 10.0])), 1e-3)
    m = ocp.IntegratedActionModel(dyn, costs, dt=0.02, name=f"kkt_probe_{case}")
    states = _random_states(robot, 2, rng, robot.q0, 0.1)
    _assert_same_kernels(m, states, rng)
    # a terminal node whose cost reads the contact force: its Hxx, Hxp through the curvature too
    term = ocp.IntegratedActionModel(dyn, costs, dt=0.0, name=f"kkt_probe_{case}_T")
    built, plain, used = _second_order_both_ways(term, terminal=True)
    assert used
    for x in states:
        for name, a, b in zip(built.name_out(), built(x, term.p_default), plain(x, term.p_default)):
            a, b = np.asarray(a), np.asarray(b)
            assert np.abs(a - b).max(initial=0.0) <= 1e-10 * (1.0 + np.abs(b).max(initial=0.0)), name
    if case == "panda":
        switchable = models.ContactFwdDynamics(robot, contacts, switchable=True, damping=1e-3)
        m = ocp.IntegratedActionModel(switchable, ocp.Costs().add("u", ocp.ControlResidual(switchable.nu), 1.0), dt=0.02,
                                      name="kkt_probe_switchable")
        for status in (1.0, 0.0):
            values = m.p_default.copy()
            values[[i for i, q in enumerate(m.parameters) if q.name.endswith(".active")]] = status
            _assert_same_kernels(m, states, rng, values)


def test_discrete_parameters_have_no_sensitivities():
    """A contact's on/off status (a parameter with ``allowed`` values) is a switch: ``jacobian`` refuses it by name,
    ``gradient`` has no entry for it, the OCP layer refuses to take it, and the kernels' columns for it are zero —
    the continuous parameters' sensitivities are unchanged (finite differences of re-solves)."""
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    hold = np.array([0.3, 0.0, 0.5])
    contact = models.Contact3D(robot, "panda_hand", "local_world_aligned", gains=(5.0, 20.0), target=ocp.Parameter("hold", 3, hold))
    dyn = models.ContactFwdDynamics(robot, [contact], switchable=True, damping=1e-6)
    x_ref = np.concatenate([robot.q0, np.zeros(robot.nv)])
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, x_ref), 1.0).add("u", models.ControlGravity(robot), 1e-3)
    run = ocp.IntegratedActionModel(dyn, costs, dt=0.02, name="discrete_probe")
    term = ocp.IntegratedActionModel(dyn, ocp.Costs().add("x", ocp.StateResidual(dyn.state, x_ref), 10.0), dt=0.0,
                                     name="discrete_probe_T")
    p = ocp.ShootingProblem(x_ref, [run] * 6, term)
    p.set_parameter(f"{contact.name}.active", 0.0)
    p.set_parameter(f"{contact.name}.active", 1.0, nodes=[2, 3])
    s = solve(p, compiled=False)   # (a model used nowhere else: the virtual machine spares its compiles)
    S = Sensitivities(p, s.xs, s.us, backend="interpreted")
    with pytest.raises(SensitivityError, match="discrete parameter"):
        S.jacobian(f"{contact.name}.active")
    G = S.gradient(np.ones((7, p.nx)), np.ones((6, p.nu)))
    assert f"{contact.name}.active" not in G
    J = S.jacobian("hold")
    np.testing.assert_allclose(G["hold"], J.xs.sum(axis=(0, 1)) + J.us.sum(axis=(0, 1)), rtol=1e-9)
    # the adjoint of a random loss for every continuous parameter (the contact's Jacobians depend on "hold": ∂Z/∂p;
    # the state targets reach Hxp on a diagonal only: the adjoint's masks) against the forward sensitivities
    rng = np.random.default_rng(12)
    gx, gu = rng.standard_normal((7, p.ndx)), rng.standard_normal((6, p.nu))
    G = S.gradient(gx, gu, coordinates=False)
    assert set(G) == {"hold", "x.xref", "x0"}
    for name in G:
        Jn = S.jacobian(name)
        ref = np.einsum("tim,ti->m", Jn.xs, gx) + np.einsum("tim,ti->m", Jn.us, gu)
        np.testing.assert_allclose(np.ravel(G[name]), ref, rtol=1e-9, atol=1e-10 * max(1.0, np.abs(ref).max()))
    fx, fu = finite_differences(p, "hold", hold.copy(), None, compiled=False)
    close(J.xs, fx, 1e-5)
    close(J.us, fu, 1e-5)
    from crocas.learned_terminal import OCPLayer

    with pytest.raises(ValueError, match="discrete parameter"):
        OCPLayer(p, [f"{contact.name}.active"])


@pytest.mark.parametrize("switchable", [False, True], ids=["fixed", "switchable"])
def test_second_order_through_the_impulse_kkt_equals_ad_through_it(switchable):
    """The same for a touch-down (``models.ImpulseDynamics``: ``v⁺, Λ`` of the impulse KKT system, restitution and
    damping) on Solo12's two feet, with a cost on an impulse; switchable (statuses as parameters, one foot off)."""
    rng = np.random.default_rng(7)
    robot = models.load("solo12")
    impulses = [models.Impulse3D(robot, f, "local_world_aligned") for f in ("FL_FOOT", "HR_FOOT")]
    dyn = models.ImpulseDynamics(robot, impulses, r_coeff=0.2, damping=1e-4, switchable=switchable)
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, np.concatenate([robot.q0, np.zeros(robot.nv)])), 1.0) \
        .add("f", models.ContactForce(dyn, impulses[0].name, np.array([0.0, 0.0, 1.0])), 1e-2)
    m = models.ImpulseActionModel(dyn, costs, name=f"impulse_probe_{switchable}")
    values = m.p_default.copy()
    if switchable:
        values[[i for i, q in enumerate(m.parameters) if q.name == f"{impulses[1].name}.active"]] = 0.0
    _assert_same_kernels(m, _random_states(robot, 2, rng, robot.q0, 0.1), rng, values)


@BACKENDS
def test_vector_pass_on_the_kept_factorisation_is_the_full_riccati_pass(compiled):
    """``kernels.value_gradients`` (the solves after the build: matrix–vector products on the kept ``K, Vxx`` and
    Cholesky factors) gives the full Riccati pass's ``k, Vx`` for the same linear terms and offsets — random data,
    gaps included, compiled and interpreted."""
    from crocas.ocp.backend.compiled.codegen import CFLAGS_LIGHT, compile_function
    from crocas.ocp.backend.protocol import backward_arrays
    from crocas.ocp.backend.reference.riccati import riccati
    from crocas.ocp.sensitivities import kernels

    rng = np.random.default_rng(11)
    T, ndx, nu = 9, 5, 3
    F = lambda *shape: np.asfortranarray(rng.standard_normal(shape))  # noqa: E731
    def spd(n):
        A = rng.standard_normal((n, n))
        return A @ A.T + n * np.eye(n)
    deriv = {"Fx": F(ndx, T * ndx), "Fu": F(ndx, T * nu), "Lx": F(ndx, T), "Lu": F(nu, T),
             "Lxx": np.asfortranarray(np.hstack([spd(ndx) for _ in range(T)])), "Lxu": 0.1 * F(ndx, T * nu),
             "Luu": np.asfortranarray(np.hstack([spd(nu) for _ in range(T)])), "Lx_T": F(ndx, 1), "Lxx_T": spd(ndx)}
    fs = F(ndx, T + 1)
    out = backward_arrays(T, ndx, nu)
    assert riccati(deriv, fs, 0.0, True, out)
    L = np.linalg.cholesky(out["Quu"].reshape(nu, nu, T, order="F").transpose(2, 0, 1))
    fn = kernels.value_gradients(ndx, nu, T)
    fn = compile_function(fn, CFLAGS_LIGHT) if compiled else fn
    res = fn(Fx=deriv["Fx"], Fu=deriv["Fu"], K=out["K"], Quu_chol=L.transpose(1, 2, 0).reshape(nu, T * nu, order="F"),
             Vxx=out["Vxx"], fs=fs, qx=deriv["Lx"], qu=deriv["Lu"], qT=deriv["Lx_T"])
    np.testing.assert_allclose(np.asarray(res["k"]), out["k"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(res["Vx"]), out["Vx"], rtol=1e-10, atol=1e-12)
