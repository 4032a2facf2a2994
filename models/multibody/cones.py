r"""Linearised friction and wrench cones: ``lb ≤ A f ≤ ub`` (Crocoddyl's ``FrictionCone`` and
``WrenchCone``, same rows in the same order).

The surface has normal ``n = R e_z`` and tangents ``R e_x, R e_y``; ``nf`` (even) facets approximate
the cone ``‖f_t‖ ≤ μ f_n``, from outside or, with ``inner``, from inside (``μ cos(π/nf)``). Use them with
:class:`~crocas.models.ContactFrictionCone` / :class:`~crocas.models.ContactWrenchCone` and
``ocp.QuadraticBarrier(cone.lb, cone.ub)``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ...ocp.validation import as_matrix, as_vector, positive


def _cone_arguments(rotation, mu, nf, min_nforce, max_nforce):
    R = as_matrix(rotation, "rotation", (3, 3))
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise ValueError(f"rotation: expected a rotation matrix (RᵀR = I, det R = 1), got {R.tolist()}")
    mu = positive(mu, "mu")
    if isinstance(nf, bool) or not isinstance(nf, (int, np.integer)) or nf < 2 or nf % 2:
        raise ValueError(f"nf: expected an even number of facets >= 2, got {nf!r}")
    min_nforce, max_nforce = float(min_nforce), float(max_nforce)
    if not (0 <= min_nforce < max_nforce) or np.isnan(max_nforce):
        raise ValueError(f"min_nforce, max_nforce: expected 0 <= min_nforce < max_nforce, got {min_nforce}, {max_nforce}")
    return R, mu, int(nf), min_nforce, max_nforce


def _friction_rows(R: np.ndarray, mu: float, nf: int) -> np.ndarray:
    """The nf facet rows then the normal row, (nf + 1, 3)."""
    theta = 2.0 * np.pi / nf
    rows = []
    for i in range(nf // 2):
        t = np.array([np.cos(theta * i), np.sin(theta * i), 0.0])
        rows += [(t - mu * np.array([0, 0, 1.0])) @ R.T, (-t - mu * np.array([0, 0, 1.0])) @ R.T]
    rows.append(R.T[2])
    return np.array(rows)


class FrictionCone:
    r"""``A f`` (nf + 1 rows) for a 3D force ``f``: rows ``(±t_i − μ n)ᵀ f ≤ 0`` for the facet
    directions ``t_i`` (angles ``2πi/nf``, in pairs), then ``min_nforce ≤ nᵀ f ≤ max_nforce``."""

    def __init__(self, rotation=np.eye(3), mu: float = 0.7, nf: int = 4, inner: bool = True,
                 min_nforce: float = 0.0, max_nforce: float = np.inf):
        self.rotation, self.mu, self.nf, self.min_nforce, self.max_nforce = _cone_arguments(rotation, mu, nf, min_nforce, max_nforce)
        self.inner = bool(inner)
        mu_eff = self.mu * np.cos(np.pi / self.nf) if self.inner else self.mu
        self.A = _friction_rows(self.rotation, mu_eff, self.nf)
        self.lb = np.full(self.nf + 1, -np.inf)
        self.ub = np.zeros(self.nf + 1)
        self.lb[self.nf], self.ub[self.nf] = self.min_nforce, self.max_nforce

    @property
    def nr(self) -> int:
        return self.A.shape[0]

    def __repr__(self) -> str:
        return f"FrictionCone(mu={self.mu}, nf={self.nf}, inner={self.inner})"


class WrenchCone:
    r"""``A w`` (nf + 13 rows) for a 6D wrench ``w = (f, τ)`` on a rectangular foot of size ``box =
    (length, width)``: the friction cone of ``f`` (nf + 1 rows), the centre of pressure inside the
    box (4 rows) and the yaw torque bounds (8 rows) — Crocoddyl's ``WrenchCone``."""

    def __init__(self, rotation=np.eye(3), mu: float = 0.7, box: Sequence[float] = (0.2, 0.1), nf: int = 4,
                 inner: bool = True, min_nforce: float = 0.0, max_nforce: float = np.inf):
        self.rotation, self.mu, self.nf, self.min_nforce, self.max_nforce = _cone_arguments(rotation, mu, nf, min_nforce, max_nforce)
        self.box = as_vector(box, "box", size=2)
        if np.any(self.box <= 0):
            raise ValueError(f"box: expected a positive (length, width), got {self.box.tolist()}")
        self.inner = bool(inner)
        mu = self.mu * np.cos(np.pi / self.nf) if self.inner else self.mu
        Rt = self.rotation.T
        n = self.nf
        A = np.zeros((n + 13, 6))
        A[: n + 1, :3] = _friction_rows(self.rotation, mu, n)
        L, W = 0.5 * self.box[0], 0.5 * self.box[1]
        # centre of pressure: |τ_x| ≤ W f_n, |τ_y| ≤ L f_n (in the surface frame)
        A[n + 1] = np.r_[-W * Rt[2], Rt[0]]
        A[n + 2] = np.r_[-W * Rt[2], -Rt[0]]
        A[n + 3] = np.r_[-L * Rt[2], Rt[1]]
        A[n + 4] = np.r_[-L * Rt[2], -Rt[1]]
        # yaw torque: the four corners' bounds on τ_z, below then above
        corners = [(W, L, -mu, -mu), (W, -L, -mu, mu), (-W, L, mu, -mu), (-W, -L, mu, mu)]
        for k, (a, b, c, d) in enumerate(corners):
            left = np.array([a, b, -mu * (L + W)]) @ Rt
            right = np.array([c, d, -1.0]) @ Rt
            A[n + 5 + k] = np.r_[left, right]
            A[n + 9 + k] = np.r_[left, -right]
        self.A = A
        self.lb = np.full(n + 13, -np.inf)
        self.ub = np.zeros(n + 13)
        self.lb[n], self.ub[n] = self.min_nforce, self.max_nforce

    @property
    def nr(self) -> int:
        return self.A.shape[0]

    def __repr__(self) -> str:
        return f"WrenchCone(mu={self.mu}, box={self.box.tolist()}, nf={self.nf}, inner={self.inner})"
