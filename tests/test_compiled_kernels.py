"""The compiled solver kernels (``codegen=True``, the default): the C forward pass
(``ocp/backend/compiled/rollout.py``) against the CasADi fold it replaces, on a problem with several models,
per-node control sizes, parameters and a control box; libraries that depend on the node models only
(another horizon or arrangement of the same models compiles nothing); and the codegen default."""

from __future__ import annotations

import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp
from crocas.ocp.backend.compiled import rollout as rollout_c
from crocas.ocp.backend.interpreted import kernels


def node_models():
    """Two running models — a nonlinear one with a parameter and a control box, and a coasting one
    with nu = 0 — and a terminal model with its own parameter (x = (p, v) ∈ ℝ⁴)."""
    x, u, u0 = ca.SX.sym("x", 4), ca.SX.sym("u", 2), ca.SX.sym("u", 0)
    ref = ocp.Parameter("ref", 2, [0.3, -0.2])
    w = ocp.Parameter("w", 1, 2.0)
    dt = 0.1
    acc = ca.vertcat(u[0] - ca.sin(x[0]), u[1] * ca.cos(x[1]) - 0.1 * x[3])
    pushed = ocp.ActionModel(x, u, next_state=ca.vertcat(x[:2] + dt * x[2:], x[2:] + dt * acc),
                             cost=w * ca.sumsqr(x[:2] - ref) + 0.5 * ca.sumsqr(u) + ca.sin(x[2]) ** 2,
                             name="pushed", u_bounds=([-1.0, -0.5], [1.0, 0.5]))
    coast = ocp.ActionModel(x, u0, next_state=ca.vertcat(x[:2] + dt * x[2:], 0.98 * x[2:]), cost=0.1 * ca.sumsqr(x[2:]),
                            name="coast")
    goal = ocp.Parameter("goal", 2, [1.0, 0.5])
    terminal = ocp.ActionModel(x, u0, next_state=x, cost=10 * ca.sumsqr(x[:2] - goal) + ca.sumsqr(x[2:]), name="goal")
    return pushed, coast, terminal


def problem_of(arrangement: str, models_=None) -> ocp.ShootingProblem:
    """``arrangement``: one letter per running node, ``p`` (pushed) or ``c`` (coast)."""
    pushed, coast, terminal = models_ or node_models()
    problem = ocp.ShootingProblem(np.array([0.2, -0.1, 0.0, 0.3]), [pushed if a == "p" else coast for a in arrangement], terminal)
    rows = [t for t, a in enumerate(arrangement) if a == "p"]
    problem.set_parameter("ref", np.stack([[np.sin(t), np.cos(t)] for t in rows]))   # a different value per node
    return problem


def random_forward_inputs(problem, rng):
    T, nx, ndx, nu = problem.T, problem.nx, problem.ndx, problem.nu
    return {"xs": rng.normal(size=(nx, T + 1)), "us": rng.normal(size=(nu, T)), "K": 0.3 * rng.normal(size=(nu, T * ndx)),
            "k": rng.normal(size=(nu, T)), "fs": 0.1 * rng.normal(size=(ndx, T + 1)), "Vxx": rng.normal(size=(ndx, (T + 1) * ndx)),
            "x0": problem.x0, "alpha": 0.5, "c": 1.0, "infeas": 1.0, "ps": problem.ps}


