r"""Estimation pieces of MOTO's policy evaluation: importance weights and the weighted ridge fit of a
quadratic function (the state distributions and densities are computed in :mod:`~crocas.moto.algorithm`).

A quadratic in ``z ∈ ℝᵈ`` is returned as ``(c, g, H)``: ``q(z) = c + gᵀz + ½ zᵀHz`` (H symmetric).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass
class Quadratic:
    """``q(z) = c + gᵀz + ½ zᵀ H z``."""

    c: float
    g: np.ndarray
    H: np.ndarray

    def __call__(self, Z: np.ndarray) -> np.ndarray:
        Z = np.atleast_2d(Z)
        return self.c + Z @ self.g + 0.5 * np.einsum("ni,ij,nj->n", Z, self.H, Z)


def importance_weights(log_target: np.ndarray, log_proposal: np.ndarray) -> np.ndarray:
    """Self-normalised importance weights ``w ∝ p/q`` with mean 1 (computed in log space)."""
    lw = log_target - log_proposal
    lw = lw - np.max(lw)
    w = np.exp(lw)
    return w * (len(w) / w.sum())


def log_mixture(log_components: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``log Σⱼ (nⱼ/Σn) pⱼ(x)`` from ``log_components (J, N)`` and sample counts ``(J,)``: the
    density of a dataset pooled from J sources (the balance-heuristic proposal)."""
    a = log_components + np.log(counts / counts.sum())[:, None]
    m = np.max(a, axis=0)
    np.subtract(a, m, out=a)
    np.exp(a, out=a)
    return m + np.log(np.sum(a, axis=0))


@functools.lru_cache(maxsize=None)
def upper_triangle(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row and column indices of the upper triangle of a d×d matrix, and ½ on its diagonal, 1 off it."""
    i, j = np.triu_indices(d)
    return i, j, np.where(i == j, 0.5, 1.0)


def quadratic_features(Z: np.ndarray) -> np.ndarray:
    """``[1, z, ½zᵢ², zᵢzⱼ (i<j)]`` per row: a linear model on these is ``c + gᵀz + ½zᵀHz``."""
    N, d = Z.shape
    i, j, half = upper_triangle(d)
    Phi = np.empty((N, 1 + d + len(i)))
    Phi[:, 0] = 1.0
    Phi[:, 1 : 1 + d] = Z
    np.multiply(Z[:, i] * Z[:, j], half, out=Phi[:, 1 + d :])
    return Phi


def fit_quadratic(Z: np.ndarray, y: np.ndarray, w: np.ndarray | None = None, ridge: float = 1e-6) -> Quadratic:
    r"""Weighted ridge regression of ``y ≈ c + gᵀz + ½zᵀHz``.

    The fit is done in standardised coordinates (weighted mean/std of z and y), where the ridge
    ``ridge · Σw`` penalises all but the bias; the result is mapped back to the original ``z``.
    """
    Z, y = np.asarray(Z, dtype=float), np.asarray(y, dtype=float)
    w = np.ones(len(y)) if w is None else np.asarray(w, dtype=float)
    d = Z.shape[1]
    wn = w / w.sum()
    mu = wn @ Z
    sd = np.sqrt(wn @ (Z - mu) ** 2)
    sd = np.where(sd > 1e-12, sd, 1.0)
    my = wn @ y
    sy = np.sqrt(wn @ (y - my) ** 2)
    sy = sy if sy > 1e-12 else 1.0
    Phi = quadratic_features((Z - mu) / sd)
    PhiW = Phi.T * w
    A = PhiW @ Phi
    diag = np.full(Phi.shape[1], (ridge + 1e-12) * w.sum())
    diag[0] = 1e-12 * w.sum()  # the bias is not penalised
    A[np.diag_indices_from(A)] += diag
    theta = np.linalg.solve(A, PhiW @ ((y - my) / sy))
    c_t, g_t = theta[0], theta[1 : 1 + d]
    H_t = np.zeros((d, d))
    iu = upper_triangle(d)[:2]
    H_t[iu] = theta[1 + d :]
    H_t = H_t + np.triu(H_t, 1).T
    Dinv = 1.0 / sd
    H = sy * (Dinv[:, None] * H_t * Dinv[None, :])
    g = sy * Dinv * g_t - H @ mu
    c = sy * (c_t - g_t @ (Dinv * mu) + 0.5 * (Dinv * mu) @ H_t @ (Dinv * mu)) + my
    return Quadratic(float(c), g, 0.5 * (H + H.T))


def expected_q(Q: Quadratic, K: np.ndarray, k: np.ndarray, Sigma: np.ndarray, nx: int) -> Quadratic:
    r"""``V(s) = E_{a∼N(Ks+k, Σ)}[Q(s, a)]``, a quadratic in s (closed form)."""
    H, g, c = Q.H, Q.g, Q.c
    Hss, Has, Haa = H[:nx, :nx], H[nx:, :nx], H[nx:, nx:]
    gs, ga = g[:nx], g[nx:]
    Hv = Hss + K.T @ Has + Has.T @ K + K.T @ Haa @ K
    gv = gs + K.T @ ga + Has.T @ k + K.T @ Haa @ k
    cv = c + ga @ k + 0.5 * k @ Haa @ k + 0.5 * np.trace(Haa @ Sigma)
    return Quadratic(float(cv), gv, 0.5 * (Hv + Hv.T))
