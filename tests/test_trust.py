"""Regressions of the trust review (issue 13): each test failed (or hung) on the version before the
fix, except the one whose docstring says otherwise.

Wrong answers under an ordinary status, hangs, crashes on damaged caches, silently accepted bad
declarations and unclear errors — one test per case, asserting the behaviour a user relies on.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
import torch

from crocas import learned_terminal as lt
from crocas import models, ocp
from crocas.ocp import cache as crocas_cache


# ---- wrong answers under an ordinary status ---------------------------------------------------------
def test_fddp_rejects_a_step_whose_expected_gradient_is_hugely_negative():
    """Crocoddyl tests |d₀| < th_grad; crocas tested d₀ < th_grad, so a step with d₀ = −1e6 (and a
    positive expected improvement) was accepted whatever its cost — Panda solves ended at 1e301."""
    problem = ocp.ShootingProblem(np.zeros(3), [models.unicycle()] * 3, models.unicycle(terminal=True))
    solver = ocp.SolverFDDP(problem)
    solver.is_feasible = True
    solver.d = np.array([-1e6, 3e6])          # ΔV_exp(1) = d₀ + ½d₁ = 5e5 > 0: a descent direction
    solver.dV = -1e300                         # the trial exploded the cost
    assert not solver._accept(1.0)
    solver.d = np.array([1e-13, 0.0])          # a genuinely vanishing gradient still accepts any step
    assert solver._accept(1.0)


def _rounded_continuous_state(robot: models.Robot) -> np.ndarray:
    """A kinova state whose continuous joints hold (cos θ, sin θ) with c² + s² rounding above 1."""
    q = pin.neutral(robot.model)
    for j in robot.model.joints[1:]:
        if j.nq == 2:
            for th in np.linspace(0.1, 3.0, 400):
                c, s = np.cos(th), np.sin(th)
                if 2.0 * (c * c + s * s) > 2.0:
                    q[j.idx_q : j.idx_q + 2] = c, s
                    break
    return np.concatenate([q, 0.1 * np.ones(robot.nv)])


def test_state_residual_jacobian_on_continuous_joints_at_its_reference():
    """r = x ⊖ xref at x = xref: Rx = I. The bridge's SO(2) log returned the constant 0 when
    c² + s² rounded to 1 + 2⁻⁵², so Rx had zeros on the diagonal of continuous joints."""
    robot = models.load("kinova")
    state = models.StateMultibody(robot)
    x = _rounded_continuous_state(robot)
    costs = ocp.Costs().add("x", ocp.StateResidual(state, x), 1.0)
    model = ocp.IntegratedActionModel(models.FreeFwdDynamics(robot), costs, dt=0.0)
    d = model.calc_diff(x)
    np.testing.assert_allclose(d.Lxx, np.eye(state.ndx), atol=1e-12)


def test_dynamics_jacobian_on_continuous_joints_matches_finite_differences():
    """Fx through the Lie groups on the kinova (a check beside the regression above; it also passed
    before, since the defect needed the *next* state's unit complex to round above 1 — the kinova
    example test in tests/conformance is where it showed: 40 iterations to 13.24 instead of 72 to 8.125)."""
    robot = models.load("kinova")
    state = models.StateMultibody(robot)
    model = ocp.IntegratedActionModel(models.FreeFwdDynamics(robot), ocp.Costs(), dt=0.01, integrator="semi_implicit_euler")
    x, u = _rounded_continuous_state(robot), 0.3 * np.ones(robot.nv)
    d = model.calc_diff(x, u)
    xs, dx = ca.SX.sym("x", state.nx), ca.SX.sym("dx", state.ndx)
    integ = ca.Function("i", [xs, dx], [state.integrate(xs, dx)])
    x1 = ca.SX.sym("x1", state.nx)
    diff = ca.Function("d", [xs, x1], [state.difference(xs, x1)])
    h, fd = 1e-6, np.zeros((state.ndx, state.ndx))
    for i in range(state.ndx):
        e = np.zeros(state.ndx)
        e[i] = h
        xp, xm = np.asarray(integ(x, e)).ravel(), np.asarray(integ(x, -e)).ravel()
        fd[:, i] = (np.asarray(diff(d.xnext, model.calc(xp, u)[0])).ravel()
                    - np.asarray(diff(d.xnext, model.calc(xm, u)[0])).ravel()) / (2 * h)
    np.testing.assert_allclose(d.Fx, fd, atol=1e-6)


def test_differential_model_calc_diff_into_its_own_data_on_a_manifold():
    robot = models.load("kinova")
    dam = ocp.DifferentialActionModel(models.FreeFwdDynamics(robot))
    data = dam.create_data()
    x = np.concatenate([pin.neutral(robot.model), np.zeros(robot.nv)])
    out = dam.calc_diff(x, np.zeros(robot.nv), data)
    assert out is data and data.xout.shape == (dam.ndx,)         # ẋ is a tangent vector
    np.testing.assert_allclose(data.xout[robot.nv:], pin.aba(robot.model, robot.model.createData(), x[:robot.nq],
                                                              np.zeros(robot.nv), np.zeros(robot.nv)), atol=1e-10)


def test_torch_terminal_differentiates_in_the_tangent_space():
    """nx = 15, ndx = 12 on the kinova: TorchTerminal's Lx/Lxx must equal the CasADi export's."""
    robot = models.load("kinova")
    state = models.StateMultibody(robot)
    torch.manual_seed(0)
    net = lt.ResidualValueNet(state.nx, hidden=(16, 16, 16))
    x = _rounded_continuous_state(robot)
    d_ref, d = lt.GaussNewtonTerminal(net, state).calc_diff(x), lt.TorchTerminal(net, state).calc_diff(x)
    assert d.Lx.shape == (state.ndx,)
    np.testing.assert_allclose(d.Lx, d_ref.Lx, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d.Lxx, d_ref.Lxx, rtol=1e-9, atol=1e-12)


def test_terminal_model_with_dt_ignores_dt_as_crocoddyl():
    """Crocoddyl's terminal node is ℓ(x_T) whatever the integrated model's dt; crocas scaled it by dt."""
    dyn = models.PendulumDynamics()
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, [np.pi, 0.0]), 100.0)
    running = ocp.IntegratedActionModel(dyn, ocp.Costs().add("u", ocp.ControlResidual(1), 1e-2), dt=0.01)
    with_dt = ocp.ShootingProblem(np.zeros(2), [running] * 5, ocp.IntegratedActionModel(dyn, costs, dt=0.01))
    without = ocp.ShootingProblem(np.zeros(2), [running] * 5, ocp.IntegratedActionModel(dyn, costs, dt=0.0))
    xs, us = [np.zeros(2)] * 6, [np.zeros(1)] * 5
    assert with_dt.calc(xs, us) == pytest.approx(without.calc(xs, us), rel=1e-14)
    assert with_dt.calc(xs, us) == pytest.approx(0.5 * 100.0 * np.pi**2, rel=1e-12)
    assert with_dt.terminal_model.dt == 0.0


def test_running_model_with_dt_zero_is_refused():
    dyn = models.PendulumDynamics()
    frozen = ocp.IntegratedActionModel(dyn, ocp.Costs(), dt=0.0)
    with pytest.raises(ValueError, match=r"running_models\[0\]: expected an integrated model with dt > 0, got dt = 0"):
        ocp.ShootingProblem(np.zeros(2), [frozen] * 3, frozen)


# ---- hangs and stale results --------------------------------------------------------------------
@pytest.mark.parametrize("bad", [-1.0, float("inf"), 0.0, "big"])
def test_bad_initial_regularisation_is_refused(bad):
    problem = ocp.ShootingProblem(np.zeros(3), [models.unicycle()] * 3, models.unicycle(terminal=True))
    with pytest.raises(ValueError, match="init_reg"):
        ocp.SolverFDDP(problem).solve(init_reg=bad)


def test_nan_initial_regularisation_means_the_default_as_crocoddyl():
    problem = ocp.ShootingProblem([1.0, -1.0, 0.5], [models.unicycle()] * 10, models.unicycle(terminal=True))
    a, b = ocp.SolverFDDP(problem).solve(init_reg=float("nan")), ocp.SolverFDDP(problem).solve()
    assert a.converged and a.iterations == b.iterations and a.cost == b.cost


def test_zero_iterations_return_the_warm_start_with_its_own_cost():
    problem = ocp.ShootingProblem([1.0, -1.0, 0.5], [models.unicycle()] * 10, models.unicycle(terminal=True))
    solver = ocp.SolverFDDP(problem)
    assert solver.solve().converged                        # leaves cost/stop of a solved problem behind
    xs = [np.array([1.0, -1.0, 0.5])] * 11
    us = [np.ones(2)] * 10
    res = solver.solve(xs, us, maxiter=0)
    assert res.status is ocp.SolverStatus.MAX_ITER and res.iterations == 0
    assert res.cost == pytest.approx(problem.calc(xs, us), rel=1e-12)
    assert np.isnan(res.stop)
    np.testing.assert_array_equal(res.us, np.ones((10, 2)))


# ---- caches -------------------------------------------------------------------------------------------
def test_truncated_or_garbage_kernel_is_rebuilt_not_loaded(tmp_path):
    """A truncated .so used to kill the process with SIGBUS when loaded: each load runs in a fresh
    child process (as a user's next session would), so a crash fails the test instead of killing it."""
    script = textwrap.dedent(f"""
        import logging, os, sys
        os.environ["CROCAS_CODEGEN_CACHE"] = {str(tmp_path)!r}
        import casadi as ca
        from crocas.ocp.backend.compiled import codegen
        logging.basicConfig(level=logging.WARNING, stream=sys.stdout, format="%(message)s")
        x = ca.SX.sym("x", 3)
        g = codegen.compile_function(ca.Function("trust_kernel", [x], [ca.sin(x) * ca.sumsqr(x)]))
        print("value", float(g([1.0, 2.0, 3.0])[0]))
    """)

    def child() -> str:
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
        assert f"value {np.sin(1.0) * 14.0}" in out.stdout
        child.stderr = out.stderr
        return out.stdout

    assert "does not match" not in child()
    assert child.stderr.count("crocas: compiling trust_kernel to C") == 1   # one line while it compiles
    child()
    assert "compiling" not in child.stderr                                   # loaded from the cache
    lib = next(p for p in tmp_path.iterdir() if p.name.endswith(".so"))
    data = lib.read_bytes()
    for damage in (data[: len(data) // 3], b"", b"garbage" * 100):
        lib.write_bytes(damage)
        assert "does not match the digest recorded when it was written" in child()
    assert "does not match" not in child()


def test_damaged_robot_expressions_are_rebuilt(tmp_path, monkeypatch, caplog):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "bridge").symlink_to(crocas_cache.cache_root() / "bridge")    # reuse the built bridge program
    monkeypatch.setenv("CROCAS_CACHE", str(cache))
    robot = models.load("ur5")
    files = sorted((cache / "robots").glob("*/aba.casadi"))
    assert len(files) == 1
    files[0].write_bytes(files[0].read_bytes()[:100])                   # truncated
    with caplog.at_level("WARNING"):
        again = models.load("ur5")
    assert "damaged or incomplete" in caplog.text and "aba" in caplog.text
    q, v, tau = robot.q0, np.ones(robot.nv), np.zeros(robot.nv)
    a_ref = pin.aba(robot.model, robot.model.createData(), q, v, tau)
    np.testing.assert_allclose(np.asarray(again.aba(q, v, tau)).ravel(), a_ref, atol=1e-10)


def test_damaged_bridge_program_is_detected_and_rebuilt(tmp_path, monkeypatch):
    from crocas.models.multibody import bridge

    exe = bridge.executable_path()
    cache = tmp_path / "cache"
    copy = cache / exe.relative_to(crocas_cache.cache_root())
    copy.parent.mkdir(parents=True)
    copy.write_bytes(exe.read_bytes()[:1000])                            # a truncated program
    (copy.parent / "crocas_bridge.sha256").write_text(crocas_cache.file_digest(exe))
    monkeypatch.setenv("CROCAS_CACHE", str(cache))

    class BuildStarted(Exception):
        pass

    def refuse(*args, **kwargs):
        raise BuildStarted

    monkeypatch.setattr(bridge, "ThreadPoolExecutor", refuse)             # stop where compilation would begin
    with pytest.raises(BuildStarted):
        bridge.build_executable()
    assert not copy.exists()                                              # the damaged program was removed


# ---- viewer --------------------------------------------------------------------------------------------
def assert_process_ends(pid: int, message: str, seconds: float = 10.0) -> None:
    """Wait for ``pid`` to be gone; kill it and fail with ``message`` if it is still there."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    os.kill(pid, 9)
    pytest.fail(message)


def test_viewer_refuses_display_after_close_and_its_server_dies_with_the_interpreter():
    script = textwrap.dedent("""
        from crocas import models
        v = models.PendulumViewer(models.NLinkPendulumDynamics(2))
        print(v._proc.pid, flush=True)
        v.close()
        try:
            v.display([0.1, 0.2, 0, 0])
        except RuntimeError as e:
            print("refused:", e, flush=True)
        w = models.PendulumViewer(models.NLinkPendulumDynamics(2))   # never closed
        print(w._proc.pid, flush=True)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.split("\n")
    assert lines[1].startswith("refused:") and "closed" in lines[1]
    assert_process_ends(int(lines[2]), "the meshcat server of a viewer never closed outlived its interpreter")


def test_viewer_server_dies_when_its_interpreter_is_killed():
    script = "from crocas import models; import time; v = models.PendulumViewer(models.NLinkPendulumDynamics(2)); " \
             "print(v._proc.pid, flush=True); time.sleep(60)"
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    server = int(proc.stdout.readline())
    proc.kill()
    proc.wait()
    assert_process_ends(server, "the meshcat server outlived its killed interpreter")


# ---- silently accepted declarations -------------------------------------------------------------------
MIMIC_URDF = """<robot name="mimicbot">
  <link name="base"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="a"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/><mimic joint="j1" multiplier="1" offset="0"/></joint>
</robot>
"""


def test_urdf_mimic_joint_is_refused_unless_locked(tmp_path):
    path = tmp_path / "mimicbot.urdf"
    path.write_text(MIMIC_URDF)
    with pytest.raises(ValueError, match=r"mimic joints \('j2' mimics 'j1'\).*locked=\['j2'\]"):
        models.from_urdf(path)
    assert models.from_urdf(path, locked=["j2"]).nv == 1


def test_typo_in_reaching_weights_is_refused():
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    with pytest.raises(ValueError, match=r"weights: no weight called 'reahc'.*did you mean \['reach'"):
        models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=3, weights={"reahc": 2.0})


def test_zero_mass_link_is_named_when_the_dynamics_are_declared():
    m = pin.Model()
    j1 = m.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "shoulder")
    m.appendBodyToJoint(j1, pin.Inertia.FromBox(1.0, 0.1, 0.1, 0.5), pin.SE3.Identity())
    j2 = m.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0, 0, 0.5])), "elbow")
    m.appendBodyToJoint(j2, pin.Inertia.Zero(), pin.SE3.Identity())
    robot = models.Robot(m, name="floppy")                 # kinematics alone are fine
    assert np.asarray(robot.crba(np.zeros(2))).shape == (2, 2)   # its kinematics and inertia still compute
    with pytest.raises(ValueError, match=r"singular joint-space inertia.*'elbow'"):
        models.FreeFwdDynamics(robot)
    assert models.FreeFwdDynamics(robot, armature=[0.0, 0.1]).nu == 2      # armature gives it inertia