@pytest.mark.parametrize("clamp", [False, True])
@pytest.mark.parametrize("arrangement", ["ppcpccpp", "p", "cccp", "pcpcpcpcpcpcppppppcc"])
def test_compiled_forward_pass_equals_the_casadi_fold(arrangement, clamp):
    problem = problem_of(arrangement)
    rng = np.random.default_rng(len(arrangement))
    compiled, folded = rollout_c.forward_external(problem, clamp), kernels.forward_function(problem, clamp)
    for alpha, c, infeas in [(0.5, 1.0, 1.0), (1.0, 0.0, 0.0), (0.25, 1.0, 0.0)]:
        args = {**random_forward_inputs(problem, rng), "alpha": alpha, "c": c, "infeas": infeas}
        a, b = compiled.call(args), folded.call(args)
        assert float(a["finite"]) == float(b["finite"]) == 1.0
        for key in ("xs_try", "us_try", "cost", "dv"):
            y = np.asarray(b[key])
            np.testing.assert_allclose(np.asarray(a[key]), y, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(y).max()), err_msg=key)
    if clamp:   # the box is applied on the pushed nodes
        us = np.asarray(a["us_try"])
        pushed = [t for t, ch in enumerate(arrangement) if ch == "p"]
        assert np.all(np.abs(us[0, pushed]) <= 1.0) and np.all(np.abs(us[1, pushed]) <= 0.5)


def test_compiled_forward_pass_reports_blowups_like_the_fold():
    problem = problem_of("ppcp")
    args = random_forward_inputs(problem, np.random.default_rng(0))
    compiled, folded = rollout_c.forward_external(problem), kernels.forward_function(problem)
    for bad in ("k", "xs"):
        broken = dict(args)
        broken[bad] = args[bad].copy()
        broken[bad][0, 1] = 1e200 if bad == "k" else np.nan
        assert float(compiled.call(broken)["finite"]) == float(folded.call(broken)["finite"]) == 0.0


def test_kernels_are_compiled_once_for_every_horizon_and_arrangement(tmp_path, monkeypatch, capfd):
    """The libraries depend on the node models only: a solver for another T or another arrangement of
    the same models loads them (no gcc run, no new file), and solves as the interpreted solver does."""
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    m = node_models()
    first = ocp.SolverFDDP(problem_of("ppcpccpp", m), codegen=True)
    libs, objects = sorted(tmp_path.glob("*.so")), sorted(tmp_path.glob("*.o"))
    assert len(libs) == 6   # the diff kernels of pushed, coast and goal, the gaps, the backward and the forward pass
    assert len(objects) == 3   # the rollout steps of pushed and coast and the terminal step, linked into the forward pass
    assert capfd.readouterr().err.count("crocas: compiling") == 9
    for arrangement in ("pc" * 20, "cpp", "ccccpppp" * 5):
        problem = problem_of(arrangement, m)
        compiled = ocp.SolverFDDP(problem, codegen=True)
        assert capfd.readouterr().err.count("crocas: compiling") == 0
        assert sorted(tmp_path.glob("*.so")) == libs and sorted(tmp_path.glob("*.o")) == objects
        a = compiled.solve(maxiter=50)
        b = ocp.SolverFDDP(problem, codegen=False).solve(maxiter=50)
        assert a.converged and a.iterations == b.iterations
        np.testing.assert_allclose(a.xs, b.xs, rtol=0, atol=1e-10)
    assert first.solve(maxiter=50).converged
    ocp.SolverFDDP(problem_of("ppp", m), codegen=True)   # a subset of the models: its own forward pass, linked only
    assert capfd.readouterr().err.count("crocas: compiling") == 1 and len(list(tmp_path.glob("*.so"))) == len(libs) + 1
    assert sorted(tmp_path.glob("*.o")) == objects


