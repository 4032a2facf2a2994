"""Regressions of the second trust review (issues 29 and 35): wrong answers under an ordinary status on
the default (compiled) path, valid declarations that failed, and inputs accepted without a clear error.
Each test failed on the version before its fix.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from crocas import learned_terminal as lt
from crocas import models, moto, ocp
from crocas.ocp import cache as crocas_cache
from crocas.ocp.backend.compiled import codegen

BACKENDS = pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "interpreted"])


def _cost_free_terminal(nx: int) -> ocp.ActionModel:
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", 0)
    return ocp.ActionModel(x, u, next_state=x)


# ---- 29.1: a cost-free node got the previous node's cost in the compiled rollout -------------------------
@BACKENDS
def test_cost_free_terminal_node_costs_nothing_in_the_rollout(compiled):
    """The generated rollout step of a node whose cost is structurally zero wrote no cost, so the
    compiled forward pass counted the last running node's cost twice (REG_MAX 357.49 instead of
    CONVERGED 337.4549, the interpreted and the reference value)."""
    p = ocp.ShootingProblem(np.array([1.559, 0.229, 0.945]), [models.unicycle()] * 3, _cost_free_terminal(3))
    r = ocp.SolverFDDP(p, codegen=compiled).solve(maxiter=200)
    assert r.status is ocp.SolverStatus.CONVERGED and r.iterations == 11
    assert r.cost == pytest.approx(337.45493296822235, rel=1e-12)
    assert r.cost == pytest.approx(p.calc(r.xs, r.us), rel=1e-13)    # the cost of the returned trajectory


@BACKENDS
@pytest.mark.parametrize("kind", ["empty_costs", "no_cost", "zero_terminal"])
def test_cost_free_nodes_mid_horizon_and_terminal(compiled, kind):
    """Cost-free running nodes (an empty ``ocp.Costs()``, a model without cost) and the learned
    terminal's ``zero_terminal``: the solver's cost is the problem's cost of its trajectory."""
    dyn = models.PendulumDynamics()
    costly = ocp.IntegratedActionModel(dyn, ocp.Costs().add("x", ocp.StateResidual(dyn.state, [np.pi, 0.0]), 1.0)
                                       .add("u", ocp.ControlResidual(1), 1e-2), dt=0.05)
    if kind == "empty_costs":
        free = ocp.IntegratedActionModel(dyn, ocp.Costs(), dt=0.05)
    else:
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
        free = ocp.ActionModel(x, u, next_state=x + 0.05 * ca.vertcat(x[1], u[0] - 9.81 * ca.sin(x[0])))
    terminal = lt.zero_terminal(dyn.state) if kind == "zero_terminal" else _cost_free_terminal(2)
    p = ocp.ShootingProblem(np.zeros(2), [costly] * 10 + [free] * 5 + [costly] * 10, terminal)
    r = ocp.SolverFDDP(p, codegen=compiled).solve(maxiter=300)
    assert r.converged
    assert r.cost == pytest.approx(p.calc(r.xs, r.us), rel=1e-12)
    ref = ocp.SolverFDDP(p, codegen=not compiled).solve(maxiter=300)
    assert r.iterations == ref.iterations and r.cost == pytest.approx(ref.cost, rel=1e-12)