def test_locked_joint_named_twice():
    with pytest.raises(ValueError, match=r"locked: joint 'panda_finger_joint1' is named twice"):
        models.load("panda", locked=["panda_finger_joint1", "panda_finger_joint1"])


# ---- unclear errors -----------------------------------------------------------------------------------
def test_numpy_integers_are_accepted_where_python_integers_are():
    problem = ocp.ShootingProblem([1.0, -1.0, 0.5], [models.unicycle()] * 5, models.unicycle(terminal=True))
    assert ocp.SolverFDDP(problem).solve(maxiter=np.int64(50)).converged
    assert ocp.ControlResidual(np.int32(2)).nr == 2

    class Numeric(ocp.NumericActionModel):
        def calc(self, x, u=None, data=None, p=None):
            return x, 0.0

        def calc_diff(self, x, u=None, data=None, p=None):
            return self.create_data()

    assert Numeric(ocp.StateVector(2), np.int64(1)).nu == 1
    assert ocp.IpoptOptions(max_iter=np.int64(5)).max_iter == 5
    with pytest.raises(ValueError, match=r"maxiter: expected an integer >= 0, got 2.5"):
        ocp.SolverFDDP(problem).solve(maxiter=2.5)


def test_state_and_control_sharing_a_symbol_is_refused():
    x = ca.SX.sym("x", 2)
    with pytest.raises(ValueError, match=r"x, u: expected distinct symbols"):
        ocp.ActionModel(x, x[1:], next_state=x)
    with pytest.raises(ValueError, match=r"x, u: expected distinct symbols"):
        ocp.Dynamics(x, x[:1], x)


