r"""Box-constrained QP by projected Newton (Tassa et al. 2014), as Crocoddyl's ``BoxQP``.

``min_x ½ xᵀHx + qᵀx  s.t.  lb ≤ x ≤ ub``: from the clamped warm start, each iteration splits the
variables into *clamped* (at a bound with the gradient pushing outwards) and *free*, takes the
Newton step on the free ones, and backtracks with projection until
``f_old − f_new > th_acceptstep · gᵀ(x − x_new)``. Stops when ``‖g‖∞ ≤ th_grad``, nothing is free,
or the Newton step is below ``th_grad``. As in Crocoddyl, ``Hff_inv`` is that of the last Newton
step (or of the initial free set when it stops at once).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ALPHAS = tuple(2.0**-n for n in range(10))


@dataclass
class BoxQPSolution:
    """``x`` (n,), the ``free`` and ``clamped`` index lists and ``Hff_inv`` (inverse of the free block)."""

    x: np.ndarray
    free: list[int]
    clamped: list[int]
    Hff_inv: np.ndarray


def box_qp(
    H: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray, xinit: np.ndarray,
    maxiter: int = 100, th_acceptstep: float = 0.1, th_grad: float = 1e-5, reg: float = 0.0,
) -> BoxQPSolution:
    """Solve the box QP; raises ``np.linalg.LinAlgError`` when the free Hessian is not positive definite."""
    n = q.size
    x = np.minimum(np.maximum(xinit, lb), ub)
    sol = BoxQPSolution(x, [], [], np.zeros((0, 0)))
    for k in range(maxiter):
        g = q + H @ x
        clamped_mask = ((x == lb) & (g > 0.0)) | ((x == ub) & (g < 0.0))
        free = [j for j in range(n) if not clamped_mask[j]]
        clamped = [j for j in range(n) if clamped_mask[j]]
        sol.free, sol.clamped = free, clamped
        if np.max(np.abs(g)) <= th_grad or not free:
            if k == 0:
                Hff = H[np.ix_(free, free)] + reg * np.eye(len(free))
                L = np.linalg.cholesky(Hff)
                sol.Hff_inv = cholesky_inverse(L)
            sol.x = x
            return sol
        Hff = H[np.ix_(free, free)] + reg * np.eye(len(free))
        L = np.linalg.cholesky(Hff)
        sol.Hff_inv = cholesky_inverse(L)
        rhs = -q[free]
        if clamped:
            rhs = rhs - H[np.ix_(free, clamped)] @ x[clamped]
        dx = np.zeros(n)
        dx[free] = cholesky_solve(L, rhs) - x[free]
        if np.max(np.abs(dx)) < th_grad:  # no more improvement
            sol.x = x
            return sol
        f_old = 0.5 * x @ H @ x + q @ x
        for alpha in ALPHAS:
            x_new = np.minimum(np.maximum(x + alpha * dx, lb), ub)
            f_new = 0.5 * x_new @ H @ x_new + q @ x_new
            if f_old - f_new > th_acceptstep * g @ (x - x_new):
                x = x_new
                break
    sol.x = x
    return sol


def cholesky_solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A⁻¹ b`` from the lower Cholesky factor ``L`` of ``A`` (two triangular solves)."""
    from scipy.linalg import solve_triangular

    return solve_triangular(L.T, solve_triangular(L, b, lower=True), lower=False)


def cholesky_inverse(L: np.ndarray) -> np.ndarray:
    return cholesky_solve(L, np.eye(L.shape[0]))
