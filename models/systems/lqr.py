"""Linear-quadratic regulators (Crocoddyl's ``ActionModelLQR``), including random instances."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ... import ocp
from ...ocp.validation import as_matrix, as_vector


@dataclass(frozen=True)
class LQRData:
    r"""``x' = A x + B u + f``; ``ℓ = ½xᵀQx + ½uᵀRu + xᵀNu + qᵀx + rᵀu`` (shapes nx, nu)."""

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    N: np.ndarray
    f: np.ndarray
    q: np.ndarray
    r: np.ndarray

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]


def lqr_data(A, B, Q, R, N=None, f=None, q=None, r=None) -> LQRData:
    """Check shapes and fill defaults (zeros) of an LQR."""
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: expected a square matrix, got shape {A.shape}")
    nx = A.shape[0]
    B = np.asarray(B, dtype=float)
    if B.ndim != 2 or B.shape[0] != nx:
        raise ValueError(f"B: expected a matrix with {nx} rows, got shape {B.shape}")
    nu = B.shape[1]
    return LQRData(
        as_matrix(A, "A", (nx, nx)), as_matrix(B, "B", (nx, nu)), as_matrix(Q, "Q", (nx, nx)),
        as_matrix(R, "R", (nu, nu)), np.zeros((nx, nu)) if N is None else as_matrix(N, "N", (nx, nu)),
        np.zeros(nx) if f is None else as_vector(f, "f", nx), np.zeros(nx) if q is None else as_vector(q, "q", nx),
        np.zeros(nu) if r is None else as_vector(r, "r", nu),
    )


def random_lqr(nx: int, nu: int, rng: np.random.Generator, drift: bool = True) -> LQRData:
    """A random LQR: ``A, B`` Gaussian (A scaled to be near-stable), ``Q, R`` positive definite,
    ``N`` small so that ``[[Q, N], [Nᵀ, R]]`` stays positive definite, random ``f, q, r``."""
    A = np.eye(nx) + 0.1 * rng.standard_normal((nx, nx)) / np.sqrt(nx)
    B = rng.standard_normal((nx, nu)) / np.sqrt(nx)
    Lq, Lr = rng.standard_normal((nx, nx)), rng.standard_normal((nu, nu))
    Q = Lq @ Lq.T / nx + np.eye(nx)
    R = Lr @ Lr.T / nu + np.eye(nu)
    N = 0.1 * rng.standard_normal((nx, nu)) / np.sqrt(nx * nu)
    f = 0.1 * rng.standard_normal(nx) if drift else np.zeros(nx)
    return LQRData(A, B, Q, R, N, f, rng.standard_normal(nx), rng.standard_normal(nu))


def lqr(data: LQRData, terminal: bool = False, name: str = "lqr") -> ocp.ActionModel:
    """The LQR action model (exact Hessians). Terminal: ``nu = 0``, ``ℓ = ½xᵀQx + qᵀx``."""
    x = ca.SX.sym("x", data.nx)
    if terminal:
        u = ca.SX.sym("u", 0)
        cost = 0.5 * ca.bilin(ca.DM(data.Q), x, x) + ca.dot(ca.DM(data.q), x)
        return ocp.ActionModel(x, u, next_state=x, cost=cost, name=name + "_terminal")
    u = ca.SX.sym("u", data.nu)
    xnext = ca.mtimes(ca.DM(data.A), x) + ca.mtimes(ca.DM(data.B), u) + ca.DM(data.f)
    cost = (
        0.5 * ca.bilin(ca.DM(data.Q), x, x) + 0.5 * ca.bilin(ca.DM(data.R), u, u)
        + ca.bilin(ca.DM(data.N), x, u) + ca.dot(ca.DM(data.q), x) + ca.dot(ca.DM(data.r), u)
    )
    return ocp.ActionModel(x, u, next_state=xnext, cost=cost, name=name)
