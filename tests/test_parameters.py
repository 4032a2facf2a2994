"""Run-time parameters: a target, a weight, a dynamics constant or x0 changed on an existing problem
gives the iterates of a freshly built one (and Crocoddyl's, for the Panda), and builds or compiles
nothing."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import crocoddyl
import numpy as np
import pytest

from crocas import models, ocp
from crocas.ocp.backend.compiled import codegen

from arm_oracle import crocoddyl_reaching


class ConstructionCounter:
    """Counts CasADi Function constructions, external loads and kernel compilations while active."""

    def __init__(self, monkeypatch):
        self.count = 0
        original_init, original_external, original_compile = ca.Function.__init__, ca.external, codegen.compile_function

        def init(fn, *args, **kwargs):
            self.count += 1
            original_init(fn, *args, **kwargs)

        def external(*args, **kwargs):
            self.count += 1
            return original_external(*args, **kwargs)

        def compile_function(*args, **kwargs):
            self.count += 1
            return original_compile(*args, **kwargs)

        monkeypatch.setattr(ca.Function, "__init__", init)
        monkeypatch.setattr(ca, "external", external)
        monkeypatch.setattr(codegen, "compile_function", compile_function)


def history(solver, *args, **kwargs):
    log = ocp.CallbackLogger()
    solver.callbacks = [log]
    res = solver.solve(*args, **kwargs)
    return res, np.array(log.costs)


# ---- a small OCP with a parameter in every role ---------------------------------------------------
def point_mass_problem(target=(1.0, -0.5), weight=2.0, mass=1.5, x0=(0.0, 0.0, 0.0, 0.0), T=30, params=True):
    """A 2-D point mass ``ẍ = u / m`` (RK4) driven to ``target``: target, terminal weight and mass
    are Parameters (``params``) or constants."""
    P = (lambda name, shape, v: ocp.Parameter(name, shape, v)) if params else (lambda name, shape, v: np.asarray(v, float))
    m = P("mass", 1, [mass])
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    dyn = ocp.Dynamics(x, u, ca.vertcat(x[2:], u / (m if params else float(m[0]))))
    tgt = P("goal", 2, target)
    reach = ocp.ExpressionResidual(x, u, x[:2] - (tgt.sym if params else ca.DM(tgt)), name="reach")
    running = ocp.Costs().add("reach", reach, 1.0).add("u", ocp.ControlResidual(2), 1e-2)
    terminal = ocp.Costs().add("reach", reach, P("w_T", 1, [weight]) if params else weight)
    terminal.add("v", ocp.StateResidual(ocp.StateVector(4)), 1.0)
    run = ocp.IntegratedActionModel(dyn, running, dt=0.05, integrator="rk4", name="pm")
    term = ocp.IntegratedActionModel(dyn, terminal, dt=0.0, name="pm_T")
    return ocp.ShootingProblem(np.asarray(x0, float), [run] * T, term)


def test_parameters_are_found_and_stacked_per_node():
    p = point_mass_problem()
    run, term = p.running_models[0], p.terminal_model
    assert [q.name for q in run.parameters] == ["mass", "goal", "u.uref"]
    assert [q.name for q in term.parameters] == ["goal", "w_T", "v.xref"]  # dt = 0: the mass plays no part
    assert set(p.parameter_names) == {"mass", "goal", "u.uref", "w_T", "v.xref"}
    assert p.ps.size == p.T * run.nparam + term.nparam
    np.testing.assert_array_equal(p.get_parameter("goal"), np.tile([1.0, -0.5], (p.T + 1, 1)))
    np.testing.assert_array_equal(p.get_parameter("w_T", p.T), [2.0])
    with pytest.raises(ValueError, match=r"nodes: parameter 'w_T' is not used at node\(s\) \[0\]"):
        p.set_parameter("w_T", 1.0, nodes=0)
    with pytest.raises(ValueError, match=r"no parameter 'gaol'.*did you mean \['goal'\]"):
        p.set_parameter("gaol", [0.0, 0.0])
    with pytest.raises(ValueError, match=r"value of parameter 'goal': expected shape \(2,\), got shape \(3,\)"):
        p.set_parameter("goal", [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"parameter 'goal': expected one value of shape \(2,\) for all 3 nodes, or one per node "
                                         r"as an array of shape \(3, 2\) \(nodes first\), got shape \(2, 2\)"):
        p.set_parameter("goal", np.zeros((2, 2)), nodes=[0, 1, 2])
    with pytest.raises(ValueError, match="finite"):
        p.set_parameter("goal", [np.nan, 0.0])


def test_changed_target_weight_mass_and_x0_equal_a_fresh_problem_and_build_nothing(monkeypatch):
    reused = point_mass_problem()
    solver = ocp.SolverFDDP(reused)
    solver.solve(maxiter=100)
    counter = ConstructionCounter(monkeypatch)
    reused.set_parameter("goal", [-0.3, 0.8])
    reused.set_parameter("w_T", 50.0)
    reused.set_parameter("mass", 0.7)
    reused.x0 = [0.2, 0.1, 0.0, 0.3]
    res, costs = history(solver, maxiter=100)
    assert counter.count == 0, "changing parameters or x0 must not build or compile anything"
    monkeypatch.undo()
    fresh = ocp.SolverFDDP(point_mass_problem((-0.3, 0.8), 50.0, 0.7, (0.2, 0.1, 0.0, 0.3), params=False))
    ref, ref_costs = history(fresh, maxiter=100)
    assert res.converged and ref.converged and res.iterations == ref.iterations
    np.testing.assert_allclose(costs, ref_costs, rtol=1e-12)
    np.testing.assert_allclose(res.xs, ref.xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.xs[-1][:2], [-0.3, 0.8], atol=0.05)  # it went to the new goal


def test_a_target_moving_along_the_horizon_equals_per_node_models():
    T = 30
    path = np.column_stack([np.cos(np.linspace(0, 2, T + 1)), np.sin(np.linspace(0, 2, T + 1))])
    reused = point_mass_problem(T=T)
    reused.set_parameter("goal", path)
    res, costs = history(ocp.SolverDDP(reused), maxiter=100)
    per_node = [point_mass_problem(target=path[t], T=T, params=False) for t in range(T + 1)]
    ref_problem = ocp.ShootingProblem(reused.x0, [q.running_models[0] for q in per_node[:T]], per_node[T].terminal_model)
    ref, ref_costs = history(ocp.SolverDDP(ref_problem), maxiter=100)
    assert res.converged and res.iterations == ref.iterations
    np.testing.assert_allclose(costs, ref_costs, rtol=1e-12)
    np.testing.assert_allclose(res.xs, ref.xs, rtol=0, atol=1e-12)


def test_compiled_kernels_take_parameters_as_data(monkeypatch, tmp_path):
    """With code generation: a new value compiles nothing and writes nothing to the cache, and the
    compiled solve equals the interpreted one."""
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    problem = point_mass_problem(T=10)
    solver = ocp.SolverFDDP(problem, codegen=True)
    files = sorted(Path(tmp_path).iterdir())
    assert files, "codegen=True wrote no kernels"
    problem.set_parameter("goal", [0.4, 0.4])
    problem.set_parameter("mass", 3.0)
    counter = ConstructionCounter(monkeypatch)
    res, costs = history(solver, maxiter=50)
    assert counter.count == 0
    monkeypatch.undo()
    assert sorted(Path(tmp_path).iterdir()) == files
    interpreted = point_mass_problem(target=(0.4, 0.4), mass=3.0, T=10, params=False)
    ref, ref_costs = history(ocp.SolverFDDP(interpreted), maxiter=50)
    assert res.iterations == ref.iterations
    np.testing.assert_allclose(costs, ref_costs, rtol=1e-10)


def test_ipopt_reuses_its_transcription_for_new_parameters():
    problem = point_mass_problem(T=20)
    ipopt = ocp.SolverIpopt(problem)
    ipopt.solve()
    problem.set_parameter("goal", [0.5, 0.9])
    problem.set_parameter("mass", 2.5)
    res = ipopt.solve()
    ref = ocp.SolverIpopt(point_mass_problem(target=(0.5, 0.9), mass=2.5, T=20, params=False)).solve()
    assert res.converged and ref.converged
    np.testing.assert_allclose(res.xs, ref.xs, rtol=0, atol=1e-8)
    assert res.cost == pytest.approx(ref.cost, rel=1e-9)


def test_numeric_protocol_takes_a_node_parameter_vector():
    problem = point_mass_problem()
    run = problem.running_models[0]
    x, u = np.array([0.1, 0.2, 0.3, -0.1]), np.array([1.0, -2.0])
    fresh = point_mass_problem(mass=0.5, params=False).running_models[0]
    p = run.stack_parameters({"mass": 0.5})
    assert p[0] == 0.5 and np.array_equal(p[1:], run.p_default[1:])   # mass comes first
    with pytest.raises(ValueError, match=r"model 'pm' has no parameter\(s\) \['mas'\]"):
        run.stack_parameters({"mas": 0.5})
    np.testing.assert_allclose(run.calc(x, u, p=p)[0], fresh.calc(x, u)[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.calc_diff(x, u, p=p).Fu, fresh.calc_diff(x, u).Fu, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match=r"p: expected a vector of size 5, got size 3"):
        run.calc(x, u, p=p[:3])


def test_parameter_declaration_errors():
    with pytest.raises(ValueError, match="name: expected a name"):
        ocp.Parameter("2fast", 3)
    with pytest.raises(ValueError, match=r"shape: expected sizes >= 1"):
        ocp.Parameter("a", 0)
    with pytest.raises(ValueError, match=r"value: expected shape \(3,\), got shape \(2,\)"):
        ocp.Parameter("a", 3, [1.0, 2.0])
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    a, b = ocp.Parameter("k", 1, [1.0]), ocp.Parameter("k", 1, [2.0])
    with pytest.raises(ValueError, match="two different parameters are called 'k'"):
        ocp.ActionModel(x, u, next_state=x * a + b, residual=x)
    m1 = ocp.ActionModel(x, u, next_state=x * ocp.Parameter("g", 1, [1.0]), residual=x, name="one")
    m2 = ocp.ActionModel(x, u, next_state=x + ocp.Parameter("g", 2, [1.0, 1.0]), residual=x, name="two")
    with pytest.raises(ValueError, match=r"parameter 'g': model 'two' declares it with shape \(2,\), another model .* shape \(1,\)"):
        ocp.ShootingProblem(np.zeros(2), [m1, m2], m1)
    with pytest.raises(ValueError, match=r"weights: expected size 3 \(the residual's\), got size 2"):
        ocp.ActionModel(x, u, next_state=x, residual=ca.vertcat(x, u), weights=ocp.Parameter("w", 2))
    with pytest.raises(ValueError, match=r"xref: expected a Parameter of shape \(2,\), got 'r' of shape \(3,\)"):
        ocp.StateResidual(ocp.StateVector(2), ocp.Parameter("r", 3))


# ---- the Panda against Crocoddyl, with the target and a weight changed at run time ----------------
@pytest.fixture(scope="module")
def panda():
    return models.load("panda", locked=list(models.PANDA_LOCKED))


def test_panda_target_weight_and_x0_changed_at_run_time_match_crocoddyl(panda, monkeypatch):
    """The reaching OCP built once; its target (``reach.target``), terminal weight (a Parameter) and
    x0 changed three times; each solve is compared iteration by iteration with Crocoddyl's on an
    OCP built for those values."""
    frame, T, dt = "panda_hand_tcp", 40, 0.03
    weight = ocp.Parameter("t_reach", 1, [1e3])
    problem = models.reaching_problem(panda, frame, (0.4, 0.2, 0.5), T=T, dt=dt, weights={"t_reach": weight})
    assert {"reach.target", "x_reg.xref", "t_reach"} <= set(problem.parameter_names)
    solver = ocp.SolverFDDP(problem)
    rng = np.random.default_rng(3)
    for target, w in (((0.5, -0.2, 0.4), 1e3), ((0.3, 0.3, 0.7), 300.0), ((0.55, 0.0, 0.3), 2e3)):
        q0 = panda.q0 + rng.uniform(-0.3, 0.3, panda.nq)
        x0 = np.concatenate([q0, np.zeros(panda.nv)])
        counter = ConstructionCounter(monkeypatch)
        problem.set_parameter("reach.target", target)
        problem.set_parameter("t_reach", w)
        problem.x0 = x0
        xs, us = models.gravity_compensation(problem)
        res, costs = history(solver, xs, us, maxiter=100)
        assert counter.count == 0
        monkeypatch.undo()
        cproblem = crocoddyl_reaching(panda, frame, target, x0, T, dt, np.zeros(panda.nv), weights={"t_reach": w})
        theirs = crocoddyl.SolverFDDP(cproblem)
        log = crocoddyl.CallbackLogger()
        theirs.setCallbacks([log])
        ok = theirs.solve(xs, us, 100, False)
        assert res.converged and ok
        assert res.iterations == theirs.iter
        np.testing.assert_allclose(costs, np.array(log.costs), rtol=1e-8)
        np.testing.assert_allclose(res.xs[-1], np.array(theirs.xs)[-1], rtol=0, atol=1e-8)


def test_ps_view_follows_set_parameter_and_belongs_to_each_copy():
    """``ps_view`` (the read-only array solvers bind their kernels to) is the problem's own ``ps``, made once: it
    shows later ``set_parameter`` calls, refuses writes, and a deep copy's view is of its own ``ps`` (not the
    original's, nor a stale copy of it)."""
    import copy

    p = point_mass_problem()
    view = p.ps_view
    assert p.ps_view is view
    with pytest.raises(ValueError, match="read-only"):
        view[0] = 1.0
    p.set_parameter("goal", [3.0, 4.0])
    np.testing.assert_array_equal(view, p.ps)
    q = copy.deepcopy(p)
    q.set_parameter("goal", [-1.0, 2.0])
    np.testing.assert_array_equal(q.ps_view, q.ps)
    np.testing.assert_array_equal(q.get_parameter("goal", 0), [-1.0, 2.0])
    np.testing.assert_array_equal(p.get_parameter("goal", 0), [3.0, 4.0])
    np.testing.assert_array_equal(view, p.ps)
