r"""MOTO's per-time-step policy update: the dual over (η, ω) and the closed-form new policy.

Problem at step t (rewards ``Q = −cost``), with ``ρ = N(μ_s, Σ_s)`` and ``π_old = N(Ks + k, Σ)``:

.. math::  \max_π E_ρ[∫π Q]  \ \text{s.t.}\ E_ρ[KL(π‖π_{old})] ≤ ε,\quad E_ρ[H(π)] ≥ β.

With the fitted ``Q(s, a) = ½aᵀQ_aa a + aᵀQ_as s + aᵀq_a + (terms in s only)`` the solution is
``π ∝ π_old^{η/λ} exp(Q/λ)``, ``λ = η + ω``:

.. math::  F = (ηΣ^{-1} − Q_{aa})^{-1},\ L = ηΣ^{-1}K + Q_{as},\ f = ηΣ^{-1}k + q_a,\quad
           π(a|s) = N(F L s + F f,\ λ F),

and the dual (to minimise over ``η > η_min``, ``ω ≥ 0``; ``η_min`` makes ``ηΣ⁻¹ − Q_aa ≻ 0``)

.. math::  g(η, ω) = ηε − ωβ + E_ρ[½(Ls+f)ᵀF(Ls+f) − ½η(Ks+k)ᵀΣ^{-1}(Ks+k)]
           − ½η\log|2πΣ| + ½λ n\log 2π + ½λ\log|F| + ½λ n\log λ

(``n = nu``), whose gradient is ``(ε − E_ρ KL(π‖π_old), E_ρ H(π) − β)`` (envelope theorem).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from .policy import gaussian_entropy, gaussian_kl

LOG2PI = np.log(2 * np.pi)


@dataclass
class DualProblem:
    """Everything the update at one time step needs (see the module docstring)."""

    mu_s: np.ndarray
    Sigma_s: np.ndarray
    K: np.ndarray
    k: np.ndarray
    Sigma: np.ndarray
    Q_aa: np.ndarray
    Q_as: np.ndarray
    q_a: np.ndarray
    epsilon: float
    beta: float | None  # None: no entropy constraint (ω ≡ 0)

    def __post_init__(self) -> None:
        self.P = np.linalg.inv(self.Sigma)
        self.n = self.Sigma.shape[0]
        # η_min: largest generalised eigenvalue of (Q_aa, Σ⁻¹), i.e. of Σ^{½} Q_aa Σ^{½}
        C = np.linalg.cholesky(self.Sigma)
        nu_max = float(np.max(np.linalg.eigvalsh(C.T @ self.Q_aa @ C)))
        self.eta_min = max(nu_max, 0.0) * (1 + 1e-9) + 1e-12

    def _expect_quad(self, M: np.ndarray, m: np.ndarray, W: np.ndarray) -> float:
        """``E_ρ[(Ms+m)ᵀW(Ms+m)]``."""
        v = M @ self.mu_s + m
        return float(v @ W @ v + np.trace(M.T @ W @ M @ self.Sigma_s))

    def _parts(self, eta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(F, L, f)``; raises ``np.linalg.LinAlgError`` if ``F`` is not PD."""
        Fi = eta * self.P - self.Q_aa
        Lc = np.linalg.cholesky(0.5 * (Fi + Fi.T))  # raises when not PD
        F = np.linalg.inv(Lc.T) @ np.linalg.inv(Lc)
        return 0.5 * (F + F.T), eta * self.P @ self.K + self.Q_as, eta * self.P @ self.k + self.q_a

    def update(self, eta: float, omega: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(F, K_new, k_new, Σ_new)``; raises ``np.linalg.LinAlgError`` if ``F`` is not PD."""
        F, L, f = self._parts(eta)
        return F, F @ L, F @ f, (eta + omega) * F

    def value_and_gradient(self, eta: float, omega: float) -> tuple[float, np.ndarray]:
        """``g(η, ω)`` and its analytic gradient ``(ε − E_ρ KL, E_ρ H − β)`` from one factorisation."""
        F, L, f = self._parts(eta)
        lam, n = eta + omega, self.n
        beta = 0.0 if self.beta is None else self.beta
        logdet_F = np.linalg.slogdet(F)[1]
        g = (eta * self.epsilon - omega * beta + 0.5 * self._expect_quad(L, f, F)
             - 0.5 * eta * self._expect_quad(self.K, self.k, self.P)
             - 0.5 * eta * (n * LOG2PI + np.linalg.slogdet(self.Sigma)[1])
             + 0.5 * lam * n * LOG2PI + 0.5 * lam * logdet_F + 0.5 * lam * n * np.log(lam))
        kl = gaussian_kl(self.mu_s, self.Sigma_s, (F @ L, F @ f, lam * F), (self.K, self.k, self.Sigma))
        g_omega = 0.0 if self.beta is None else 0.5 * (n * (LOG2PI + 1 + np.log(lam)) + logdet_F) - self.beta
        return float(g), np.array([self.epsilon - kl, g_omega])

    def value(self, eta: float, omega: float) -> float:
        """``g(η, ω)``."""
        return self.value_and_gradient(eta, omega)[0]

    def gradient(self, eta: float, omega: float) -> np.ndarray:
        """Analytic ``(∂g/∂η, ∂g/∂ω)``."""
        return self.value_and_gradient(eta, omega)[1]

    def kl(self, eta: float, omega: float) -> float:
        """``E_ρ KL(π_new ‖ π_old)``."""
        _, Kn, kn, Sn = self.update(eta, omega)
        return self._kl(Kn, kn, Sn)

    def entropy(self, eta: float, omega: float) -> float:
        """``E_ρ H(π_new) = ½ log|2πe λF|``."""
        return self._entropy(self.update(eta, omega)[3])

    def outcome(self, eta: float, omega: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """``(K_new, k_new, Σ_new, E_ρ KL, E_ρ H)`` from one factorisation."""
        _, Kn, kn, Sn = self.update(eta, omega)
        return Kn, kn, Sn, self._kl(Kn, kn, Sn), self._entropy(Sn)

    def _kl(self, Kn: np.ndarray, kn: np.ndarray, Sn: np.ndarray) -> float:
        return gaussian_kl(self.mu_s, self.Sigma_s, (Kn, kn, Sn), (self.K, self.k, self.Sigma))

    def _entropy(self, Sn: np.ndarray) -> float:
        return gaussian_entropy(Sn)


def concave_part(Q_aa: np.ndarray) -> np.ndarray:
    """The negative semi-definite matrix nearest to the symmetric ``Q_aa`` in Frobenius norm:
    ``V min(Λ, 0) Vᵀ`` for ``Q_aa = V Λ Vᵀ``."""
    lam, V = np.linalg.eigh(0.5 * (Q_aa + Q_aa.T))
    return (V * np.minimum(lam, 0.0)) @ V.T


@dataclass
class DualSolution:
    eta: float
    omega: float
    K: np.ndarray
    k: np.ndarray
    Sigma: np.ndarray
    kl: float
    entropy: float
    fallback: bool  # η had to be increased beyond the dual optimum to satisfy the bounds


def solve_dual(d: DualProblem, tol: float = 1e-9, start: tuple[float, float] | None = None) -> DualSolution:
    """Minimise the dual. It is convex, so a point satisfying the KKT conditions is its minimum;
    the active sets are tried in order of how often they occur, each solved by root finding to
    ``tol`` (relative) on the constraints:

    1. only the KL bound active: ``ω = 0``, ``E KL(η) = ε`` (1-D, KL decreases with η), accepted
       if ``E H ≥ β`` there;
    2. both active: ``E KL = ε``, ``E H = β`` with ``ω > 0`` (2-D);
    3. otherwise (e.g. entropy active with slack KL): L-BFGS-B on ``(log(η − η_min), ω)`` with
       the analytic gradient, then the active constraints polished by root finding.

    Safe fallback: if the result violates a bound or ``F`` is not positive definite, η is
    increased geometrically (more conservative, closer to ``π_old``) until the KL bound holds and
    ``F ≻ 0``; a non-PD covariance is never returned. ``start``: initial ``(η, ω)`` (e.g. the
    previous iteration's at this step).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # trial points may overflow
        return _solve_dual(d, tol, start)


def _solve_dual(d: DualProblem, tol: float, start: tuple[float, float] | None) -> DualSolution:
    eta0, omega0 = (max(1.0, 10 * d.eta_min), 0.0) if start is None else start
    eta0 = max(eta0, 2 * d.eta_min + 1e-12)
    only_kl = _kl_active(d, eta0, 0.0, tol)
    if only_kl is not None and _feasible(d, *only_kl, tol):
        return _safe(d, *only_kl, tol)
    if d.beta is not None:
        eta1 = only_kl[0] if only_kl is not None else eta0
        for omega1 in dict.fromkeys(w for w in (omega0, 0.1 * eta1, eta1) if w > 0):
            both = _both_active(d, eta1, omega1, tol)
            if both is not None and _feasible(d, *both, tol):
                return _safe(d, *both, tol)
    return _minimise_dual(d, tol, eta0, omega0)


def _minimise_dual(d: DualProblem, tol: float, eta0: float, omega0: float) -> DualSolution:
    """Active set 3 (see :func:`solve_dual`): L-BFGS-B, then :func:`_polish`."""
    use_omega = d.beta is not None

    def unpack(p):
        return d.eta_min + np.exp(p[0]), (max(p[1], 0.0) if use_omega else 0.0)

    def fun(p):
        eta, omega = unpack(p)
        try:
            val, gr = d.value_and_gradient(eta, omega)
        except np.linalg.LinAlgError:
            return 1e300, np.zeros(2)
        return val, np.array([gr[0] * (eta - d.eta_min), gr[1] if use_omega else 0.0])

    p0 = np.array([np.log(eta0 - d.eta_min), omega0 if use_omega else 0.0])
    bounds = [(-40.0, 40.0), (0.0, 1e8 if use_omega else 0.0)]
    res = optimize.minimize(fun, p0, jac=True, method="L-BFGS-B", bounds=bounds,
                            options={"maxiter": 200, "ftol": 1e-13, "gtol": 1e-10})  # the polish makes it exact
    eta, omega = unpack(res.x)
    eta, omega = _polish(d, eta, omega, tol)
    return _safe(d, eta, omega, tol)


def _polish(d: DualProblem, eta: float, omega: float, tol: float) -> tuple[float, float]:
    """Make the active constraints of the L-BFGS-B point hold with equality (KKT conditions):
    both active → 2-D root; only KL → 1-D root in η (ω = 0); only entropy → 1-D root in ω at
    the (minimal) η found. Falls back on the other cases, then on the point itself."""
    try:
        kl_active = d.kl(eta, omega) > d.epsilon * (1 - 1e-3)
    except np.linalg.LinAlgError:
        kl_active = True
    ent_active = d.beta is not None and omega > 0
    cases = [_both_active, _kl_active, _entropy_active]
    first = 0 if (kl_active and ent_active) else 1 if kl_active else 2 if ent_active else None
    order = ([cases[first]] if first is not None else []) + [c for i, c in enumerate(cases) if i != first]
    if first is None and _feasible(d, eta, omega, tol):
        return eta, omega
    for case in order:
        if case is _both_active or case is _entropy_active:
            if d.beta is None:
                continue
        r = case(d, eta, max(omega, 1e-6) if case is not _kl_active else 0.0, tol)
        if r is not None and _feasible(d, *r, tol):
            return r
    return eta, omega


def _feasible(d: DualProblem, eta: float, omega: float, tol: float) -> bool:
    try:
        *_, kl, ent = d.outcome(eta, omega)
    except np.linalg.LinAlgError:
        return False
    return kl <= d.epsilon * (1 + tol) and (d.beta is None or ent >= d.beta - tol * max(1.0, abs(d.beta)))


def _kl_active(d: DualProblem, eta: float, omega: float, tol: float) -> tuple[float, float] | None:
    """ω = 0 and ``KL(η) = ε`` (KL decreases with η): bracket and brentq in ``log(η − η_min)``."""
    def gap(v):
        try:
            return d.kl(d.eta_min + np.exp(v), 0.0) - d.epsilon
        except np.linalg.LinAlgError:
            return np.inf

    lo = hi = np.log(eta - d.eta_min)
    for _ in range(100):
        if gap(lo) > 0:
            break
        lo -= 1.0
    for _ in range(100):
        if gap(hi) < 0:
            break
        hi += 1.0
    if not gap(lo) > 0 > gap(hi):
        return None
    v = optimize.brentq(gap, lo, hi, xtol=1e-14, rtol=1e-14, maxiter=500)
    return d.eta_min + float(np.exp(v)), 0.0


def _entropy_active(d: DualProblem, eta: float, omega: float, tol: float) -> tuple[float, float] | None:
    """KL inactive (η at its lower end) and ``H(η, ω) = β``: brentq in ``log ω``."""
    def gap(v):
        try:
            return d.entropy(eta, np.exp(v)) - d.beta
        except np.linalg.LinAlgError:
            return np.nan

    lo = hi = np.log(omega)
    for _ in range(100):
        if gap(lo) < 0:
            break
        lo -= 1.0
    for _ in range(100):
        if gap(hi) > 0:
            break
        hi += 1.0
    if not gap(lo) < 0 < gap(hi):
        return None
    v = optimize.brentq(gap, lo, hi, xtol=1e-14, rtol=1e-14, maxiter=500)
    return eta, float(np.exp(v))


def _both_active(d: DualProblem, eta: float, omega: float, tol: float) -> tuple[float, float] | None:
    """Solve ``KL = ε``, ``H = β`` for ``(η, ω)`` (in ``log(η − η_min), log ω``) from a nearby point;
    the residual decides success (MINPACK's own flag is often pessimistic at this tolerance)."""
    def eqs(p):
        e, o = d.eta_min + np.exp(p[0]), np.exp(p[1])
        try:
            return [d.kl(e, o) / d.epsilon - 1.0, d.entropy(e, o) - d.beta]
        except np.linalg.LinAlgError:
            return [1e6, 1e6]

    p0 = [np.log(eta - d.eta_min), np.log(omega)]
    for method in ("hybr", "lm"):
        sol = optimize.root(eqs, p0, method=method, tol=1e-14)
        if max(abs(v) for v in eqs(sol.x)) < tol:
            return d.eta_min + float(np.exp(sol.x[0])), float(np.exp(sol.x[1]))
    return None


def _safe(d: DualProblem, eta: float, omega: float, tol: float) -> DualSolution:
    fallback = False
    for _ in range(200):
        try:
            Kn, kn, Sn, kl, ent = d.outcome(eta, omega)
            np.linalg.cholesky(Sn)
            ok = kl <= d.epsilon * (1 + tol) + 1e-12 and np.all(np.isfinite(Kn)) and np.all(np.isfinite(kn))
            if d.beta is not None:
                ok = ok and ent >= d.beta - tol * max(1.0, abs(d.beta))
            if ok:
                return DualSolution(eta, omega, Kn, kn, Sn, kl, ent, fallback)
        except np.linalg.LinAlgError:
            pass
        fallback = True
        eta = 2.0 * eta + 1e-8  # towards π_old: KL → 0, F ≻ 0, entropy → H(π_old) > β
    raise np.linalg.LinAlgError("solve_dual: no admissible (η, ω) found")
