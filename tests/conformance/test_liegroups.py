"""Property tests: crocas' configuration Lie groups against Pinocchio on every joint type.

Values of ``integrate`` / ``difference`` against ``pinocchio.integrate`` / ``difference``; tangent
Jacobians — CasADi's derivatives of the composed expressions, the way action models take them —
against ``pinocchio.dIntegrate`` / ``dDifference``. Hypothesis draws configurations over the whole
range, with the edge cases that broke the first version: angles at the ±π wrap-around, identical
and nearly identical configurations (where the SO(2) log of the bridge had a constant branch), unit
complex numbers / quaternions whose norm rounds to 1 ± 2⁻⁵², negative quaternion w, rotations near π.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crocas.models.multibody.liegroups import configuration_functions, configuration_residual

JOINTS = {
    "revolute": pin.JointModelRY,
    "revolute_unaligned": lambda: pin.JointModelRevoluteUnaligned(np.array([0.6, 0.0, 0.8])),
    "continuous": pin.JointModelRUBZ,
    "continuous_x": pin.JointModelRUBX,
    "prismatic": pin.JointModelPX,
    "spherical": pin.JointModelSpherical,
    "planar": pin.JointModelPlanar,
    "free_flyer": pin.JointModelFreeFlyer,
}
EPS = np.finfo(float).eps
TOL = dict(rtol=1e-9, atol=1e-9)
#: Pinocchio's analytic Jlog6 / SE(2) Jlog are themselves approximations near small angles: at a
#: free-flyer rotation of 2e-3 rad its dDifference is off by 1e-8 from the central finite difference
#: of its own ``difference`` values, which agrees with ours to 1e-10. The Jacobians are compared to
#: 1e-7 (the defect these tests guard against was an error of order 1).
JTOL = dict(rtol=1e-7, atol=1e-7)


@lru_cache(maxsize=None)
def joint_model(kind: str) -> pin.Model:
    m = pin.Model()
    jid = m.addJoint(0, JOINTS[kind](), pin.SE3.Identity(), kind)
    m.appendBodyToJoint(jid, pin.Inertia.FromBox(1.0, 0.1, 0.2, 0.3), pin.SE3.Identity())
    return m


@lru_cache(maxsize=None)
def functions(kind: str):
    """Values and the four tangent Jacobians, as CasADi Functions of our expressions."""
    m = joint_model(kind)
    integ, diff = configuration_functions(m)
    q, q1, v, d = ca.SX.sym("q", m.nq), ca.SX.sym("q1", m.nq), ca.SX.sym("v", m.nv), ca.SX.sym("d", m.nv)
    zero = ca.DM.zeros(m.nv)

    def at_zero(expr):
        return ca.substitute(ca.jacobian(expr, d), d, zero)

    qv = integ(q, v)
    J = {
        "dint_dq": at_zero(diff(qv, integ(integ(q, d), v))),
        "dint_dv": at_zero(diff(qv, integ(q, v + d))),
        "ddiff_dq0": at_zero(diff(integ(q, d), q1)),
        "ddiff_dq1": at_zero(diff(q, integ(q1, d))),
    }
    return integ, diff, ca.Function("J", [q, q1, v], list(J.values()), ["q", "q1", "v"], list(J))


def unit(vec: np.ndarray, rounding: int) -> np.ndarray:
    """``vec`` normalised, then scaled so that its squared norm is off 1 by ``rounding`` ulps."""
    u = vec / np.linalg.norm(vec)
    return u * (1.0 + rounding * EPS / 2)


angles = st.one_of(
    st.floats(-np.pi, np.pi),
    st.sampled_from([0.0, np.pi, -np.pi, np.pi - 1e-9, -np.pi + 1e-12, 1e-9, -1e-7, 0.05, 0.1, 0.1 + 1e-9]),
)
roundings = st.sampled_from([0, 1, -1, 2, -2])


@st.composite
def rotation_vectors(draw):
    axis = np.array(draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3)))
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    angle = draw(st.one_of(st.floats(0, np.pi - 1e-6), st.sampled_from([0.0, 1e-9, 1e-5, 0.1, 0.2, np.pi - 1e-6])))
    return axis / np.linalg.norm(axis) * angle


def quaternion(draw) -> np.ndarray:
    w = draw(rotation_vectors())
    quat = pin.Quaternion(pin.exp3(w)).coeffs()       # (x, y, z, w)
    if draw(st.booleans()):
        quat = -quat                                   # the same rotation, w < 0
    return unit(quat, draw(roundings))


@st.composite
def configuration(draw, kind: str) -> np.ndarray:
    trans = lambda n: np.array(draw(st.lists(st.floats(-3, 3), min_size=n, max_size=n)))  # noqa: E731
    if kind in ("revolute", "revolute_unaligned", "prismatic"):
        return np.array([draw(angles)])
    if kind.startswith("continuous"):
        th = draw(angles)
        return unit(np.array([np.cos(th), np.sin(th)]), draw(roundings))
    if kind == "planar":
        th = draw(angles)
        return np.concatenate([trans(2), unit(np.array([np.cos(th), np.sin(th)]), draw(roundings))])
    if kind == "spherical":
        return quaternion(draw)
    return np.concatenate([trans(3), quaternion(draw)])


@st.composite
def cases(draw, kind: str):
    """(q0, q1, v): q1 is q0 itself, q0 moved by a tiny or a finite step, or independent."""
    m = joint_model(kind)
    q0 = draw(configuration(kind))
    how = draw(st.sampled_from(["same", "tiny", "step", "independent"]))
    if how == "independent":
        q1 = draw(configuration(kind))
    else:
        scale = {"same": 0.0, "tiny": 1e-8, "step": 0.5}[how]
        step = np.array(draw(st.lists(st.floats(-1, 1), min_size=m.nv, max_size=m.nv)))
        q1 = pin.integrate(m, q0, scale * step)
    v = np.array(draw(st.lists(st.floats(-2, 2), min_size=m.nv, max_size=m.nv)))
    if draw(st.booleans()):
        v = v * draw(st.sampled_from([0.0, 1e-9, 1e-5]))
    return q0, q1, v


def rotation_angle(m: pin.Model, q0: np.ndarray, q1: np.ndarray) -> float:
    return float(np.linalg.norm(pin.difference(m, q0, q1)[-3:])) if m.nv >= 3 else abs(float(pin.difference(m, q0, q1)[-1]))


def reference_integrate(m: pin.Model, kind: str, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``pinocchio.integrate``, except for the planar joint: Pinocchio's SE(2) exp divides by ω
    above |ω| = 1e-14 and loses up to 5e-4 at ω = 1e-13, so the reference there is the same motion
    through Pinocchio's SE(3) ``exp6`` (a Taylor series near 0)."""
    if kind != "planar":
        return pin.integrate(m, q, v)
    M0 = pin.SE3(np.array([[q[2], -q[3], 0], [q[3], q[2], 0], [0, 0, 1.0]]), np.array([q[0], q[1], 0.0]))
    M1 = M0 * pin.exp6(pin.Motion(np.array([v[0], v[1], 0.0]), np.array([0.0, 0.0, v[2]])))
    return np.array([M1.translation[0], M1.translation[1], M1.rotation[0, 0], M1.rotation[1, 0]])