@BACKENDS
def test_box_fddp_with_a_cost_free_terminal(compiled):
    """BoxFDDP gave 348.26 instead of 344.84 compiled."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    box = models.unicycle()
    limited = ocp.ActionModel(x, u, next_state=box.calc_fn(x, u, ca.DM.zeros(box.nparam))[0],
                              residual=ca.vertcat(10 * x, u), u_bounds=([-1.0, -1.0], [1.0, 1.0]))
    p = ocp.ShootingProblem(np.array([1.559, 0.229, 0.945]), [limited] * 10, _cost_free_terminal(3))
    r = ocp.SolverBoxFDDP(p, codegen=compiled).solve(maxiter=200)
    assert r.converged
    assert r.cost == pytest.approx(p.calc(r.xs, r.us), rel=1e-12)
    assert np.all(np.abs(r.us) <= 1.0 + 1e-12)


# ---- 29.2: two models of one structure -----------------------------------------------------------------
def _waypoints() -> ocp.ShootingProblem:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    dyn = ocp.Dynamics(x, u, ca.vertcat(x[1], u[0] - 0.1 * x[1] - 9.81 * ca.sin(x[0])))

    def model(target):
        c = ocp.Costs().add("x", ocp.StateResidual(dyn.state, target), 1e-2).add("u", ocp.ControlResidual(1), 1e-2)
        return ocp.IntegratedActionModel(dyn, c, dt=0.02, integrator="semi_implicit_euler")

    final = ocp.IntegratedActionModel(dyn, ocp.Costs().add("x", ocp.StateResidual(dyn.state, [np.pi, 0.0]), 100.0), dt=0.0)
    return ocp.ShootingProblem(np.zeros(2), [model([np.pi, 0.0])] * 50 + [model([0.5 * np.pi, 0.0])] * 50, final)


def test_two_models_of_one_structure_build_and_share_their_kernels():
    """The compiled forward pass linked one rollout object per model; two models of the same graph
    exported the same symbols and ld stopped ("multiple definition of crocas_rollout_<hash>_work")."""
    problem = _waypoints()
    a = ocp.SolverFDDP(problem, codegen=True).solve(maxiter=100)
    b = ocp.SolverFDDP(problem, codegen=False).solve(maxiter=100)
    assert a.converged and a.iterations == b.iterations
    np.testing.assert_allclose(a.xs, b.xs, rtol=0, atol=1e-10)
    # the two halves really differ: the second target pulls the middle of the trajectory elsewhere
    assert problem.node_parameters(10)[0] != problem.node_parameters(60)[0]


# ---- 29.3: QuadraticBarrier at a tie --------------------------------------------------------------------
def test_quadratic_barrier_hessian_at_a_bound_is_one_as_crocoddyl():
    import crocoddyl

    lb, ub = np.array([-1.0, 0.0, -np.inf]), np.array([1.0, 0.0, 2.0])
    r = ca.SX.sym("r", 3)
    a, Ar, Arr = ocp.QuadraticBarrier(lb, ub).derivatives(r)
    f = ca.Function("f", [r], [a, Ar, Arr])
    theirs = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(lb, ub))
    data = theirs.createData()
    for rv in (np.array([1.0, 0.0, 2.0]), np.array([-1.0, 0.0, -5.0]), np.array([1.5, 0.2, 2.5]), np.array([0.3, -0.1, 0.0])):
        theirs.calc(data, rv)
        theirs.calcDiff(data, rv)
        va, vAr, vArr = (np.asarray(v) for v in f(rv))
        assert va.item() == pytest.approx(data.a_value, abs=1e-15)
        np.testing.assert_allclose(vAr.ravel(), data.Ar, atol=1e-15)
        np.testing.assert_array_equal(vArr, np.asarray(data.Arr))     # 1 on a bound (r = lb or r = ub), as Crocoddyl


def test_saturations_and_relu_take_the_one_sided_derivative_at_a_tie():
    """CasADi differentiates fmax/fmin as ½ at a tie: the pendulum's torque clamp and the exported ReLU
    now take the derivative of the branch they select (torch's ReLU has gradient 0 at 0)."""
    import torch

    dyn = models.NLinkPendulumDynamics(2, torque_limits=[1.0, 1.0])
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    J = ca.Function("J", [x, u], [ca.jacobian(dyn.xdot(x, u), u)])
    Jt = np.asarray(J(np.zeros(4), [1.0, 0.5]))          # joint 0 exactly at its limit, joint 1 inside
    Jin = np.asarray(J(np.zeros(4), [0.5, 0.5]))
    np.testing.assert_allclose(Jt[:, 0], 0.0, atol=0)      # saturated at the tie: no effect of u₀
    np.testing.assert_allclose(Jt[:, 1], Jin[:, 1], rtol=1e-12)
    net = torch.nn.Sequential(torch.nn.Linear(2, 2, dtype=torch.float64), torch.nn.ReLU())
    with torch.no_grad():
        net[0].weight.copy_(torch.eye(2, dtype=torch.float64))
        net[0].bias.zero_()
    z = ca.SX.sym("z", 2)
    g = ca.Function("g", [z], [ca.jacobian(lt.residual_expression(net, z), z)])
    t = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    jac = torch.autograd.functional.jacobian(net, t)
    np.testing.assert_allclose(np.asarray(g([0.0, 0.0])), jac.numpy(), atol=0)


# ---- 29.4: switches take exactly 0 or 1 ---------------------------------------------------------------
@pytest.fixture(scope="module")
def solo_contacts():
    robot = models.load("solo12")
    feet = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
    dyn = models.ContactFwdDynamics(robot, [models.Contact3D(robot, f) for f in feet], switchable=True)
    model = ocp.IntegratedActionModel(dyn, ocp.Costs().add("u", ocp.ControlResidual(dyn.nu), 1e-3), dt=0.01)
    x0 = np.concatenate([robot.model.referenceConfigurations["standing"], np.zeros(robot.nv)])
    return robot, model, x0


@pytest.mark.parametrize("bad", [0.5, 2.0, -1.0, 1e-9])
def test_contact_switch_refuses_values_other_than_zero_and_one(solo_contacts, bad):
    robot, model, x0 = solo_contacts
    problem = ocp.ShootingProblem(x0, [model] * 3, model)
    with pytest.raises(ValueError, match=r"FL_FOOT\.active.*one of \[0\.0, 1\.0\]"):
        problem.set_parameter("FL_FOOT.active", bad)
    with pytest.raises(ValueError, match=r"FL_FOOT\.active' at node 1: expected each entry to be one of"):
        problem.set_parameter("FL_FOOT.active", [[1.0], [bad], [0.0]])            # one value per running node
    with pytest.raises(ValueError, match="one of"):
        model.stack_parameters({"FL_FOOT.active": bad})
    p = model.stack_parameters()
    offset = sum(q.size for q in model.parameters[: [q.name for q in model.parameters].index("FL_FOOT.active")])
    p[offset] = bad
    with pytest.raises(ValueError, match=r"p: the entries of parameter 'FL_FOOT\.active'.*one of"):
        model.calc(x0, np.zeros(model.nu), p=p)
    problem.set_parameter("FL_FOOT.active", 0.0)                                   # off, then on again
    problem.set_parameter("FL_FOOT.active", 1)


# ---- 29.5: a robot cache file without its digest is rebuilt, never adopted -------------------------------
def test_robot_expressions_without_digest_are_rebuilt_not_adopted(tmp_path, monkeypatch, caplog):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "bridge").symlink_to(crocas_cache.cache_root() / "bridge")
    monkeypatch.setenv("CROCAS_CACHE", str(cache))
    robot = models.load("ur5")
    folder = next((cache / "robots").iterdir())
    # a *valid but wrong* CasADi file (it loads: a zero RNEA of the right sizes), and no digest beside it
    wrong = folder / "rnea.casadi"
    original = ca.Function.load(str(wrong))
    q, v, a = (ca.SX.sym(n, original.sparsity_in(i)) for i, n in enumerate(("q", "v", "a")))
    ca.Function(original.name(), [q, v, a], [ca.SX.zeros(original.sparsity_out(0))],
                original.name_in(), original.name_out()).save(str(wrong))
    (folder / "rnea.casadi.sha256").unlink()
    with caplog.at_level("WARNING"):
        again = models.load("ur5")
    q, v, a = robot.q0 + 0.1, np.ones(robot.nv), np.ones(robot.nv)
    ref = pin.rnea(robot.model, robot.model.createData(), q, v, a)
    np.testing.assert_allclose(np.asarray(again.rnea(q, v, a)).ravel(), ref, atol=1e-10)
    assert (folder / "rnea.casadi.sha256").exists()


