"""Contact and impulse dynamics, force / cone / centre-of-mass residuals against Crocoddyl 3.2.1's
``DifferentialActionModelContactFwdDynamics``, ``ActionModelImpulseFwdDynamics`` and residuals, at
random states over the whole configuration space, on solo12 and ANYmal (4 × 3D) and Talos legs (2 × 6D)."""

from __future__ import annotations

import crocoddyl
import numpy as np
import pinocchio as pin
import pytest
from oracle import manifold_fd

from crocas import models, ocp
from crocas.ocp.parameters import stacked_default

FEET = {
    "solo12": ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"],
    "anymal": ["LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"],
    "talos_legs": ["left_sole_link", "right_sole_link"],
}
REFS = {"local": pin.LOCAL, "local_world_aligned": pin.LOCAL_WORLD_ALIGNED}
_robots: dict = {}


def robot(name: str) -> models.Robot:
    if name not in _robots:
        _robots[name] = models.load(name)
    return _robots[name]


def random_state(r: models.Robot, rng) -> np.ndarray:
    """A configuration drawn over the whole joint range (base anywhere in a 2 m box) and a random velocity."""
    lo, hi = r.model.lowerPositionLimit.copy(), r.model.upperPositionLimit.copy()
    lo[:3], hi[:3] = -1.0, 1.0
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    q = pin.randomConfiguration(r.model, lo, hi)
    return np.concatenate([q, rng.standard_normal(r.nv)])


def compare(ours, theirs, names, scale_of=None):
    for n in names:
        a, b = np.asarray(getattr(ours, n)), np.asarray(getattr(theirs, n))
        scale = max(1.0, np.abs(b).max())
        np.testing.assert_allclose(a, b, atol=1e-9 * scale, rtol=0, err_msg=n)


def match_node(r, ours, theirs, cd, x, u, p=None):
    """Both DAMs' calc and calcDiff at ``(x, u)`` (crocas' at parameters ``p``): the acceleration, Fx,
    Fu, cost and its derivatives to 1e-9 relative; crocas' node data."""
    theirs.calc(cd, x, u)
    theirs.calcDiff(cd, x, u)
    d = ours.calc_diff(x, u, p=p)
    nv = r.nv
    # crocas' xout is the tangent ẋ = (v, a); Crocoddyl's the acceleration a
    np.testing.assert_array_equal(d.xout[:nv], x[r.nq:])
    np.testing.assert_allclose(d.xout[nv:], cd.xout, atol=1e-9 * max(1.0, np.abs(cd.xout).max()), rtol=0)
    np.testing.assert_allclose(d.Fx[nv:], cd.Fx, atol=1e-9 * max(1.0, np.abs(cd.Fx).max()), rtol=0)
    np.testing.assert_allclose(d.Fu[nv:], cd.Fu, atol=1e-9 * max(1.0, np.abs(cd.Fu).max()), rtol=0)
    np.testing.assert_allclose(d.cost, cd.cost, rtol=1e-9)
    compare(d, cd, ["Lx", "Lu", "Lxx", "Lxu", "Luu"])
    return d


