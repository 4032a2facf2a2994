"""crocas' integrated models vs Crocoddyl's ``IntegratedActionModelRK`` (RK2/3/4) and
``IntegratedActionModelEuler``, node by node, on a manifold robot (kinova) and a vector one
(talos_arm): xnext, cost and every derivative at random states and controls (Gauss-Newton cost
Hessians through the stages, as Crocoddyl's)."""

from __future__ import annotations

import crocoddyl
import numpy as np
import pinocchio as pin
import pytest

from crocas import models, ocp

SCHEMES = {
    "rk2": lambda dam, dt: crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.two, dt),
    "rk3": lambda dam, dt: crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.three, dt),
    "rk4": lambda dam, dt: crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, dt),
    "semi_implicit_euler": lambda dam, dt: crocoddyl.IntegratedActionModelEuler(dam, dt),
}
FRAMES = {"kinova": "j2s6s200_end_effector", "talos_arm": "gripper_left_fingertip_1_link"}


def pair(name: str, scheme: str, dt: float = 0.05):
    robot = models.load(name)
    xref = np.concatenate([robot.q0, np.zeros(robot.nv)])
    target = np.array([0.3, 0.2, 0.4])
    dyn = models.FreeFwdDynamics(robot)
    costs = ocp.Costs().add("x", ocp.StateResidual(dyn.state, xref), 0.3)
    costs.add("u", ocp.ControlResidual(robot.nv), 1e-2).add("ee", models.FrameTranslation(robot, FRAMES[name], target), 2.0)
    ours = ocp.IntegratedActionModel(dyn, costs, dt=dt, integrator=scheme)

    state = crocoddyl.StateMultibody(robot.model)
    act = crocoddyl.ActuationModelFull(state)
    c = crocoddyl.CostModelSum(state, act.nu)
    c.addCost("x", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, xref, act.nu)), 0.3)
    c.addCost("u", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, act.nu)), 1e-2)
    ee = crocoddyl.ResidualModelFrameTranslation(state, robot.model.getFrameId(FRAMES[name]), target, act.nu)
    c.addCost("ee", crocoddyl.CostModelResidual(state, ee), 2.0)
    theirs = SCHEMES[scheme](crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, c), dt)
    return robot, ours, theirs


def finite_differences(model, data, state, robot, x, u, h=1e-6):
    """Central differences of Crocoddyl's own ``calc`` (xnext, cost) in the tangent space:
    (Fx, Fu, Lx, Lu). The perturbations use Crocoddyl's ``integrate``; the differences of the next
    states use crocas' exact Lie-group ``difference`` — Pinocchio's SO(2) log returns 0 for angles
    below ~1.5e-8, which is the size of these differences."""
    ndx, nu = state.ndx, u.size
    model.calc(data, x, u)
    base = np.array(data.xnext)
    nq = robot.nq

    def diff(x0, x1):
        return np.concatenate([np.asarray(robot.difference(x0[:nq], x1[:nq])).ravel(), x1[nq:] - x0[nq:]])

    Fx, Fu, Lx, Lu = np.zeros((ndx, ndx)), np.zeros((ndx, nu)), np.zeros(ndx), np.zeros(nu)

    def at(xx, uu):
        model.calc(data, xx, uu)
        return diff(base, np.array(data.xnext)), float(data.cost)

    for i in range(ndx):
        e = np.zeros(ndx)
        e[i] = h
        (fp, cp), (fm, cm) = at(state.integrate(x, e), u), at(state.integrate(x, -e), u)
        Fx[:, i], Lx[i] = (fp - fm) / (2 * h), (cp - cm) / (2 * h)
    for i in range(nu):
        e = np.zeros(nu)
        e[i] = h
        (fp, cp), (fm, cm) = at(x, u + e), at(x, u - e)
        Fu[:, i], Lu[i] = (fp - fm) / (2 * h), (cp - cm) / (2 * h)
    return Fx, Fu, Lx, Lu


@pytest.mark.parametrize("scheme", sorted(SCHEMES))
@pytest.mark.parametrize("name", sorted(FRAMES))
def test_integrated_model_matches_crocoddyl(name, scheme):
    """RK2, RK4, Euler: every field to 1e-9. RK3: values to 1e-9, derivatives against finite
    differences of Crocoddyl's own values — Crocoddyl 3.2.1's RK derivative (``rk.hxx``, stage 1:
    ``dkvi_dv = time_step_ / 2 * dki_dqi``) hard-codes the stage coefficient ½ of RK2/RK4, while RK3's
    is ⅓, so its RK3 ``Fx`` is wrong (checked below); crocas' agrees with the finite differences."""
    robot, ours, theirs = pair(name, scheme)
    data = theirs.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = pin.randomConfiguration(robot.model, -np.pi * np.ones(robot.nq), np.pi * np.ones(robot.nq))
        x = np.concatenate([q, rng.uniform(-1, 1, robot.nv)])
        u = rng.uniform(-2, 2, robot.nv)
        theirs.calc(data, x, u)
        theirs.calcDiff(data, x, u)
        d = ours.calc_diff(x, u)
        np.testing.assert_allclose(d.xnext, data.xnext, atol=1e-9)
        assert d.cost == pytest.approx(data.cost, rel=1e-9, abs=1e-12)
        scale = lambda M: max(1.0, float(np.abs(M).max()))  # noqa: E731
        if scheme == "rk3":
            their_Fx = np.array(data.Fx)
            fd = dict(zip(("Fx", "Fu", "Lx", "Lu"), finite_differences(theirs, theirs.createData(), theirs.state, robot, x, u)))
            for key, ref in fd.items():
                np.testing.assert_allclose(getattr(d, key), ref, atol=1e-6 * scale(ref), err_msg=key)
            assert np.abs(their_Fx - fd["Fx"]).max() > 1e-5 * scale(fd["Fx"])   # Crocoddyl's RK3 Fx is off
            continue
        for key in ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
            theirs_val = np.asarray(getattr(data, key))
            np.testing.assert_allclose(getattr(d, key), theirs_val, atol=1e-9 * scale(theirs_val), err_msg=key)