# ---- 29.6: empty control boxes -------------------------------------------------------------------------
@pytest.mark.parametrize("lb, ub", [(np.inf, np.inf), (-np.inf, -np.inf), ([0.0, np.inf], [1.0, np.inf])])
def test_empty_control_boxes_are_refused_by_name(lb, ub):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    with pytest.raises(ValueError, match=r"u_bounds: expected bounds that some finite value satisfies"):
        ocp.ActionModel(x, u, next_state=x + u, residual=ca.vertcat(x, u), u_bounds=(lb, ub))
    with pytest.raises(ValueError, match=r"lb, ub: expected lb < \+inf and ub > -inf"):
        ocp.QuadraticBarrier(np.broadcast_to(lb, 2), np.broadcast_to(ub, 2))


# ---- 29.7: the ∂PVP fingerprint records the start distribution and the callables -------------------------
def _dpvp(folder, sampler, **kw):
    def make_problem(x0, terminal):
        return ocp.ShootingProblem(x0, [models.unicycle()] * 5, terminal or models.unicycle(terminal=True))
    return lt.DPVP(make_problem, sampler, horizon=5, samples_per_iter=4, checkpoint_dir=folder, n_validation=4,
                   workers=1, progress=False, value_net={"hidden": (8, 8)}, state_net={"hidden": (8,)},
                   control_net={"hidden": (8,)}, value_training=lt.TrainOptions(epochs=5),
                   trajectory_training=lt.TrainOptions(epochs=5), **kw)