def pinocchio_so2_rounding(kind: str, q0: np.ndarray, q1: np.ndarray) -> float:
    """How far Pinocchio's own SO(2) ``difference`` value may be off: when ``2 (c₀c₁ + s₀s₁)``
    rounds above 2 its log returns exactly 0 instead of the (tiny) angle θ; for a planar joint the
    translation part moves by at most ``|θ| (1 + |t|)``. Elsewhere 0."""
    if not (kind.startswith("continuous") or kind == "planar"):
        return 0.0
    a, b = q0[-2:], q1[-2:]
    if 2.0 * (a @ b) <= 2.0:
        return 0.0
    theta = abs(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b))
    return theta * (1.0 + float(np.abs(q1[:2] - q0[:2]).sum()) if kind == "planar" else 1.0)


@pytest.mark.parametrize("kind", sorted(JOINTS))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(data=st.data())
def test_integrate_difference_and_jacobians_match_pinocchio(kind, data):
    m = joint_model(kind)
    q0, q1, v = data.draw(cases(kind))
    integ, diff, jac = functions(kind)
    np.testing.assert_allclose(np.asarray(integ(q0, v)).ravel(), reference_integrate(m, kind, q0, v), **TOL)
    J = {k: np.asarray(val) for k, val in jac(q=q0, q1=q1, v=v).items()}
    np.testing.assert_allclose(J["dint_dq"], pin.dIntegrate(m, q0, v, pin.ARG0), err_msg="dIntegrate/dq", **JTOL)
    np.testing.assert_allclose(J["dint_dv"], pin.dIntegrate(m, q0, v, pin.ARG1), err_msg="dIntegrate/dv", **JTOL)
    if rotation_angle(m, q0, q1) > np.pi - 1e-6:
        return  # the log is discontinuous at a rotation of π: values and Jacobians depend on the side
    np.testing.assert_allclose(np.asarray(diff(q0, q1)).ravel(), pin.difference(m, q0, q1), rtol=1e-9,
                               atol=1e-9 + pinocchio_so2_rounding(kind, q0, q1))
    np.testing.assert_allclose(J["ddiff_dq0"], pin.dDifference(m, q0, q1, pin.ARG0), err_msg="dDifference/dq0", **JTOL)
    np.testing.assert_allclose(J["ddiff_dq1"], pin.dDifference(m, q0, q1, pin.ARG1), err_msg="dDifference/dq1", **JTOL)


