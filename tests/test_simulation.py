"""The MuJoCo plant (models/simulation/mujoco.py) against numeric Pinocchio, which it is written from."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from crocas import models, ocp

mujoco = pytest.importorskip("mujoco")
from crocas.models.simulation import MujocoPlant  # noqa: E402

SOLO_FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
_robots: dict = {}


def robot(name: str) -> models.Robot:
    if name not in _robots:
        _robots[name] = (models.load("panda", locked=list(models.PANDA_LOCKED)).with_armature(models.PANDA_ARMATURE)
                         if name == "panda" else models.load(name))
    return _robots[name]


def random_state(m: pin.Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A configuration over the whole joint range (unbounded joints within ±π, the base within ±1 m, any
    orientation) and a random velocity."""
    lo, hi = np.maximum(m.lowerPositionLimit, -np.pi), np.minimum(m.upperPositionLimit, np.pi)
    if m.joints[1].shortname() == "JointModelFreeFlyer":
        lo[:3], hi[:3] = -1.0, 1.0
    return pin.randomConfiguration(m, lo, hi), rng.standard_normal(m.nv)


def bare_robot(model: pin.Model) -> models.Robot:
    """A Robot around a hand-built Pinocchio model, without its CasADi functions (all the plant reads)."""
    r = models.Robot.__new__(models.Robot)
    r.model, r.q0, r.name = model, pin.neutral(model), "handmade"
    return r


def handmade(free: bool = False, placement: pin.SE3 | None = None) -> pin.Model:
    """Joints not in depth-first order (a, b children of the root; c child of a), unaligned axes, a continuous joint,
    optionally under a free flyer."""
    rng = np.random.default_rng(1)
    m = pin.Model()
    root = m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity() if placement is None else placement, "base") if free else 0
    inertia = lambda: pin.Inertia(1.0 + rng.random(), 0.1 * rng.standard_normal(3), np.diag(0.2 + 0.1 * rng.random(3)))  # noqa: E731
    a = m.addJoint(root, pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8])), pin.SE3(np.eye(3), np.array([0.0, 0.1, 0.0])), "a")
    b = m.addJoint(root, pin.JointModelPrismaticUnaligned(np.array([0.8, 0.0, 0.6])), pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.1), np.array([1.0, 0.0, 0.0])), "b")
    c = m.addJoint(a, pin.JointModelRUBZ(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.5])), "c")
    for j in ([root] if free else []) + [a, b, c]:
        m.appendBodyToJoint(j, inertia(), pin.SE3.Identity())
    return m


@pytest.mark.parametrize("name", ["panda", "solo12", "anymal", "talos", "kinova", "handmade", "handmade_free"])
def test_accelerations_equal_pinocchio_aba(name):
    """Contacts and joint limits off: MuJoCo's v̇ is Pinocchio's ABA (armature included) at random states
    and torques, and the state conversions are inverse to each other."""
    r = bare_robot(handmade(free=name.endswith("free"))) if name.startswith("handmade") else robot(name)
    m, d = r.model, r.model.createData()
    plant = MujocoPlant(r, contacts=False, limits=False)
    if name.startswith("handmade"):   # MuJoCo numbers the joints depth first: a, c, b
        assert [plant.mj_model.joint(k).name for k in range(plant.mj_model.njnt)][-3:] == ["a", "c", "b"]
    rng = np.random.default_rng(3)
    free = m.joints[1].shortname() == "JointModelFreeFlyer"
    assert plant.nu == m.nv - (6 if free else 0)
    for _ in range(10):
        q, v = random_state(m, rng)
        u = 5.0 * rng.standard_normal(plant.nu)
        tau = np.concatenate([np.zeros(6), u]) if free else u
        a = pin.aba(m, d, q, v, tau)
        np.testing.assert_allclose(plant.acceleration(np.concatenate([q, v]), u), a, rtol=0, atol=1e-10 * max(1.0, np.abs(a).max()))
        qpos, qvel = plant.to_mujoco(np.concatenate([q, v]))
        back = plant.from_mujoco(qpos, qvel)
        np.testing.assert_allclose(back[m.nv * 0 + m.nq:], v, atol=1e-12)
        np.testing.assert_allclose(pin.difference(m, q, back[: m.nq]), 0.0, atol=1e-12)   # the quaternion's sign aside


