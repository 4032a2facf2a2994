r"""The configuration Lie groups of a kinematic tree, written in CasADi SX with exact derivatives.

``integrate(q, v) = q ⊕ v`` and ``difference(q0, q1) = q1 ⊖ q0`` joint by joint, with Pinocchio's
conventions (its ``integrate`` / ``difference`` values, to round-off):

- vector joints (revolute, prismatic, unaligned): ``q + v``, ``q1 − q0``;
- SO(2) (unbounded revolute, ``q = (cos θ, sin θ)``): rotation by ``v`` with Pinocchio's
  first-order renormalisation ``q ← q (3 − ‖q‖²)/2``; ``difference = atan2(c₀s₁ − s₀c₁, c₀c₁ + s₀s₁)``;
- SO(3) (spherical, unit quaternion ``(x, y, z, w)``): ``q ⊗ exp(v)``, ``log(q₀⁻¹ ⊗ q₁)`` (the
  rotation of angle ≤ π);
- SE(2) (planar, ``(x, y, cos θ, sin θ)``) and SE(3) (free-flyer, ``(p, quaternion)``):
  ``M ⊗ exp(v)`` and ``log(M₀⁻¹ M₁)`` with the groups' exponential coordinates (``V(ω)`` coupling).

The series that replace closed forms near 0 follow :mod:`~crocas.models.multibody.se3` (switch at θ = 0.1). Why not the bridge's own SX instantiation of Pinocchio's Lie groups: their guarded branches are
right for values but not for derivatives — e.g. Pinocchio's SO(2) ``log`` returns the *constant* 0
when ``c² + s²`` rounds to ``1 + 2⁻⁵²``, so CasADi's derivative of ``difference`` there was ``0``
instead of ``[−s, c]`` (wrong ``Fx`` and state-residual Jacobians on continuous joints). Here every
branch is either smooth (``atan2``) or a Taylor series carried to the order that keeps first and
second derivatives exact at the switch, so ``ca.jacobian`` of these expressions gives
``pinocchio.dIntegrate`` / ``dDifference`` (checked by property tests on every joint type).
"""

from __future__ import annotations

import casadi as ca
import pinocchio as pin

from .se3 import SERIES_BELOW, log_alpha, safe_norm, series, skew

#: Joint families by Pinocchio's ``shortname()``.
SO2_JOINTS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")
SO3_JOINTS = ("JointModelSpherical",)
SE2_JOINTS = ("JointModelPlanar",)
SE3_JOINTS = ("JointModelFreeFlyer",)
VECTOR_JOINTS = (
    "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
    "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned",
)

# ---- SO(2) --------------------------------------------------------------------------------------
def _so2_log(c: ca.SX, s: ca.SX) -> ca.SX:
    return ca.atan2(s, c)


def _so2_integrate(q: ca.SX, v: ca.SX) -> ca.SX:
    c, s = ca.cos(v[0]), ca.sin(v[0])
    out = ca.vertcat(c * q[0] - s * q[1], s * q[0] + c * q[1])
    return out * (3.0 - ca.sumsqr(out)) / 2.0


def _so2_difference(q0: ca.SX, q1: ca.SX) -> ca.SX:
    return _so2_log(q0[0] * q1[0] + q0[1] * q1[1], q0[0] * q1[1] - q0[1] * q1[0])


# ---- quaternions (x, y, z, w) ---------------------------------------------------------------------
def _qmul(a: ca.SX, b: ca.SX) -> ca.SX:
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return ca.vertcat(aw * bv + bw * av + ca.cross(av, bv), aw * bw - ca.dot(av, bv))


def _qconj(q: ca.SX) -> ca.SX:
    return ca.vertcat(-q[:3], q[3])


def _qrotate(q: ca.SX, p: ca.SX) -> ca.SX:
    """``R(q) p`` for a unit quaternion: ``p + 2w (v × p) + 2 v × (v × p)``."""
    v, w = q[:3], q[3]
    t = ca.cross(v, p)
    return p + 2.0 * w * t + 2.0 * ca.cross(v, t)


