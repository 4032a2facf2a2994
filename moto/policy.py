r"""Time-dependent linear-Gaussian policies ``π_t(a|s) = N(K_t s + k_t, Σ_t)``."""

from __future__ import annotations

import numpy as np


class LinearGaussianPolicy:
    """Gains ``K (T, nu, nx)``, offsets ``k (T, nu)``, covariances ``Sigma (T, nu, nu)`` (PD)."""

    def __init__(self, K: np.ndarray, k: np.ndarray, Sigma: np.ndarray):
        K, k, Sigma = (np.array(a, dtype=float) for a in (K, k, Sigma))
        if K.ndim != 3:
            raise ValueError(f"K: expected shape (T, nu, nx), got {K.shape}")
        T, nu, nx = K.shape
        if k.shape != (T, nu):
            raise ValueError(f"k: expected shape ({T}, {nu}), got {k.shape}")
        if Sigma.shape != (T, nu, nu):
            raise ValueError(f"Sigma: expected shape ({T}, {nu}, {nu}), got {Sigma.shape}")
        for t in range(T):
            if not np.all(np.isfinite(Sigma[t])) or np.min(np.linalg.eigvalsh(0.5 * (Sigma[t] + Sigma[t].T))) <= 0:
                raise ValueError(f"Sigma[{t}]: expected a positive definite covariance, got eigenvalues "
                                 f"{np.linalg.eigvalsh(0.5 * (Sigma[t] + Sigma[t].T))}")
        self.K, self.k, self.Sigma = K, k, 0.5 * (Sigma + np.swapaxes(Sigma, 1, 2))
        self.T, self.nu, self.nx = T, nu, nx
        self._chol = np.linalg.cholesky(self.Sigma)

    @classmethod
    def zeros(cls, T: int, nx: int, nu: int, std: float | np.ndarray = 1.0) -> "LinearGaussianPolicy":
        """``K = 0``, ``k = 0``, ``Σ = diag(std²)`` at every step."""
        std = np.broadcast_to(np.asarray(std, dtype=float), (nu,))
        if not np.all(std > 0):
            raise ValueError(f"std: expected positive exploration noise, got {std}")
        return cls(np.zeros((T, nu, nx)), np.zeros((T, nu)), np.tile(np.diag(std**2), (T, 1, 1)))

    def mean(self, t: int, X: np.ndarray) -> np.ndarray:
        return X @ self.K[t].T + self.k[t]

    def act(self, t: int, X: np.ndarray, noise: bool = False, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (M, nu) at states ``X (M, nx)``: the mean, plus Gaussian noise if ``noise``."""
        A = self.mean(t, np.atleast_2d(X))
        if noise:
            if rng is None:
                raise ValueError("rng: expected a numpy Generator when noise=True")
            A = A + rng.standard_normal(A.shape) @ self._chol[t].T
        return A

    def log_prob(self, t: int, X: np.ndarray, A: np.ndarray) -> np.ndarray:
        """``log π_t(a|s)`` (M,)."""
        d = A - self.mean(t, X)
        z = np.linalg.solve(self._chol[t], d.T)
        logdet = 2 * np.sum(np.log(np.diag(self._chol[t])))
        return -0.5 * np.sum(z**2, axis=0) - 0.5 * (logdet + self.nu * np.log(2 * np.pi))

    def entropy(self, t: int) -> float:
        """``H(π_t) = ½ log|2πe Σ_t|`` (independent of the state)."""
        return gaussian_entropy(self.Sigma[t])


def gaussian_entropy(Sigma: np.ndarray) -> float:
    """``H(N(·, Σ)) = ½ log|2πe Σ|`` for a PD covariance ``Σ (n, n)``."""
    return 0.5 * (Sigma.shape[0] * np.log(2 * np.pi * np.e) + np.linalg.slogdet(Sigma)[1])


def gaussian_kl(mu_s: np.ndarray, Sigma_s: np.ndarray, new: tuple, old: tuple) -> float:
    r"""``E_{s∼N(μ_s, Σ_s)} KL(N(K₁s + k₁, Σ₁) ‖ N(K₀s + k₀, Σ₀))`` in closed form; ``new``/``old``
    are ``(K, k, Σ)`` triples."""
    K1, k1, S1 = new
    K0, k0, S0 = old
    n = S1.shape[0]
    S0inv = np.linalg.inv(S0)
    dK, dk = K1 - K0, k1 - k0
    dm = dK @ mu_s + dk
    quad = dm @ S0inv @ dm + np.trace(dK.T @ S0inv @ dK @ Sigma_s)
    return 0.5 * (np.trace(S0inv @ S1) - n + np.linalg.slogdet(S0)[1] - np.linalg.slogdet(S1)[1] + quad)