def contact_case(name: str, reference: str, gains, rng, off: str | None = None):
    """The same contact DAM in both libraries: every foot in contact (but ``off``: crocas' contacts
    switchable, Crocoddyl's ``changeContactStatus(off, False)``), costs on every force-dependent residual."""
    r = robot(name)
    m, feet = r.model, FEET[name]
    six = name == "talos_legs"
    xref = [rng.standard_normal(3) for _ in feet]
    Mref = [pin.SE3(pin.exp3(rng.standard_normal(3)), rng.standard_normal(3)) for _ in feet]
    if six:
        contacts = [models.Contact6D(r, f, reference, gains, target=M) for f, M in zip(feet, Mref)]
    else:
        contacts = [models.Contact3D(r, f, reference, gains, target=p) for f, p in zip(feet, xref)]
    dyn = models.ContactFwdDynamics(r, contacts, switchable=off is not None)
    nu = dyn.nu
    cone = models.WrenchCone(np.eye(3), 0.7, (0.2, 0.1), 4, False) if six else models.FrictionCone(np.eye(3), 0.7, 4, False)
    fref = rng.standard_normal(6 if six else 3)
    com_ref = rng.standard_normal(3)
    costs = ocp.Costs()
    costs.add("com", models.CoMPosition(r, com_ref), 1e2)
    costs.add("x_reg", ocp.StateResidual(dyn.state, np.concatenate([r.q0, np.zeros(r.nv)])), 1e-1)
    costs.add("u_reg", ocp.ControlResidual(nu), 1e-2)
    costs.add("force", models.ContactForce(dyn, feet[0], fref), 1e-3)
    cone_residual = models.ContactWrenchCone(dyn, feet[-1], cone) if six else models.ContactFrictionCone(dyn, feet[-1], cone)
    costs.add("cone", cone_residual, 10.0, activation=ocp.QuadraticBarrier(cone.lb, cone.ub))
    # the same residual under a plain quadratic: curved at every state (the barrier is flat inside the
    # cone), so the Gauss-Newton Hessian taken through the force's Jacobians
    # (ocp.intermediates.factored_jacobians) is always part of what is compared
    costs.add("cone_quad", cone_residual, 0.5)
    ours = ocp.DifferentialActionModel(dyn, costs)

    state = crocoddyl.StateMultibody(m)
    act = crocoddyl.ActuationModelFloatingBase(state)
    cm = crocoddyl.ContactModelMultiple(state, nu)
    for i, f in enumerate(feet):
        fid = m.getFrameId(f)
        c = (crocoddyl.ContactModel6D(state, fid, Mref[i], REFS[reference], nu, np.array(gains)) if six else
             crocoddyl.ContactModel3D(state, fid, xref[i], REFS[reference], nu, np.array(gains)))
        cm.addContact(f, c)
    if off is not None:
        cm.changeContactStatus(off, False)
    cs = crocoddyl.CostModelSum(state, nu)
    cs.addCost("com", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelCoMPosition(state, com_ref, nu)), 1e2)
    cs.addCost("x_reg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, np.concatenate([r.q0, np.zeros(r.nv)]), nu)), 1e-1)
    cs.addCost("u_reg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), 1e-2)
    f0 = m.getFrameId(feet[0])
    cs.addCost("force", crocoddyl.CostModelResidual(
        state, crocoddyl.ResidualModelContactForce(state, f0, pin.Force(fref) if six else pin.Force(fref, np.zeros(3)), 6 if six else 3, nu)), 1e-3)
    fl = m.getFrameId(feet[-1])
    if six:
        ccone = crocoddyl.WrenchCone(np.eye(3), 0.7, np.array([0.2, 0.1]), 4, False)
        cres = crocoddyl.ResidualModelContactWrenchCone(state, fl, ccone, nu)
    else:
        ccone = crocoddyl.FrictionCone(np.eye(3), 0.7, 4, False)
        cres = crocoddyl.ResidualModelContactFrictionCone(state, fl, ccone, nu)
    np.testing.assert_allclose(cone.A, ccone.A, atol=1e-15)
    np.testing.assert_array_equal(cone.lb, ccone.lb)
    np.testing.assert_array_equal(cone.ub, ccone.ub)
    cs.addCost("cone", crocoddyl.CostModelResidual(
        state, crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(ccone.lb, ccone.ub)), cres), 10.0)
    cs.addCost("cone_quad", crocoddyl.CostModelResidual(state, cres), 0.5)
    theirs = crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, cm, cs, 0.0, True)
    return r, ours, theirs, feet


CASES = [("solo12", "local_world_aligned", (0.0, 50.0)), ("solo12", "local", (3.0, 7.0)),
         ("anymal", "local_world_aligned", (0.0, 50.0)), ("anymal", "local", (2.0, 0.0)),
         ("talos_legs", "local", (0.0, 0.0)), ("talos_legs", "local_world_aligned", (4.0, 9.0))]