def test_missing_libraries_compile_concurrently_longest_first(tmp_path, monkeypatch):
    """The solver's libraries compile on a pool, one gcc per core: the derivative kernels and the rollout
    steps' objects overlap (they used to compile one after another in the calling thread, and the
    forward pass of all models as one translation unit), the longest ones first, and a damaged
    object is rebuilt before it is linked."""
    import subprocess
    import threading
    import time

    from crocas.ocp.backend.compiled import codegen

    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen.os, "cpu_count", lambda: 2)
    real_run, lock, running, log = subprocess.run, threading.Lock(), set(), []

    def run(cmd, **kwargs):   # log (what starts, what else runs meanwhile)
        name = re.match(r"(.+)_[0-9a-f]{24}\.", Path(next(c for c in cmd if c.endswith(".part"))).name).group(1)
        with lock:
            log.append((name, sorted(running)))
            running.add(name)
        time.sleep(0.3)
        try:
            return real_run(cmd, **kwargs)
        finally:
            with lock:
                running.discard(name)

    monkeypatch.setattr(codegen.subprocess, "run", run)
    m = node_models()
    ocp.SolverFDDP(problem_of("ppcpccpp", m), codegen=True)
    assert len(log) == 9 and max(len(others) for _, others in log) == 1   # two at a time
    assert any(name.endswith("_diff_batch") and others[0].endswith("_diff_batch") for name, others in log if others)
    two = problem_of("pc", m)
    sizes = {f"{n.diff_fn.name()}_batch": n.diff_fn.n_instructions() for n in [g.node for g in two.groups] + [two.terminal_model]}
    sizes.update({f.name(): f.n_instructions() for f in rollout_c.forward_steps(two)[0]})
    planned = sorted(sizes, key=lambda k: -sizes[k])   # the longest first (two workers: starts may swap neighbours)
    started = [name for name, _ in log[:6]]
    assert sorted(started) == sorted(planned) and all(abs(started.index(k) - i) <= 1 for i, k in enumerate(planned))
    assert log[-1][0] == "ddp_forward"   # linked once its objects are there
    damaged = next(tmp_path.glob("crocas_terminal_*.o"))
    damaged.write_bytes(damaged.read_bytes()[:100])
    log.clear()
    assert ocp.SolverFDDP(problem_of("ppp", m), codegen=True).solve(maxiter=50).converged
    # the damaged object rebuilt, then the forward pass of this subset of the models linked
    assert [name for name, _ in log] == [damaged.name[: -len("_0123456789abcdef01234567.o")], "ddp_forward"]



def test_models_at_few_nodes_compile_with_light_flags(tmp_path, monkeypatch):
    """A model at no more than 5 % of the nodes (here the coasting node, 1 of 41, and the terminal one)
    gets ``CFLAGS_LIGHT`` (-O1: a third of the gcc time; at most that share of the run time), the others
    ``CFLAGS``; the
    solver solves as the interpreted one does."""
    import subprocess

    from crocas.ocp.backend.compiled import codegen

    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    real_run, flags = subprocess.run, {}

    def run(cmd, **kwargs):
        out = Path(next(c for c in cmd if c.endswith(".part"))).name
        full = set(codegen.CFLAGS) - set(codegen.CFLAGS_LIGHT) <= set(cmd)   # the options light flags lack
        flags[re.match(r"(.+)_[0-9a-f]{24}\.", out).group(1)] = "full" if full else "light"
        return real_run(cmd, **kwargs)

    monkeypatch.setattr(codegen.subprocess, "run", run)
    problem = problem_of("p" * 20 + "c" + "p" * 19)
    a = ocp.SolverFDDP(problem, codegen=True).solve(maxiter=50)
    b = ocp.SolverFDDP(problem, codegen=False).solve(maxiter=50)
    assert a.converged and a.iterations == b.iterations
    np.testing.assert_allclose(a.xs, b.xs, rtol=0, atol=1e-10)
    assert flags["pushed_diff_batch"] == "full" and flags["coast_pad2_diff_batch"] == flags["goal_diff_batch"] == "light"
    fns, distinct, _ = rollout_c.forward_steps(problem)
    assert {n.name: flags[f.name()] for f, n in zip(fns, distinct)} == {"pushed": "full", "coast_pad2": "light"}
    assert flags[fns[-1].name()] == "light"   # the terminal step