def _exp3(w: ca.SX) -> ca.SX:
    """Unit quaternion of the rotation vector ``w``."""
    t2 = ca.sumsqr(w)
    t = safe_norm(t2)
    sin_by_t = series(t2, ca.sin(t / 2) / t, (0.5, -1.0 / 48, 1.0 / 3840, -1.0 / 645120))
    cos_half = series(t2, ca.cos(t / 2), (1.0, -1.0 / 8, 1.0 / 384, -1.0 / 46080))
    return ca.vertcat(sin_by_t * w, cos_half)


def _log3(q: ca.SX) -> ca.SX:
    """Rotation vector (angle in [0, π]) of a unit quaternion (``q`` and ``−q`` give the same)."""
    sign = ca.if_else(q[3] >= 0, 1.0, -1.0)
    v, w = sign * q[:3], sign * q[3]
    n2 = ca.sumsqr(v)
    r2 = n2 / (w * w + 1e-300)
    # 2 atan2(n, w) / n, and its series (2/w) Σ (−r²)ᵏ/(2k+1) for r = n/w → 0 (to r¹⁴: < 1e-16 at r = 0.1)
    series_r = 2.0 / w * sum(((-r2) ** k / (2 * k + 1) for k in range(8)), ca.SX(0))
    factor = ca.if_else(r2 < SERIES_BELOW, series_r, 2.0 * ca.atan2(safe_norm(n2), w) / safe_norm(n2))
    return factor * v


def _so3_integrate(q: ca.SX, v: ca.SX) -> ca.SX:
    out = _qmul(q, _exp3(v))
    return out * (3.0 - ca.sumsqr(out)) / 2.0


def _so3_difference(q0: ca.SX, q1: ca.SX) -> ca.SX:
    return _log3(_qmul(_qconj(q0), q1))


# ---- SE(3): (p, quaternion) ---------------------------------------------------------------------------
def _se3_integrate(q: ca.SX, v: ca.SX) -> ca.SX:
    p, quat, lin, w = q[:3], q[3:], v[:3], v[3:]
    t2 = ca.sumsqr(w)
    t = safe_norm(t2)
    beta = series(t2, 2.0 * ca.sin(t / 2) ** 2 / t2, (0.5, -1.0 / 24, 1.0 / 720, -1.0 / 40320))   # (1 − cos t)/t²
    gamma = series(t2, (t - ca.sin(t)) / (t2 * t), (1.0 / 6, -1.0 / 120, 1.0 / 5040, -1.0 / 362880, 1.0 / 39916800))
    W = skew(w)
    dp = lin + beta * ca.mtimes(W, lin) + gamma * ca.mtimes(W, ca.mtimes(W, lin))   # V(ω) v
    quat1 = _qmul(quat, _exp3(w))
    quat1 = ca.if_else(ca.dot(quat1, quat) < 0, -quat1, quat1)   # as Pinocchio: stay in q's hemisphere
    quat1 = quat1 * (3.0 - ca.sumsqr(quat1)) / 2.0
    return ca.vertcat(p + _qrotate(quat, dp), quat1)


def _se3_difference(q0: ca.SX, q1: ca.SX) -> ca.SX:
    inv0 = _qconj(q0[3:])
    dp = _qrotate(inv0, q1[:3] - q0[:3])
    w = _log3(_qmul(inv0, q1[3:]))
    W = skew(w)
    lin = dp - 0.5 * ca.mtimes(W, dp) + log_alpha(ca.sumsqr(w)) * ca.mtimes(W, ca.mtimes(W, dp))   # V(ω)⁻¹ p
    return ca.vertcat(lin, w)


# ---- SE(2): (x, y, cos θ, sin θ) ------------------------------------------------------------------------
def _rot2(c: ca.SX, s: ca.SX, p: ca.SX) -> ca.SX:
    return ca.vertcat(c * p[0] - s * p[1], s * p[0] + c * p[1])


def _se2_integrate(q: ca.SX, v: ca.SX) -> ca.SX:
    th = v[2]
    t2 = th * th
    c, s = ca.cos(th), ca.sin(th)
    sinc = series(t2, s / th, (1.0, -1.0 / 6, 1.0 / 120, -1.0 / 5040))
    cosc = th * series(t2, 2.0 * ca.sin(th / 2) ** 2 / t2, (0.5, -1.0 / 24, 1.0 / 720, -1.0 / 40320))   # (1 − cos θ)/θ
    t = ca.vertcat(sinc * v[0] - cosc * v[1], cosc * v[0] + sinc * v[1])
    c0, s0 = q[2], q[3]
    return ca.vertcat(q[:2] + _rot2(c0, s0, t), c0 * c - s0 * s, s0 * c + c0 * s)