@pytest.mark.parametrize("name,reference,gains", CASES)
def test_contact_dynamics_match_crocoddyl(name, reference, gains):
    rng = np.random.default_rng(abs(hash((name, reference))) % 2**32)
    r, ours, theirs, feet = contact_case(name, reference, gains, rng)
    cd = theirs.createData()
    for _ in range(3):
        x = random_state(r, rng)
        u = rng.standard_normal(ours.nu) * 10
        match_node(r, ours, theirs, cd, x, u)
        # the forces themselves, evaluated from the model's named expressions
        forces = ours.dynamics.forces(x, u)
        for f in feet:
            lam = forces[f]
            want = cd.multibody.contacts.contacts[f].f.vector
            want = want if lam.size == 6 else want[:3]
            np.testing.assert_allclose(lam, want, atol=1e-9 * max(1.0, np.abs(want).max()), rtol=0, err_msg=f)


def with_values(model, **values) -> np.ndarray:
    """``model``'s stacked parameters at their defaults but ``values`` (by parameter name)."""
    return stacked_default(model.parameters, values)


@pytest.mark.parametrize("name,reference,gains,off", [("anymal", "local_world_aligned", (0.0, 50.0), "RF_FOOT"),
                                                      ("solo12", "local", (3.0, 7.0), "FR_FOOT"),
                                                      ("talos_legs", "local_world_aligned", (4.0, 9.0), "left_sole_link")])
def test_switched_off_contacts_match_crocoddyls_inactive_contacts(name, reference, gains, off):
    """A switchable contact set with one contact off (``<contact>.active`` = 0) against Crocoddyl's
    ``changeContactStatus(name, False)``: accelerations, derivatives, costs (a force cost on a foot that
    is off included) and forces (0 for the one that is off); the quasi-static control too."""
    rng = np.random.default_rng(11)
    r, ours, theirs, feet = contact_case(name, reference, gains, rng, off=off)
    p = with_values(ours, **{f"{off}.active": 0.0})
    cd = theirs.createData()
    nv = r.nv
    for _ in range(3):
        x = random_state(r, rng)
        u = rng.standard_normal(ours.nu) * 10
        d = match_node(r, ours, theirs, cd, x, u, p)
        forces = ours.dynamics.forces(x, u, values={f"{off}.active": 0.0})
        assert not np.any(forces[off])
        for f in feet:
            if f != off:
                want = cd.multibody.contacts.contacts[f].f.vector
                want = want if forces[f].size == 6 else want[:3]
                np.testing.assert_allclose(forces[f], want, atol=1e-9 * max(1.0, np.abs(want).max()), rtol=0, err_msg=f)
        # all on: the dynamics of the full set (the switchable model's defaults)
        full = ours.calc_diff(x, u)
        assert np.abs(full.xout - d.xout).max() > 1e-6
    x0 = np.concatenate([r.q0, np.zeros(nv)])
    node = ocp.IntegratedActionModel(ours.dynamics, dt=0.01)
    qs = node.quasi_static(x0, with_values(node, **{f"{off}.active": 0.0}))
    np.testing.assert_allclose(qs, theirs.quasiStatic(theirs.createData(), x0), atol=1e-9)
    with pytest.raises(ValueError, match="switchable: expected True or False"):
        models.ContactFwdDynamics(r, [models.Contact3D(r, feet[0])], switchable="yes")


IMPULSE_CASES = [("anymal", "local_world_aligned", 0.0, None), ("solo12", "local", 0.0, None),
                 ("talos_legs", "local_world_aligned", 0.0, None), ("anymal", "local", 0.3, None),
                 ("anymal", "local_world_aligned", 0.0, "LH_FOOT"), ("talos_legs", "local_world_aligned", 0.0, "right_sole_link")]


