"""Robots: a ``pinocchio.Model`` plus its CasADi Functions from the bridge."""

from __future__ import annotations

import difflib
from functools import cached_property
from pathlib import Path
from typing import Sequence

import casadi as ca
import numpy as np
import pinocchio as pin

from ...ocp.validation import as_vector, casadi_name
from . import bridge
from .liegroups import configuration_functions

REFERENCE_FRAMES = ("local", "local_world_aligned")


def _close(name: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=3, cutoff=0.5)
    return f"; close matches: {close}" if close else ""


class Robot:
    r"""A kinematic tree with CasADi Functions of its algorithms.

    Attributes: ``model`` (``pinocchio.Model``), ``visual_model`` / ``collision_model``
    (``pinocchio.GeometryModel`` or None), ``q0`` (reference configuration), ``name``; and
    Functions ``aba(q, v, tau) -> a``, ``rnea(q, v, a) -> tau``, ``crba(q) -> M`` (symmetric),
    ``minverse(q) -> M⁻¹``, ``gravity(q) -> g``, ``aba_derivatives(q, v, tau) -> (a, da_dq, da_dv, da_dtau)``,
    ``rnea_derivatives(q, v, a) -> (tau, dtau_dq, dtau_dv, M)`` (tangent-space derivatives),
    ``integrate(q, dq)``, ``difference(q0, q1)``, and per frame :meth:`frame_placement`,
    :meth:`frame_velocity`, :meth:`frame_acceleration`, :meth:`frame_classical_acceleration`,
    :meth:`frame_jacobian`; the centre of mass :meth:`com` and its Jacobian :meth:`com_jacobian`.
    ``joint_kinematics(q, v)`` / ``joint_acceleration(q, v, a)`` are the bridge's per-joint placements,
    velocities and spatial accelerations (local frames) they are built from.
    """

    def __init__(self, model: pin.Model, visual_model=None, collision_model=None, q0=None, name: str = "robot"):
        self.model = model
        self.visual_model, self.collision_model = visual_model, collision_model
        self.name = name
        self.q0 = pin.neutral(model) if q0 is None else as_vector(q0, "q0", size=model.nq)
        fns = bridge.functions(model)
        self.aba, self.rnea, self.crba, self.gravity = fns["aba"], fns["rnea"], fns["crba"], fns["gravity"]
        self.aba_derivatives, self.rnea_derivatives = fns["aba_derivatives"], fns["rnea_derivatives"]
        self.joint_kinematics, self.joint_acceleration = fns["joint_kinematics"], fns["joint_acceleration"]
        self.minverse = fns["minverse"]
        # Lie-group operations with exact derivatives (see liegroups.py for why not the bridge's)
        self.integrate, self.difference = configuration_functions(model)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @cached_property
    def has_free_flyer(self) -> bool:
        return self.model.njoints > 1 and self.model.joints[1].shortname() == "JointModelFreeFlyer"

    def with_armature(self, armature: Sequence[float] | np.ndarray) -> "Robot":
        """A copy whose model carries ``armature`` (nv,) — added to the joint-space inertia by ABA/CRBA."""
        arm = as_vector(armature, "armature", size=self.nv)
        if np.any(arm < 0):
            raise ValueError(f"armature: expected non-negative values, got {arm.tolist()}")
        model = self.model.copy()
        model.armature = arm
        return Robot(model, self.visual_model, self.collision_model, self.q0, self.name)

    # ---- frames -------------------------------------------------------------------------------
    def frame_id(self, frame: str) -> int:
        """Index of the frame ``frame``; the error lists close matches."""
        if not isinstance(frame, str) or not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise ValueError(f"frame: no frame called {frame!r} in robot {self.name!r}{_close(str(frame), names)}")
        return self.model.getFrameId(frame)

    def _frame_kinematics(self, frame: str, q: ca.SX, v: ca.SX):
        f = self.model.frames[self.frame_id(frame)]
        j = f.parentJoint
        pos, rot, vel = self.joint_kinematics(q, v)
        p_j, R_j = pos[:, j], ca.reshape(rot[:, j], 3, 3)
        v_j, w_j = vel[:3, j], vel[3:, j]
        R_jf, p_jf = ca.DM(f.placement.rotation), ca.DM(f.placement.translation)
        return p_j + ca.mtimes(R_j, p_jf), ca.mtimes(R_j, R_jf), v_j, w_j, R_j, R_jf, p_jf

    def frame_placement(self, frame: str) -> ca.Function:
        """``q -> (translation (3,), rotation (3, 3))`` of ``frame`` in the world."""
        q = ca.SX.sym("q", self.nq)
        p, R, *_ = self._frame_kinematics(frame, q, ca.SX.zeros(self.nv))
        return ca.Function(casadi_name(f"placement_{frame}"), [q], [p, R], ["q"], ["translation", "rotation"])

    def frame_velocity(self, frame: str, reference: str = "local") -> ca.Function:
        """``(q, v) -> (linear (3,), angular (3,))`` spatial velocity of ``frame``, expressed in the
        frame (``"local"``) or in a frame at its origin aligned with the world (``"local_world_aligned"``)."""
        if reference not in REFERENCE_FRAMES:
            raise ValueError(f"reference: expected one of {REFERENCE_FRAMES}, got {reference!r}")
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        _, _, v_j, w_j, R_j, R_jf, p_jf = self._frame_kinematics(frame, q, v)
        lin_j = v_j + ca.cross(w_j, p_jf)  # velocity of the frame origin, joint axes
        if reference == "local":
            lin, ang = ca.mtimes(R_jf.T, lin_j), ca.mtimes(R_jf.T, w_j)
        else:
            lin, ang = ca.mtimes(R_j, lin_j), ca.mtimes(R_j, w_j)
        return ca.Function(casadi_name(f"velocity_{frame}_{reference}"), [q, v], [ca.vertcat(lin, ang)], ["q", "v"], ["velocity"])

    def _frame_motion(self, frame: str, q: ca.SX, v: ca.SX, a: ca.SX, reference: str):
        """Spatial velocity and acceleration ``(lin, ang)`` of ``frame`` in ``reference``, and its rotation."""
        if reference not in REFERENCE_FRAMES:
            raise ValueError(f"reference: expected one of {REFERENCE_FRAMES}, got {reference!r}")
        f = self.model.frames[self.frame_id(frame)]
        j = f.parentJoint
        _, R_f, v_j, w_j, R_j, R_jf, p_jf = self._frame_kinematics(frame, q, v)
        acc = self.joint_acceleration(q, v, a)
        al_j, aw_j = acc[:3, j], acc[3:, j]
        # the motion transform fXj: (lin, ang) -> (R_jfᵀ (lin + ang × p_jf), R_jfᵀ ang)
        vel = ca.mtimes(R_jf.T, v_j + ca.cross(w_j, p_jf)), ca.mtimes(R_jf.T, w_j)
        accel = ca.mtimes(R_jf.T, al_j + ca.cross(aw_j, p_jf)), ca.mtimes(R_jf.T, aw_j)
        if reference == "local_world_aligned":
            vel = tuple(ca.mtimes(R_f, m) for m in vel)
            accel = tuple(ca.mtimes(R_f, m) for m in accel)
        return vel, accel, R_f

    def frame_acceleration(self, frame: str, reference: str = "local") -> ca.Function:
        """``(q, v, a) -> (6,)`` spatial acceleration (linear, angular) of ``frame`` in ``reference``
        (Pinocchio's ``getFrameAcceleration``); with ``a = 0`` it is the drift ``J̇ v``."""
        q, v, a = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv), ca.SX.sym("a", self.nv)
        _, (lin, ang), _ = self._frame_motion(frame, q, v, a, reference)
        return ca.Function(casadi_name(f"acceleration_{frame}_{reference}"), [q, v, a], [ca.vertcat(lin, ang)],
                           ["q", "v", "a"], ["acceleration"])

    def frame_classical_acceleration(self, frame: str, reference: str = "local") -> ca.Function:
        """``(q, v, a) -> (3,)`` acceleration of the origin of ``frame``, ``α + ω × ν`` from the spatial
        acceleration ``(α, ·)`` and velocity ``(ν, ω)`` (Pinocchio's ``getFrameClassicalAcceleration``)."""
        q, v, a = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv), ca.SX.sym("a", self.nv)
        (nu, om), (al, _), _ = self._frame_motion(frame, q, v, a, reference)
        return ca.Function(casadi_name(f"classical_acceleration_{frame}_{reference}"), [q, v, a],
                           [al + ca.cross(om, nu)], ["q", "v", "a"], ["acceleration"])

    @cached_property
    def mass(self) -> float:
        """Total mass of the tree."""
        return float(sum(self.model.inertias[i].mass for i in range(1, self.model.njoints)))

    @cached_property
    def com(self) -> ca.Function:
        """``(q, v) -> (c (3,), ċ (3,))``: position and velocity of the centre of mass in the world
        (Pinocchio's ``centerOfMass(model, data, q, v)``: ``c = Σ mᵢ (pᵢ + Rᵢ cᵢ) / m``)."""
        if self.mass <= 0:
            raise ValueError(f"robot: {self.name!r} has no mass, its centre of mass is undefined")
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        pos, rot, vel = self.joint_kinematics(q, v)
        c, cd = ca.SX.zeros(3), ca.SX.zeros(3)
        for i in range(1, self.model.njoints):
            Y = self.model.inertias[i]
            if Y.mass == 0:
                continue
            R, lever = ca.reshape(rot[:, i], 3, 3), ca.DM(Y.lever)
            c += Y.mass * (pos[:, i] + ca.mtimes(R, lever))
            cd += Y.mass * ca.mtimes(R, vel[:3, i] + ca.cross(vel[3:, i], lever))
        return ca.Function("com", [q, v], [c / self.mass, cd / self.mass], ["q", "v"], ["com", "vcom"])

    @cached_property
    def com_jacobian(self) -> ca.Function:
        """``q -> Jc (3, nv)`` with ``ċ = Jc v`` (Pinocchio's ``jacobianCenterOfMass``)."""
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        J = ca.substitute(ca.jacobian(self.com(q, v)[1], v), v, ca.DM.zeros(self.nv))
        return ca.Function("com_jacobian", [q], [J], ["q"], ["J"])

    def frame_jacobian(self, frame: str, reference: str = "local_world_aligned") -> ca.Function:
        """``q -> J (6, nv)`` with ``frame_velocity(q, v) = J v``."""
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        J = ca.jacobian(self.frame_velocity(frame, reference)(q, v), v)
        J = ca.substitute(J, v, ca.DM.zeros(self.nv))
        return ca.Function(casadi_name(f"jacobian_{frame}_{reference}"), [q], [J], ["q"], ["J"])

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv})"