def test_callbacks_not_in_a_list_are_refused():
    problem = ocp.ShootingProblem(np.zeros(3), [models.unicycle()] * 3, models.unicycle(terminal=True))
    with pytest.raises(ValueError, match=r"callbacks: expected a list of callables"):
        ocp.SolverFDDP(problem, callbacks=ocp.CallbackVerbose())
    with pytest.raises(ValueError, match=r"callbacks\[1\]: expected a callable"):
        ocp.SolverFDDP(problem, callbacks=[ocp.CallbackVerbose(), "verbose"])


class FlakyTerminal(ocp.NumericActionModel):
    """A numeric terminal cost that raises while the solver explores x[0] > 0.5, for a while."""

    def __init__(self):
        super().__init__(ocp.StateVector(3), 0, name="flaky")
        self.broken = True

    def calc(self, x, u=None, data=None, p=None):
        if self.broken and x[0] > 0.5:
            raise KeyError("sensor offline")
        return np.asarray(x, dtype=float).copy(), float(x @ x)

    def calc_diff(self, x, u=None, data=None, p=None):
        d = self.create_data()
        d.xnext[:], d.cost = self.calc(x)
        d.Fx[:] = np.eye(3)
        d.Lx[:], d.Lxx[:] = 2 * np.asarray(x), 2 * np.eye(3)
        return d