@pytest.mark.parametrize("name,reference,r_coeff,off", IMPULSE_CASES)
def test_impulse_dynamics_match_crocoddyl(name, reference, r_coeff, off):
    """Values against Crocoddyl always; derivatives against Crocoddyl for r_coeff = 0 and against central
    differences for r_coeff > 0 (Crocoddyl's calcDiff drops the restitution term: its ∂v⁺/∂x is that of r = 0).
    ``off``: crocas' impulses switchable with that one off, Crocoddyl's ``changeImpulseStatus(off, False)``."""
    rng = np.random.default_rng(7)
    r = robot(name)
    m, feet = r.model, FEET[name]
    six = name == "talos_legs"
    imp = [(models.Impulse6D if six else models.Impulse3D)(r, f, reference) for f in feet]
    dyn = models.ImpulseDynamics(r, imp, r_coeff=r_coeff, damping=1e-12, switchable=off is not None)
    target = rng.standard_normal(3)
    costs = ocp.Costs()
    costs.add("foot", models.FrameTranslation(r, feet[0], target), 1e7)
    costs.add("x_reg", ocp.StateResidual(dyn.state, np.concatenate([r.q0, np.zeros(r.nv)])), 10.0,
              activation=ocp.WeightedQuadratic(np.r_[[1.0] * 6, [10.0] * (r.nv - 6), [10.0] * r.nv] ** 2))
    costs.add("com_jump", models.ImpulseCoM(dyn), 1.0)
    costs.add("impulse", models.ContactForce(dyn, feet[-1]), 1e-2)
    ours = models.ImpulseActionModel(dyn, costs)

    state = crocoddyl.StateMultibody(m)
    im = crocoddyl.ImpulseModelMultiple(state)
    for f in feet:
        fid = m.getFrameId(f)
        im.addImpulse(f, (crocoddyl.ImpulseModel6D if six else crocoddyl.ImpulseModel3D)(state, fid, REFS[reference]))
    values = {}
    if off is not None:
        im.changeImpulseStatus(off, False)
        values = {f"{off}.active": 0.0}
    cs = crocoddyl.CostModelSum(state, 0)
    cs.addCost("foot", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelFrameTranslation(state, m.getFrameId(feet[0]), target, 0)), 1e7)
    w = np.r_[[1.0] * 6, [10.0] * (r.nv - 6), [10.0] * r.nv] ** 2
    cs.addCost("x_reg", crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(w), crocoddyl.ResidualModelState(
        state, np.concatenate([r.q0, np.zeros(r.nv)]), 0)), 10.0)
    cs.addCost("com_jump", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelImpulseCoM(state)), 1.0)
    nc = 6 if six else 3
    cs.addCost("impulse", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelContactForce(
        state, m.getFrameId(feet[-1]), pin.Force.Zero(), nc, 0)), 1e-2)
    theirs = crocoddyl.ActionModelImpulseFwdDynamics(state, im, cs, r_coeff, 1e-12, True)
    cd = theirs.createData()
    for _ in range(3):
        x = random_state(r, rng)
        # impulse nodes are running nodes of DDP: Crocoddyl's calc(x, u) with an empty u (its calc(x)
        # would zero every force residual, as on a terminal node)
        theirs.calc(cd, x, np.zeros(0))
        theirs.calcDiff(cd, x, np.zeros(0))
        d = ours.calc_diff(x, p=with_values(ours, **values))
        np.testing.assert_allclose(d.xnext, cd.xnext, atol=1e-9 * max(1.0, np.abs(cd.xnext).max()), rtol=0)
        np.testing.assert_allclose(d.cost, cd.cost, rtol=1e-9)
        if r_coeff == 0:
            compare(d, cd, ["Fx", "Lx", "Lxx"])
        else:
            Fx, _, Lx = manifold_fd(ours, x, np.zeros(0))
            np.testing.assert_allclose(d.Fx, Fx, atol=1e-5 * max(1.0, np.abs(Fx).max()), rtol=0)
            np.testing.assert_allclose(d.Lx, Lx, atol=1e-5 * max(1.0, np.abs(Lx).max()), rtol=0)
            assert np.abs(d.Fx - np.asarray(cd.Fx)).max() > 1e-3   # the term Crocoddyl leaves out
        forces = dyn.forces(x, values=values)
        for f in feet:
            lam = forces[f]
            want = np.zeros(6) if f == off else cd.multibody.impulses.impulses[f].f.vector
            want = want if six else want[:3]
            np.testing.assert_allclose(lam, want, atol=1e-9 * max(1.0, np.abs(want).max()), rtol=0, err_msg=f)


