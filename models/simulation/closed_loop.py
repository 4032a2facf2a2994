r"""Closed-loop MPC on a simulated plant: the plant steps at its own rate, the MPC solves at a chosen rate, and
between two solves a policy turns the last solution into torques at the plant's rate.

Policies (``policy=``), with ``e = x_ref(s) ⊖ x`` the measured state's error to the plan interpolated at the
time ``s`` since the solve's measurement, and ``j`` the plan's node at ``s``:

- ``"hold"``: ``u₀`` of the last solve, held (the classic MPC loop);
- ``"pd"``: ``us_j + Kp e_q + Kd e_v`` on the actuated joints (a joint PD around the plan, as used on legged
  robots, where the Riccati gains are large at contact switches);
- ``"riccati"``: ``us_j + K_j e`` (the solver's feedback gains, ``u = us − K (x ⊖ xs)``).

``torque_limit`` clips every applied torque. **Real-time mode** (``realtime=True``) makes the controller's
latency part of the simulation: each control step's compute time (re-planning plus solve, measured on the wall
clock) passes in simulated time before its control is applied, the previous policy acting meanwhile, and a
step whose compute exceeds the control period is a *missed deadline*: the next solve starts at the first
period boundary after it finished. Without it, solves are instantaneous in simulated time (the compute time is
still recorded). A fixed ``latency`` models a known delay the same way (deterministic, e.g. for tests). The first
solve is made before the clock starts, as a controller initialises before it is switched on.

A run never raises on what happens in the loop: a fall (``terminate``), a non-finite state or control, a
simulator that gave up (MuJoCo resets a state whose accelerations blew up), or an exception in the controller
ends it with that ``status``, its time, message and state (:class:`ClosedLoopLog`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from ... import ocp
from ...ocp.backend.buffers import BufferedFunction
from ...ocp.backend.steps import state_functions
from ...ocp.validation import positive, real

#: What a run ends with: ``"completed"`` (the whole duration), ``"fell"`` (``terminate`` said so),
#: ``"nonfinite"`` (a NaN/inf state or control), ``"simulator"`` (the simulator reported divergence),
#: ``"controller"`` (the re-planning or the solve raised).
STATUSES = ("completed", "fell", "nonfinite", "simulator", "controller")
POLICIES = ("hold", "pd", "riccati")


@dataclass
class ClosedLoopLog:
    """What a closed-loop run recorded, one row per control step ``i`` (at time ``t[i]``)."""

    period: float                         #: control period [s]
    plant_dt: float                       #: the plant's step [s]
    t: np.ndarray                         #: (n,) times of the solves [s]
    xs: np.ndarray                        #: (n, nx) the states measured for the solves
    us: np.ndarray                        #: (n, nu) the solves' first controls
    applied: np.ndarray                   #: (n, nu) the torques applied at the first plant step after each solve
    compute_time: np.ndarray              #: (n,) wall-clock time of each control step (re-planning + solve) [s]
    solve_time: np.ndarray                #: (n,) of which the solve (``MPC.solve_times``) [s]
    iterations: np.ndarray                #: (n,) solver iterations
    statuses: list[str]                   #: (n,) solver statuses
    latency: np.ndarray                   #: (n,) simulated time from measurement to application [s] (0 unless real time / latency)
    missed: np.ndarray                    #: (n,) bool: the step's latency exceeded the control period
    saturated: np.ndarray                 #: (n,) fraction of the period's plant steps with a clipped torque
    forces: dict[str, np.ndarray]         #: contact → (n, 3) the simulator's contact force at each solve (world frame) [N]
    status: str = "completed"             #: see :data:`STATUSES`
    message: str = ""                     #: why the run ended early
    end_time: float = 0.0                 #: the simulated time the run ended [s]
    end_state: np.ndarray | None = None   #: the last state (the one that ended it, if any)
    info: dict[str, Any] = field(default_factory=dict)   #: what the caller's ``record(t, x)`` returned, per step

    @property
    def ok(self) -> bool:
        return self.status == "completed"

    def summary(self) -> dict[str, Any]:
        """Status, duration, missed deadlines, compute time median / p99 / max [ms]."""
        c = self.compute_time
        return {"status": self.status, "message": self.message, "end_time": self.end_time, "steps": int(len(self.t)),
                "missed_deadlines": int(self.missed.sum()),
                "compute_ms": {k: float(1e3 * v) for k, v in
                               (("median", np.median(c)), ("p99", np.percentile(c, 99)), ("max", c.max()))} if len(c) else {},
                "saturated": float(self.saturated.mean()) if len(self.saturated) else 0.0}


@runtime_checkable
class Controller(Protocol):
    """What :class:`ClosedLoop` drives: :class:`~crocas.ocp.MPC`, or a peer's MPC written to the same interface (the
    benchmarks' Crocoddyl controller). ``results[-1]`` has ``xs``, ``us``, ``iterations`` and ``status`` of the last
    solve; ``solver.K`` its feedback gains (for ``policy="riccati"``)."""

    problem: ocp.ShootingProblem
    results: list
    solve_times: list

    def step(self, x: np.ndarray, parameters: Mapping[str, Any] | None = None) -> np.ndarray: ...


def fall_detector(min_height: float, max_tilt: float = np.radians(60.0)) -> Callable[[float, np.ndarray], str | None]:
    """``terminate(t, x)`` for a free-flyer robot: ``"fell"`` messages when the base is below ``min_height`` [m] or
    tilted (its z axis from the vertical) by more than ``max_tilt`` [rad]."""
    min_height, max_tilt = real(min_height, "min_height"), positive(max_tilt, "max_tilt")

    def terminate(t: float, x: np.ndarray) -> str | None:
        qx, qy = x[3], x[4]
        cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy) / max(float(np.dot(x[3:7], x[3:7])), 1e-300)
        if x[2] < min_height:
            return f"base height {x[2]:.3f} m < {min_height:.3f} m at t = {t:.3f} s"
        if cos_tilt < np.cos(max_tilt):
            return f"base tilted {np.degrees(np.arccos(np.clip(cos_tilt, -1, 1))):.1f} deg > {np.degrees(max_tilt):.1f} deg at t = {t:.3f} s"
        return None

    return terminate


class ClosedLoop:
    r"""Run ``mpc`` in closed loop on ``plant`` (see the module docstring).

    Parameters
    ----------
    plant
        A simulator with ``timestep``, ``time``, ``reset(x)``, ``state()``, ``step(u, n=1, external=None)``
        (:class:`~crocas.models.simulation.MujocoPlant`); optionally ``contact_forces()`` and ``diverged``.
    mpc : ocp.MPC
        The controller (or any :class:`Controller`); its problem's nodes' ``dt`` gives the plan's time axis.
    rate : float
        Solves per second; the control period ``1 / rate`` must be a whole number of plant steps.
    parameters : callable or None
        ``(t, x) -> {name: value}``: the run-time parameters of each step (re-planning), e.g.
        :meth:`~crocas.models.tasks.locomotion_mpc.QuadrupedMPC.parameters`.
    policy : str
        ``"hold"``, ``"pd"`` or ``"riccati"`` (:data:`POLICIES`).
    kp, kd : float
        The joint PD's gains of ``policy="pd"``.
    torque_limit : float, array or None
        ``|u| ≤ torque_limit`` on every applied torque.
    realtime : bool
        Latency from the measured compute time, and deadlines (see the module docstring).
    latency : float
        A fixed latency [s] of every solve but the first (added to the measured one in real time), rounded up to
        plant steps; a latency beyond the period is a missed deadline.
    disturbance : callable or None
        ``t -> generalized force (nv,)`` applied by the plant (e.g. a push), or None.
    terminate : callable or None
        ``(t, x) -> message or None``, checked at every control step: a message ends the run as ``"fell"``
        (:func:`fall_detector`).
    record : callable or None
        ``(t, x) -> {key: value}``, stored per step in ``log.info`` (e.g. the tracking error).
    """

    def __init__(self, plant, mpc: ocp.MPC, rate: float, parameters: Callable[[float, np.ndarray], Mapping] | None = None,
                 policy: str = "hold", kp: float = 0.0, kd: float = 0.0, torque_limit=None, realtime: bool = False,
                 latency: float = 0.0,
                 disturbance: Callable[[float], np.ndarray] | None = None,
                 terminate: Callable[[float, np.ndarray], str | None] | None = None,
                 record: Callable[[float, np.ndarray], Mapping] | None = None):
        if not isinstance(mpc, Controller) or not isinstance(mpc.problem, ocp.ShootingProblem):
            raise ValueError(f"mpc: expected an ocp.MPC (or a controller with its problem, step, results and solve_times), "
                             f"got {type(mpc).__name__}")
        for attr in ("timestep", "reset", "state", "step"):
            if not hasattr(plant, attr):
                raise ValueError(f"plant: expected a simulator with timestep, reset(x), state(), step(u, n, external) "
                                 f"(e.g. models.simulation.MujocoPlant), got {type(plant).__name__} without {attr!r}")
        self.plant, self.mpc = plant, mpc
        self.plant_dt = positive(plant.timestep, "plant.timestep")
        rate = positive(rate, "rate")
        self.substeps = int(round(1.0 / (rate * self.plant_dt)))
        if self.substeps < 1 or abs(self.substeps * self.plant_dt * rate - 1.0) > 1e-9:
            raise ValueError(f"rate: expected a control period 1/rate that is a whole number of plant steps "
                             f"({self.plant_dt} s), got rate = {rate!r} Hz")
        self.period = self.substeps * self.plant_dt
        if policy not in POLICIES:
            raise ValueError(f"policy: expected one of {POLICIES}, got {policy!r}")
        self.policy = policy
        self.kp, self.kd = real(kp, "kp"), real(kd, "kd")
        for name, value in (("callable parameters", parameters), ("disturbance", disturbance), ("terminate", terminate),
                            ("record", record)):
            if value is not None and not callable(value):
                raise ValueError(f"{name.split()[-1]}: expected a callable or None, got {type(value).__name__}")
        self.parameters, self.disturbance, self.terminate, self.record = parameters, disturbance, terminate, record
        problem = mpc.problem
        self.nu, self.nx = problem.nu, problem.nx
        if torque_limit is None:
            self.torque_limit = None
        else:
            lim = np.broadcast_to(np.asarray(torque_limit, dtype=float), (self.nu,)).copy() if np.ndim(torque_limit) == 0 \
                else np.asarray(torque_limit, dtype=float).reshape(-1)
            if lim.shape != (self.nu,) or not np.all(lim > 0):
                raise ValueError(f"torque_limit: expected None, a positive number or {self.nu} positive numbers, got {torque_limit!r}")
            self.torque_limit = lim
        self.realtime = bool(realtime)
        self.latency = real(latency, "latency")
        if not (np.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"latency: expected a fixed delay >= 0 [s], got {latency!r}")
        self.node_dt = float(problem.running_models[0].dt) if hasattr(problem.running_models[0], "dt") else self.period
        integrate, difference = state_functions(problem.state)
        xa, xb, x = (ca.SX.sym(n, problem.nx) for n in ("xa", "xb", "x"))
        f = ca.SX.sym("f")
        x_ref = integrate(xa, f * difference(xa, xb))
        #: ``(xa, xb, f, x) -> e = x_ref ⊖ x`` with ``x_ref = xa ⊕ f (xb ⊖ xa)``: the plan between two nodes, in place
        self._error = BufferedFunction(ca.Function("plan_error", [xa, xb, f, x], [difference(x, x_ref)],
                                                   ["xa", "xb", "f", "x"], ["e"]))
        ndx = problem.ndx
        nv = ndx // 2
        if policy == "pd" and self.nu not in (nv, nv - 6):
            raise ValueError(f"policy: 'pd' drives the actuated joints, the last nu of nv = {nv} velocities, which needs "
                             f"nu = nv or nv - 6 (a floating base); got nu = {self.nu}")
        self._joints = np.arange(nv - self.nu, nv)   # the actuated joints' tangent indices

    # ---- the policy between solves ---------------------------------------------------------------------------
    def _plan(self, res) -> dict:
        """What the policy needs of a solve (it may act for several periods when deadlines are missed): the states,
        controls (and gains) of the whole solution."""
        plan = {"xs": np.asarray(res.xs), "us": np.asarray(res.us)}
        if self.policy == "riccati":
            plan["K"] = [np.array(K) for K in self.mpc.solver.K]
        return plan

    def _control(self, plan: dict, s: float, x: np.ndarray) -> np.ndarray:
        """The torques at time ``s`` after the plan's measurement, at the measured state ``x``."""
        if self.policy == "hold":
            return plan["us"][0]
        pos = s / self.node_dt
        j = min(int(np.floor(pos + 1e-9)), len(plan["us"]) - 1)   # a node's own time lands on it despite round-off
        f = min(max(pos - j, 0.0), 1.0)
        ev = self._error
        ev.inputs["xa"][:, 0], ev.inputs["xb"][:, 0], ev.inputs["x"][:, 0] = plan["xs"][j], plan["xs"][j + 1], x
        ev.inputs["f"][0, 0] = f if f > 1e-9 else 0.0
        e = ev.call()["e"][:, 0]
        if self.policy == "riccati":
            return plan["us"][j] + plan["K"][j] @ e
        nv = len(e) // 2
        return plan["us"][j] + self.kp * e[self._joints] + self.kd * e[nv + self._joints]

    def _forces(self) -> dict[str, np.ndarray]:
        read = getattr(self.plant, "contact_forces", None)
        return read() if read is not None else {}

    # ---- the run -------------------------------------------------------------------------------------------
    def run(self, duration: float, x0: np.ndarray | None = None, progress: bool = True) -> ClosedLoopLog:
        """Simulate ``duration`` seconds from ``x0`` (default: the plant's current state); the log."""
        from tqdm import tqdm

        duration = positive(duration, "duration")
        plant, mpc = self.plant, self.mpc
        if x0 is not None:
            plant.reset(x0)
        steps = int(round(duration / self.period))
        rows: dict[str, list] = {k: [] for k in ("t", "xs", "us", "applied", "compute", "solve", "iters", "status", "latency",
                                                 "missed", "saturated")}
        forces: dict[str, list] = {}
        info: dict[str, list] = {}
        status, message = "completed", ""
        plan = pending = None      # the acting plan, and one computed but not applied yet (real time)
        t_plan = t_pending = switch_at = 0.0
        n_done = 0     # plant steps taken: the run's clock is n_done · plant_dt (the plant's own may reset)
        t_next = 0.0   # the next solve, in time since the start
        x = plant.state()

        def end(kind: str, text: str) -> None:
            nonlocal status, message
            status, message = kind, text

        bar = tqdm(total=steps, desc="closed loop", unit="step", disable=not progress)
        for i in range(steps):
            t = n_done * self.plant_dt
            if pending is not None and t >= switch_at - 1e-9:   # a plan due now takes over before the next solve
                plan, t_plan, pending = pending, t_pending, None
            solve_now = t >= t_next - 1e-9
            if solve_now:
                if not np.all(np.isfinite(x)):
                    end("nonfinite", f"non-finite state at t = {t:.3f} s")
                    break
                if self.terminate is not None:
                    why = self.terminate(t, x)
                    if why:
                        end("fell", str(why))
                        break
                wall = time.perf_counter()
                try:
                    params = self.parameters(t, x) if self.parameters is not None else None
                    mpc.step(x, params)
                except Exception as exc:   # a run reports what ended it, it does not crash the caller
                    end("controller", f"{type(exc).__name__}: {exc} at t = {t:.3f} s")
                    break
                compute = time.perf_counter() - wall
                res = mpc.results[-1]
                delay = 0.0
                if plan is not None:   # the controller's latency (the first solve is made before the clock starts)
                    delay = self.latency + (compute if self.realtime else 0.0)
                    delay = float(np.ceil(delay / self.plant_dt - 1e-9) * self.plant_dt)
                if delay > 0:          # the previous policy acts while this one is computed
                    pending, t_pending, switch_at = self._plan(res), t, t + delay
                    t_next = t + self.period * max(1.0, float(np.ceil(delay / self.period - 1e-9)))
                else:
                    plan, t_plan, t_next = self._plan(res), t, t + self.period
                rows["t"].append(t), rows["xs"].append(x.copy()), rows["us"].append(res.us[0].copy())
                rows["compute"].append(compute), rows["solve"].append(mpc.solve_times[-1])
                rows["iters"].append(res.iterations), rows["status"].append(res.status.name)
                rows["latency"].append(delay), rows["missed"].append(delay > self.period)
                for name, f in self._forces().items():
                    forces.setdefault(name, []).append(np.asarray(f, dtype=float))
                if self.record is not None:
                    for key, value in dict(self.record(t, x)).items():
                        info.setdefault(key, []).append(value)
            clipped, first = 0, None
            for k in range(self.substeps):
                s_now = n_done * self.plant_dt
                if pending is not None and s_now >= switch_at - 1e-9:
                    plan, t_plan, pending = pending, t_pending, None
                xk = x if k == 0 or self.policy == "hold" else plant.state()
                u = self._control(plan, s_now - t_plan, xk)
                if self.torque_limit is not None:
                    v = np.clip(u, -self.torque_limit, self.torque_limit)
                    clipped += bool(np.any(v != u))
                    u = v
                if not np.all(np.isfinite(u)):
                    end("nonfinite", f"non-finite control at t = {s_now:.3f} s")
                    break
                if first is None:
                    first = u.copy()
                ext = self.disturbance(s_now) if self.disturbance is not None else None
                plant.step(u, 1, external=ext)
                n_done += 1
                if getattr(plant, "diverged", False):
                    # MuJoCo has reset its state (and time): report the step that diverged
                    end("simulator", f"the simulator reported divergent accelerations in the step from t = {s_now:.3f} s")
                    x = xk   # the last state measured before it
                    break
            if status != "completed":
                break
            if solve_now:
                rows["applied"].append(first), rows["saturated"].append(clipped / self.substeps)
            x = plant.state()
            bar.update(1)
        bar.close()
        n = len(rows["applied"])   # a step that ended the run has no applied torques: drop its partial row
        trim = lambda v: v[:n]  # noqa: E731
        log = ClosedLoopLog(
            period=self.period, plant_dt=self.plant_dt, t=np.array(trim(rows["t"])),
            xs=np.array(trim(rows["xs"])).reshape(-1, self.nx), us=np.array(trim(rows["us"])).reshape(-1, self.nu),
            applied=np.array(rows["applied"]).reshape(-1, self.nu), compute_time=np.array(trim(rows["compute"])),
            solve_time=np.array(trim(rows["solve"])), iterations=np.array(trim(rows["iters"]), dtype=int),
            statuses=trim(rows["status"]), latency=np.array(trim(rows["latency"])),
            missed=np.array(trim(rows["missed"]), dtype=bool), saturated=np.array(rows["saturated"]),
            forces={k: np.array(trim(v)).reshape(-1, 3) for k, v in forces.items()},
            status=status, message=message, end_time=n_done * self.plant_dt,
            end_state=x if status == "simulator" else plant.state(),
            info={k: np.array(trim(v)) for k, v in info.items()})
        return log
