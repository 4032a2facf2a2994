r"""A MuJoCo plant built from a crocas robot: an independent simulator for closed-loop tests of controllers.

:class:`MujocoPlant` writes a MuJoCo model (``mujoco.MjSpec``) from the robot's Pinocchio model, joint by joint,
rather than from its URDF. MuJoCo cannot load example-robot-data's URDFs as shipped: ``package://`` mesh paths,
DAE meshes, and inertias Pinocchio accepts but MuJoCo rejects. Every Pinocchio joint becomes a body, placed at
``jointPlacements[i]`` in its parent, with the joint's inertia (``inertias[i]``: mass, centre of mass, rotational
inertia about it, principal axes from its eigen-decomposition) and a MuJoCo joint of the same kind:

- a revolute or prismatic joint about a coordinate or unaligned axis becomes a hinge or slide;
- a continuous (unbounded revolute) joint becomes a hinge; Pinocchio's ``(cos θ, sin θ)`` maps to ``θ``;
- a free flyer becomes a freejoint.

Each joint's armature is ``model.armature`` of its velocity index, its range ``[lowerPositionLimit,
upperPositionLimit]`` (limited if finite), and every actuated degree of freedom gets an unbounded motor (``u = τ``,
as crocas' full actuation). The fixed links Pinocchio merged into a joint's body are in that inertia already.
Optional contact geometry: a sphere at each foot frame (a geom of its joint's body) and a floor plane, with a stiff
soft contact (``solref = [0.004, 1]``: MuJoCo's default contact sinks ~3 mm); the feet collide with the floor only.
No other geometry, so no self-collision. Joints are matched between the two models by name.

State conventions. crocas (Pinocchio) is ``x = (q, v)``: a free flyer's ``q = (p, quaternion xyzw)``, ``v =
(v_local, ω_local)``. MuJoCo's freejoint has ``qpos = (p, quaternion wxyz)``, ``qvel = (R v_local, ω_local)``.
The linear velocity is in the world frame, the angular one in the body frame. :meth:`MujocoPlant.to_mujoco` and
:meth:`MujocoPlant.from_mujoco` convert. MuJoCo enforces joint limits and contacts; Pinocchio's ABA does
neither. With both switched off (``contacts=False, limits=False``) :meth:`MujocoPlant.acceleration` is
``aba(q, v, τ)`` to round-off (``tests/test_simulation.py``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from ...ocp.validation import as_vector, real
from ..multibody.robot import Robot

try:
    import mujoco
except ImportError as _exc:   # an optional extra: crocas[simulation]
    raise ImportError("crocas.models.simulation needs MuJoCo: pip install 'crocas[simulation]' (mujoco)") from _exc

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _quat_wxyz(R: np.ndarray) -> list[float]:
    q = pin.Quaternion(R)   # coeffs() is (x, y, z, w)
    return [q.w, q.x, q.y, q.z]


def _rotation(wxyz: np.ndarray) -> np.ndarray:
    """The rotation matrix of a quaternion in MuJoCo's ``(w, x, y, z)`` order (normalised first)."""
    return pin.Quaternion(wxyz[0], *wxyz[1:4]).normalized().toRotationMatrix()


def _joint_kind(joint) -> tuple[str, np.ndarray | None]:
    """``("hinge" | "slide" | "continuous" | "free", axis)`` of a Pinocchio joint model, or a ValueError."""
    short = joint.shortname()
    if short == "JointModelFreeFlyer":
        return "free", None
    for prefix, kind in (("JointModelRUB", "continuous"), ("JointModelR", "hinge"), ("JointModelP", "slide")):
        if short.startswith(prefix) and len(short) == len(prefix) + 1 and short[-1] in _AXES:
            return kind, np.array(_AXES[short[-1]])
    unaligned = {"JointModelRevoluteUnaligned": "hinge", "JointModelPrismaticUnaligned": "slide"}
    if short in unaligned:   # the generic JointModel does not expose the axis; the concrete one does
        return unaligned[short], np.asarray(joint.extract().axis, dtype=float).reshape(3)
    raise ValueError(f"robot: joint type {short} has no MuJoCo counterpart here (revolute and prismatic joints about "
                     "a coordinate or unaligned axis, continuous joints about a coordinate axis, and free flyers)")