def test_matrix_kernels_compile_with_loop_flags(tmp_path, monkeypatch):
    """A kernel whose C is loops over matrices (a learned terminal: an MX graph of the network's layers) is compiled
    with ``CFLAGS_LOOPS`` (-O3); the straight-line SX kernels — the running model's, every rollout step (the terminal's
    is its value alone, scalar code) — keep theirs; the compiled solve is the interpreted one's."""
    import subprocess

    torch = pytest.importorskip("torch")
    from crocas import learned_terminal as lt
    from crocas.ocp.backend import compiled
    from crocas.ocp.backend.compiled import codegen

    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    real_run, flags = subprocess.run, {}

    def run(cmd, **kwargs):
        out = Path(next(c for c in cmd if c.endswith(".part"))).name
        match = re.match(r"(.+)_[0-9a-f]{24}\.", out)
        if match:
            flags[match.group(1)] = "-O3" if "-O3" in cmd else "-O1"
        return real_run(cmd, **kwargs)

    monkeypatch.setattr(codegen.subprocess, "run", run)
    task = lt.unicycle_task(horizon=20)
    torch.manual_seed(0)
    net = lt.ResidualValueNet(3, hidden=(16, 16))
    net.fit_normalisation(torch.randn(30, 3, dtype=torch.float64), torch.rand(30, dtype=torch.float64))
    terminal = lt.GaussNewtonTerminal(net, task.default_terminal.state)
    problem = task.make_problem(np.array([1.0, -0.5, 0.3]), terminal)
    running = problem.running_models[0]
    assert compiled.compact(terminal.diff_fn) and not compiled.compact(running.diff_fn)
    a = ocp.SolverFDDP(problem, codegen=True).solve(maxiter=100)
    b = ocp.SolverFDDP(problem, codegen=False).solve(maxiter=100)
    assert a.converged and a.iterations == b.iterations
    np.testing.assert_allclose(a.xs, b.xs, rtol=0, atol=1e-10)
    assert flags[f"{terminal.diff_fn.name()}_batch"] == "-O3" and flags[f"{running.diff_fn.name()}_batch"] == "-O1", flags
    fns, distinct, _ = rollout_c.forward_steps(problem)   # the rollout steps are scalar (SX) code, the terminal's too
    assert not compiled.compact(fns[-1]) and flags[fns[-1].name()] == flags[fns[0].name()] == "-O1", flags


def test_code_generation_is_the_default(tmp_path, monkeypatch):
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    monkeypatch.delenv("CROCAS_CODEGEN", raising=False)
    problem = problem_of("pcp")
    assert ocp.SolverFDDP(problem).codegen is True and len(list(tmp_path.glob("*.so"))) == 6
    assert ocp.SolverFDDP(problem, codegen=False).codegen is False

    class Drift(ocp.NumericActionModel):   # a Python callback model cannot be code-generated
        def __init__(self):
            super().__init__(ocp.StateVector(4), nu=0, name="drift")

        def calc(self, x, u=None, data=None, p=None):
            return np.asarray(x, dtype=float) * 0.99, 0.5 * float(np.dot(x, x))

        def calc_diff(self, x, u=None, data=None, p=None):
            x = np.asarray(x, dtype=float)
            return dict(Fx=0.99 * np.eye(4), Fu=np.zeros((4, 0)), Lx=x, Lu=np.zeros(0), Lxx=np.eye(4),
                        Lxu=np.zeros((4, 0)), Luu=np.zeros((0, 0)))

    pushed, coast, terminal = node_models()
    numeric = ocp.ShootingProblem(np.zeros(4), [pushed, Drift(), pushed], terminal)
    assert ocp.SolverFDDP(numeric).codegen is False
    with pytest.raises(ValueError, match="codegen: expected False for a problem with numeric"):
        ocp.SolverFDDP(numeric, codegen=True)
    monkeypatch.setenv("CROCAS_CODEGEN", "0")
    assert ocp.SolverFDDP(problem).codegen is False
    monkeypatch.setenv("CROCAS_CODEGEN", "sometimes")
    with pytest.raises(ValueError, match="CROCAS_CODEGEN: expected 0 or 1, got 'sometimes'"):
        ocp.SolverFDDP(problem)
    with pytest.raises(ValueError, match="codegen: expected True, False or None"):
        ocp.SolverFDDP(problem, codegen="yes")