def test_dpvp_refuses_to_resume_with_another_start_distribution(tmp_path):
    narrow = lambda rng, n: rng.uniform(-1, 1, (n, 3))         # noqa: E731
    wide = lambda rng, n: rng.uniform(-1, 1, (n, 3)) * 5.0      # noqa: E731
    _dpvp(tmp_path, narrow).run(1)
    with pytest.raises(lt.checkpoint.CheckpointMismatch, match="sample_x0"):
        _dpvp(tmp_path, wide)
    _dpvp(tmp_path, narrow)                                       # the same task resumes


def test_dpvp_task_version_replaces_the_source_digest(tmp_path):
    def sampler(rng, n):
        return rng.uniform(-1, 1, (n, 3))
    _dpvp(tmp_path, sampler, task_version="v1").run(1)
    with pytest.raises(lt.checkpoint.CheckpointMismatch, match="callables"):
        _dpvp(tmp_path, sampler, task_version="v2")
    with pytest.raises(lt.checkpoint.CheckpointMismatch, match="callables"):
        _dpvp(tmp_path, sampler)                                   # the source digest is not "v1"
    with pytest.raises(ValueError, match="task_version"):
        _dpvp(tmp_path / "other", sampler, task_version=3)


# ---- 29.8: MPC.step is atomic ---------------------------------------------------------------------------
def test_mpc_step_with_one_bad_parameter_changes_nothing():
    robot = models.load("panda", locked=["panda_finger_joint1", "panda_finger_joint2"])
    reach = models.FrameTranslation(robot, "panda_hand_tcp", [0.4, 0.2, 0.5])
    dyn = models.FreeFwdDynamics(robot)
    costs = ocp.Costs().add("reach", reach, 1.0).add("u", ocp.ControlResidual(robot.nv), 1e-3)
    run = ocp.IntegratedActionModel(dyn, costs, dt=0.05)
    x0 = np.concatenate([robot.q0, np.zeros(robot.nv)])
    problem = ocp.ShootingProblem(x0, [run] * 5, run)
    mpc = ocp.MPC(problem, maxiter=1)
    before = problem.ps
    names = problem.parameter_names
    with pytest.raises(ValueError, match="u.weight|finite|shape"):
        mpc.step(x0, {"reach.target": [0.1, 0.1, 0.1], names[-1]: [np.nan] * problem.get_parameter(names[-1], 0).size})
    np.testing.assert_array_equal(problem.ps, before)
    assert not mpc.results


# ---- 29.9: stale partial files in the codegen cache -----------------------------------------------------
def test_partial_files_of_a_killed_compilation_are_removed(tmp_path):
    """kill -9 while gcc writes a library (or a full disk) left ``*.part`` files in the cache for ever; the
    next process that uses the cache removes those whose writer is gone — never another live process's —
    and says so."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()                                           # a writer that no longer runs
    stale = [tmp_path / f"kernel_0123.so.{dead.pid}-140.part", tmp_path / f"kernel_0123.so.sha256.{dead.pid}-140.part"]
    live = tmp_path / f"other_4567.so.{os.getpid()}-7.part"   # this test's process is alive: kept
    for part in stale + [live]:
        part.write_bytes(b"\x7fELF half written")
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        import logging, os, sys
        os.environ["CROCAS_CODEGEN_CACHE"] = {str(tmp_path)!r}
        logging.basicConfig(level=logging.WARNING, stream=sys.stdout, format="%(message)s")
        from crocas.ocp.backend.compiled import codegen
        codegen.cache_dir()
    """)], capture_output=True, text=True, timeout=120)
    assert "removed 2 partial file(s)" in out.stdout, out.stdout + out.stderr
    assert not any(p.exists() for p in stale) and live.exists()


def test_a_failed_compilation_leaves_no_partial_file(tmp_path, monkeypatch):
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    bad = "int broken(void) { return }"
    with pytest.raises(RuntimeError, match="gcc failed compiling broken"):
        codegen.source_library(bad, "broken")
    assert not list(tmp_path.glob("*.part"))