def check_inertia(model: pin.Model, robot_name: str) -> None:
    """Raise if the joint-space inertia ``M(q0) + diag(armature)`` is singular (a joint that moves no
    mass: ABA would return inf/NaN), naming the joints and the massless bodies they carry."""
    if model.nv == 0:
        return
    data = model.createData()
    M = pin.crba(model, data, pin.neutral(model))
    M = np.triu(M) + np.triu(M, 1).T
    scale = max(1.0, float(np.max(np.abs(np.diag(M)))))
    eig = np.linalg.eigvalsh(M)
    if eig[0] > 1e-12 * scale:
        return
    weak = [j for j in range(1, model.njoints)
            if np.min(np.diag(M)[model.joints[j].idx_v : model.joints[j].idx_v + model.joints[j].nv]) <= 1e-12 * scale]
    massless = [model.names[j] for j in range(1, model.njoints) if model.inertias[j].mass <= 0 and
                np.allclose(model.inertias[j].inertia, 0)]
    raise ValueError(
        f"model: robot {robot_name!r} has a singular joint-space inertia (smallest eigenvalue {eig[0]:.3g}): "
        f"joints {[model.names[j] for j in weak] or '(a combination)'} move no mass; bodies with zero mass and "
        f"inertia on joints {massless}. Give the links inertia, add armature, or lock those joints"
    )


