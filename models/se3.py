r"""Symbolic SO(3)/SE(3) logarithms (CasADi SX), for rotation and placement residuals.

``log3(R) = θ a/‖a‖`` with ``a = ½(R − Rᵀ)^∨`` (‖a‖ = sin θ) and ``θ = atan2(‖a‖, (tr R − 1)/2)``;
``log6(R, p) = (V(ω)⁻¹ p, ω)`` with ``V⁻¹ = I − ½[ω]× + α[ω]×²``,
``α = (1 − θ sin θ / (2(1 − cos θ))) / θ²``. Near θ = 0 both use their Taylor series, written so
that every branch and its derivative stays finite (``if_else`` evaluates both). Rotation errors
close to π are outside their domain of accuracy (as for any axis-angle residual).
"""

from __future__ import annotations

import casadi as ca

_SMALL = 1e-6


def skew(w: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def log3(R: ca.SX) -> ca.SX:
    """Rotation vector ω (3,) of a rotation matrix R (3, 3)."""
    a = 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    s2 = ca.sumsqr(a)
    s = ca.sqrt(s2 + 1e-40)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = ca.atan2(s, c)
    factor = ca.if_else(s2 < _SMALL**2, 1.0 + s2 / 6.0 + 3.0 * s2**2 / 40.0, theta / s)
    return factor * a


def log6(R: ca.SX, p: ca.SX) -> ca.SX:
    """Spatial log ``(linear (3,), angular (3,))`` of the placement (R, p)."""
    w = log3(R)
    t2 = ca.sumsqr(w)
    t = ca.sqrt(t2 + 1e-40)
    big = (1.0 - t * ca.sin(t) / (2.0 * (1.0 - ca.cos(t) + 1e-300))) / (t2 + 1e-300)
    alpha = ca.if_else(t2 < _SMALL**2, 1.0 / 12.0 + t2 / 720.0, big)
    W = skew(w)
    v = p - 0.5 * ca.mtimes(W, p) + alpha * ca.mtimes(W, ca.mtimes(W, p))
    return ca.vertcat(v, w)