class MujocoPlant:
    """A MuJoCo simulation of ``robot`` (see the module docstring).

    Parameters
    ----------
    robot : Robot
        A crocas robot (``models.load(...)``, ``models.from_urdf(...)``); its Pinocchio model is converted.
    timestep : float
        The simulation step [s] (1 kHz by default).
    feet : sequence of str
        Frames that get a contact sphere (e.g. a quadruped's feet); a floor is added when there are any.
    foot_radius : float or None
        The spheres' radius [m]; ``None``: sized from the robot — the lowest foot frame's height in the
        ``stance`` configuration if it is in (0, 5 cm] (the frame at the centre of a ball foot standing on z = 0,
        as example-robot-data's quadrupeds), else 1.5 cm.
    stance : array or None
        A configuration ``q`` standing on the floor: the floor is put under its lowest foot, at the height of
        that frame minus the radius (default: the model's ``"standing"`` or ``"half_sitting"`` reference
        configuration, else the robot's ``q0``).
    contacts, limits : bool
        Whether MuJoCo computes contacts and enforces the joint ranges.
    integrator : str
        MuJoCo's integrator: ``"implicitfast"`` (default), ``"Euler"``, ``"RK4"``.
    """

    def __init__(self, robot: Robot, timestep: float = 1e-3, feet: Sequence[str] = (), foot_radius: float | None = None,
                 stance: np.ndarray | None = None, contacts: bool = True, limits: bool = True, integrator: str = "implicitfast"):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas robot (models.load, models.from_urdf), got {type(robot).__name__}")
        self.robot, self.model = robot, robot.model
        self.timestep = real(timestep, "timestep")
        if not (np.isfinite(self.timestep) and 0 < self.timestep <= 0.1):
            raise ValueError(f"timestep: expected a step in (0, 0.1] s, got {timestep!r}")
        integrators = {"implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST, "Euler": mujoco.mjtIntegrator.mjINT_EULER,
                       "RK4": mujoco.mjtIntegrator.mjINT_RK4}
        if integrator not in integrators:
            raise ValueError(f"integrator: expected one of {sorted(integrators)}, got {integrator!r}")
        self.feet = tuple(feet)
        for f in self.feet:
            if not isinstance(f, str) or not self.model.existFrame(f):
                raise ValueError(f"feet: no frame called {f!r} in {robot.name}")
        refs = self.model.referenceConfigurations
        default = next((refs[k] for k in ("standing", "half_sitting") if k in refs), robot.q0)
        self.stance = as_vector(default if stance is None else stance, "stance", size=self.model.nq)
        heights = self._foot_heights(self.stance)
        if foot_radius is None:
            low = min(heights) if heights else 0.0
            self.foot_radius = low if 0 < low <= 0.05 else 0.015
        else:
            self.foot_radius = real(foot_radius, "foot_radius")
            if not (np.isfinite(self.foot_radius) and self.foot_radius > 0):
                raise ValueError(f"foot_radius: expected None or a radius > 0 [m], got {foot_radius!r}")
        #: The floor's height (z) [m]: under the stance's lowest foot.
        self.floor_height = (min(heights) - self.foot_radius) if heights else 0.0
        spec = mujoco.MjSpec()
        spec.modelname = robot.name or "robot"
        spec.compiler.degree = False   # joint ranges in radians, as Pinocchio's (MuJoCo's default is degrees)
        spec.option.timestep = self.timestep
        spec.option.integrator = integrators[integrator]
        spec.option.gravity = np.asarray(self.model.gravity.linear, dtype=float)
        self._build(spec)
        self.mj_model = spec.compile()
        if not contacts:
            self.mj_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        if not limits:
            self.mj_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
        self.data = mujoco.MjData(self.mj_model)
        self._probe = mujoco.MjData(self.mj_model)   # acceleration() evaluates here, never on the simulation
        self.nq, self.nv = self.model.nq, self.model.nv
        self.nu = self.mj_model.nu
        # MuJoCo numbers its joints depth first, Pinocchio in any parent-first order: match them by name
        self._layout = [(kind, iq, iv, int(self.mj_model.joint(name).qposadr[0]), int(self.mj_model.joint(name).dofadr[0]))
                        for kind, iq, iv, name in self._layout]
        self._unactuated = np.setdiff1d(np.arange(self.nv), self._actuated)
        self._geom_names = {int(self.mj_model.geom(f).id): f for f in self.feet}
        self.reset()

    # ---- the model ----------------------------------------------------------------------------------
    def _build(self, spec) -> None:
        m = self.model
        bodies = {0: spec.worldbody}
        self._layout = []   # per joint: (kind, idx_q, idx_v, name); MuJoCo's addresses are looked up after compiling
        self._actuated = []
        for i in range(1, m.njoints):
            joint = m.joints[i]
            kind, axis = _joint_kind(joint)
            M = m.jointPlacements[i]
            body = bodies[m.parents[i]].add_body(name=m.names[i], pos=np.asarray(M.translation, dtype=float),
                                                 quat=_quat_wxyz(np.asarray(M.rotation)))
            inertia = m.inertias[i]
            body.mass = max(float(inertia.mass), 1e-9)
            body.ipos = np.asarray(inertia.lever, dtype=float)
            I = np.asarray(inertia.inertia, dtype=float)
            w, V = np.linalg.eigh(0.5 * (I + I.T))
            if np.linalg.det(V) < 0:
                V[:, 0] = -V[:, 0]
            body.iquat = _quat_wxyz(V)
            body.inertia = np.maximum(w, 1e-12)
            body.explicitinertial = True
            bodies[i] = body
            iv = joint.idx_v
            if kind == "free":
                if m.parents[i] != 0 or not M.isIdentity():
                    raise ValueError(f"robot: free flyer {m.names[i]!r} must be the root joint at the identity placement "
                                     "(a MuJoCo freejoint's configuration is the body's world pose)")
                if np.any(m.armature[iv : iv + 6]):
                    raise ValueError(f"robot: free flyer {m.names[i]!r} has armature, which a MuJoCo freejoint has not")
                body.add_freejoint(name=m.names[i])
            else:
                lo, hi = float(m.lowerPositionLimit[joint.idx_q]), float(m.upperPositionLimit[joint.idx_q])
                # Pinocchio's "no limit" is ±max double: finite, but no range
                limited = kind != "continuous" and max(abs(lo), abs(hi)) < 1e300 and lo < hi
                jt = mujoco.mjtJoint.mjJNT_SLIDE if kind == "slide" else mujoco.mjtJoint.mjJNT_HINGE
                body.add_joint(name=m.names[i], type=jt, axis=axis, armature=float(m.armature[iv]),
                               limited=mujoco.mjtLimited.mjLIMITED_TRUE if limited else mujoco.mjtLimited.mjLIMITED_FALSE,
                               range=[lo, hi] if limited else [0.0, 0.0])
                spec.add_actuator(name=m.names[i], target=m.names[i], trntype=mujoco.mjtTrn.mjTRN_JOINT,
                                  ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE)
                self._actuated.append(iv)
            self._layout.append((kind, joint.idx_q, iv, m.names[i]))
        for f in self.feet:
            frame = m.frames[m.getFrameId(f)]
            if frame.parentJoint == 0:
                raise ValueError(f"feet: frame {f!r} is fixed to the world")
            P = frame.placement
            bodies[frame.parentJoint].add_geom(name=f, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[self.foot_radius, 0, 0],
                                               pos=np.asarray(P.translation, dtype=float), solref=[0.004, 1.0],
                                               friction=[1.0, 0.005, 0.0001], mass=0.0, contype=1, conaffinity=0)
        if self.feet:
            spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], solref=[0.004, 1.0],
                                    pos=[0.0, 0.0, self.floor_height], contype=0, conaffinity=1)

    def _foot_heights(self, q: np.ndarray) -> list[float]:
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        return [float(data.oMf[self.model.getFrameId(f)].translation[2]) for f in self.feet]

    # ---- state conversion ---------------------------------------------------------------------------
    def to_mujoco(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(qpos, qvel)`` of the crocas state ``x = (q, v)`` (see the module docstring)."""
        x = as_vector(x, "x", size=self.nq + self.nv)
        q, v = x[: self.nq], x[self.nq :]
        qpos, qvel = np.zeros(self.mj_model.nq), np.zeros(self.mj_model.nv)
        for kind, iq, iv, aq, av in self._layout:
            if kind == "free":
                quat = q[iq + 3 : iq + 7] / np.linalg.norm(q[iq + 3 : iq + 7])
                qpos[aq : aq + 3], qpos[aq + 3 : aq + 7] = q[iq : iq + 3], [quat[3], *quat[:3]]
                R = _rotation(qpos[aq + 3 : aq + 7])
                qvel[av : av + 3], qvel[av + 3 : av + 6] = R @ v[iv : iv + 3], v[iv + 3 : iv + 6]
            elif kind == "continuous":
                qpos[aq], qvel[av] = np.arctan2(q[iq + 1], q[iq]), v[iv]
            else:
                qpos[aq], qvel[av] = q[iq], v[iv]
        return qpos, qvel

    def from_mujoco(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """The crocas state ``x = (q, v)`` of MuJoCo's ``(qpos, qvel)``."""
        q, v = np.zeros(self.nq), np.zeros(self.nv)
        for kind, iq, iv, aq, av in self._layout:
            if kind == "free":
                w, xyz = qpos[aq + 3], qpos[aq + 4 : aq + 7]
                q[iq : iq + 3], q[iq + 3 : iq + 7] = qpos[aq : aq + 3], [*xyz, w]
                R = _rotation(qpos[aq + 3 : aq + 7])
                v[iv : iv + 3], v[iv + 3 : iv + 6] = R.T @ qvel[av : av + 3], qvel[av + 3 : av + 6]
            elif kind == "continuous":
                q[iq : iq + 2], v[iv] = [np.cos(qpos[aq]), np.sin(qpos[aq])], qvel[av]
            else:
                q[iq], v[iv] = qpos[aq], qvel[av]
        return np.concatenate([q, v])

    # ---- simulation -----------------------------------------------------------------------------------
    def reset(self, x: np.ndarray | None = None) -> None:
        """Set the state (default: ``stance`` at rest) and time 0."""
        mujoco.mj_resetData(self.mj_model, self.data)
        x = np.concatenate([self.stance, np.zeros(self.nv)]) if x is None else x
        self.data.qpos[:], self.data.qvel[:] = self.to_mujoco(x)
        mujoco.mj_forward(self.mj_model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def state(self) -> np.ndarray:
        """The current state in crocas' convention."""
        return self.from_mujoco(self.data.qpos, self.data.qvel)

    def _torques(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.size == self.nv and self.nv != self.nu:   # a full generalized force: only the actuated entries act
            if np.any(u[self._unactuated]):
                raise ValueError(f"u: a generalized force on unactuated coordinates {self._unactuated.tolist()} (the free "
                                 "flyer's) has no motor here; pass it as step(..., external=...)")
            u = u[self._actuated]
        if u.size != self.nu:
            raise ValueError(f"u: expected {self.nu} joint torques (or {self.nv} generalized forces), got {u.size}")
        if not np.all(np.isfinite(u)):
            raise ValueError("u: expected finite torques, got NaN or inf entries")
        return u

    def _generalized(self, f: np.ndarray, data=None) -> np.ndarray:
        """crocas' generalized force ``f`` (nv,) as MuJoCo's: a free flyer's linear part (local) in the world frame."""
        f = as_vector(f, "external", size=self.nv)
        data = self.data if data is None else data
        out = np.zeros(self.mj_model.nv)
        for kind, iq, iv, aq, av in self._layout:
            if kind == "free":
                R = _rotation(data.qpos[aq + 3 : aq + 7])
                out[av : av + 3], out[av + 3 : av + 6] = R @ f[iv : iv + 3], f[iv + 3 : iv + 6]
            else:
                out[av] = f[iv]
        return out

    def step(self, u: np.ndarray, n: int = 1, external: np.ndarray | None = None) -> np.ndarray:
        """Hold the torques ``u`` (and the generalized force ``external``, (nv,) in crocas' convention, e.g. a
        push) for ``n`` simulation steps; the new state."""
        n = int(n)
        if n < 1:
            raise ValueError(f"n: expected a number of steps >= 1, got {n}")
        self.data.ctrl[:] = self._torques(u)
        for _ in range(n):
            self.data.qfrc_applied[:] = 0.0 if external is None else self._generalized(external)
            mujoco.mj_step(self.mj_model, self.data)
        self.data.qfrc_applied[:] = 0.0
        return self.state()

    @property
    def diverged(self) -> bool:
        """True once MuJoCo found non-finite or huge accelerations, positions or velocities (it then resets the
        state to its reference silently: a run that goes on after this simulates something else)."""
        w = self.data.warning
        return any(w[k].number > 0 for k in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                                              mujoco.mjtWarning.mjWARN_BADQVEL))

    def contact_forces(self) -> dict[str, np.ndarray]:
        """``{foot: f}``: the floor's force on each foot sphere (3,) in the world frame [N] (zero when not touching)."""
        out = {f: np.zeros(3) for f in self.feet}
        wrench = np.zeros(6)
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            names = (self._geom_names.get(int(c.geom1)), self._geom_names.get(int(c.geom2)))
            foot = names[0] if names[0] in out else names[1] if names[1] in out else None
            if foot is None:
                continue
            mujoco.mj_contactForce(self.mj_model, self.data, i, wrench)
            # the contact frame's rows are its axes (normal first, from geom1 to geom2); the force acts on geom2
            f = np.asarray(c.frame, dtype=float).reshape(3, 3).T @ wrench[:3]
            out[foot] += f if foot == names[1] else -f
        return out

    def acceleration(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """MuJoCo's ``v̇`` (crocas' convention: a free flyer's linear part as the derivative of the local
        velocity, i.e. Pinocchio's ``a``) at state ``x`` under torques ``u``, evaluated on a data of its own:
        the simulation's state and time are untouched."""
        data = self._probe
        data.qpos[:], data.qvel[:] = self.to_mujoco(x)
        data.ctrl[:] = self._torques(u)
        mujoco.mj_forward(self.mj_model, data)
        a = np.zeros(self.nv)
        for kind, iq, iv, aq, av in self._layout:
            if kind == "free":
                R = _rotation(data.qpos[aq + 3 : aq + 7])
                w_local = data.qvel[av + 3 : av + 6]
                v_world = data.qvel[av : av + 3]
                # d/dt (Rᵀ v_w) = Rᵀ v̇_w − ω × (Rᵀ v_w)
                v_local = R.T @ v_world
                a[iv : iv + 3] = R.T @ data.qacc[av : av + 3] - np.cross(w_local, v_local)
                a[iv + 3 : iv + 6] = data.qacc[av + 3 : av + 6]
            else:
                a[iv] = data.qacc[av]
        return a