def _check_locked(model: pin.Model, locked: Sequence[str], robot_name: str) -> list[int]:
    if isinstance(locked, str):
        raise ValueError(f"locked: expected a list of joint names, got the string {locked!r}")
    ids = []
    names = list(model.names)
    seen = set()
    for name in locked:
        if name in seen:
            raise ValueError(f"locked: joint {name!r} is named twice, expected each joint once, got {list(locked)}")
        seen.add(name)
        if not isinstance(name, str) or not model.existJointName(name) or name == "universe":
            raise ValueError(f"locked: robot {robot_name!r} has no joint called {name!r}{_close(str(name), names[1:])}")
        ids.append(model.getJointId(name))
    return ids


def _reduce(model, geoms, q_ref, locked_ids):
    reduced, reduced_geoms = pin.buildReducedModel(model, [g for g in geoms if g is not None] or [pin.GeometryModel()], locked_ids, q_ref)
    q = np.zeros(reduced.nq)
    for j in range(1, reduced.njoints):
        full = model.joints[model.getJointId(reduced.names[j])]
        mine = reduced.joints[j]
        q[mine.idx_q : mine.idx_q + mine.nq] = q_ref[full.idx_q : full.idx_q + full.nq]
    it = iter(reduced_geoms)
    out = [next(it) if g is not None else None for g in geoms]
    return reduced, out, q


