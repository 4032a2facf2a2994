"""Constrained OCPs declared twice — for mim-solvers' CSQP (on Crocoddyl's models) and for crocas — the oracle of
``ocp.SolverCSQP``: mim-solvers' ``examples/ur5.py`` problem (T = 40, dt = 0.05, the end effector kept in the box
[-1, -1, -1]–[1, 0.4, 0.4] from node 1 on, the terminal node included) and the same with a torque box on every
running node (node 0 included)."""

from __future__ import annotations

import crocoddyl  # noqa: F401 (loads the Boost libraries mim_solvers links against: import it first)
import mim_solvers
import numpy as np

from crocas import models, ocp

EE_LB, EE_UB = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 0.4, 0.4])
TARGET = np.array([0.4, 0.4, 0.4])
#: The torque box of the ``torque_limit`` variant (N·m; binds on the shoulder joints while reaching).
TAU = 15.0


def mim_ur5(T: int = 40, dt: float = 5e-2, torque_limit: bool = False) -> crocoddyl.ShootingProblem:
    """mim-solvers' ``examples/ur5.py`` problem as it writes it (one thread)."""
    robot = models.load("ur5")
    state = crocoddyl.StateMultibody(robot.model)
    act = crocoddyl.ActuationModelFull(state)
    fid = robot.model.getFrameId("tool0")
    x0 = np.zeros(state.nx)
    runs = []
    for t in range(T + 1):
        c = crocoddyl.CostModelSum(state)
        c.addCost("stateReg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, x0)), 1e-1)
        c.addCost("ctrlRegGrav", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControlGrav(state)), 1e-4)
        reach = crocoddyl.ResidualModelFrameTranslation(state, fid, TARGET)
        c.addCost("translation", crocoddyl.CostModelResidual(state, reach), 4.0 if t != T else 40.0)
        cons = crocoddyl.ConstraintModelManager(state, act.nu)
        if t != 0:
            ee = crocoddyl.ResidualModelFrameTranslation(state, fid, np.zeros(3))
            cons.addConstraint("ee_bound", crocoddyl.ConstraintModelResidual(state, ee, EE_LB, EE_UB))
        if torque_limit and t != T:
            u = crocoddyl.ResidualModelControl(state, act.nu)
            cons.addConstraint("torque", crocoddyl.ConstraintModelResidual(state, u, -TAU * np.ones(act.nu), TAU * np.ones(act.nu)))
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, c, cons)
        runs.append(crocoddyl.IntegratedActionModelEuler(dam, dt))
    problem = crocoddyl.ShootingProblem(x0, runs[:-1], runs[-1])
    problem.nthreads = 1
    return problem


def crocas_ur5(T: int = 40, dt: float = 5e-2, torque_limit: bool = False) -> ocp.ShootingProblem:
    """The same OCP in crocas: the box as path constraints of nodes 1…T, the torque limit as control boxes."""
    robot = models.load("ur5")
    dyn = models.FreeFwdDynamics(robot)
    x0 = np.zeros(robot.nq + robot.nv)

    def costs(terminal: bool) -> ocp.Costs:
        c = ocp.Costs()
        c.add("stateReg", ocp.StateResidual(dyn.state, x0), 1e-1)
        c.add("ctrlRegGrav", models.ControlGravity(robot), 1e-4)   # at the terminal node (u = 0): -g(q), as Crocoddyl's
        c.add("translation", models.FrameTranslation(robot, "tool0", TARGET), 40.0 if terminal else 4.0)
        return c

    box = ocp.Constraints().add("ee_bound", models.FrameTranslation(robot, "tool0", np.zeros(3)), EE_LB, EE_UB)
    u_bounds = (-TAU * np.ones(robot.nv), TAU * np.ones(robot.nv)) if torque_limit else None
    kw = dict(dt=dt, integrator="semi_implicit_euler", u_bounds=u_bounds)
    first = ocp.IntegratedActionModel(dyn, costs(False), name="ur5_csqp_first", **kw)
    run = ocp.IntegratedActionModel(dyn, costs(False), constraints=box, name="ur5_csqp", **kw)
    term = ocp.IntegratedActionModel(dyn, costs(True), dt=0.0, constraints=box, name="ur5_csqp_terminal")
    return ocp.ShootingProblem(x0, [first] + [run] * (T - 1), term)


