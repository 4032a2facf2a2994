r"""Gait builders: multi-phase legged-locomotion OCPs (the problems Crocoddyl's
``utils/quadruped.py`` and ``utils/biped.py`` build, declared through crocas).

A gait is a sequence of phases; each node is one of

- a **support node**: :class:`~crocas.models.ContactFwdDynamics` with the feet on the ground as contacts
  (Baumgarte ``Kd`` = 50, forces in the world's axes), costs: state regularisation, control
  regularisation, state bounds (quadratic barrier), one friction (3D feet) or wrench (6D feet) cone per
  contact and, while a foot swings, the swing foot's and the centre of mass's tracking;
- a **touch-down node** (:class:`~crocas.models.ImpulseActionModel`, nu = 0) on the landing feet.

With ``inverse=True`` the support nodes are :class:`~crocas.models.ContactInvDynamics` instead (Crocoddyl's
``fwddyn=False``): the control is the acceleration and the support feet's forces (in the feet's name order, as
Crocoddyl's ``ContactModelMultiple``), the torques and the contacts' accelerations are equality constraints
(``ocp.SolverIntro``), and the control regularisation costs the joint torques (``JointEffort(dynamics)``).

Nodes of the same structure (same feet in contact, same tracked quantities) share one action model:
the tracked targets are run-time parameters (``"comTrack.target"``, ``"<foot>_footTrack.target"``) set per
node on the problem, so a whole gait compiles a handful of node kernels, whatever its length.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pinocchio as pin

from ... import ocp
from ...ocp.validation import as_vector, integer, positive
from ...ocp.integrators import INTEGRATORS
from ...ocp.parameters import unstacked
from ..multibody.cones import FrictionCone, WrenchCone
from ..multibody.contacts import Contact3D, Contact6D, ContactFwdDynamics, ForceSource
from ..multibody.dynamics import FreeFwdDynamics
from ..multibody.inverse_dynamics import ContactInvDynamics
from ..multibody.impulses import Impulse3D, Impulse6D, ImpulseActionModel, ImpulseDynamics
from ..multibody.residuals import CoMPosition, ContactFrictionCone, ContactWrenchCone, FramePlacement, FrameTranslation, JointEffort
from ..multibody.robot import Robot


#: Weights of the CoM tracking, the contact cones and the swing feet's tracking (Crocoddyl's gaits).
COM_WEIGHT, CONE_WEIGHT, SWING_WEIGHT = 1e6, 1e1, 1e6


def standing_state(robot: Robot, x_default=None) -> np.ndarray:
    """``x_default`` checked (nx,), or by default the robot's ``"standing"`` configuration (else ``q0``) at rest."""
    m = robot.model
    if x_default is None:
        q = m.referenceConfigurations["standing"] if "standing" in m.referenceConfigurations else robot.q0
        x_default = np.concatenate([q, np.zeros(m.nv)])
    return as_vector(x_default, "x_default", size=m.nq + m.nv)


def feet_and_com(robot: Robot, data, feet: Sequence[str], x: np.ndarray) -> tuple[dict, np.ndarray]:
    """``({foot: position (3,)}, centre of mass (3,))`` in the world at the configuration of the state ``x``
    (Pinocchio on ``data``, one of ``robot.model``'s)."""
    m = robot.model
    q = x[: m.nq]
    pin.framesForwardKinematics(m, data, q)
    return {f: data.oMf[m.getFrameId(f)].translation.copy() for f in feet}, pin.centerOfMass(m, data, q).copy()


