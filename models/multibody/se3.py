r"""Symbolic SO(3)/SE(3) maths in CasADi SX with accurate values *and* derivatives.

``log3(R) = θ a/‖a‖`` with ``a = ½(R − Rᵀ)^∨`` (‖a‖ = sin θ) and ``θ = atan2(‖a‖, (tr R − 1)/2)``;
``log6(R, p) = (V(ω)⁻¹ p, ω)`` with ``V⁻¹ = I − ½[ω]× + α(θ)[ω]×²``, ``α = (1 − (θ/2) cot(θ/2)) / θ²``.

Closed forms that cancel near θ = 0 (``1 − (θ/2)cot(θ/2)``, ``θ − sin θ``, ``asin(s)/s``) are
replaced by their series below ``θ² = SERIES_BELOW`` (θ = 0.1), carried far enough that the series is
exact to round-off at the switch, where the closed forms have lost at most ~1e-12: values *and*
their CasADi derivatives stay accurate to ~1e-10 across the switch. (A switch at θ = 1e-6 lost 2e-9
of log6's value at θ = 1e-4, and 1e-8 of its derivative, enough to move FDDP iterates on Crocoddyl's
kinova example.) ``if_else`` builds both branches; an SX ``if_else`` propagates neither the NaN of
the branch not taken nor that of its derivative. Rotation errors close to π are outside log3's
domain of accuracy (as for any axis-angle residual built from ``R − Rᵀ``).
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca

#: Squared angle below which the series replace the closed forms.
SERIES_BELOW = 1e-2


def series(t2: ca.SX, closed: ca.SX, coeffs: Sequence[float], below: float = SERIES_BELOW) -> ca.SX:
    """``closed`` when ``t2 ≥ below``, else ``Σₖ coeffs[k] t2ᵏ``."""
    total = sum((c * t2**k for k, c in enumerate(coeffs)), ca.SX(0))
    return ca.if_else(t2 < below, total, closed)


def safe_norm(t2: ca.SX) -> ca.SX:
    """``√t2`` that stays finite (with a finite derivative) at ``t2 = 0``."""
    return ca.sqrt(t2 + 1e-300)


def skew(w: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def log_alpha(t2: ca.SX) -> ca.SX:
    """``α(θ) = (1 − (θ/2) cot(θ/2)) / θ²`` of ``V(ω)⁻¹ = I − ½[ω]× + α[ω]×²`` (``t2 = θ²``)."""
    t = safe_norm(t2)
    closed = (1.0 - t / 2 * ca.cos(t / 2) / ca.sin(t / 2)) / t2
    return series(t2, closed, (1.0 / 12, 1.0 / 720, 1.0 / 30240, 1.0 / 1209600, 1.0 / 47900160))


def log3(R: ca.SX) -> ca.SX:
    """Rotation vector ω (3,) of a rotation matrix R (3, 3)."""
    a = 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    s2 = ca.sumsqr(a)
    s = safe_norm(s2)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = ca.atan2(s, c)
    # θ/sin θ = asin(s)/s for θ < π/2: 1 + s²/6 + 3s⁴/40 + 5s⁶/112 + 35s⁸/1152 + 63s¹⁰/2816
    small = ca.logic_and(s2 < SERIES_BELOW, c > 0)
    asin_s = 1.0 + s2 / 6.0 + 3.0 * s2**2 / 40.0 + 5.0 * s2**3 / 112.0 + 35.0 * s2**4 / 1152.0 + 63.0 * s2**5 / 2816.0
    factor = ca.if_else(small, asin_s, theta / s)
    return factor * a


def log6(R: ca.SX, p: ca.SX) -> ca.SX:
    """Spatial log ``(linear (3,), angular (3,))`` of the placement (R, p)."""
    w = log3(R)
    W = skew(w)
    v = p - 0.5 * ca.mtimes(W, p) + log_alpha(ca.sumsqr(w)) * ca.mtimes(W, ca.mtimes(W, p))
    return ca.vertcat(v, w)