# ---- 29.10: clear errors ---------------------------------------------------------------------------------
def _unicycle_problem(T: int = 3) -> ocp.ShootingProblem:
    return ocp.ShootingProblem(np.array([1.0, -1.0, 0.5]), [models.unicycle()] * T, models.unicycle(terminal=True))


def _run_with_env(env: dict, code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "CROCAS_CODEGEN": "1", **env})


_SOLVE = textwrap.dedent("""
    import numpy as np
    from crocas import models, ocp
    p = ocp.ShootingProblem(np.ones(3), [models.unicycle()] * 3, models.unicycle(terminal=True))
    try:
        ocp.SolverFDDP(p, codegen=True)
    except ValueError as e:
        print("ValueError:", e)
""")


def test_cache_variables_that_are_empty_or_name_a_file_are_refused(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = _run_with_env({"CROCAS_CACHE": ""}, _SOLVE)
    assert "ValueError: CROCAS_CACHE: expected the path of a cache directory, got an empty string" in out.stdout, out.stderr
    out = _run_with_env({"CROCAS_CACHE": str(afile)}, _SOLVE)
    assert "ValueError: CROCAS_CACHE: expected a directory" in out.stdout and "which is a file" in out.stdout, out.stderr
    out = _run_with_env({"CROCAS_CODEGEN_CACHE": str(afile)}, _SOLVE)
    assert "ValueError: CROCAS_CODEGEN_CACHE: expected a directory" in out.stdout, out.stderr


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_read_only_cache_is_refused_with_what_to_do(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    out = _run_with_env({"CROCAS_CODEGEN_CACHE": str(ro)}, _SOLVE)
    assert "expected a writable directory" in out.stdout and "codegen=False" in out.stdout, out.stderr


def test_read_only_cache_as_root_too(tmp_path):
    """Root ignores permissions; a full or read-only file system is simulated by a probe that fails."""
    code = textwrap.dedent(f"""
        import errno, os
        os.environ["CROCAS_CODEGEN_CACHE"] = {str(tmp_path / "c")!r}
        from pathlib import Path
        real = Path.write_bytes
        def refuse(self, data):
            if ".write-test" in self.name:
                raise OSError(errno.EROFS, "Read-only file system", str(self))
            return real(self, data)
        Path.write_bytes = refuse
    """) + _SOLVE
    out = _run_with_env({}, code)
    assert "CROCAS_CODEGEN_CACHE: expected a writable directory" in out.stdout and "Read-only" in out.stdout, out.stderr
    code = code.replace("errno.EROFS", "errno.ENOSPC").replace("Read-only file system", "No space left on device")
    out = _run_with_env({}, code)
    assert "the disk is full" in out.stdout, out.stderr


def test_ipopt_refuses_a_non_finite_warm_start():
    p = _unicycle_problem()
    xs = [np.ones(3)] * 4
    xs[2] = np.array([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"xs_init: expected finite values, got NaN or inf entries at node\(s\) \[2\]"):
        ocp.SolverIpopt(p).solve(xs, [np.zeros(2)] * 3)


class _WrongSize(ocp.NumericActionModel):
    def __init__(self):
        super().__init__(ocp.StateVector(2), nu=1, name="wrong_size")

    def calc(self, x, u=None, data=None, p=None):
        return np.zeros(3), 0.0           # xnext of size 3 for nx = 2

    def calc_diff(self, x, u=None, data=None, p=None):
        d = self.create_data()
        return d


def test_numeric_model_with_a_wrong_xnext_size_names_it():
    m = _WrongSize()
    p = ocp.ShootingProblem(np.zeros(2), [m] * 2, m)
    with pytest.raises(ocp.ModelEvaluationError, match=r"wrong_size.*expected xnext of shape 2, got shape \(3,\)"):
        p.calc([np.zeros(2)] * 3, [np.zeros(1)] * 2)


def test_gait_with_a_wrong_x0_size_names_it():
    robot = models.load("solo12")
    gaits = models.QuadrupedGaits(robot, ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"])
    with pytest.raises(ValueError, match=rf"x0: expected .*{robot.nq + robot.nv}"):
        gaits.walking(np.zeros(5), 0.1, 0.05, 0.02, 5, 2)


def test_viewer_refuses_short_or_nan_configurations_and_negative_dt():
    v = models.PendulumViewer(models.NLinkPendulumDynamics(2))
    try:
        with pytest.raises(ValueError, match=r"x: expected a configuration of size nq = 2 or a state of size nx = 4, got size 1"):
            v.display([0.1])
        with pytest.raises(ValueError, match="x: expected finite values"):
            v.display([np.nan, 0.0])
        with pytest.raises(ValueError, match="dt: expected a finite number > 0"):
            v.play(np.zeros((3, 4)), dt=-0.1)
        v.display([0.1, 0.2])
    finally:
        v.close()


@pytest.mark.parametrize("nodes, match", [(2.0, "nodes: expected None, a node index"), ([2, 2], r"nodes: expected distinct nodes, got node\(s\) \[2\]"),
                                          ([], "nodes: expected at least one node index"), ([3, -1], r"distinct nodes, got node\(s\) \[3\]")])
def test_set_parameter_refuses_bad_node_selections(nodes, match):
    p = ocp.ShootingProblem(np.zeros(3), [models.unicycle()] * 3, models.unicycle(terminal=True))
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    target = ocp.Parameter("goal", 3, [1.0, 0.0, 0.0])
    m = ocp.ActionModel(x, u, next_state=x + 0.1 * ca.vertcat(u, 0), residual=ca.vertcat(x - target, u))
    p = ocp.ShootingProblem(np.zeros(3), [m] * 3, m)
    with pytest.raises(ValueError, match=match):
        p.set_parameter("goal", [1.0, 2.0, 3.0], nodes=nodes)


def test_set_parameter_takes_a_column_as_one_value():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    target = ocp.Parameter("goal", 2, [1.0, 0.0])
    m = ocp.ActionModel(x, u, next_state=x + 0.1 * ca.vertcat(u, 0), residual=ca.vertcat(x - target, u))
    p = ocp.ShootingProblem(np.zeros(2), [m] * 5, m)
    p.set_parameter("goal", np.array([[3.0], [4.0]]))                  # (2, 1): one value for every node
    np.testing.assert_array_equal(p.get_parameter("goal"), np.tile([3.0, 4.0], (6, 1)))
    p.set_parameter("goal", np.arange(12.0).reshape(6, 2))             # (6, 2): one per node
    np.testing.assert_array_equal(p.get_parameter("goal", 5), [10.0, 11.0])
    with pytest.raises(ValueError, match=r"one per node as an array of shape \(6, 2\)"):
        p.set_parameter("goal", np.zeros((3, 2)))


@pytest.mark.parametrize("options, match", [({"alphas": 0.5}, "alphas: expected a non-empty sequence"),
                                            ({"alphas": "1"}, "alphas: expected a non-empty sequence"),
                                            ({"alphas": [1.0, True]}, "alphas"),
                                            ({"th_stepinc": -1}, r"th_stepinc: expected a step-length threshold in \[0, 1\]"),
                                            ({"th_stop": "1e-9"}, "th_stop: expected a finite number"),
                                            ({"reg_max": float("nan")}, "reg_max: expected a finite number")])
def test_solver_options_refuse_bad_values_by_name(options, match):
    with pytest.raises(ValueError, match=match):
        ocp.SolverOptions(**options)


def test_solver_options_take_numpy_scalars():
    o = ocp.SolverOptions(th_stop=np.float32(1e-6), reg_incfactor=np.int64(10), alphas=np.array([1.0, 0.5]))
    assert type(o.th_stop) is float and type(o.reg_incfactor) is float and o.alphas == (1.0, 0.5)
    r = ocp.SolverFDDP(_unicycle_problem(10), options=o).solve()
    assert r.converged


def test_moto_needs_two_rollouts_per_iteration():
    task = moto.Task.from_problem(_unicycle_problem(5), x0_cov=1e-4 * np.eye(3))
    with pytest.raises(ValueError, match="rollouts_per_iter: expected an integer M >= 2"):
        moto.MOTO(task, rollouts_per_iter=1)


def test_gps_with_every_rollout_diverged_says_so():
    def blowup(t, X, U):
        return np.full_like(X, np.nan), np.zeros(len(X))
    task = moto.Task.from_problem(_unicycle_problem(3), x0_cov=1e-4 * np.eye(3))
    task._step = blowup                                  # every rollout diverges
    gps = moto.GPS(task, rollouts_per_iter=4)
    with pytest.raises(RuntimeError, match=r"GPS iteration 1: 0 valid rollout\(s\).*diverged"):
        gps.iterate()


# ---- 35.1 / 35.2: nx = 1 and nu = 0 ---------------------------------------------------------------------
@BACKENDS
def test_nx1_coasting_node_declared_by_cost(compiled):
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 0)
    xa, ua = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    coast = ocp.ActionModel(x, u, next_state=0.9 * x, cost=0.5 * ca.sumsqr(x))
    act = ocp.ActionModel(xa, ua, next_state=xa + 0.1 * ua, cost=0.5 * ca.sumsqr(xa) + 0.5 * ca.sumsqr(ua))
    term = ocp.ActionModel(x, u, next_state=x, cost=ca.sumsqr(x))
    assert coast.calc_diff([1.0]).Lu.shape == (0,)
    r = ocp.SolverFDDP(ocp.ShootingProblem([1.0], [act, coast, act], term), codegen=compiled).solve()
    assert r.converged
    # closed form: this LQ's optimum (a scalar Riccati recursion by hand)
    P, gains = 2.0, []
    for kind in ("act", "coast", "act")[::-1]:
        if kind == "coast":
            P = 1.0 + 0.81 * P
        else:
            k = 0.1 * P / (1.0 + 0.01 * P)
            gains.append(k)
            P = 1.0 + P - 0.1 * P * k
    assert r.cost == pytest.approx(0.5 * P, rel=1e-10)
    lqr_coast = models.lqr(models.lqr_data(0.9 * np.eye(1), np.zeros((1, 1)), np.eye(1), np.eye(1)), terminal=True)
    p = ocp.ShootingProblem([1.0], [act, lqr_coast, act], term)
    assert ocp.SolverFDDP(p, codegen=compiled).solve().converged
    all_coast = ocp.SolverFDDP(ocp.ShootingProblem([1.0], [coast] * 3, term), codegen=compiled).solve()
    assert all_coast.converged and all_coast.cost == pytest.approx(0.5 * (1 + 0.81 + 0.81**2) + 0.729**2, rel=1e-12)


def test_nx1_nu0_costs_with_a_state_residual_and_a_scalar_cost():
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 0)
    costs = ocp.Costs().add("x", ocp.StateResidual(ocp.StateVector(1)), 1.0).add("s", ocp.ScalarCost(x, u, x[0] ** 4), 2.0)
    m = ocp.ActionModel(x, u, next_state=x, costs=costs)
    d = m.calc_diff([2.0])
    assert d.cost == pytest.approx(0.5 * 4 + 2 * 16) and d.Lu.shape == (0,) and d.Luu.shape == (0, 0)
    assert d.Lx[0] == pytest.approx(2.0 + 2 * 4 * 8) and d.Lxx[0, 0] == pytest.approx(1.0 + 2 * 12 * 4)


# ---- 35.3: activations with Parameter weights or bounds -------------------------------------------------
@BACKENDS
@pytest.mark.parametrize("kind", ["weighted", "barrier"])
def test_activation_weights_and_bounds_as_parameters(compiled, kind):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    if kind == "weighted":
        param = ocp.Parameter("aw", 2, [1.0, 2.0])
        act = ocp.WeightedQuadratic(param)
        value = [3.0, 0.5]
        expect = lambda xv, w: 0.5 * np.dot(w, xv * xv)   # noqa: E731
    else:
        param = ocp.Parameter("lb", 2, [-0.1, -0.1])
        act = ocp.QuadraticBarrier(param, [0.1, 0.1])
        value = [-0.5, 0.05]
        expect = lambda xv, lb: 0.5 * np.sum(np.minimum(xv - lb, 0) ** 2 + np.maximum(xv - 0.1, 0) ** 2)   # noqa: E731
    c = ocp.Costs().add("a", ocp.StateResidual(ocp.StateVector(2)), 1.0, act).add("u", ocp.ControlResidual(1), 1.0)
    m = ocp.ActionModel(x, u, next_state=x + 0.1 * ca.vertcat(x[1], u), costs=c)
    xv = np.array([-0.3, 0.4])
    assert m.calc(xv, [0.0])[1] == pytest.approx(expect(xv, param.value.ravel()), rel=1e-14)
    assert m.calc(xv, [0.0], p=m.stack_parameters({param.name: value}))[1] == pytest.approx(expect(xv, np.array(value)), rel=1e-14)
    p = ocp.ShootingProblem(xv, [m] * 10, m)
    p.set_parameter(param.name, value)
    r = ocp.SolverFDDP(p, codegen=compiled).solve()
    assert r.converged and r.cost == pytest.approx(p.calc(r.xs, r.us), rel=1e-12)
