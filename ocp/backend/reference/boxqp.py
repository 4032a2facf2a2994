r"""Box-constrained QPs ``min_x ½ xᵀHx + qᵀx  s.t.  lb ≤ x ≤ ub`` (the box-DDP backward pass, Tassa et al. 2014).

Two variants (``SolverBoxFDDP(problem, boxqp=...)``):

- :func:`box_qp` (``"active_set"``, the default): the exact minimiser, by a primal active-set
  method, with the final free set's ``Hff_inv``. (crocas used a projected Newton until it was found
  to stop short of the minimum on a few per cent of ill-conditioned QPs: a projected Newton step
  need not descend when the Hessian is not diagonal, and then no step length passes the line search
  — the warm start came back with ``k = 0``, which BoxFDDP reads as converged.)
- :func:`box_qp_crocoddyl` (``"crocoddyl"``): Crocoddyl 3.2's ``BoxQP::solve`` as written, to
  reproduce its iterates. Its line search tests ``f_old − f_new > th_acceptstep · g̃ᵀ(x − x_new)``
  with ``g̃`` the gradient whose *free* entries are negated, so it accepts steps that increase ``f``;
  on QPs where the active set flips it cycles between two active sets until ``maxiter`` and returns
  a point that is not the minimum (seen on ANYmal's jump in Crocoddyl's ``boxfddp_vs_boxddp.py``: a
  node QP ends at f = −300 where the minimum is −655; tests/conformance/test_crocoddyl_examples.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..protocol import BOXQP_ALPHAS as ALPHAS


@dataclass
class BoxQPSolution:
    """``x`` (n,), the ``free`` and ``clamped`` index lists and ``Hff_inv`` (inverse of the free block)."""

    x: np.ndarray
    free: list[int]
    clamped: list[int]
    Hff_inv: np.ndarray


def box_qp(
    H: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray, xinit: np.ndarray, maxiter: int | None = None,
) -> BoxQPSolution:
    r"""The exact minimiser by a primal active-set method (Nocedal & Wright, Alg. 16.3, for bounds).

    From the clamped warm start, the working set ``W`` holds variables fixed at a bound (initially
    those at a bound whose gradient pushes outwards). Each iteration solves the equality-constrained
    QP on the free set ``F``, ``H_FF x_F = −(q_F + H_FW x_W)``, and moves towards it until the first
    free variable reaches a bound (which joins ``W``); at a minimiser on ``F`` it releases the bound
    with the most negative multiplier (``g_i`` at a lower bound, ``−g_i`` at an upper one), and stops
    when none is negative. ``f`` never increases, and the active set is exact at the end: ``free`` is
    ``F``, ``clamped`` is ``W`` and ``Hff_inv = H_FF⁻¹``. ``maxiter`` (default ``10 n + 10``) only
    bounds degenerate zero-length cycles. Raises ``np.linalg.LinAlgError`` when ``H_FF`` is not
    positive definite.
    """
    n = q.size
    x = np.minimum(np.maximum(np.asarray(xinit, dtype=float), lb), ub)
    g = q + H @ x
    fixed = ((x == lb) & (g > 0.0)) | ((x == ub) & (g < 0.0))
    at_optimum_on_free = False
    for _ in range(10 * n + 10 if maxiter is None else maxiter):
        free = np.flatnonzero(~fixed)
        if at_optimum_on_free or free.size == 0:
            g = q + H @ x
            lam = np.where(x == lb, g, -g)
            lam[~fixed] = np.inf
            i = int(np.argmin(lam))
            if not lam[i] < -1e-12 * max(1.0, float(np.max(np.abs(g)))):
                break
            fixed[i], at_optimum_on_free = False, False
            continue
        L = np.linalg.cholesky(H[np.ix_(free, free)])
        x_star = cholesky_solve(L, -(q[free] + H[np.ix_(free, np.flatnonzero(fixed))] @ x[fixed]))
        p = x_star - x[free]
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(p < 0, (lb[free] - x[free]) / p, np.where(p > 0, (ub[free] - x[free]) / p, np.inf))
        j = int(np.argmin(room))
        if room[j] >= 1.0:
            x[free] = x_star
            at_optimum_on_free = True
        else:
            x[free] = x[free] + room[j] * p
            x[free[j]] = lb[free[j]] if p[j] < 0 else ub[free[j]]
            fixed[free[j]] = True
    free, clamped = np.flatnonzero(~fixed), np.flatnonzero(fixed)
    Hff_inv = cholesky_inverse(np.linalg.cholesky(H[np.ix_(free, free)])) if free.size else np.zeros((0, 0))
    return BoxQPSolution(x, free.tolist(), clamped.tolist(), Hff_inv)


def box_qp_crocoddyl(
    H: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray, xinit: np.ndarray,
    maxiter: int = 100, th_acceptstep: float = 0.1, th_grad: float = 1e-5, reg: float = 0.0,
) -> BoxQPSolution:
    """Crocoddyl 3.2's ``BoxQP::solve`` (see the module docstring for how it differs). Every
    iteration splits the variables into *clamped* (at a bound, the gradient pushing outwards) and
    free, takes the projected Newton step on the free ones with the line search above, then stops if
    their gradient *before* the step was at most ``th_grad``; the solution's ``free``/``clamped``/``Hff_inv``
    are those of the last iteration. Raises ``np.linalg.LinAlgError`` like :func:`box_qp`."""
    n = q.size
    x = np.minimum(np.maximum(xinit, lb), ub)
    sol = BoxQPSolution(x, [], [], np.zeros((0, 0)))
    for _ in range(maxiter):
        g = q + H @ x
        clamped_mask = ((x == lb) & (g > 0.0)) | ((x == ub) & (g < 0.0))
        free = [j for j in range(n) if not clamped_mask[j]]
        clamped = [j for j in range(n) if clamped_mask[j]]
        L = np.linalg.cholesky(H[np.ix_(free, free)] + reg * np.eye(len(free)))
        sol.free, sol.clamped, sol.Hff_inv = free, clamped, cholesky_inverse(L)
        qf = q[free] + H[np.ix_(free, free)] @ x[free] + H[np.ix_(free, clamped)] @ x[clamped]
        dx = np.zeros(n)
        dx[free] = cholesky_solve(L, -qf) if free else 0.0
        g[free] = -qf
        f_old = 0.5 * x @ H @ x + q @ x
        for alpha in ALPHAS:
            x_new = np.minimum(np.maximum(x + alpha * dx, lb), ub)
            if f_old - (0.5 * x_new @ H @ x_new + q @ x_new) > th_acceptstep * g @ (x - x_new):
                x = x_new
                break
        if not free or np.max(np.abs(qf)) <= th_grad:
            break
    sol.x = x
    return sol


#: ``boxqp=`` names → the box-QP solvers.
BOX_QPS = {"active_set": box_qp, "crocoddyl": box_qp_crocoddyl}


def cholesky_solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A⁻¹ b`` from the lower Cholesky factor ``L`` of ``A`` (two triangular solves)."""
    from scipy.linalg import solve_triangular

    return solve_triangular(L.T, solve_triangular(L, b, lower=True), lower=False)


def cholesky_inverse(L: np.ndarray) -> np.ndarray:
    return cholesky_solve(L, np.eye(L.shape[0]))