def mim_solve(problem: crocoddyl.ShootingProblem, maxiter: int, **options) -> mim_solvers.SolverCSQP:
    """mim-solvers' CSQP from ``(x0, …, x0), (0, …, 0)`` with ``options`` (its attribute names)."""
    s = mim_solvers.SolverCSQP(problem)
    for k, v in options.items():
        setattr(s, k, v)
    nu = problem.runningModels[0].nu
    s.solve([problem.x0] * (problem.T + 1), [np.zeros(nu)] * problem.T, maxiter)
    return s


# ---- mim-solvers' examples/solo12.py: a CoM circle with the exact friction cone on the four feet ----------------
SOLO_FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
SOLO_Q0 = np.array([0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 1.0] + 2 * [0.0, 0.8, -1.6] + 2 * [0.0, -0.8, 1.6])
MU = 0.8
#: mim-solvers' settings of its Solo12 example (attribute names of mim_solvers.SolverCSQP)
SOLO_OPTIONS = dict(max_qp_iters=1000, use_filter_line_search=False, termination_tolerance=1e-4, mu_dynamic=-1.0,
                    lag_mul_inf_norm_coef=10.0, eps_abs=1e-6, eps_rel=1e-6)


def solo_com_targets(N: int, dt: float) -> np.ndarray:
    """The CoM reference of every node (N + 1, 3): a circle of 6.5 cm at 0.2 Hz around the feet's centre."""
    import pinocchio as pin

    r = models.load("solo12")
    data = r.model.createData()
    pin.forwardKinematics(r.model, data, SOLO_Q0)
    pin.updateFramePlacements(r.model, data)
    feet = [data.oMf[r.model.getFrameId(f)].translation for f in SOLO_FEET]
    ref = sum(feet) / 4
    ref[2] = pin.centerOfMass(r.model, data, SOLO_Q0)[2].item()
    w, t = 2 * np.pi * 0.2, dt * np.arange(N + 1)
    return ref + 0.065 * np.stack([np.sin(w * t), np.cos(w * t) - 1, 0 * t], axis=1)


def _solo_weights(nv: int) -> np.ndarray:
    return np.array([0.0] * 3 + [500.0] * 3 + [0.01] * (nv - 6) + [10.0] * 6 + [1.0] * (nv - 6))


class _MimFrictionCone(crocoddyl.ResidualModelAbstract):
    """mim-solvers' ``utils_solo12.ResidualFrictionCone``: ``μ F_z − ‖F_t‖`` of a contact's force."""

    def __init__(self, state, contact_name, mu, nu):
        crocoddyl.ResidualModelAbstract.__init__(self, state, 1, nu, True, True, True)
        self.mu, self.contact_name = mu, contact_name

    def calc(self, data, x, u=None):
        F = data.shared.contacts.contacts[self.contact_name].f.vector[:3]
        data.r[0] = self.mu * F[2] - np.sqrt(F[0] ** 2 + F[1] ** 2)

    def calcDiff(self, data, x, u=None):
        c = data.shared.contacts.contacts[self.contact_name]
        F = c.f.vector[:3]
        n = np.sqrt(F[0] ** 2 + F[1] ** 2)
        dcone = np.array([[-F[0] / n, -F[1] / n, self.mu]])
        data.Rx[:] = dcone @ c.df_dx[:3]
        data.Ru[:] = dcone @ c.df_du[:3]