def _se2_difference(q0: ca.SX, q1: ca.SX) -> ca.SX:
    c0, s0, c1, s1 = q0[2], q0[3], q1[2], q1[3]
    th = _so2_log(c0 * c1 + s0 * s1, c0 * s1 - s0 * c1)
    t = _rot2(c0, -s0, q1[:2] - q0[:2])
    t2 = th * th
    # α = θ sin θ / (2 (1 − cos θ)) = (θ/2) cot(θ/2)
    alpha = series(t2, th / 2 * ca.cos(th / 2) / ca.sin(th / 2), (1.0, -1.0 / 12, -1.0 / 720, -1.0 / 30240))
    return ca.vertcat(alpha * t[0] + th / 2 * t[1], alpha * t[1] - th / 2 * t[0], th)


_GROUPS = {
    **{j: (_so2_integrate, _so2_difference) for j in SO2_JOINTS},
    **{j: (_so3_integrate, _so3_difference) for j in SO3_JOINTS},
    **{j: (_se2_integrate, _se2_difference) for j in SE2_JOINTS},
    **{j: (_se3_integrate, _se3_difference) for j in SE3_JOINTS},
}


def _joints(model: pin.Model):
    for joint in model.joints[1:]:
        kind = joint.shortname()
        if kind not in VECTOR_JOINTS and kind not in _GROUPS:
            raise ValueError(
                f"model: joint of type {kind} has no configuration group in crocas, expected one of "
                f"{sorted(VECTOR_JOINTS + tuple(_GROUPS))}"
            )
        yield kind, joint.idx_q, joint.nq, joint.idx_v, joint.nv


def configuration_functions(model: pin.Model) -> tuple[ca.Function, ca.Function]:
    """``integrate(q, dq) -> q_next`` and ``difference(q0, q1) -> dq`` of ``model`` as SX Functions."""
    q, dq, q1 = ca.SX.sym("q", model.nq), ca.SX.sym("dq", model.nv), ca.SX.sym("q1", model.nq)
    out_int, out_diff = [], []
    for kind, iq, nq, iv, nv in _joints(model):
        a, b, va = q[iq : iq + nq], q1[iq : iq + nq], dq[iv : iv + nv]
        if kind in VECTOR_JOINTS:
            out_int.append(a + va)
            out_diff.append(b - a)
        else:
            integrate, difference = _GROUPS[kind]
            out_int.append(integrate(a, va))
            out_diff.append(difference(a, b))
    integ = ca.Function("integrate", [q, dq], [ca.vertcat(*out_int) if out_int else ca.SX(0, 1)], ["q", "dq"], ["q_next"])
    diff = ca.Function("difference", [q, q1], [ca.vertcat(*out_diff) if out_diff else ca.SX(0, 1)], ["q0", "q1"], ["dq"])
    return integ, diff


def configuration_residual(model: pin.Model) -> ca.Function:
    """``c(q)`` (nq − nv,) of ``model``: per joint whose configuration has one coordinate more than its tangent —
    a unit quaternion (free-flyer, spherical: ``‖quat‖² − 1``) or a unit (cos, sin) pair (unbounded revolute,
    planar: ``cos² + sin² − 1``) — zero exactly on the configuration manifold."""
    q = ca.SX.sym("q", model.nq)
    rows = []
    for kind, iq, nq, _, nv in _joints(model):
        if nq == nv:
            continue
        a = q[iq : iq + nq]
        unit = a[3:] if kind in SE3_JOINTS else a[2:] if kind in SE2_JOINTS else a   # quat / (cos, sin)
        rows.append(ca.sumsqr(unit) - 1.0)
    out = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    if out.size1() != model.nq - model.nv:
        raise ValueError(f"model: expected one unit-norm row per joint with nq = nv + 1, got {out.size1()} rows for "
                         f"nq − nv = {model.nq - model.nv}")
    return ca.Function("configuration_residual", [q], [out], ["q"], ["c"])

