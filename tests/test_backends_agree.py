"""Differential test of the two solver backends on node-model shapes nobody writes by hand.

Random small problems (seeded, so a failure reproduces) mix every way of declaring a node — ``residual=``,
``cost=``, ``costs=`` with every activation (weights and bounds also as run-time parameters), LQR models
and LQR terminals used as coasting nodes, integrated ``Dynamics`` with every integrator, cost-free nodes —
with nx from 1 to 4, nodes of nu = 0 among nodes with controls, several models of one structure, control
boxes and parameters with a value per node. On each problem the compiled backend (the default), the
interpreted one and the NumPy reference must give the same node derivatives and the same solves (status,
iterations, cost, trajectory), and the cost the reference reports must be the problem's cost of the
trajectory it returns — an independent check of the forward pass. The node derivatives are also held to central finite differences.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp
from crocas.ocp.backend import DERIVATIVES

BACKENDS = ("compiled", "interpreted", "reference")

SEEDS = range(int(__import__("os").environ.get("CROCAS_FUZZ_SEEDS", 24)))


class _Maker:
    """Random node models of one problem (state size ``nx``) from the generator ``rng``."""

    def __init__(self, rng: np.random.Generator, nx: int):
        self.rng, self.nx = rng, nx
        self.count = 0

    def _dynamics(self, x: ca.SX, u: ca.SX) -> ca.SX:
        rng, nx, nu = self.rng, self.nx, u.size1()
        A = 0.2 * rng.standard_normal((nx, nx))
        out = ca.mtimes(ca.DM(A), ca.sin(x))
        if nu:
            out += ca.mtimes(ca.DM(rng.standard_normal((nx, nu))), u)
        return out

    def _param(self, role: str, size: int, low: float, high: float) -> ocp.Parameter:
        self.count += 1
        return ocp.Parameter(f"{role}{self.count}", size, self.rng.uniform(low, high, size))

    def _activation(self, nr: int):
        kind = self.rng.integers(5)
        if kind == 0:
            return ocp.Quadratic()
        if kind == 1:
            return ocp.WeightedQuadratic(self._param("w", nr, 0.5, 2.0) if self.rng.random() < 0.5 else self.rng.uniform(0.5, 2.0, nr))
        if kind == 2:
            lb = self._param("lb", nr, -0.6, -0.2) if self.rng.random() < 0.5 else self.rng.uniform(-0.6, -0.2, nr)
            ub = self.rng.uniform(0.2, 0.6, nr)
            if self.rng.random() < 0.3:
                ub[0] = np.inf
            return ocp.QuadraticBarrier(lb, ub)
        if kind == 3:
            return ocp.Smooth1Norm(eps=float(self.rng.uniform(0.5, 2.0)))
        return None

    def model(self, nu: int, family: str | None = None, terminal: bool = False) -> ocp.ActionModelAbstract:
        rng, nx = self.rng, self.nx
        families = ["residual", "cost", "costs", "lqr", "integrated", "free"] + ([] if terminal else ["box"])
        family = family or families[rng.integers(len(families))]
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        dt = 0.1
        if family == "lqr":
            data = models.lqr_data(np.eye(nx) + 0.1 * rng.standard_normal((nx, nx)), rng.standard_normal((nx, max(nu, 1)))[:, :nu],
                                   np.eye(nx), np.eye(nu), q=0.1 * rng.standard_normal(nx), r=0.1 * rng.standard_normal(nu))
            return models.lqr(data, terminal=nu == 0)
        if family == "integrated":
            dyn = ocp.Dynamics(x, u, self._dynamics(x, u))
            costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, rng.uniform(-1, 1, nx)), float(rng.uniform(0.5, 2)),
                                    self._activation(nx))
            if nu:
                costs.add("u", ocp.ControlResidual(nu), 0.1)
            integrator = list(ocp.INTEGRATORS)[rng.integers(len(ocp.INTEGRATORS))] if nx % 2 == 0 else \
                ["euler", "rk2", "rk3", "rk4"][rng.integers(4)]
            return ocp.IntegratedActionModel(dyn, costs, dt=0.0 if terminal else dt, integrator=integrator)
        xnext = x if terminal else x + dt * self._dynamics(x, u)
        if family == "free":   # cost-free; with controls, their cost alone (a cost-free control makes Quu singular up
            # to the regularisation when nu > rank Fu: the gains then amplify round-off, and iterates of two backends part)
            return ocp.ActionModel(x, u, next_state=xnext) if nu == 0 else ocp.ActionModel(x, u, next_state=xnext, residual=u)
        if family == "residual":
            target = self._param("target", nx, -1, 1) if rng.random() < 0.5 else rng.uniform(-1, 1, nx)
            r = ca.vertcat(ca.sin(x) - target, u) if nu else ca.sin(x) - target
            return ocp.ActionModel(x, u, next_state=xnext, residual=r, weights=rng.uniform(0.5, 2, nx + nu))
        if family == "cost":
            c = ca.sumsqr(x) + 0.1 * ca.sum1(x**4) + (ca.sumsqr(u) + ca.dot(ca.sin(x[:1]), u[:1]) if nu else 0)
            return ocp.ActionModel(x, u, next_state=xnext, cost=c)
        st = ocp.StateVector(nx)
        costs = ocp.Costs().add("x", ocp.StateResidual(st, rng.uniform(-1, 1, nx)), float(rng.uniform(0.5, 2)), self._activation(nx))
        if rng.random() < 0.5:
            costs.add("s", ocp.ScalarCost(x, u, 0.1 * ca.sum1(ca.cos(x))), 1.0)
        if nu:
            costs.add("u", ocp.ControlResidual(nu), self._param("uw", 1, 0.05, 0.2) if rng.random() < 0.5 else 0.1)
        bounds = (-np.full(nu, 0.5), np.full(nu, 0.5)) if family == "box" and nu else None
        return ocp.ActionModel(x, u, next_state=xnext, costs=costs, u_bounds=bounds)


def random_problem(seed: int, labels: set | None = None) -> ocp.ShootingProblem:
    """A random problem (see the module docstring); ``labels`` collects what it contains (for the coverage test)."""
    labels = set() if labels is None else labels
    rng = np.random.default_rng(seed)
    nx = int(rng.integers(1, 5))
    make = _Maker(rng, nx)
    T = int(rng.integers(3, 13))
    nu_max = int(rng.integers(1, 3))
    families = ["residual", "cost", "costs", "lqr", "integrated", "free", "box"]
    kinds = []
    for _ in range(int(rng.integers(1, 4))):
        nu = 0 if rng.random() < 0.25 else nu_max
        family = families[rng.integers(len(families))]
        kinds.append(make.model(nu, family))
        labels.add(family if nu else f"{family}_nu0")
    if rng.random() < 0.5:   # two models of one structure: built alike, distinct objects (their values differ per node)
        sub = int(rng.integers(1 << 30))
        family = families[rng.integers(len(families))]
        kinds += [_Maker(np.random.default_rng(sub), nx).model(nu_max, family) for _ in range(2)]
        labels.add("twin")
    running = []
    while len(running) < T:
        running += [kinds[rng.integers(len(kinds))]] * int(rng.integers(1, 4))
    running = running[:T]
    if all(m.nu == 0 for m in running):
        running[0] = make.model(nu_max)
    terminal = make.model(0, terminal=True)
    problem = ocp.ShootingProblem(rng.uniform(-1, 1, nx), running, terminal)
    for name in problem.parameter_names:   # a value per node for every parameter
        values = problem.get_parameter(name)
        problem.set_parameter(name, values * rng.uniform(0.8, 1.2, values.shape))
    labels.update({f"nx{nx}", "params" if problem.parameter_names else "no_params"})
    if any(n == 0 for n in problem.nus) and any(n > 0 for n in problem.nus):
        labels.add("nu0_mid")
    return problem


def _solver_class(problem, name: str):
    boxed = any(m.has_control_limits for m in problem.running_models)
    return {"ddp": ocp.SolverBoxDDP if boxed else ocp.SolverDDP, "fddp": ocp.SolverBoxFDDP if boxed else ocp.SolverFDDP}[name]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_three_backends_agree(seed):
    """The compiled and interpreted backends against the NumPy reference (node by node, each model's own
    ``diff_fn``): the derivative pass at a random iterate, then DDP and FDDP (their box variants when the
    problem has control limits) — status, iterations, cost and trajectory."""
    problem = random_problem(seed)
    rng = np.random.default_rng(1000 + seed)
    T, nx, nu = problem.T, problem.nx, problem.nu
    xs = rng.uniform(-1, 1, (nx, T + 1))
    us = rng.uniform(-0.4, 0.4, (nu, T))
    passes = {}
    for backend in BACKENDS:
        solver = ocp.SolverFDDP(problem, backend=backend)
        solver.set_candidate(xs.T, problem.controls(us))
        assert solver.calc_diff(), f"seed {seed}: {backend}"
        ws = solver.backend.workspace
        passes[backend] = {"cost": ws.cost, "ffeas": ws.ffeas, "fs": ws.fs, **{k: np.asarray(v) for k, v in ws.deriv.items()}}
    for backend in ("compiled", "interpreted"):
        for name in ("cost", "fs", "ffeas", *DERIVATIVES):
            np.testing.assert_allclose(passes[backend][name], passes["reference"][name], rtol=1e-12, atol=1e-12,
                                       err_msg=f"seed {seed}: {backend} {name}")
    warm = (list(xs.T), us) if seed % 2 else (None, np.zeros((nu, T)))
    for name in ("ddp", "fddp"):
        cls = _solver_class(problem, name)
        ref = cls(problem, backend="reference").solve(warm[0], problem.controls(warm[1]), maxiter=60)
        what = f"seed {seed} {cls.__name__} ({problem})"
        # the trajectories to within what the problem itself makes of round-off: the reference solve again
        # from controls moved by 1e-13 (a well-posed problem moves ~1e-13; a nonconvex one far from its optimum
        # after 60 iterations, more)
        moved = cls(problem, backend="reference").solve(warm[0], problem.controls(warm[1] + 1e-13), maxiter=60)
        floor = float(np.abs(moved.xs - ref.xs).max()) if moved.iterations == ref.iterations else 0.0
        for backend in ("compiled", "interpreted"):
            res = cls(problem, backend=backend).solve(warm[0], problem.controls(warm[1]), maxiter=60)
            assert res.status == ref.status and res.iterations == ref.iterations, f"{what} {backend}"
            assert res.cost == pytest.approx(ref.cost, rel=1e-9, abs=1e-12), f"{what} {backend}"
            np.testing.assert_allclose(res.xs, ref.xs, rtol=0, atol=max(1e-9, 10 * floor), err_msg=f"{what} {backend}")
        for res in (ref,):   # the reported cost is the cost of the reported trajectory
            if res.is_feasible and np.isfinite(res.cost):
                assert res.cost == pytest.approx(problem.calc(res.xs, res.us), rel=1e-9, abs=1e-12), what


@pytest.mark.parametrize("seed", SEEDS[:8])
def test_node_derivatives_of_random_models_match_finite_differences(seed):
    problem = random_problem(seed)
    rng = np.random.default_rng(2000 + seed)
    h = 1e-6
    for t, m in enumerate(problem.running_models + [problem.terminal_model]):
        p = problem.node_parameters(t)
        x, u = rng.uniform(-1, 1, m.nx), rng.uniform(-0.3, 0.3, m.nu)
        d = m.calc_diff(x, u, p=p)
        Fx, Lx = np.zeros((m.ndx, m.ndx)), np.zeros(m.ndx)
        for i in range(m.nx):
            e = np.zeros(m.nx)
            e[i] = h
            (xp, cp), (xm, cm) = m.calc(x + e, u, p=p), m.calc(x - e, u, p=p)
            Fx[:, i], Lx[i] = (xp - xm) / (2 * h), (cp - cm) / (2 * h)
        np.testing.assert_allclose(d.Fx, Fx, rtol=1e-5, atol=1e-6, err_msg=f"seed {seed} node {t} Fx")
        np.testing.assert_allclose(d.Lx, Lx, rtol=1e-5, atol=1e-6, err_msg=f"seed {seed} node {t} Lx")
        for i in range(m.nu):
            e = np.zeros(m.nu)
            e[i] = h
            (xp, cp), (xm, cm) = m.calc(x, u + e, p=p), m.calc(x, u - e, p=p)
            np.testing.assert_allclose(d.Fu[:, i], (xp - xm) / (2 * h), rtol=1e-5, atol=1e-6, err_msg=f"seed {seed} node {t} Fu")
            assert d.Lu[i] == pytest.approx((cp - cm) / (2 * h), rel=1e-5, abs=1e-6), f"seed {seed} node {t} Lu"


def test_the_random_problems_cover_the_shapes_they_promise():
    """The generator really produces what the module docstring says, over SEEDS (a test of the test)."""
    labels: set = set()
    for seed in SEEDS:
        random_problem(seed, labels)
    want = {"nx1", "nx2", "nx3", "nx4", "nu0_mid", "twin", "box", "free", "free_nu0", "lqr_nu0", "params", "residual", "cost",
            "costs", "integrated", "cost_nu0"}
    assert want <= labels, sorted(want - labels)