def test_an_exception_inside_a_numeric_model_is_one_short_error_and_the_solver_stays_usable():
    term = FlakyTerminal()
    problem = ocp.ShootingProblem([1.0, 0.0, 0.0], [models.unicycle()] * 5, term)
    solver = ocp.SolverFDDP(problem)
    xs = [np.array([1.0, 0.0, 0.0])] * 6
    with pytest.raises(ocp.ModelEvaluationError) as info:
        solver.solve(xs, [np.zeros(2)] * 5)
    msg = str(info.value)
    assert "numeric model 'flaky' raised at the terminal node" in msg and "KeyError: 'sensor offline'" in msg
    assert len(msg) < 300 and "casadi" not in msg.lower()
    assert info.value.node == 5 and isinstance(info.value.__cause__, KeyError)
    term.broken = False
    assert solver.solve(xs, [np.zeros(2)] * 5).converged


def test_torch_terminal_error_from_a_gradient_tracking_tensor_is_readable():
    class Blowup(torch.nn.Module):
        def forward(self, x):
            return torch.log(x[:, :1] - 10.0)

    state = ocp.StateVector(3)
    term = lt.TorchTerminal(torch.nn.Sequential(torch.nn.Linear(3, 3), Blowup()), state)
    with pytest.raises(ValueError, match="non-finite residual"):
        term.calc_diff(np.zeros(3))                        # the Jacobian pass (tensors tracking gradients)
    problem = ocp.ShootingProblem(np.zeros(3), [models.unicycle()] * 3, term)
    with pytest.raises(ocp.ModelEvaluationError, match=r"'torch_terminal' raised at the terminal node.*non-finite residual"):
        ocp.SolverFDDP(problem).solve()


