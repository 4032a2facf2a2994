r"""A receding-horizon two-beat gait (trot, pace, bound) for a quadruped: one OCP, re-planned at every MPC step.
(The trot is the one run in closed loop: ``examples/mpc_trot.py``, Solo12 and ANYmal in MuJoCo.)

The OCP (:attr:`QuadrupedMPC.problem`) has ``horizon`` running nodes of one model: the KKT contact dynamics of
the four feet, each contact switchable (``<foot>.active``), a friction cone per foot (its weight a run-time
parameter, 0 while the foot swings) and a tracked swing trajectory per foot (its weight 0 while the foot is on the
ground), the centre of mass tracked at every node, the state regularised towards a posture whose base yaw and velocity
follow the command. The terminal node regularises the state and tracks the CoM. So the whole receding horizon
is *one* compiled node kernel, and an MPC step only writes parameters.

:meth:`QuadrupedMPC.parameters` ``(t, x)`` is what an MPC step sets, from the gait clock and the measured state:

- **contact schedule**: a foot is in stance at a node's time ``τ = t + k·dt`` unless its pair swings then.
  After ``start`` seconds of standing, the two pairs alternate: ``swing`` seconds in the air, then ``double``
  seconds on all four feet.
- **footholds**, re-planned from the measured base at every step (Raibert's heuristic): the hip's predicted
  position at touch-down ``t_td``, plus half a stance of commanded motion, plus ``k (v − v_cmd)`` with
  ``k = √(z_com / g)``: a robot pushed sideways steps sideways.
- **swing trajectories**: a straight line from the lift-off point to the foothold, raised by
  ``4 h s (1 − s)``, where ``s ∈ [0, 1]`` is the swing's phase and ``h`` the step height.
- **CoM targets** along a commanded path: the path advances with the command (forward/lateral velocity
  in the base's yaw frame, yaw rate) and is re-anchored along its direction of travel to the measured CoM.
  So the robot is not pulled forward to catch up with lost time, but a lateral drift or a push is pulled
  back to the path. The CoM height is the standing one.
- **state reference**: the standing posture with the path's yaw and the commanded base velocity.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from ... import ocp
from ...ocp.validation import as_vector, integer, positive, real
from ..multibody.cones import FrictionCone
from ..multibody.contacts import Contact3D, ContactFwdDynamics
from ..multibody.dynamics import FreeFwdDynamics
from ..multibody.residuals import CoMPosition, ContactFrictionCone, FrameTranslation
from ..multibody.robot import Robot
from .gaits import feet_and_com, standing_state

#: Which feet swing together, by position in ``feet = (left-front, right-front, left-hind, right-hind)``.
GAITS = {"trot": ((0, 3), (1, 2)), "pace": ((0, 2), (1, 3)), "bound": ((0, 1), (2, 3))}
#: Cost weights: CoM tracking, friction cones, swing feet, state regularisation, control regularisation.
WEIGHTS = {"com": 1e5, "cone": 1e1, "swing": 1e6, "state": 1e1, "control": 1e-1}


def _yaw_rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _base_rotation(q: np.ndarray) -> np.ndarray:
    return pin.Quaternion(float(q[6]), float(q[3]), float(q[4]), float(q[5])).normalized().toRotationMatrix()


def base_yaw(q: np.ndarray) -> float:
    """The yaw [rad] of a free-flyer configuration's base orientation (quaternion ``q[3:7]``, xyzw)."""
    R = _base_rotation(q)
    return float(np.arctan2(R[1, 0], R[0, 0]))


def base_tilt(q: np.ndarray) -> float:
    """The angle [rad] between a free-flyer configuration's base z axis and the vertical."""
    return float(np.arccos(np.clip(_base_rotation(q)[2, 2], -1.0, 1.0)))