def test_difference_jacobian_at_a_rounded_unit_complex_is_not_zero():
    """The case that broke the bridge's SO(2) log: q0 = q1 with c² + s² = 1 + 2⁻⁵² gave dΘ/dq = 0."""
    m = joint_model("continuous")
    th = 0.7
    q = np.array([np.cos(th), np.sin(th)])
    for k in range(-3, 4):                      # find a representation whose squared norm rounds up
        qk = unit(q, k)
        if qk @ qk > 1.0:
            break
    assert qk @ qk > 1.0
    _, _, jac = functions("continuous")
    J = np.asarray(jac(q=qk, q1=qk, v=np.zeros(1))["ddiff_dq1"])
    np.testing.assert_allclose(J, [[1.0]], atol=1e-12)
    np.testing.assert_allclose(J, pin.dDifference(m, qk, qk, pin.ARG1), atol=1e-12)   # numeric Pinocchio agrees


@pytest.mark.parametrize("kind", sorted(JOINTS))
def test_configuration_residual_is_zero_exactly_on_the_manifold(kind):
    """``configuration_residual`` (the equalities SolverIpopt imposes on coordinate states): nq − nv rows, zero at
    Pinocchio's random and neutral configurations, and not zero once the unit quaternion / (cos, sin) pair is
    scaled off the unit sphere — while the tangent ``difference`` cannot see the scale (which is why a
    transcription needs the rows)."""
    m = joint_model(kind)
    c = configuration_residual(m)
    _, diff = configuration_functions(m)
    assert c.size1_out(0) == m.nq - m.nv
    for q in (pin.neutral(m), pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq))):
        np.testing.assert_allclose(np.asarray(c(q)).ravel(), 0.0, atol=1e-14)
        if m.nq > m.nv:
            scaled = q.copy()
            unit = slice(3, 7) if kind == "free_flyer" else slice(2, 4) if kind == "planar" else slice(0, m.nq)
            scaled[unit] *= 1.5
            assert np.abs(np.asarray(c(scaled)).ravel()).max() > 0.5
            rotation = {"free_flyer": slice(3, 6), "planar": slice(2, 3)}.get(kind, slice(0, m.nv))   # its tangent rows
            np.testing.assert_allclose(np.asarray(diff(q, scaled)).ravel()[rotation], 0.0, atol=1e-12)