@dataclass
class Gait:
    """A built gait: the ``problem`` and, per running node, the feet in contact (``supports``; at a
    touch-down node, the landing feet) and whether the node is a touch-down (``impulses``)."""

    problem: ocp.ShootingProblem
    supports: list[tuple[str, ...]]
    impulses: list[bool]

    def forces(self, t: int, x: np.ndarray, u: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The contact forces ``{foot: λ}`` (impulses at a touch-down) of the feet in contact at running
        node ``t``, at ``(x, u)`` and the node's parameters (which of a shared model's contacts are on)."""
        t = integer(t, "t")
        if not 0 <= t < self.problem.T:
            raise ValueError(f"t: expected a running node in [0, {self.problem.T}), got {t}")
        m = self.problem.running_models[t]
        dyn = m.differential.dynamics if isinstance(m, ocp.IntegratedActionModel) else m.dynamics
        if not isinstance(dyn, ForceSource):
            return {}
        values = unstacked(m.parameters, self.problem.node_parameters(t))
        lam = dyn.forces(x, u if m.nu else None, values=values)
        return {f: lam[f] for f in self.supports[t]}


@dataclass
class _Node:
    """One node of a gait plan: which model structure, and its tracked targets."""

    kind: str                                    # "support" or "impulse"
    feet: tuple[str, ...]                        # contacts (support) or landing feet (impulse)
    com: np.ndarray | None = None                # CoM target
    swing: dict = field(default_factory=dict)    # foot -> target translation (or SE3 for 6D feet)


class _GaitBuilder:
    """What the quadruped and biped builders share: the node models (one per structure), the state
    costs, and assembling a plan of nodes into a problem with per-node targets."""

    six_d: bool
    #: weight of a landing foot's tracking at its touch-down node; whether support nodes bound the state
    impulse_foot_weight: float = 1e7
    state_bounds: bool = True

    def __init__(self, robot: Robot, feet: Sequence[str], mu: float, surface, x_default, integrator: str,
                 torque_limits: bool = False, merge_phases: bool = True, inverse: bool = False):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        if not robot.has_free_flyer:
            raise ValueError(f"robot: a gait needs a floating base, robot {robot.name!r} has none")
        self.robot, self.feet = robot, tuple(feet)
        for f in self.feet:
            robot.frame_id(f)
        self.mu = positive(mu, "mu")
        self.surface = np.asarray(surface, dtype=float)
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: expected one of {sorted(INTEGRATORS)} ('semi_implicit_euler' is Crocoddyl's "
                             f"Euler), got {integrator!r}")
        self.integrator = integrator
        if not isinstance(torque_limits, (bool, np.bool_)):
            raise ValueError(f"torque_limits: expected True or False, got {torque_limits!r}")
        self.torque_limits = bool(torque_limits)
        if not isinstance(merge_phases, (bool, np.bool_)):
            raise ValueError(f"merge_phases: expected True or False, got {merge_phases!r}")
        self.merge_phases = bool(merge_phases)
        if not isinstance(inverse, (bool, np.bool_)):
            raise ValueError(f"inverse: expected True or False, got {inverse!r}")
        if inverse and torque_limits:
            raise ValueError("torque_limits: under inverse dynamics (inverse=True) the torques are not the controls, "
                             "so a control box cannot bound them; expected torque_limits=False")
        self.inverse = bool(inverse)
        self.x_default = standing_state(robot, x_default)
        self._data = robot.model.createData()
        self._models: dict = {}
        self.first_step = True

    # ---- geometry of the current state ------------------------------------------------------------------
    def _feet_and_com(self, x0: np.ndarray) -> tuple[dict, np.ndarray]:
        """The feet positions ``{foot: p}`` and the centre of mass at the configuration of ``x0``."""
        return feet_and_com(self.robot, self._data, self.feet, as_vector(x0, "x0", size=self.robot.nq + self.robot.nv))

    # ---- node models (one per structure) ----------------------------------------------------------------
    def _state_weights(self) -> np.ndarray:
        nv = self.robot.nv
        return np.array([0.0] * 3 + [500.0] * 3 + [0.01] * (nv - 6) + [10.0] * 6 + [1.0] * (nv - 6))

    def _impulse_state_weights(self) -> np.ndarray:
        nv = self.robot.nv
        return np.array([1.0] * 6 + [10.0] * (nv - 6) + [10.0] * nv)

    def _state_costs(self, costs: ocp.Costs, state) -> None:
        costs.add("stateReg", ocp.StateResidual(state, self.x_default), 1e1,
                  activation=ocp.WeightedQuadratic(self._state_weights() ** 2))
        if self.state_bounds:
            lb, ub = state.limits()
            costs.add("stateBounds", ocp.StateResidual(state, state.zero()), 1e3, activation=ocp.QuadraticBarrier(lb, ub))

    def _contact(self, foot: str):
        return Contact3D(self.robot, foot, "local_world_aligned", (0.0, 50.0))

    def _cone_cost(self, costs: ocp.Costs, dyn, foot: str, weight) -> None:
        raise NotImplementedError

    @staticmethod
    def _weight(name: str, value: float, switched: bool):
        """A cost weight: ``value``, or the run-time parameter ``<name>.weight`` of that default when the
        term is on at some of the model's nodes only (0 where it is off)."""
        return ocp.Parameter(f"{name}.weight", 1, value) if switched else value

    def _swing_residual(self, foot: str):
        return FrameTranslation(self.robot, foot, np.zeros(3))

    def _support_model(self, dt: float, feet: tuple, com: bool | None, swing: tuple, terminal: bool = False,
                       switched: bool = False):
        """The node model of a support phase on ``feet`` with the ``swing`` feet tracked; ``com``: the CoM
        tracked (True), not (False), or at some of the nodes of this structure only (None: its weight
        is the run-time parameter ``comTrack.weight``, 0 where it is not tracked — one model, one compiled
        kernel, for both kinds of node). ``switched``: the contacts are switchable (``<foot>.active``) and
        the cones' and swing feet's weights parameters, for phases on subsets of ``feet`` (see ``_problem``)."""
        key = ("terminal" if terminal else "support", dt, feet, com, swing, switched)
        if key in self._models:
            return self._models[key]
        costs = ocp.Costs()
        if terminal:   # what Crocoddyl's calc(x) of the last node counts: the terms that need no control
            dyn = FreeFwdDynamics(self.robot, actuation="floating_base")
        elif self.inverse:   # one model per set of feet (no switching): the forces in the feet's name order
            dyn = ContactInvDynamics(self.robot, [self._contact(f) for f in sorted(feet)], actuation="floating_base")
        else:
            dyn = ContactFwdDynamics(self.robot, [self._contact(f) for f in feet], actuation="floating_base",
                                     switchable=switched)
        if com is not False:
            costs.add("comTrack", CoMPosition(self.robot, np.zeros(3)), self._weight("comTrack", COM_WEIGHT, not com))
        if not terminal:
            for f in feet:
                self._cone_cost(costs, dyn, f, self._weight(f"{f}_{self.cone_name}", CONE_WEIGHT, switched))
        for f in swing:
            costs.add(f"{f}_footTrack", self._swing_residual(f), self._weight(f"{f}_footTrack", SWING_WEIGHT, switched))
        self._state_costs(costs, dyn.state)
        if not terminal:
            costs.add("ctrlReg", JointEffort(dyn) if self.inverse else ocp.ControlResidual(dyn.nu), 1e-1)
        model = ocp.IntegratedActionModel(dyn, costs, dt=0.0 if terminal else dt, integrator=self.integrator,
                                          name=f"{'terminal' if terminal else 'support'}_{len(feet)}",
                                          u_bounds=self._u_bounds() if self.torque_limits and not terminal else None)
        self._models[key] = model
        return model

    def _u_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``±effortLimit`` of the actuated joints (the last ``nv − 6`` entries), read when the node
        model is first built — Crocoddyl's contact dynamics' ``u_lb``/``u_ub``."""
        lim = np.asarray(self.robot.model.effortLimit, dtype=float)[6:].copy()
        if np.any(~(lim > 0)):
            raise ValueError(f"torque_limits: robot {self.robot.name!r} has non-positive effortLimit entries "
                             f"{lim[~(lim > 0)].tolist()} on its actuated joints")
        return -lim, lim

    def _impulse_model(self, feet: tuple, swing: tuple, switched: bool = False):
        key = ("impulse", feet, swing, switched)
        if key in self._models:
            return self._models[key]
        kind = Impulse6D if self.six_d else Impulse3D
        dyn = ImpulseDynamics(self.robot, [kind(self.robot, f, "local_world_aligned") for f in feet], r_coeff=0.0, damping=1e-12,
                              switchable=switched)
        costs = ocp.Costs()
        for f in swing:
            costs.add(f"{f}_footTrack", self._swing_residual(f), self._weight(f"{f}_footTrack", self.impulse_foot_weight, switched))
        costs.add("stateReg", ocp.StateResidual(dyn.state, self.x_default), 1e1,
                  activation=ocp.WeightedQuadratic(self._impulse_state_weights() ** 2))
        model = ImpulseActionModel(dyn, costs, name=f"impulse_{len(feet)}")
        self._models[key] = model
        return model

    def _footsteps(self, com_ref, feet_pos: dict, swing: tuple, step_length, step_height, knots) -> list[_Node]:
        """The swing knots of the feet ``swing`` and their touch-down; moves ``com_ref`` and ``feet_pos``."""
        support = tuple(f for f in self.feet if f not in swing)
        share = len(swing) / len(self.feet)
        half = knots / 2
        nodes = []
        for k in range(knots):
            if k < half:
                dz = step_height * k / half
            elif k == half:
                dz = step_height
            else:
                dz = step_height * (1 - float(k - half) / half)
            dp = np.array([step_length * (k + 1) / knots, 0.0, dz])
            targets = {f: feet_pos[f] + dp for f in swing}
            com = np.array([step_length * (k + 1) / knots, 0.0, 0.0]) * share + com_ref
            nodes.append(_Node("support", support, com, targets))
        nodes.append(_Node("impulse", swing, None, dict(targets)))
        com_ref += [step_length * share, 0.0, 0.0]
        for f in swing:
            feet_pos[f] = feet_pos[f] + [step_length, 0.0, 0.0]
        return nodes

    def _start(self, x0):
        feet_pos, com = self._feet_and_com(x0)
        com_ref = sum(feet_pos.values()) / len(feet_pos)
        com_ref[2] = com[2]
        return feet_pos, com_ref

    # ---- assembling a plan ------------------------------------------------------------------------------
    def _hosts(self, plan: list[_Node]) -> dict:
        """``{(kind, feet): feet of the model that runs them}``. With ``merge_phases``, a support phase on
        a subset of another phase's feet with one point contact (3 rows) fewer runs on that phase's model
        with the missing contact switched off (the quadruped walk's 3-foot phases on the 4-foot one:
        +18 % of SX code at those nodes, four kernels fewer to compile), and the touch-downs (a node each)
        share one model over all their landing feet. Without it every structure has its own model."""
        kinds = list(dict.fromkeys((n.kind, n.feet) for n in plan))   # in plan order: the same hosts in every process
        hosts = {k: k[1] for k in kinds}
        if not self.merge_phases:
            return hosts
        rows = lambda feet: len(feet) * (6 if self.six_d else 3)  # noqa: E731
        supports = [f for k, f in kinds if k == "support" and not self.inverse]   # inverse: a model per set of feet
        for kind, feet in kinds:
            if kind == "support":
                bigger = [F for F in supports if set(feet) < set(F) and rows(F) - rows(feet) <= 3]
                if bigger:
                    hosts[(kind, feet)] = min(bigger, key=len)
        touchdowns = [feet for k, feet in kinds if k == "impulse"]
        if len(touchdowns) > 1:
            landing = tuple(f for f in self.feet if any(f in feet for feet in touchdowns))
            for feet in touchdowns:
                hosts[("impulse", feet)] = landing
        return hosts

    def _problem(self, x0, plan: list[_Node], dt: float) -> Gait:
        x0 = np.asarray(x0, dtype=float)
        last = plan[-1]
        runs = plan[:-1]   # the nodes of the running models (the last one is the terminal node)
        hosts = self._hosts(runs)
        groups: dict = {}
        for node in runs:
            groups.setdefault((node.kind, hosts[(node.kind, node.feet)]), []).append(node)
        # a model is switched when its nodes differ in their feet or in the feet they track
        switched = {k: any(n.feet != k[1] for n in nodes) or len({frozenset(n.swing) for n in nodes}) > 1
                    for k, nodes in groups.items()}
        swing = {k: tuple(f for f in self.feet if any(f in n.swing for n in nodes)) for k, nodes in groups.items()}
        tracked = {k: {n.com is not None for n in nodes} for k, nodes in groups.items()}
        key = lambda node: (node.kind, hosts[(node.kind, node.feet)])  # noqa: E731
        com_of = lambda node: None if len(tracked[key(node)]) == 2 else node.com is not None  # noqa: E731
        running = []
        for node in runs:
            k = key(node)
            if node.kind == "impulse":
                running.append(self._impulse_model(k[1], swing[k], switched[k]))
            else:
                running.append(self._support_model(dt, k[1], com_of(node), swing[k], switched=switched[k]))
        if last.kind == "impulse":   # a touch-down as the last node: only its state costs count
            terminal = self._impulse_model(last.feet, tuple(last.swing))
        else:
            terminal = self._support_model(dt, last.feet, last.com is not None, tuple(last.swing), terminal=True)
        problem = ocp.ShootingProblem(x0, running, terminal)
        for t, node in enumerate(plan):
            at = t if t < len(plan) - 1 else -1   # the last plan node is the terminal one
            if node.com is not None:
                problem.set_parameter("comTrack.target", node.com, nodes=at)
            for f, target in node.swing.items():
                self._set_swing_target(problem, f, target, at)
            if at == -1:   # the terminal model: not one of the running ones, nothing switched
                continue
            k = key(node)
            if node.kind == "support" and com_of(node) is None:
                problem.set_parameter("comTrack.weight", COM_WEIGHT if node.com is not None else 0.0, nodes=at)
            if switched[k]:
                for f in k[1] if node.kind == "impulse" or not self.inverse else ():   # inverse supports: no switches
                    problem.set_parameter(f"{f}.active", float(f in node.feet), nodes=at)
                    if node.kind == "support":
                        problem.set_parameter(f"{f}_{self.cone_name}.weight", CONE_WEIGHT * (f in node.feet), nodes=at)
                full = SWING_WEIGHT if node.kind == "support" else self.impulse_foot_weight
                for f in swing[k]:
                    problem.set_parameter(f"{f}_footTrack.weight", full * (f in node.swing), nodes=at)
        supports = [n.feet for n in plan[:-1]]
        return Gait(problem, supports, [n.kind == "impulse" for n in plan[:-1]])

    @property
    def _height_foot(self) -> str:
        """The foot whose height the jump's landing height is measured from (Crocoddyl's ``rfFootPos0``)."""
        raise NotImplementedError

    def _landing_knots(self, ground_knots: int) -> int:
        return ground_knots

    def jumping(self, x0, jump_height: float, jump_length: Sequence[float], dt: float, ground_knots: int,
                flying_knots: int) -> Gait:
        """A jump of ``jump_length`` (3,) with apex ``jump_height`` above the straight line: take-off on
        every foot (``ground_knots``), flight up (CoM tracked) and down (``flying_knots`` each), touch-down on every
        foot, landing (``ground_knots`` nodes for a quadruped, half of them for a biped, as Crocoddyl)."""
        jump_height, dt = float(jump_height), positive(dt, "dt")
        jump = np.asarray(jump_length, dtype=float).reshape(-1)
        if jump.size != 3 or not np.all(np.isfinite(jump)):
            raise ValueError(f"jump_length: expected 3 finite numbers, got {jump_length!r}")
        ground_knots, flying_knots = integer(ground_knots, "ground_knots", 1), integer(flying_knots, "flying_knots", 1)
        feet_pos, com = self._feet_and_com(x0)
        dz = jump[2] - feet_pos[self._height_foot][2]
        for p in feet_pos.values():
            p[2] = 0.0
        com_ref = sum(feet_pos.values()) / len(feet_pos)
        com_ref[2] = com[2]
        plan = [_Node("support", self.feet) for _ in range(ground_knots)]
        up = np.array([jump[0] / 2.0, jump[1] / 2.0, jump[2] / 2.0 + jump_height])
        plan += [_Node("support", (), up * (k + 1) / flying_knots + com_ref) for k in range(flying_knots)]
        plan += [_Node("support", ()) for _ in range(flying_knots)]
        plan.append(_Node("impulse", self.feet, None, {f: feet_pos[f] + jump for f in self.feet}))
        landed = jump.copy()
        landed[2] = dz
        plan += [_Node("support", self.feet, com_ref + landed) for _ in range(self._landing_knots(ground_knots))]
        return self._problem(x0, plan, dt)

    def _set_swing_target(self, problem, foot: str, target, node: int) -> None:
        if self.six_d:   # a placement with the world's orientation
            problem.set_parameter(f"{foot}_footTrack.rotation", np.eye(3), nodes=node)
            problem.set_parameter(f"{foot}_footTrack.translation", np.asarray(target, dtype=float), nodes=node)
        else:
            problem.set_parameter(f"{foot}_footTrack.target", np.asarray(target, dtype=float), nodes=node)


class QuadrupedGaits(_GaitBuilder):
    r"""Walking, trotting, pacing, bounding and jumping OCPs for a quadruped with point feet
    (Crocoddyl's ``SimpleQuadrupedalGaitProblem``; the same nodes, costs and weights).

    ``feet``: the frames of the left-front, right-front, left-hind and right-hind feet. ``mu`` the
    friction coefficient (4-facet outer cone), ``surface`` its rotation; ``x_default`` the posture the
    state regularisation pulls to (default: the robot's ``"standing"`` configuration).
    ``first_step`` (True after construction): the next walk/trot/pace starts with half steps, as in
    Crocoddyl, and is then cleared. ``torque_limits``: bound the contact nodes' joint torques by
    ``±robot.model.effortLimit[6:]`` (as read when a node model is first built), the control box
    Crocoddyl's contact dynamics always carry; only the box solvers (``SolverBoxFDDP``/``SolverBoxDDP``)
    enforce it, so it is off by default (FDDP/DDP would warn that they ignore it). The state bounds
    read ``lowerPositionLimit``/``upperPositionLimit``/``velocityLimit`` the same way. ``inverse``: the support
    nodes under inverse dynamics (see the module docstring; Crocoddyl's ``fwddyn=False``), for ``ocp.SolverIntro``.
    """

    six_d = False
    cone_name = "frictionCone"

    def __init__(self, robot: Robot, feet: Sequence[str], mu: float = 0.7, surface=np.eye(3), x_default=None,
                 integrator: str = "semi_implicit_euler", torque_limits: bool = False, merge_phases: bool = True,
                 inverse: bool = False):
        if isinstance(feet, str) or len(feet) != 4:
            raise ValueError(f"feet: expected the four feet (lf, rf, lh, rh), got {feet!r}")
        super().__init__(robot, feet, mu, surface, x_default, integrator, torque_limits, merge_phases, inverse)
        self.lf, self.rf, self.lh, self.rh = self.feet

    @property
    def _height_foot(self) -> str:
        return self.rf

    def _cone_cost(self, costs, dyn, foot, weight):
        cone = FrictionCone(self.surface, self.mu, 4, False)
        costs.add(f"{foot}_frictionCone", ContactFrictionCone(dyn, foot, cone), weight,
                  activation=ocp.QuadraticBarrier(cone.lb, cone.ub))

    def _two_phase(self, x0, first: tuple, second: tuple, step_length, step_height, dt, step_knots, support_knots,
                   half_first: bool) -> Gait:
        step_length = float(step_length)
        step_height = float(step_height)
        dt = positive(dt, "dt")
        step_knots, support_knots = integer(step_knots, "step_knots", 2), integer(support_knots, "support_knots", 1)
        feet_pos, com_ref = self._start(x0)
        double = [_Node("support", self.feet) for _ in range(support_knots)]
        plan = list(double)
        for i, swing in enumerate(first):
            length = 0.5 * step_length if (half_first and self.first_step) else step_length
            plan += self._footsteps(com_ref, feet_pos, swing, length, step_height, step_knots)
        if half_first:
            self.first_step = False
        plan += list(double)
        for swing in second:
            plan += self._footsteps(com_ref, feet_pos, swing, step_length, step_height, step_knots)
        plan.append(_Node("support", self.feet))
        return self._problem(x0, plan, dt)

    def walking(self, x0, step_length: float, step_height: float, dt: float, step_knots: int, support_knots: int) -> Gait:
        """One gait cycle of walking: right-hind, right-front, (support), left-hind, left-front steps."""
        return self._two_phase(x0, ((self.rh,), (self.rf,)), ((self.lh,), (self.lf,)), step_length, step_height, dt,
                               step_knots, support_knots, half_first=True)

    def trotting(self, x0, step_length: float, step_height: float, dt: float, step_knots: int, support_knots: int) -> Gait:
        """One trotting cycle: the right-front + left-hind pair, then the left-front + right-hind pair."""
        return self._two_phase(x0, ((self.rf, self.lh),), ((self.lf, self.rh),), step_length, step_height, dt,
                               step_knots, support_knots, half_first=True)

    def pacing(self, x0, step_length: float, step_height: float, dt: float, step_knots: int, support_knots: int) -> Gait:
        """One pacing cycle: both right feet, then both left feet."""
        return self._two_phase(x0, ((self.rf, self.rh),), ((self.lf, self.lh),), step_length, step_height, dt,
                               step_knots, support_knots, half_first=True)

    def bounding(self, x0, step_length: float, step_height: float, dt: float, step_knots: int, support_knots: int) -> Gait:
        """One bounding cycle: both front feet, then both hind feet (full steps from the start)."""
        return self._two_phase(x0, ((self.lf, self.rf),), ((self.lh, self.rh),), step_length, step_height, dt,
                               step_knots, support_knots, half_first=False)

class BipedGaits(_GaitBuilder):
    r"""Walking and jumping OCPs for a biped with flat (6D) feet (Crocoddyl's ``SimpleBipedGaitProblem``: 6D contacts
    with ``Kd`` = 30, a wrench cone per foot on a 0.1 × 0.05 m sole, swing feet tracked as placements,
    no state bounds; the same weights).

    ``right_foot`` / ``left_foot``: the sole frames; ``x_default`` defaults to the ``"half_sitting"``
    configuration. ``first_step``, ``torque_limits`` and ``inverse`` as for :class:`QuadrupedGaits`.
    """

    six_d = True
    cone_name = "wrenchCone"
    impulse_foot_weight = 1e8
    state_bounds = False

    def __init__(self, robot: Robot, right_foot: str, left_foot: str, mu: float = 0.7, surface=np.eye(3),
                 sole: Sequence[float] = (0.1, 0.05), x_default=None, integrator: str = "semi_implicit_euler",
                 torque_limits: bool = False, merge_phases: bool = True, inverse: bool = False):
        if x_default is None and isinstance(robot, Robot) and "half_sitting" in robot.model.referenceConfigurations:
            x_default = np.concatenate([robot.model.referenceConfigurations["half_sitting"], np.zeros(robot.nv)])
        super().__init__(robot, (right_foot, left_foot), mu, surface, x_default, integrator, torque_limits, merge_phases,
                         inverse)
        self.right, self.left = self.feet
        self.sole = as_vector(sole, "sole", size=2)

    @property
    def _height_foot(self) -> str:
        return self.right

    def _landing_knots(self, ground_knots: int) -> int:
        return int(ground_knots / 2)

    def _contact(self, foot):
        return Contact6D(self.robot, foot, "local_world_aligned", (0.0, 30.0))

    def _cone_cost(self, costs, dyn, foot, weight):
        cone = WrenchCone(self.surface, self.mu, self.sole)
        costs.add(f"{foot}_wrenchCone", ContactWrenchCone(dyn, foot, cone), weight,
                  activation=ocp.QuadraticBarrier(cone.lb, cone.ub))

    def _swing_residual(self, foot):
        return FramePlacement(self.robot, foot, (np.eye(3), np.zeros(3)))

    def _state_weights(self) -> np.ndarray:
        nv = self.robot.nv
        return np.array([0.0] * 3 + [500.0] * 3 + [0.01] * (nv - 6) + [10.0] * nv)

    def _impulse_state_weights(self) -> np.ndarray:
        nv = self.robot.nv
        return np.array([1.0] * 6 + [0.1] * (nv - 6) + [10.0] * nv)

    def walking(self, x0, step_length: float, step_height: float, dt: float, step_knots: int, support_knots: int) -> Gait:
        """Two steps: double support, the right foot (a half step the first time), double support, the
        left foot; the last node is the left foot's touch-down."""
        dt = positive(dt, "dt")
        step_length, step_height = float(step_length), float(step_height)
        step_knots, support_knots = integer(step_knots, "step_knots", 2), integer(support_knots, "support_knots", 1)
        feet_pos, com_ref = self._start(x0)
        double = [_Node("support", self.feet) for _ in range(support_knots)]
        first = 0.5 * step_length if self.first_step else step_length
        self.first_step = False
        plan = list(double) + self._footsteps(com_ref, feet_pos, (self.right,), first, step_height, step_knots)
        plan += list(double) + self._footsteps(com_ref, feet_pos, (self.left,), step_length, step_height, step_knots)
        return self._problem(x0, plan, dt)