class QuadrupedMPC:
    r"""The receding-horizon gait OCP of a quadruped and its per-step re-planning (see the module docstring).

    Parameters
    ----------
    robot : Robot
        A quadruped with a free flyer (``models.load("solo12")``, ``"anymal"``, …).
    feet : 4 str
        The left-front, right-front, left-hind and right-hind foot frames.
    gait : str
        ``"trot"`` (diagonal pairs), ``"pace"`` (lateral pairs) or ``"bound"`` (front, then hind pair).
    dt, horizon : float, int
        Node time step [s] and number of running nodes (the preview is ``dt · horizon`` seconds).
    swing, double, start : float
        A pair's swing time, the four-foot support between swings, and the standing time before the first
        swing [s].
    step_height : float
        The swing feet's apex above the ground [m].
    mu : float
        Friction coefficient of the feet's 4-facet cones.
    x_default : array or None
        The standing state the regularisation pulls to (default: the ``"standing"`` configuration at rest).
    weights : dict or None
        Overrides of :data:`WEIGHTS`.
    """

    def __init__(self, robot: Robot, feet: Sequence[str], gait: str = "trot", dt: float = 0.01, horizon: int = 40,
                 swing: float = 0.2, double: float = 0.05, start: float = 0.5, step_height: float = 0.05,
                 mu: float = 0.7, x_default: np.ndarray | None = None, weights: dict | None = None):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        if not robot.has_free_flyer:
            raise ValueError(f"robot: a gait needs a floating base, robot {robot.name!r} has none")
        if isinstance(feet, str) or len(feet) != 4:
            raise ValueError(f"feet: expected the four feet (lf, rf, lh, rh), got {feet!r}")
        for f in feet:
            robot.frame_id(f)
        if gait not in GAITS:
            raise ValueError(f"gait: expected one of {sorted(GAITS)}, got {gait!r}")
        self.robot, self.feet, self.gait = robot, tuple(feet), gait
        self.pairs = tuple(tuple(self.feet[i] for i in pair) for pair in GAITS[gait])
        self.dt, self.horizon = positive(dt, "dt"), integer(horizon, "horizon", 1)
        self.swing, self.step_height = positive(swing, "swing"), positive(step_height, "step_height")
        self.double, self.start = real(double, "double"), real(start, "start")
        if not (np.isfinite(self.double) and self.double >= 0):
            raise ValueError(f"double: expected a four-foot support time >= 0 [s], got {double!r}")
        if not (np.isfinite(self.start) and self.start >= 0):
            raise ValueError(f"start: expected a standing time >= 0 [s], got {start!r}")
        if self.swing < 2 * self.dt:
            raise ValueError(f"swing: expected at least two nodes (>= 2 dt = {2 * self.dt}) in the air, got {swing!r}")
        self.mu = positive(mu, "mu")
        unknown = set(weights or {}) - set(WEIGHTS)
        if unknown:
            raise ValueError(f"weights: unknown names {sorted(unknown)}; expected some of {sorted(WEIGHTS)}")
        self.weights = {**WEIGHTS, **(weights or {})}
        m = robot.model
        self.x_default = standing_state(robot, x_default)
        self._data = m.createData()
        feet_pos, com = self._feet_and_com(self.x_default)
        base = self.x_default[:2]
        #: per foot: the standing offset from the base in the base's yaw frame (xy) and the foot frame's height
        self.offsets = {f: feet_pos[f][:2] - base for f in self.feet}
        self.foot_height = {f: float(feet_pos[f][2]) for f in self.feet}
        self.com_height = float(com[2])
        self._offsets = np.array([self.offsets[f] for f in self.feet])          # (4, 2)
        self._heights = np.array([self.foot_height[f] for f in self.feet])      # (4,)
        #: each foot's swing start within a cycle [s]
        self._begin = np.array([(0 if f in self.pairs[0] else 1) * (self.swing + self.double) for f in self.feet])
        self.raibert_gain = float(np.sqrt(self.com_height / np.linalg.norm(m.gravity.linear)))
        self.problem = self._build()
        self.command()
        self.reset()

    # ---- the OCP ------------------------------------------------------------------------------------------
    def _state_weights(self) -> np.ndarray:
        nv = self.robot.nv
        return np.array([0.0] * 3 + [500.0] * 3 + [0.01] * (nv - 6) + [10.0] * 6 + [1.0] * (nv - 6)) ** 2

    def _build(self) -> ocp.ShootingProblem:
        w, robot = self.weights, self.robot
        #: the contact dynamics of the running nodes (its ``quasi_static`` warm-starts the first solve)
        self.dynamics = dyn = ContactFwdDynamics(robot, [Contact3D(robot, f, "local_world_aligned", (0.0, 50.0)) for f in self.feet],
                                                 actuation="floating_base", switchable=True)
        cone = FrictionCone(np.eye(3), self.mu, 4, False)
        costs = ocp.Costs()
        costs.add("comTrack", CoMPosition(robot, np.zeros(3)), w["com"])
        for f in self.feet:
            costs.add(f"{f}_frictionCone", ContactFrictionCone(dyn, f, cone), ocp.Parameter(f"{f}_frictionCone.weight", 1, w["cone"]),
                      activation=ocp.QuadraticBarrier(cone.lb, cone.ub))
            costs.add(f"{f}_footTrack", FrameTranslation(robot, f, np.zeros(3)), ocp.Parameter(f"{f}_footTrack.weight", 1, 0.0))
        costs.add("stateReg", ocp.StateResidual(dyn.state, self.x_default), w["state"],
                  activation=ocp.WeightedQuadratic(self._state_weights()))
        costs.add("ctrlReg", ocp.ControlResidual(dyn.nu), w["control"])
        running = ocp.IntegratedActionModel(dyn, costs, dt=self.dt, integrator="semi_implicit_euler", name=f"{self.gait}_mpc")
        free = FreeFwdDynamics(robot, actuation="floating_base")
        terminal_costs = ocp.Costs()
        terminal_costs.add("comTrack", CoMPosition(robot, np.zeros(3)), w["com"])
        terminal_costs.add("stateReg", ocp.StateResidual(free.state, self.x_default), w["state"],
                           activation=ocp.WeightedQuadratic(self._state_weights()))
        terminal = ocp.IntegratedActionModel(free, terminal_costs, dt=0.0, name=f"{self.gait}_mpc_terminal")
        return ocp.ShootingProblem(self.x_default, [running] * self.horizon, terminal)

    def warm_start(self, x: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """``xs = [x]·(T+1)``, ``us`` the quasi-static torques of the four-foot stance at ``x``: the first MPC step's
        warm start."""
        x = as_vector(x, "x", size=self.problem.nx)
        return [x] * (self.horizon + 1), [self.dynamics.quasi_static(x)] * self.horizon

    # ---- commands and the gait clock ----------------------------------------------------------------------
    def command(self, velocity: Sequence[float] = (0.0, 0.0), yaw_rate: float = 0.0) -> None:
        """From the next :meth:`parameters` call on, walk at ``velocity`` (forward, lateral) [m/s] in the base's yaw
        frame and turn at ``yaw_rate`` [rad/s]."""
        self.velocity = as_vector(velocity, "velocity", size=2)
        self.yaw_rate = real(yaw_rate, "yaw_rate")
        if not np.isfinite(self.yaw_rate):
            raise ValueError(f"yaw_rate: expected a finite rate [rad/s], got {yaw_rate!r}")

    def reset(self) -> None:
        """Forget the path and the lift-off points: the next :meth:`parameters` call starts a new run."""
        self._t = None
        self._path = self._yaw = None
        self._liftoff: dict[str, np.ndarray] = {}

    @property
    def cycle(self) -> float:
        """The gait period [s]: both pairs' swings and supports."""
        return 2.0 * (self.swing + self.double)

    def _swings(self, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whether each foot swings at each time of ``taus`` (a bool array (4, len)), and that swing's lift-off time
        (NaN where the foot is in stance)."""
        taus = np.asarray(taus, dtype=float)[None, :]
        phase = np.mod(taus - self.start, self.cycle)
        begin = self._begin[:, None]
        swinging = (taus >= self.start) & (phase >= begin) & (phase < begin + self.swing)
        return swinging, np.where(swinging, taus - (phase - begin), np.nan)

    def swing_interval(self, foot: str, tau: float) -> tuple[float, float] | None:
        """``(lift-off, touch-down)`` times of ``foot``'s swing at time ``tau`` [s], or None if it is in stance."""
        i = self.feet.index(foot)
        swinging, lift = self._swings(np.array([real(tau, "tau")]))
        return (float(lift[i, 0]), float(lift[i, 0]) + self.swing) if swinging[i, 0] else None

    def stance(self, t: float) -> tuple[str, ...]:
        """The feet on the ground at time ``t`` [s]."""
        return tuple(f for f in self.feet if self.swing_interval(f, t) is None)

    # ---- re-planning ---------------------------------------------------------------------------------------
    def _feet_and_com(self, x: np.ndarray) -> tuple[dict, np.ndarray]:
        return feet_and_com(self.robot, self._data, self.feet, x)

    def _advance_path(self, t: float, com: np.ndarray, q: np.ndarray) -> None:
        """Move the commanded path on to time ``t`` and re-anchor it along its direction to the measured ``com``
        (the first call starts it at the measured CoM and base yaw of the configuration ``q``)."""
        if self._t is None:
            self._t, self._path, self._yaw = t, com[:2].copy(), base_yaw(q)
        elif t < self._t:
            raise ValueError(f"t: expected a time >= the previous call's {self._t} s (reset() starts again), got {t}")
        walk = max(0.0, t - max(self._t, self.start))   # the path moves once the gait has started
        self._path = self._path + walk * (_yaw_rotation(self._yaw)[:2, :2] @ self.velocity)
        self._yaw += walk * self.yaw_rate
        self._t = t
        speed = float(np.linalg.norm(self.velocity))
        if speed > 0:
            heading = _yaw_rotation(self._yaw)[:2, :2] @ (self.velocity / speed)
            self._path = self._path + heading * float(heading @ (com[:2] - self._path))

    def _path_ahead(self, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The path's position (len, 2) and yaw (len,) at the times ``taus`` (>= the current time)."""
        walk = np.maximum(taus - max(self._t, self.start), 0.0) * (taus > self.start)
        yaw = self._yaw + walk * self.yaw_rate
        if self.yaw_rate == 0.0:
            return self._path + walk[:, None] * (_yaw_rotation(self._yaw)[:2, :2] @ self.velocity), yaw
        # the arc of a constant velocity in the turning frame
        vx, vy = self.velocity
        w, y0 = self.yaw_rate, self._yaw
        dx = (vx * (np.sin(yaw) - np.sin(y0)) + vy * (np.cos(yaw) - np.cos(y0))) / w
        dy = (-vx * (np.cos(yaw) - np.cos(y0)) + vy * (np.sin(yaw) - np.sin(y0))) / w
        return self._path + np.stack([dx, dy], axis=1), yaw

    def path_offset(self, x: np.ndarray) -> float:
        """The CoM's signed lateral distance [m] from the commanded path (positive to its left) at the state ``x``,
        for the path as of the last :meth:`parameters` call (0 before the first)."""
        if self._t is None:
            return 0.0
        _, com = self._feet_and_com(as_vector(x, "x", size=self.problem.nx))
        left = _yaw_rotation(self._yaw)[:2, 1]
        return float(left @ (com[:2] - self._path))

    def parameters(self, t: float, x: np.ndarray) -> dict[str, np.ndarray]:
        """The parameters of the MPC step at time ``t`` [s] from the measured state ``x``: contact statuses, cone
        and swing weights, swing-foot targets, CoM targets and the state reference of every node (see the module
        docstring). Calls must come in time order (:meth:`reset` starts a new run)."""
        t = real(t, "t")
        x = as_vector(x, "x", size=self.problem.nx)
        nq, T, dt = self.robot.nq, self.horizon, self.dt
        feet_now, com = self._feet_and_com(x)
        self._advance_path(t, com, x[:nq])
        taus = t + dt * np.arange(T + 1)
        path, yaw = self._path_ahead(taus)
        base = x[:2]
        R = _base_rotation(x)
        v_world = (R @ x[nq : nq + 3])[:2]
        v_cmd = _yaw_rotation(self._yaw)[:2, :2] @ self.velocity
        stance_time = self.cycle - self.swing
        out: dict[str, np.ndarray] = {
            "comTrack.target": np.column_stack([path, np.full(T + 1, self.com_height)]),
        }
        xref = np.tile(self.x_default, (T + 1, 1))
        xref[:, :2] = path
        xref[:, 3:7] = np.column_stack([np.zeros((T + 1, 2)), np.sin(0.5 * yaw), np.cos(0.5 * yaw)])   # xyzw, about z
        xref[:, nq : nq + 2] = self.velocity          # the base's linear velocity, in its own frame
        xref[:, nq + 5] = self.yaw_rate
        out["stateReg.xref"] = xref
        correction = 0.5 * stance_time * v_cmd + self.raibert_gain * (v_world - v_cmd)
        now = np.array([feet_now[f] for f in self.feet])                         # (4, 3)
        swinging, lift = self._swings(taus[:T])                                  # (4, T)
        for i, f in enumerate(self.feet):
            if not swinging[i, 0]:   # on the ground now: a later swing lifts off from here
                self._liftoff[f] = now[i]
        start_points = np.array([self._liftoff.get(f, now[i]) for i, f in enumerate(self.feet)])
        target = np.repeat(now[:, None, :], T, axis=1)                           # stance nodes: where the feet are
        fi, k = np.nonzero(swinging)
        if len(k):
            lift = lift[fi, k]
            start = np.where((lift <= t + 1e-9)[:, None], start_points[fi], now[fi])   # a swing under way: from lift-off
            # the hip at touch-down (the base moved as the path does), half a stance ahead, plus Raibert's correction
            i_td = np.minimum(np.ceil((lift + self.swing - t) / dt - 1e-9).astype(int), T)
            c, s_ = np.cos(yaw[i_td]), np.sin(yaw[i_td])
            o = self._offsets[fi]
            hip = base + (path[i_td] - path[0]) + np.column_stack([c * o[:, 0] - s_ * o[:, 1], s_ * o[:, 0] + c * o[:, 1]])
            heights = self._heights[fi]
            phase = np.clip((taus[k] + dt - lift) / self.swing, 0.0, 1.0)   # where the node's step ends
            p = np.empty((len(k), 3))
            p[:, :2] = start[:, :2] + phase[:, None] * (hip + correction - start[:, :2])
            p[:, 2] = heights + 4.0 * self.step_height * phase * (1.0 - phase)
            target[fi, k] = p
        active = (~swinging).astype(float)[:, :, None]                           # (4, T, 1)
        for i, f in enumerate(self.feet):
            out[f"{f}.active"] = active[i]
            out[f"{f}_frictionCone.weight"] = self.weights["cone"] * active[i]
            out[f"{f}_footTrack.weight"] = self.weights["swing"] * (1.0 - active[i])
            out[f"{f}_footTrack.target"] = target[i]
        return out