def test_a_reaching_problem_of_another_horizon_compiles_nothing(tmp_path, monkeypatch, capfd):
    """The Panda's kernels for T = 200 serve T = 50 (the MPC's horizon)."""
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    build = lambda T: models.reaching_problem(robot, "panda_hand_tcp", (0.4, 0.2, 0.5), T=T, dt=0.03,  # noqa: E731
                                              armature=models.PANDA_ARMATURE)
    ocp.SolverFDDP(build(200), codegen=True)
    capfd.readouterr()
    libs = sorted(tmp_path.glob("*.so"))
    problem = build(50)
    solver = ocp.SolverFDDP(problem, codegen=True)
    assert capfd.readouterr().err.count("crocas: compiling") == 0 and sorted(tmp_path.glob("*.so")) == libs
    xs, us = models.gravity_compensation(problem)
    a, b = solver.solve(xs, us, maxiter=20), ocp.SolverFDDP(problem, codegen=False).solve(xs, us, maxiter=20)
    assert a.converged and a.iterations == b.iterations
    assert a.cost == pytest.approx(b.cost, rel=1e-12)


@pytest.mark.parametrize("codegen", [False, True])
def test_threaded_derivatives_give_the_same_iterates(codegen, tmp_path, monkeypatch):
    """``nthreads=2`` splits each node group between two threads: the same per-node computations,
    so the same iterates bit for bit."""
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    problem = problem_of("ppcpccpp" * 4)
    a = ocp.SolverBoxFDDP(problem, codegen=codegen).solve(maxiter=30)
    threaded = ocp.SolverBoxFDDP(problem, codegen=codegen, nthreads=2)
    b = threaded.solve(maxiter=30)
    assert a.iterations == b.iterations and a.cost == b.cost
    np.testing.assert_array_equal(a.xs, b.xs)
    for bad in (0, 1.5, True, "2"):
        with pytest.raises(ValueError, match="nthreads: expected an integer in"):
            ocp.SolverOptions(nthreads=bad)


def test_batched_kernel_equals_casadi_map(tmp_path, monkeypatch):
    """``codegen.compile_batched``: one library, loaded for any number of nodes and threads, equals
    ``fn.map(n)`` — dense and sparse (structurally zero) inputs, an empty input; every output dense
    (the solvers evaluate into dense arrays), equal to the map's densified."""
    from crocas.ocp.backend.compiled import codegen

    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    x, p, e = ca.SX.sym("x", 3), ca.SX.sym("p", ca.Sparsity.diag(2)), ca.SX.sym("e", 0)
    fn = ca.Function("probe", [x, p, e], [ca.vertcat(ca.sin(x[0]) * p[0, 0], 0, x[1] * x[2]),
                                          ca.diag(x) * p[1, 1], ca.SX(2, 0), ca.sumsqr(x)],
                     ["x", "p", "e"], ["a", "D", "none", "s"])
    batched = codegen.compile_batched(fn)
    rng = np.random.default_rng(0)
    for n, threads in ((1, 1), (3, 1), (7, 2), (2, 2)):
        X = ca.DM(rng.normal(size=(3, n)))
        P = ca.DM(ca.repmat(ca.Sparsity.diag(2), 1, n), rng.normal(size=2 * n))
        ours, ref = batched(n, threads), fn.map(n)
        a, b = ours(X, P, ca.DM(0, n)), ref(X, P, ca.DM(0, n))
        for i, (u, v) in enumerate(zip(a, b)):
            assert u.sparsity() == ca.densify(v).sparsity() and u.is_dense(), fn.name_out(i)
            np.testing.assert_array_equal(np.asarray(u), np.asarray(ca.densify(v)))
    assert len(list(tmp_path.glob("probe_batch_*.so"))) == 1