def _mimic_joints(path: Path) -> dict[str, str]:
    """``{joint: mimicked joint}`` of the ``<mimic>`` tags of a URDF file."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"path: could not parse the URDF {str(path)!r}: {exc}") from exc
    return {j.get("name"): m.get("joint") for j in root.iter("joint") for m in j.iter("mimic")}


def load(name: str, locked: Sequence[str] = ()) -> Robot:
    """A robot from example-robot-data, optionally with joints ``locked`` at its reference posture."""
    import example_robot_data as erd

    if not isinstance(name, str) or name not in erd.ROBOTS:
        raise ValueError(f"name: example-robot-data has no robot called {name!r}{_close(str(name), list(erd.ROBOTS))}")
    wrapper = erd.load(name)
    model, geoms = wrapper.model, [wrapper.visual_model, wrapper.collision_model]
    q0 = np.asarray(wrapper.q0, dtype=float)
    ids = _check_locked(model, locked, name)
    if ids:
        model, geoms, q0 = _reduce(model, geoms, q0, ids)
    return Robot(model, geoms[0], geoms[1], q0, name)


def from_urdf(
    path: str | Path, package_dirs: Sequence[str | Path] = (), floating_base: bool = False, locked: Sequence[str] = (),
) -> Robot:
    """A robot from a URDF file (with a free-flyer root if ``floating_base``)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"path: expected an existing URDF file, got {str(path)!r}")
    dirs = [str(d) for d in package_dirs] or [str(path.parent)]
    mimics = _mimic_joints(path)
    unlocked = sorted(set(mimics) - set(locked if not isinstance(locked, str) else ()))
    if unlocked:
        pairs = ", ".join(f"{j!r} mimics {mimics[j]!r}" for j in unlocked)
        raise ValueError(
            f"path: the URDF {str(path)!r} has mimic joints ({pairs}); crocas would load them as independent "
            f"joints, which is not the robot. Lock them: locked={unlocked}"
        )
    try:
        model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer()) if floating_base else pin.buildModelFromUrdf(str(path))
    except (ValueError, RuntimeError) as exc:
        raise ValueError(f"path: could not parse the URDF {str(path)!r}: {exc}") from exc
    try:
        visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL, package_dirs=dirs)
    except (ValueError, RuntimeError):
        visual = None  # meshes not found: the robot still works, the viewer has nothing to draw
    q0 = pin.neutral(model)
    ids = _check_locked(model, locked, path.stem)
    geoms = [visual, None]
    if ids:
        model, geoms, q0 = _reduce(model, geoms, q0, ids)
    return Robot(model, geoms[0], geoms[1], q0, path.stem)