def test_joint_ranges_are_radians_and_enforced():
    """With limits on, a state inside the ranges feels no limit (MuJoCo's default unit is degrees: ±2.9 rad read as
    degrees would be violated by any pose); beyond a bound MuJoCo pushes back, which ABA does not."""
    r = robot("panda")
    m, d = r.model, r.model.createData()
    plant = MujocoPlant(r)   # limits on
    q = 0.5 * (m.lowerPositionLimit + m.upperPositionLimit)
    v, u = np.zeros(m.nv), np.zeros(m.nv)
    np.testing.assert_allclose(plant.acceleration(np.concatenate([q, v]), u), pin.aba(m, d, q, v, u), atol=1e-9)
    q_out = q.copy()
    q_out[3] = m.upperPositionLimit[3] + 0.05
    a_free = pin.aba(m, d, q_out, v, u)
    assert plant.acceleration(np.concatenate([q_out, v]), u)[3] < a_free[3] - 1.0


def test_solo12_stands_on_its_feet_with_the_quasi_static_torques():
    """Feet spheres sized from the robot (its foot frames are ball centres 19 mm above the ground) on a floor under
    the standing pose: the quasi-static torques of crocas' 4-foot contact model with a joint PD hold the robot
    for 1 s (the base moves < 1 mm), and the floor carries its weight."""
    r = robot("solo12")
    plant = MujocoPlant(r, feet=SOLO_FEET)
    assert plant.foot_radius == pytest.approx(0.0191, abs=1e-4) and abs(plant.floor_height) < 1e-9
    x0 = np.concatenate([r.model.referenceConfigurations["standing"], np.zeros(r.nv)])
    dyn = models.ContactFwdDynamics(r, [models.Contact3D(r, f, "local_world_aligned", gains=(0.0, 30.0)) for f in SOLO_FEET])
    u0 = ocp.IntegratedActionModel(dyn, ocp.Costs().add("u", ocp.ControlResidual(dyn.nu), 1e-3), dt=1e-2).quasi_static(x0)
    plant.reset(x0)
    nq = r.nq
    for _ in range(1000):
        x = plant.state()
        plant.step(u0 + 3.0 * (x0[7:nq] - x[7:nq]) - 0.3 * x[nq + 6 :])
    x = plant.state()
    assert plant.time == pytest.approx(1.0)
    assert np.linalg.norm(x[:3] - x0[:3]) < 1e-3
    force = np.zeros(6)
    normal = 0.0
    for i in range(plant.data.ncon):
        mujoco.mj_contactForce(plant.mj_model, plant.data, i, force)
        normal += force[0]
    assert normal == pytest.approx(pin.computeTotalMass(r.model) * 9.81, rel=1e-2)
    forces = plant.contact_forces()   # the floor's forces on the feet, in the world frame
    assert set(forces) == set(SOLO_FEET)
    np.testing.assert_allclose(sum(forces.values()), [0.0, 0.0, normal], atol=1e-6)
    for f in SOLO_FEET:
        assert forces[f][2] == pytest.approx(normal / 4, rel=0.05)
    assert not plant.diverged


def test_a_push_as_an_external_generalized_force():
    """``step(u, external=f)`` applies f (crocas' convention) for those steps only: the velocity gained over one
    step is h·M⁻¹f on top of the free motion (semi-implicit Euler, the arm at rest)."""
    r = robot("panda")
    m, d = r.model, r.model.createData()
    plant = MujocoPlant(r, integrator="Euler", limits=False)
    q = 0.5 * (m.lowerPositionLimit + m.upperPositionLimit)
    x = np.concatenate([q, np.zeros(m.nv)])
    f = np.array([0.0, 30.0, 0.0, 20.0, 0.0, 0.0, 0.0])
    g = pin.computeGeneralizedGravity(m, d, q)
    plant.reset(x)
    v1 = plant.step(g, external=f)[m.nq:]
    np.testing.assert_allclose(v1, 1e-3 * pin.aba(m, d, q, np.zeros(m.nv), g + f), rtol=1e-9, atol=1e-12)
    plant.reset(x)
    v2 = plant.step(g)[m.nq:]   # no push: held by the gravity torques
    np.testing.assert_allclose(v2, 0.0, atol=1e-10)