class Circle(ocp.StateAbstract):
    """x = (cos θ, sin θ, ω) ∈ S¹ × ℝ (nx = 3, ndx = 2): a manifold state for the gaps fs."""

    nx, ndx = 3, 2

    def integrate(self, x, dx):
        th = ca.atan2(x[1], x[0]) + dx[0]
        return ca.vertcat(ca.cos(th), ca.sin(th), x[2] + dx[1])

    def difference(self, x0, x1):
        return ca.vertcat(ca.atan2(x0[0] * x1[1] - x0[1] * x1[0], x0[0] * x1[0] + x0[1] * x1[1]), x1[2] - x0[2])

    def zero(self):
        return np.array([1.0, 0.0, 0.0])


def pendulum_on_circle(T: int) -> ocp.ShootingProblem:
    """A pendulum on the Circle state: a torque-driven model with a parameter, a coasting nu = 0 model
    (per-node control sizes), a terminal parameter."""
    x, u, u0 = ca.SX.sym("x", 3), ca.SX.sym("u", 1), ca.SX.sym("u", 0)
    state, dt = Circle(), 0.05
    th = ca.atan2(x[1], x[0])
    step = lambda acc: state.integrate(x, dt * ca.vertcat(x[2], acc))  # noqa: E731
    w = ocp.Parameter("w", 1, 0.5)
    driven = ocp.ActionModel(x, u, next_state=step(u[0] - 9.81 * ca.sin(th)), cost=w * (1 - x[0]) ** 2 + 0.1 * ca.sumsqr(u),
                             state=state, name="driven")
    coast = ocp.ActionModel(x, u0, next_state=step(-9.81 * ca.sin(th)), cost=0.01 * x[2] ** 2, state=state, name="coasting")
    goal = ocp.Parameter("goal", 1, -1.0)
    terminal = ocp.ActionModel(x, u0, next_state=x, cost=10 * (x[0] - goal) ** 2 + x[2] ** 2, state=state, name="upright")
    nodes = [coast if t % 5 == 4 else driven for t in range(T)]
    problem = ocp.ShootingProblem(np.array([np.cos(0.3), np.sin(0.3), 0.0]), nodes, terminal)
    problem.set_parameter("w", np.linspace(0.1, 2.0, sum(n is driven for n in nodes)).reshape(-1, 1))
    return problem


@pytest.mark.parametrize("nthreads", [1, 2])
def test_compiled_derivative_pass_equals_the_casadi_composition(nthreads):
    """``backend.compiled.derivatives.CompiledDerivatives`` (each group's kernel writing into the stacked arrays, the
    compiled gap loop, cost / ffeas / finite in NumPy) against ``kernels.derivatives_function`` (the
    MX composition of ``diff_fn.map``), output for output, at random iterates of a manifold-state
    problem with per-node control sizes and per-node parameters; then with a non-finite state."""
    from crocas.ocp.backend.compiled import compiled_kernels

    problem = pendulum_on_circle(23)
    ours = compiled_kernels(problem, nthreads=nthreads)[0]
    ref = kernels.derivatives_function(problem)
    rng = np.random.default_rng(nthreads)
    for trial in range(3):
        th = rng.uniform(-np.pi, np.pi, problem.T + 1)
        xs = np.vstack([np.cos(th), np.sin(th), rng.normal(size=problem.T + 1)])
        us = rng.normal(size=(problem.nu, problem.T))
        x0 = np.array([np.cos(th[0] + 0.2), np.sin(th[0] + 0.2), 0.5])   # a gap at node 0 too
        b = ref.call({"xs": xs, "us": us, "x0": x0, "ps": problem.ps})
        ours.inputs["xs"][:], ours.inputs["us"][:], ours.inputs["x0"][:, 0], ours.inputs["ps"][:, 0] = xs, us, x0, problem.ps
        a = ours.call()
        assert set(a) == set(ref.name_out())
        for key in ref.name_out():
            y = np.asarray(b[key])
            assert a[key].shape == y.shape, key
            np.testing.assert_allclose(a[key], y, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(y).max()), err_msg=key)
        assert a["finite"][0, 0] == 1.0 and a["ffeas"][0, 0] > 0.1
    ours.inputs["xs"][2, 7] = np.nan
    assert ours.call()["finite"][0, 0] == 0.0
