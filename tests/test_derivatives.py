"""Exact derivatives: every model, residual and activation against central finite differences."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from factories import FACTORIES, MANIFOLD_FACTORIES

from crocas import ocp
from crocas.ocp.backend.compiled import codegen
from crocas.ocp.actions.protocol import DIFF_OUTPUTS

H = 1e-6


def fd_jacobian(f, z, h=H):
    f0 = np.atleast_1d(f(z))
    J = np.zeros((f0.size, z.size))
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = h
        J[:, i] = (np.atleast_1d(f(z + e)) - np.atleast_1d(f(z - e))) / (2 * h)
    return J


def sample_point(model, rng):
    return rng.uniform(-0.8, 0.8, model.nx), rng.uniform(-0.8, 0.8, model.nu)


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_action_model_derivatives_match_finite_differences(name):
    model = FACTORIES[name]()
    rng = np.random.default_rng(42)
    for _ in range(3):
        x, u = sample_point(model, rng)
        d = model.calc_diff(x, u)
        xnext, cost = model.calc(x, u)
        np.testing.assert_allclose(d.xnext, xnext, atol=1e-14)
        assert d.cost == pytest.approx(cost, abs=1e-14)
        tol = dict(rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(d.Fx, fd_jacobian(lambda z: model.calc(z, u)[0], x), **tol)
        np.testing.assert_allclose(d.Lx, fd_jacobian(lambda z: model.calc(z, u)[1], x).ravel(), **tol)
        if model.nu:
            np.testing.assert_allclose(d.Fu, fd_jacobian(lambda z: model.calc(x, z)[0], u), **tol)
            np.testing.assert_allclose(d.Lu, fd_jacobian(lambda z: model.calc(x, z)[1], u).ravel(), **tol)
        for M in (d.Lxx, d.Luu):
            np.testing.assert_allclose(M, M.T, atol=1e-12)


@pytest.mark.parametrize("name", ["raw_exact_cost", "lqr", "lqr_terminal"])
def test_exact_cost_hessians_match_finite_differences_of_gradients(name):
    model = FACTORIES[name]()
    x, u = sample_point(model, np.random.default_rng(1))
    d = model.calc_diff(x, u)
    z = np.concatenate([x, u])
    nx = model.nx

    def grad(zz):
        dd = model.calc_diff(zz[:nx], zz[nx:])
        return np.concatenate([dd.Lx, dd.Lu])

    Hfd = fd_jacobian(grad, z)
    Hm = np.block([[d.Lxx, d.Lxu], [d.Lxu.T, d.Luu]])
    np.testing.assert_allclose(Hm, Hfd, rtol=1e-5, atol=1e-6)


def test_gauss_newton_hessian_is_RT_W_R():
    model = FACTORIES["raw_residual_weights"]()
    x, u = np.array([0.3, -0.4]), np.array([0.2, 0.7])
    d = model.calc_diff(x, u)

    def r(z):
        return np.array([np.sin(z[0]) * z[3], z[1] ** 2 - z[2], z[0] * z[1]])

    R = fd_jacobian(r, np.concatenate([x, u]))
    W = np.diag([1.0, 2.0, 0.5])
    GN = R.T @ W @ R
    np.testing.assert_allclose(d.Lxx, GN[:2, :2], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(d.Lxu, GN[:2, 2:], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(d.Luu, GN[2:, 2:], rtol=1e-6, atol=1e-8)
    assert d.cost == pytest.approx(0.5 * r(np.concatenate([x, u])) @ W @ r(np.concatenate([x, u])))


ACTIVATIONS = {
    "quadratic": ocp.Quadratic(),
    "weighted": ocp.WeightedQuadratic([1.0, 2.0, 0.1]),
    "barrier": ocp.QuadraticBarrier([-0.5, -np.inf, 0.0], [0.5, 0.2, np.inf]),
    "smooth1norm": ocp.Smooth1Norm(eps=0.3),
}


@pytest.mark.parametrize("name", sorted(ACTIVATIONS))
def test_activation_derivatives_match_finite_differences(name):
    act = ACTIVATIONS[name]
    rs = ca.SX.sym("r", 3)
    f = ca.Function("a", [rs], list(act.derivatives(rs)))
    rng = np.random.default_rng(3)
    for _ in range(5):
        r = rng.uniform(-1, 1, 3)
        a, Ar, Arr = (np.asarray(v) for v in f(r))
        val = lambda z: float(f(z)[0])  # noqa: E731
        np.testing.assert_allclose(Ar.ravel(), fd_jacobian(val, r).ravel(), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(Arr, fd_jacobian(lambda z: np.asarray(f(z)[1]).ravel(), r), rtol=1e-5, atol=1e-6)


def test_activation_values():
    r = np.array([0.7, -0.3, 0.4])
    rs = ca.SX.sym("r", 3)
    val = lambda act: float(ca.Function("a", [rs], [act.value(rs)])(r))  # noqa: E731
    assert val(ocp.Quadratic()) == pytest.approx(0.5 * r @ r)
    assert val(ocp.WeightedQuadratic([1.0, 2.0, 0.1])) == pytest.approx(0.5 * (r**2 @ [1.0, 2.0, 0.1]))
    # only entry 0 leaves its box ([-0.5, 0.5]), by 0.2
    assert val(ACTIVATIONS["barrier"]) == pytest.approx(0.5 * 0.2**2)
    assert val(ocp.Smooth1Norm(eps=0.3)) == pytest.approx(np.sum(np.sqrt(0.3 + r**2)))


@pytest.mark.parametrize("residual_name", ["state", "control", "expression"])
def test_residual_jacobians_reach_the_model_exactly(residual_name):
    """Each residual through a cost of an action model: ``Lx = Rxᵀr``, ``Lu = Ruᵀr``, ``Lxx = RxᵀRx``,
    ``Luu = RuᵀRu`` against hand-derived r, Rx, Ru (not CasADi's own Jacobian of the same expression)."""
    st = ocp.StateVector(3)
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    xv, uv = np.array([0.3, -0.1, 0.5]), np.array([0.2, -0.6])
    xref, uref = np.array([0.1, -0.2, 0.3]), np.array([0.4, 0.1])
    residual, r, Rx, Ru = {
        "state": (ocp.StateResidual(st, xref), xv - xref, np.eye(3), np.zeros((3, 2))),
        "control": (ocp.ControlResidual(2, uref), uv - uref, np.zeros((2, 3)), np.eye(2)),
        "expression": (
            ocp.ExpressionResidual(x, u, ca.vertcat(ca.sin(x[0] * u[1]), x[1] + x[2] ** 3)),
            np.array([np.sin(xv[0] * uv[1]), xv[1] + xv[2] ** 3]),
            np.array([[uv[1] * np.cos(xv[0] * uv[1]), 0, 0], [0, 1, 3 * xv[2] ** 2]]),
            np.array([[0, xv[0] * np.cos(xv[0] * uv[1])], [0, 0]]),
        ),
    }[residual_name]
    model = ocp.ActionModel(x, u, next_state=x, costs=ocp.Costs().add("r", residual, 1.0))
    d = model.calc_diff(xv, uv)
    assert d.cost == pytest.approx(0.5 * r @ r, rel=1e-14)
    np.testing.assert_allclose(d.Lx, Rx.T @ r, atol=1e-14)
    np.testing.assert_allclose(d.Lu, Ru.T @ r, atol=1e-14)
    np.testing.assert_allclose(d.Lxx, Rx.T @ Rx, atol=1e-14)
    np.testing.assert_allclose(d.Lxu, Rx.T @ Ru, atol=1e-14)
    np.testing.assert_allclose(d.Luu, Ru.T @ Ru, atol=1e-14)


def test_rk4_gauss_newton_is_exact_for_linear_dynamics_and_quadratic_costs():
    """With ẋ = Ax + Bu and quadratic residuals, the stage chain is linear: GN Hessian = true Hessian."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    A, B = ca.DM([[0.0, 1.0], [-2.0, -0.3]]), ca.DM([[0.0], [1.0]])
    dyn = ocp.Dynamics(x, u, ca.mtimes(A, x) + ca.mtimes(B, u))
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, [1.0, 0.0]), 2.0).add("u", ocp.ControlResidual(1), 0.5)
    model = ocp.IntegratedActionModel(dyn, costs, dt=0.1, integrator="rk4")
    xv, uv = np.array([0.2, -0.4]), np.array([0.3])
    d = model.calc_diff(xv, uv)
    z = np.concatenate([xv, uv])
    grad = lambda zz: np.concatenate([model.calc_diff(zz[:2], zz[2:]).Lx, model.calc_diff(zz[:2], zz[2:]).Lu])  # noqa: E731
    Hfd = fd_jacobian(grad, z)
    np.testing.assert_allclose(np.block([[d.Lxx, d.Lxu], [d.Lxu.T, d.Luu]]), Hfd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("integrator,order", [("euler", 1), ("rk2", 2), ("rk3", 3), ("rk4", 4)])
def test_integrator_convergence_order(integrator, order):
    """Error of x(t=0.8) vs a fine RK4 reference shrinks like dtᵒʳᵈᵉʳ when dt halves."""
    dyn = FACTORIES["pendulum_rk4"]().differential.dynamics
    x0, u = np.array([0.5, 0.0]), np.array([0.3])

    def simulate(dt, scheme):
        m = ocp.IntegratedActionModel(dyn, dt=dt, integrator=scheme)
        x = x0
        for _ in range(int(round(0.8 / dt))):
            x = m.calc(x, u)[0]
        return x

    ref = simulate(0.8 / 4096, "rk4")
    errs = [np.linalg.norm(simulate(0.8 / n, integrator) - ref) for n in (16, 32, 64)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.25), rates


def _manifold_point(model, rng):
    """A random state of a free-flyer model near its default (unit quaternion) and a random control."""
    x = np.asarray(model.state.zero(), dtype=float).copy()
    nq = model.nx - model.ndx // 2
    x[:3] += 0.1 * rng.standard_normal(3)
    quat = np.array([0.0, 0.0, 0.0, 1.0]) + 0.2 * rng.standard_normal(4)
    x[3:7] = quat / np.linalg.norm(quat)
    x[7:nq] += 0.3 * rng.standard_normal(nq - 7)
    x[nq:] = 0.3 * rng.standard_normal(model.ndx // 2)
    return x, 0.3 * rng.standard_normal(model.nu)


@pytest.mark.parametrize("name", sorted(FACTORIES) + sorted(MANIFOLD_FACTORIES))
def test_compiled_node_kernel_equals_the_interpreted_one(name):
    """The contract on the compiled backend: every output of the kernel solvers evaluate by default (the
    model's ``diff_fn`` code-generated, over several nodes at once) equals the interpreted ``diff_fn``,
    which the finite-difference tests above hold to the model's own ``calc``."""
    model = (FACTORIES | MANIFOLD_FACTORIES)[name]()
    rng = np.random.default_rng(5)
    n = 3
    points = [(sample_point(model, rng) if name in FACTORIES else _manifold_point(model, rng)) for _ in range(n)]
    X = np.column_stack([x for x, _ in points])
    U = np.column_stack([u for _, u in points]) if model.nu else np.zeros((0, n))
    P = np.tile(model.p_default[:, None], (1, n))
    compiled = codegen.compile_batched(model.diff_fn)(n)(x=X, u=U, p=P)
    sizes = {"xnext": 1, "cost": 1, "Fx": model.ndx, "Fu": model.nu, "Lx": 1, "Lu": 1, "Lxx": model.ndx,
             "Lxu": model.nu, "Luu": model.nu}
    for k, (x, u) in enumerate(points):
        ref = model.diff_fn(x=x, u=u, p=model.p_default)
        for out in DIFF_OUTPUTS:
            w = sizes[out]
            block = np.asarray(compiled[out])[:, k * w : (k + 1) * w]
            want = np.asarray(ca.densify(ref[out]))
            np.testing.assert_allclose(block.reshape(want.shape), want, rtol=1e-12, atol=1e-12, err_msg=f"{name} node {k} {out}")


def _tangent_fd(model, x, u, h=1e-6):
    """``Fx, Fu, Lx, Lu`` by central differences in the tangent space (x ⊕ δ, difference of the next states)."""
    xs, dxs, x1 = ca.SX.sym("x", model.nx), ca.SX.sym("dx", model.ndx), ca.SX.sym("x1", model.nx)
    integrate = ca.Function("i", [xs, dxs], [model.state.integrate(xs, dxs)])
    diff = ca.Function("d", [xs, x1], [model.state.difference(xs, x1)])
    xn = model.calc(x, u)[0]
    Fx, Lx = np.zeros((model.ndx, model.ndx)), np.zeros(model.ndx)
    for i in range(model.ndx):
        e = np.zeros(model.ndx)
        e[i] = h
        (xp, cp), (xm, cm) = (model.calc(np.asarray(integrate(x, s * e)).ravel(), u) for s in (1.0, -1.0))
        Fx[:, i] = (np.asarray(diff(xn, xp)).ravel() - np.asarray(diff(xn, xm)).ravel()) / (2 * h)
        Lx[i] = (cp - cm) / (2 * h)
    Fu, Lu = np.zeros((model.ndx, model.nu)), np.zeros(model.nu)
    for i in range(model.nu):
        e = np.zeros(model.nu)
        e[i] = h
        (xp, cp), (xm, cm) = model.calc(x, u + e), model.calc(x, u - e)
        Fu[:, i] = (np.asarray(diff(xn, xp)).ravel() - np.asarray(diff(xn, xm)).ravel()) / (2 * h)
        Lu[i] = (cp - cm) / (2 * h)
    return Fx, Fu, Lx, Lu


@pytest.mark.parametrize("name", sorted(MANIFOLD_FACTORIES))
def test_contact_and_impulse_node_derivatives_match_tangent_finite_differences(name):
    model = MANIFOLD_FACTORIES[name]()
    rng = np.random.default_rng(11)
    x, u = _manifold_point(model, rng)
    d = model.calc_diff(x, u)
    Fx, Fu, Lx, Lu = _tangent_fd(model, x, u)
    tol = dict(rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(d.Fx, Fx, **tol)
    np.testing.assert_allclose(d.Lx, Lx, **tol)
    if model.nu:
        np.testing.assert_allclose(d.Fu, Fu, **tol)
        np.testing.assert_allclose(d.Lu, Lu, **tol)
    for M in (d.Lxx, d.Luu):
        np.testing.assert_allclose(M, M.T, atol=1e-9)