def test_a_push_on_a_floating_base_and_probing_leave_the_simulation_alone():
    """A generalized force on Solo12's base and legs (crocas' convention: the base force in the base frame) gives
    ABA's velocity change over one semi-implicit Euler step; ``acceleration`` at another state changes neither the
    simulation's state nor its next step; a control of full size with base entries is refused."""
    r = robot("solo12")
    m, d = r.model, r.model.createData()
    plant = MujocoPlant(r, integrator="Euler", contacts=False, limits=False)
    rng = np.random.default_rng(4)
    q, v = random_state(m, rng)
    u, f = rng.standard_normal(12), 10.0 * rng.standard_normal(m.nv)
    plant.reset(np.concatenate([q, v]))
    probe = plant.acceleration(np.concatenate([pin.neutral(m), np.zeros(m.nv)]), np.zeros(12))
    np.testing.assert_allclose(plant.state(), np.concatenate([q, v]), atol=1e-12)
    assert np.all(np.isfinite(probe))
    x1 = plant.step(u, external=f)
    a = pin.aba(m, d, q, v, np.concatenate([np.zeros(6), u]) + f)
    h, tol = 1e-3, 1e-9 * max(1.0, np.abs(a).max())
    v1 = x1[m.nq:]
    np.testing.assert_allclose(v1[3:], v[3:] + h * a[3:], rtol=0, atol=tol)   # body angular velocity and joints
    # MuJoCo steps the base's linear velocity in the world frame: R v_local + h R (a_local + ω × v_local)
    R0, R1 = (pin.Quaternion(*xq[3:7][[3, 0, 1, 2]]).toRotationMatrix() for xq in (q, x1))
    np.testing.assert_allclose(R1 @ v1[:3], R0 @ (v[:3] + h * (a[:3] + np.cross(v[3:6], v[:3]))), rtol=0, atol=tol)
    with pytest.raises(ValueError, match="u: a generalized force on unactuated coordinates"):
        plant.step(np.concatenate([[0.0, 0.0, 100.0, 0.0, 0.0, 0.0], u]))
    plant.step(np.concatenate([np.zeros(6), u]))   # a full-size control without base entries is the joint torques


def test_bad_arguments_are_refused_by_name():
    r = robot("panda")
    with pytest.raises(ValueError, match="robot: expected a crocas robot"):
        MujocoPlant(r.model)
    with pytest.raises(ValueError, match=r"timestep: expected a step in \(0, 0.1\]"):
        MujocoPlant(r, timestep=0.0)
    with pytest.raises(ValueError, match="feet: no frame called 'toe'"):
        MujocoPlant(r, feet=["toe"])
    with pytest.raises(ValueError, match="foot_radius: expected None or a radius > 0"):
        MujocoPlant(r, feet=["panda_hand_tcp"], foot_radius=-1.0)
    with pytest.raises(ValueError, match="integrator: expected one of"):
        MujocoPlant(r, integrator="leapfrog")
    with pytest.raises(ValueError, match="free flyer 'base' must be the root joint at the identity placement"):
        MujocoPlant(bare_robot(handmade(free=True, placement=pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0])))))
    unbounded = pin.Model()
    unbounded.addJoint(0, pin.JointModelRevoluteUnboundedUnaligned(), pin.SE3.Identity(), "w")
    with pytest.raises(ValueError, match="joint type JointModelRevoluteUnboundedUnaligned has no MuJoCo counterpart"):
        MujocoPlant(bare_robot(unbounded))
    plant = MujocoPlant(r)
    with pytest.raises(ValueError, match="u: expected 7 joint torques"):
        plant.step(np.zeros(3))
    with pytest.raises(ValueError, match="u: expected finite torques"):
        plant.step(np.full(7, np.nan))
    with pytest.raises(ValueError, match="n: expected a number of steps >= 1"):
        plant.step(np.zeros(7), n=0)
    with pytest.raises(ValueError, match="x: expected"):
        plant.reset(np.zeros(3))