def mim_solo12(N: int = 40, dt: float = 0.02, mu: float = MU) -> crocoddyl.ShootingProblem:
    """mim-solvers' ``examples/solo12.py`` problem (its ``N_ocp`` = 250 there), one thread."""
    import pinocchio as pin

    r = models.load("solo12")
    m = r.model
    state = crocoddyl.StateMultibody(m)
    act = crocoddyl.ActuationModelFloatingBase(state)
    nu = act.nu
    x0 = np.concatenate([SOLO_Q0, np.zeros(m.nv)])
    com = solo_com_targets(N, dt)
    runs = []
    for t in range(N + 1):
        cm = crocoddyl.ContactModelMultiple(state, nu)
        for f in SOLO_FEET:
            cm.addContact(f + "_contact", crocoddyl.ContactModel3D(state, m.getFrameId(f), np.zeros(3), pin.LOCAL_WORLD_ALIGNED,
                                                                    nu, np.zeros(2)))
        c = crocoddyl.CostModelSum(state, nu)
        xreg = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(_solo_weights(m.nv) ** 2),
                                           crocoddyl.ResidualModelState(state, x0, nu))
        c.addCost("stateReg", xreg, 1e-1 * dt if t == N else 1e-1)
        if t != N:
            c.addCost("ctrlReg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), 1e-3)
        c.addCost("comTrack", crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(np.ones(3)),
                                                          crocoddyl.ResidualModelCoMPosition(state, com[t], nu)), 1e5)
        cons = crocoddyl.ConstraintModelManager(state, nu)
        if t != N:
            for f in SOLO_FEET:
                res = _MimFrictionCone(state, f + "_contact", mu, nu)
                cons.addConstraint(f + "_friction", crocoddyl.ConstraintModelResidual(state, res, np.array([0.0]), np.array([np.inf])))
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, cm, c, cons, 0.0, True)
        runs.append(crocoddyl.IntegratedActionModelEuler(dam, dt))
    problem = crocoddyl.ShootingProblem(x0, runs[:-1], runs[-1])
    problem.nthreads = 1
    return problem


def crocas_solo12(N: int = 40, dt: float = 0.02, mu: float = MU) -> ocp.ShootingProblem:
    """The same OCP in crocas: one running model (the CoM reference a per-node run-time parameter), the cone margin
    ``μ F_z − ‖F_t‖ ≥ 0`` of each foot a path constraint (``models.ContactFrictionConeMargin``)."""
    r = models.load("solo12")
    contacts = [models.Contact3D(r, f, "local_world_aligned", (0.0, 0.0)) for f in SOLO_FEET]
    dyn = models.ContactFwdDynamics(r, contacts)
    x0 = np.concatenate([SOLO_Q0, np.zeros(r.nv)])
    com = solo_com_targets(N, dt)

    def costs(terminal: bool) -> ocp.Costs:
        c = ocp.Costs()
        c.add("stateReg", ocp.StateResidual(dyn.state, x0), 1e-1 * dt if terminal else 1e-1,
              activation=ocp.WeightedQuadratic(_solo_weights(r.nv) ** 2))
        if not terminal:
            c.add("ctrlReg", ocp.ControlResidual(dyn.nu), 1e-3)
        c.add("comTrack", models.CoMPosition(r, com[0]), 1e5)
        return c

    cones = ocp.Constraints()
    for f in SOLO_FEET:
        cones.add(f + "_friction", models.ContactFrictionConeMargin(dyn, f, mu), 0.0, np.inf)
    run = ocp.IntegratedActionModel(dyn, costs(False), dt=dt, integrator="semi_implicit_euler", constraints=cones,
                                    name="solo12_csqp")
    term = ocp.IntegratedActionModel(dyn, costs(True), dt=0.0, name="solo12_csqp_terminal")
    problem = ocp.ShootingProblem(x0, [run] * N, term)
    problem.set_parameter("comTrack.target", com)
    return problem


def solo12_warm_start(problem: ocp.ShootingProblem) -> tuple[list, list]:
    """mim-solvers' warm start: ``x0`` everywhere, the quasi-static controls at ``x0``."""
    x0 = problem.x0
    u = problem.running_models[0].quasi_static(x0, problem.node_parameters(0))
    return [x0.copy() for _ in range(problem.T + 1)], [np.array(u) for _ in range(problem.T)]


# ---- Crocoddyl's quadrotor_ubound.py as a constrained OCP: hector, thrust 0.1 ≤ u ≤ 5 as constraint rows ----------
THRUST = (0.1, 5.0)


def _hector_thrusters():
    d_cog, cf, cm = 0.1525, 6.6e-5, 1e-6
    return [(d_cog, 0, 0, "ccw"), (0, d_cog, 0, "cw"), (-d_cog, 0, 0, "ccw"), (0, -d_cog, 0, "cw")], cm / cf


