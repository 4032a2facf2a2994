"""Robots: the bridge against numeric Pinocchio, multibody models against finite differences on the
manifold, and the Panda reaching OCP against the same OCP in Crocoddyl."""

from __future__ import annotations

import casadi as ca
import crocoddyl
import numpy as np
import pinocchio as pin
import pytest
from arm_oracle import crocoddyl_reaching
from oracle import manifold_fd

from crocas import models, ocp
from crocas.models.multibody.se3 import log3, log6

ROBOTS = {
    "panda": dict(locked=list(models.PANDA_LOCKED)),
    "ur5": {},
    "talos_arm": {},
    "solo12": {},
}
_cache: dict[str, models.Robot] = {}


def robot(name) -> models.Robot:
    if name not in _cache:
        _cache[name] = models.load(name, **ROBOTS[name])
    return _cache[name]


def random_state(r, rng):
    q = pin.randomConfiguration(r.model, -np.ones(r.nq) * 1.5, np.ones(r.nq) * 1.5) if not r.has_free_flyer else pin.randomConfiguration(
        r.model, np.concatenate([-np.ones(3), -np.ones(4), -np.ones(r.nq - 7)]), np.ones(r.nq))
    return q, rng.standard_normal(r.nv), rng.standard_normal(r.nv)


def arr(x):
    return np.asarray(x, dtype=float)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_bridge_matches_numeric_pinocchio(name):
    r = robot(name)
    m, d = r.model, r.model.createData()
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, v, w = random_state(r, rng)
        tol = dict(atol=1e-10, rtol=1e-10)
        np.testing.assert_allclose(arr(r.aba(q, v, w)).ravel(), pin.aba(m, d, q, v, w), **tol)
        np.testing.assert_allclose(arr(r.rnea(q, v, w)).ravel(), pin.rnea(m, d, q, v, w), **tol)
        M = pin.crba(m, d, q)
        np.testing.assert_allclose(arr(r.crba(q)), np.triu(M) + np.triu(M, 1).T, **tol)
        np.testing.assert_allclose(arr(r.gravity(q)).ravel(), pin.computeGeneralizedGravity(m, d, q), **tol)
        Mi = pin.computeMinverse(m, d, q)
        scale = np.abs(Mi).max()
        np.testing.assert_allclose(arr(r.minverse(q)), np.triu(Mi) + np.triu(Mi, 1).T, atol=1e-12 * scale, rtol=1e-10)
        # centre of mass and its Jacobian
        c = pin.centerOfMass(m, d, q, v)
        com, vcom = (arr(o).ravel() for o in r.com(q, v))
        np.testing.assert_allclose(com, c, **tol)
        np.testing.assert_allclose(vcom, d.vcom[0], **tol)
        np.testing.assert_allclose(arr(r.com_jacobian(q)), pin.jacobianCenterOfMass(m, m.createData(), q), **tol)
        dq = rng.standard_normal(r.nv)
        q1 = pin.integrate(m, q, dq)
        np.testing.assert_allclose(arr(r.integrate(q, dq)).ravel(), q1, **tol)
        np.testing.assert_allclose(arr(r.difference(q, q1)).ravel(), pin.difference(m, q, q1), **tol)
        # analytic derivatives (tangent space)
        pin.computeABADerivatives(m, d, q, v, w)
        a, da_dq, da_dv, Minv = (arr(o) for o in r.aba_derivatives(q, v, w))
        Minv_ref = np.triu(d.Minv) + np.triu(d.Minv, 1).T
        np.testing.assert_allclose(da_dq, d.ddq_dq, atol=1e-9, rtol=1e-9)
        np.testing.assert_allclose(da_dv, d.ddq_dv, atol=1e-9, rtol=1e-9)
        np.testing.assert_allclose(Minv, Minv_ref, atol=1e-9, rtol=1e-9)
        pin.computeRNEADerivatives(m, d, q, v, w)
        tau, dtau_dq, dtau_dv, _ = (arr(o) for o in r.rnea_derivatives(q, v, w))
        np.testing.assert_allclose(tau.ravel(), pin.rnea(m, m.createData(), q, v, w), **tol)
        np.testing.assert_allclose(dtau_dq, d.dtau_dq, atol=1e-9, rtol=1e-9)
        np.testing.assert_allclose(dtau_dv, d.dtau_dv, atol=1e-9, rtol=1e-9)
        # frames: placement, velocity (both references), Jacobian
        acc = rng.standard_normal(r.nv)
        pin.forwardKinematics(m, d, q, v, acc)
        pin.updateFramePlacements(m, d)
        for fid in np.linspace(1, len(m.frames) - 1, 5).astype(int):
            f = m.frames[int(fid)].name
            p, R = (arr(o) for o in r.frame_placement(f)(q))
            np.testing.assert_allclose(p.ravel(), d.oMf[int(fid)].translation, **tol)
            np.testing.assert_allclose(R, d.oMf[int(fid)].rotation, **tol)
            for ref, pref in (("local", pin.LOCAL), ("local_world_aligned", pin.LOCAL_WORLD_ALIGNED)):
                vf = arr(r.frame_velocity(f, ref)(q, v)).ravel()
                np.testing.assert_allclose(vf, pin.getFrameVelocity(m, d, int(fid), pref).vector, **tol)
                af = arr(r.frame_acceleration(f, ref)(q, v, acc)).ravel()
                np.testing.assert_allclose(af, pin.getFrameAcceleration(m, d, int(fid), pref).vector, **tol)
                ac = arr(r.frame_classical_acceleration(f, ref)(q, v, acc)).ravel()
                np.testing.assert_allclose(ac, pin.getFrameClassicalAcceleration(m, d, int(fid), pref).linear, **tol)
            J = pin.computeFrameJacobian(m, m.createData(), q, int(fid), pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(arr(r.frame_jacobian(f)(q)), J, **tol)


def test_se3_logs_match_pinocchio():
    rng = np.random.default_rng(1)
    Rs, ps = ca.SX.sym("R", 3, 3), ca.SX.sym("p", 3)
    f3 = ca.Function("log3", [Rs], [log3(Rs)])
    f6 = ca.Function("log6", [Rs, ps], [log6(Rs, ps)])
    for scale in (1e-9, 1e-4, 0.5, 2.5):
        M = pin.exp6(pin.Motion(scale * rng.standard_normal(6)))
        np.testing.assert_allclose(arr(f3(M.rotation)).ravel(), pin.log3(M.rotation), atol=1e-12)
        np.testing.assert_allclose(arr(f6(M.rotation, M.translation)).ravel(), pin.log6(M).vector, atol=1e-11)
    J = ca.Function("J", [Rs], [ca.jacobian(log3(Rs), Rs)])(np.eye(3))
    assert np.all(np.isfinite(arr(J)))  # finite derivatives at zero rotation error


@pytest.mark.parametrize("name,integrator", [("panda", "semi_implicit_euler"), ("solo12", "rk4"), ("solo12", "euler")])
def test_multibody_action_model_derivatives_on_the_manifold(name, integrator):
    r = robot(name)
    actuation = "floating_base" if r.has_free_flyer else "full"
    dyn = models.FreeFwdDynamics(r, actuation=actuation, armature=np.full(r.nv, 0.05))
    frame = r.model.frames[-1].name
    rot_target = pin.utils.rotate("x", 0.3)
    costs = ocp.Costs()
    costs.add("t", models.FrameTranslation(r, frame, [0.3, 0.1, 0.4]), 1.0)
    costs.add("r", models.FrameRotation(r, frame, rot_target), 0.5)
    costs.add("p", models.FramePlacement(r, frame, pin.SE3(rot_target, np.array([0.1, 0.2, 0.3]))), 0.3)
    costs.add("v", models.FrameVelocity(r, frame, reference="local_world_aligned"), 0.2)
    costs.add("x", ocp.StateResidual(dyn.state, dyn.state.zero()), 0.1)
    costs.add("u", ocp.ControlResidual(dyn.nu), 0.01)
    if not r.has_free_flyer:
        costs.add("ug", models.ControlGravity(r), 0.01)
    model = ocp.IntegratedActionModel(dyn, costs, dt=0.01, integrator=integrator)
    rng = np.random.default_rng(2)
    q, v, _ = random_state(r, rng)
    x, u = np.concatenate([q, 0.3 * v]), rng.standard_normal(dyn.nu)
    d = model.calc_diff(x, u)
    Fx, Fu, Lx = manifold_fd(model, x, u)
    np.testing.assert_allclose(d.Fx, Fx, atol=1e-6, rtol=1e-5)
    np.testing.assert_allclose(d.Fu, Fu, atol=1e-6, rtol=1e-5)
    np.testing.assert_allclose(d.Lx, Lx, atol=1e-5, rtol=1e-5)


def test_state_multibody_on_a_free_flyer():
    st = models.StateMultibody(robot("solo12"))
    assert (st.nx, st.ndx) == (37, 36) and not st.is_vector
    x, d = ca.SX.sym("x", st.nx), ca.SX.sym("d", st.ndx)
    roundtrip = ca.Function("rt", [x, d], [st.difference(x, st.integrate(x, d))])
    rng = np.random.default_rng(3)
    q = pin.randomConfiguration(st.robot.model, -np.ones(st.nq), np.ones(st.nq))
    xv, dv = np.concatenate([q, rng.standard_normal(st.nv)]), 0.3 * rng.standard_normal(st.ndx)
    np.testing.assert_allclose(arr(roundtrip(xv, dv)).ravel(), dv, atol=1e-12)
    assert models.StateMultibody(robot("panda")).is_vector


def test_state_limits():
    r = robot("panda")
    lb, ub = models.StateMultibody(r).limits()
    np.testing.assert_allclose(lb[:7], r.model.lowerPositionLimit)
    np.testing.assert_allclose(ub[7:], r.model.velocityLimit)
    lbf, _ = models.StateMultibody(robot("solo12")).limits()
    assert np.all(np.isinf(lbf[:6]))


@pytest.mark.parametrize("solver", ["ddp", "fddp"])
def test_panda_reaching_matches_crocoddyl(solver, codegen):
    r = robot("panda")
    rng = np.random.default_rng(4)
    target, T = [0.4, 0.2, 0.5], 40
    ours_cls, theirs_cls = {"ddp": (ocp.SolverDDP, crocoddyl.SolverDDP), "fddp": (ocp.SolverFDDP, crocoddyl.SolverFDDP)}[solver]
    for _ in range(5):
        x0 = np.concatenate([r.q0 + rng.uniform(-0.4, 0.4, 7), np.zeros(7)])
        p = models.reaching_problem(r, "panda_hand_tcp", target, x0=x0, T=T, armature=models.PANDA_ARMATURE)
        cp = crocoddyl_reaching(r, "panda_hand_tcp", target, x0, T, 0.03, models.PANDA_ARMATURE)
        xs, us = models.gravity_compensation(p)
        res = ours_cls(p, codegen=codegen).solve(xs, us, maxiter=100, is_feasible=True)
        theirs = theirs_cls(cp)
        assert theirs.solve(xs, us, 100, True) == res.converged
        assert res.converged
        assert res.iterations == theirs.iter
        assert res.cost == pytest.approx(theirs.cost, rel=1e-6)
        np.testing.assert_allclose(res.xs, np.array(theirs.xs), atol=1e-6)


def test_unknown_names_list_close_matches():
    with pytest.raises(ValueError, match=r"no robot called 'pandda'; close matches: \['panda'"):
        models.load("pandda")
    with pytest.raises(ValueError, match=r"locked: robot 'panda' has no joint called 'panda_finger_joint3'; close matches: \[.*'panda_finger_joint1'"):
        models.load("panda", locked=["panda_finger_joint3"])
    with pytest.raises(ValueError, match=r"frame: no frame called 'panda_hand_tpc' in robot 'panda'; close matches: \['panda_hand_tcp'"):
        models.FrameTranslation(robot("panda"), "panda_hand_tpc", [0, 0, 0])


def test_bad_urdf_and_shapes(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/></joint></robot>")
    with pytest.raises(ValueError, match=r"path: could not parse the URDF"):
        models.from_urdf(bad)
    with pytest.raises(ValueError, match=r"path: expected an existing URDF file"):
        models.from_urdf(tmp_path / "missing.urdf")
    r = robot("panda")
    with pytest.raises(ValueError, match=r"armature: expected a vector of size 7, got size 6"):
        models.FreeFwdDynamics(r, armature=[0.1] * 6)
    with pytest.raises(ValueError, match=r"target: expected a vector of size 3, got size 2"):
        models.FrameTranslation(r, "panda_hand_tcp", [0.1, 0.2])
    st = models.StateMultibody(r)
    lb, ub = st.limits()
    with pytest.raises(ValueError, match=r"activation of cost 'x_lim': activation expects a residual of size 13, got size 14"):
        ocp.Costs().add("x_lim", ocp.StateResidual(st), 1.0, ocp.QuadraticBarrier(lb[:-1], ub[:-1]))
    with pytest.raises(ValueError, match=r"actuation: 'floating_base' needs a free-flyer root"):
        models.FreeFwdDynamics(r, actuation="floating_base")


def test_urdf_robot_with_floating_base(tmp_path):
    urdf = tmp_path / "two_links.urdf"
    urdf.write_text("""<robot name="two_links">
  <link name="base"><inertial><mass value="1"/><origin xyz="0 0 0"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><mass value="0.5"/><origin xyz="0 0 0.2"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <origin xyz="0 0 0.1"/><limit lower="-2" upper="2" effort="10" velocity="5"/></joint>
</robot>""")
    r = models.from_urdf(urdf, floating_base=True)
    assert (r.nq, r.nv, r.has_free_flyer) == (8, 7, True)
    q = pin.randomConfiguration(r.model, -np.ones(8), np.ones(8))
    v, tau = np.ones(7), np.linspace(-1, 1, 7)
    np.testing.assert_allclose(arr(r.aba(q, v, tau)).ravel(), pin.aba(r.model, r.model.createData(), q, v, tau), atol=1e-10)


def test_actuation_models_give_the_torques_they_declare():
    """Full, joint selection and expression actuation: τ(x, u) against the matrices they stand for,
    and the dynamics they drive against numeric Pinocchio's ABA with that τ."""
    robot = models.load("double_pendulum")
    x, u1, u2 = ca.SX.sym("x", 4), ca.SX.sym("u", 1), ca.SX.sym("u", 2)
    sel = models.ActuationJoints(robot, ["joint2"])
    np.testing.assert_array_equal(sel.selection, [[0.0], [1.0]])
    expr = models.ActuationExpression(robot, x, u2, ca.vertcat(2.0 * u2[0], u2[1] - 0.5 * x[3]))
    xv, uv = np.array([0.3, -0.2, 0.5, 1.0]), np.array([0.7, -1.2])
    for act, u, tau in ((models.ActuationFull(robot), uv, uv), (sel, uv[:1], np.array([0.0, uv[0]])),
                        (expr, uv, np.array([1.4, -1.2 - 0.5]))):
        dyn = models.FreeFwdDynamics(robot, actuation=act)
        assert dyn.nu == u.size
        xs, us = ca.SX.sym("xs", 4), ca.SX.sym("us", dyn.nu)
        xdot = np.asarray(ca.Function("f", [xs, us], [dyn.xdot(xs, us)])(xv, u)).ravel()
        a = pin.aba(robot.model, robot.model.createData(), xv[:2], xv[2:], tau)
        np.testing.assert_allclose(xdot, np.concatenate([xv[2:], a]), rtol=1e-13, atol=1e-12)
    with pytest.raises(ValueError, match=r"joints: robot 'double_pendulum' has no joint 'joint3'"):
        models.ActuationJoints(robot, ["joint3"])
    with pytest.raises(ValueError, match="joints: expected each joint once"):
        models.ActuationJoints(robot, ["joint1", "joint1"])
    with pytest.raises(ValueError, match=r"tau: expected size nv = 2, got size 1"):
        models.ActuationExpression(robot, x, u1, u1)
    with pytest.raises(ValueError, match=r"actuation: expected 'full', 'floating_base' or a models.Actuation\* object"):
        models.FreeFwdDynamics(robot, actuation="thrusters")
    hector = models.load("hector")
    with pytest.raises(ValueError, match="has no joint besides its free flyer.*ActuationThrusters"):
        models.FreeFwdDynamics(hector, actuation="floating_base")
    with pytest.raises(ValueError, match=r"actuation: declared for a robot with \(nq, nv\) = \(2, 2\)"):
        models.FreeFwdDynamics(hector, actuation=sel)


class _PlainAD(models.FreeFwdDynamics):
    """The same dynamics differentiated by CasADi's AD through ABA (no closed-form Jacobians)."""

    def node_xdot(self, x, u):
        return self.xdot(x, u)


@pytest.mark.parametrize("case", ["solo12_floating_base", "double_pendulum_selection", "double_pendulum_expression"])
def test_closed_form_aba_derivatives_equal_casadi_ad(case):
    """Free dynamics differentiate through the bridge's analytic ABA derivatives (Crocoddyl's calcDiff)
    instead of AD through ABA: Fx, Fu, Lx, Lxx of a node equal the plain-AD node's to 1e-9 on a free-flyer
    (tangent Jacobians), with a joint selection and with a τ(x, u) that depends on the state."""
    if case.startswith("solo12"):
        r = robot("solo12")
        actuation = "floating_base"
    else:
        r = models.load("double_pendulum")
        x_, u_ = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
        actuation = (models.ActuationJoints(r, ["joint2"]) if case.endswith("selection") else
                     models.ActuationExpression(r, x_, u_, ca.vertcat(2.0 * u_[0] * ca.cos(x_[0]), u_[1] - 0.5 * x_[3] ** 2)))
    nodes = []
    for kind in (models.FreeFwdDynamics, _PlainAD):
        dyn = kind(r, actuation=actuation, armature=np.full(r.nv, 0.05))
        costs = ocp.Costs()
        costs.add("t", models.FrameTranslation(r, r.model.frames[-1].name, [0.3, 0.1, 0.4]), 1.0)
        costs.add("x", ocp.StateResidual(dyn.state, dyn.state.zero()), 0.1)
        nodes.append(ocp.IntegratedActionModel(dyn, costs, dt=0.01, integrator="semi_implicit_euler"))
    closed, plain = nodes
    assert closed.diff_fn.n_instructions() < plain.diff_fn.n_instructions()
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, v, _ = random_state(r, rng)
        x, u = np.concatenate([q, v]), rng.standard_normal(closed.nu)
        a, b = closed.calc_diff(x, u), plain.calc_diff(x, u)
        for name in ("xnext", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)