def test_free_symbols_are_an_error_not_an_assert():
    """The check survives ``python -O`` (it was an ``assert``)."""
    script = textwrap.dedent("""
        import casadi as ca
        from crocas import ocp
        from crocas.ocp.actions.lq import LQ
        x, u, z = ca.SX.sym("x", 1), ca.SX.sym("u", 1), ca.SX.sym("z")
        lq = LQ(z * x[0] ** 2, ca.SX(1, 1), ca.SX(1, 1), ca.SX(1, 1), ca.SX(1, 1), ca.SX(1, 1))
        try:
            ocp.SymbolicActionModel(ocp.StateVector(1), x, u, x + u, lq)
        except ValueError as e:
            print("refused:", e)
    """)
    out = subprocess.run([sys.executable, "-O", "-c", script], capture_output=True, text=True, timeout=120)
    assert "refused: action: expression depends on symbols other than (x, u) and ocp.Parameters: z" in out.stdout, out.stderr


def test_frame_and_model_names_that_are_not_casadi_identifiers():
    """Found by the example-robot-data sweep: frames such as ``link_11.0_tip`` (Allegro hand) or
    ``iris__rotor_3`` made CasADi refuse the Function name (a raw RuntimeError); names are sanitised."""
    robot = models.load("allegro_right_hand")
    res = models.FrameTranslation(robot, "link_11.0_tip", [0.0, 0.0, 0.1])
    dyn = models.FreeFwdDynamics(robot)
    model = ocp.IntegratedActionModel(dyn, ocp.Costs().add("tip", res, 1.0), dt=0.01, name="allegro-hand v2.0")
    x = np.concatenate([robot.q0, np.zeros(robot.nv)])
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q0)
    p = data.oMf[robot.model.getFrameId("link_11.0_tip")].translation
    assert model.calc(x, np.zeros(robot.nv))[1] == pytest.approx(0.5 * np.sum((p - [0.0, 0.0, 0.1]) ** 2) * 0.01, rel=1e-12)
    problem = ocp.ShootingProblem(x, [model] * 3, model)
    assert ocp.SolverFDDP(problem).solve(maxiter=20).converged         # the kernels build and run too