def mim_quadrotor(T: int = 200, dt: float = 3e-2) -> crocoddyl.ShootingProblem:
    """Crocoddyl's ``quadrotor_ubound.py`` costs and dynamics with the thrust box as mim-solvers' constraint rows."""
    import pinocchio as pin

    r = models.load("hector")
    state = crocoddyl.StateMultibody(r.model)
    poses, ratio = _hector_thrusters()
    kind = {"ccw": crocoddyl.ThrusterType.CCW, "cw": crocoddyl.ThrusterType.CW}
    act = crocoddyl.ActuationModelFloatingBaseThrusters(
        state, [crocoddyl.Thruster(pin.SE3(np.eye(3), np.array(p[:3], float)), ratio, kind[p[3]]) for p in poses])
    nu = act.nu
    xres = crocoddyl.ResidualModelState(state, state.zero(), nu)
    xreg = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(np.array([0.1] * 3 + [1000.0] * 3 + [1000.0] * r.nv)), xres)
    goal = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelFramePlacement(
        state, r.model.getFrameId("base_link"), pin.SE3(np.eye(3), np.array([1.0, 0.0, 1.0])), nu))
    running = crocoddyl.CostModelSum(state, nu)
    running.addCost("xReg", xreg, 1e-6)
    running.addCost("uReg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), 1e-6)
    running.addCost("trackPose", goal, 1e-2)
    terminal = crocoddyl.CostModelSum(state, nu)
    terminal.addCost("goalPose", goal, 3.0)
    cons = crocoddyl.ConstraintModelManager(state, nu)
    cons.addConstraint("thrust", crocoddyl.ConstraintModelResidual(state, crocoddyl.ResidualModelControl(state, nu),
                                                                   np.full(nu, THRUST[0]), np.full(nu, THRUST[1])))
    run = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, running, cons), dt)
    term = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, terminal), dt)
    problem = crocoddyl.ShootingProblem(np.concatenate([r.q0, np.zeros(r.nv)]), [run] * T, term)
    problem.nthreads = 1
    return problem


def crocas_quadrotor(T: int = 200, dt: float = 3e-2, thrust: tuple | None = THRUST, inverse: bool = False) -> ocp.ShootingProblem:
    """The same in crocas: the thrust box (``thrust``; None: none, Crocoddyl's ``quadrotor_fwddyn.py``) as the running
    nodes' control bounds (rows of the QP). ``inverse``: ``quadrotor_invdyn.py`` — inverse dynamics (the control is
    the acceleration, the unactuated base forces an equality) and the thrusts' ``JointEffort`` as the control cost."""
    r = models.load("hector")
    poses, ratio = _hector_thrusters()
    thrusters = [models.Thruster.at((np.eye(3), np.array(p[:3], float)), ratio, p[3]) for p in poses]
    actuation = models.ActuationThrusters(r, thrusters)
    dyn = models.FreeInvDynamics(r, actuation) if inverse else models.FreeFwdDynamics(r, actuation=actuation)
    state = dyn.state
    x_act = ocp.WeightedQuadratic(np.array([0.1] * 3 + [1000.0] * 3 + [1000.0] * r.nv))
    goal = models.FramePlacement(r, "base_link", (np.eye(3), np.array([1.0, 0.0, 1.0])))
    running = ocp.Costs().add("xReg", ocp.StateResidual(state, state.zero()), 1e-6, x_act)
    running.add("uReg", models.JointEffort(dyn) if inverse else ocp.ControlResidual(dyn.nu), 1e-6).add("trackPose", goal, 1e-2)
    terminal = ocp.Costs().add("goalPose", goal, 3.0)
    box = None if thrust is None else (np.full(dyn.nu, thrust[0]), np.full(dyn.nu, thrust[1]))
    run = ocp.IntegratedActionModel(dyn, running, dt=dt, integrator="semi_implicit_euler", u_bounds=box, name="hector_csqp")
    term = ocp.IntegratedActionModel(dyn, terminal, dt=dt, name="hector_csqp_terminal")
    return ocp.ShootingProblem(np.concatenate([r.q0, np.zeros(r.nv)]), [run] * T, term)