def test_semi_implicit_euler_contact_node_matches_crocoddyl():
    """The integrated node the gaits use: Crocoddyl's IntegratedActionModelEuler is the semi-implicit
    Euler step on the manifold; its Fx, Fu are in the tangent space."""
    rng = np.random.default_rng(3)
    r, dam, cdam, _ = contact_case("anymal", "local_world_aligned", (0.0, 50.0), rng)
    ours = ocp.IntegratedActionModel(dam, dt=1e-2, integrator="semi_implicit_euler")
    theirs = crocoddyl.IntegratedActionModelEuler(cdam, 1e-2)
    cd = theirs.createData()
    for _ in range(2):
        x, u = random_state(r, rng), rng.standard_normal(ours.nu) * 10
        theirs.calc(cd, x, u)
        theirs.calcDiff(cd, x, u)
        d = ours.calc_diff(x, u)
        np.testing.assert_allclose(d.cost, cd.cost, rtol=1e-9)
        compare(d, cd, ["xnext", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"])


def test_contact_declarations_are_checked():
    r = robot("solo12")
    c = models.Contact3D(r, "FL_FOOT")
    with pytest.raises(ValueError, match="frame: no frame called 'FL_FOT'"):
        models.Contact3D(r, "FL_FOT")
    with pytest.raises(ValueError, match="reference: expected one of"):
        models.Contact3D(r, "FL_FOOT", reference="global")
    with pytest.raises(ValueError, match="gains: expected two finite"):
        models.Contact3D(r, "FL_FOOT", gains=(1.0,))
    with pytest.raises(ValueError, match="contacts: two contacts are called 'FL_FOOT'"):
        models.ContactFwdDynamics(r, [c, models.Contact3D(r, "FL_FOOT")])
    with pytest.raises(ValueError, match="contacts: expected a list"):
        models.ContactFwdDynamics(r, c)
    with pytest.raises(ValueError, match="damping: expected a finite number >= 0"):
        models.ContactFwdDynamics(r, [c], damping=-1)
    with pytest.raises(ValueError, match="impulses: expected Impulse3D / Impulse6D objects, got Contact3D"):
        models.ImpulseDynamics(r, [c])
    dyn = models.ContactFwdDynamics(r, [c])
    with pytest.raises(ValueError, match="contact: .* has no contact called 'FR_FOOT'"):
        models.ContactForce(dyn, "FR_FOOT")
    with pytest.raises(ValueError, match="a friction cone needs a 3D contact"):
        models.ContactFrictionCone(models.ContactFwdDynamics(r, [models.Contact6D(r, "FL_FOOT")]), "FL_FOOT", models.FrictionCone())
    with pytest.raises(ValueError, match="nf: expected an even number"):
        models.FrictionCone(nf=3)
    # a force residual of one dynamics on a node of another would cost the wrong model's forces
    other = models.ContactFwdDynamics(r, [c, models.Contact3D(r, "FR_FOOT")])
    costs = ocp.Costs().add("f", models.ContactForce(other, "FL_FOOT"))
    with pytest.raises(ValueError, match="costs: item 'f' reads the quantities of"):
        ocp.DifferentialActionModel(dyn, costs)


def test_rk4_contact_node_matches_crocoddyl_values_and_finite_differences():
    """RK4 evaluates the contact dynamics at stage points that are expressions of the node's state: the
    closed-form derivatives of the first stage and plain AD through the others must combine exactly.
    Values against Crocoddyl's IntegratedActionModelRK; Fx, Fu, Lx against central differences (Crocoddyl
    3.2.1's RK4 Fx on contact dynamics is itself off by 5e-6 to 3e-5 from them, ours by ~1e-7)."""
    rng = np.random.default_rng(5)
    r, dam, cdam, _ = contact_case("solo12", "local", (3.0, 7.0), rng)
    ours = ocp.IntegratedActionModel(dam, dt=1e-2, integrator="rk4")
    theirs = crocoddyl.IntegratedActionModelRK(cdam, crocoddyl.RKType.four, 1e-2)
    cd = theirs.createData()
    x, u = random_state(r, rng), rng.standard_normal(ours.nu)
    theirs.calc(cd, x, u)
    d = ours.calc_diff(x, u)
    np.testing.assert_allclose(d.cost, cd.cost, rtol=1e-9)
    compare(d, cd, ["xnext"])
    Fx, Fu, Lx = manifold_fd(ours, x, u)
    for name, mine, fd in (("Fx", d.Fx, Fx), ("Fu", d.Fu, Fu), ("Lx", d.Lx, Lx)):
        np.testing.assert_allclose(mine, fd, atol=1e-6 * max(1.0, np.abs(fd).max()), rtol=0, err_msg=name)
