"""Dense symbolic linear algebra written out in SX scalars (small systems inside node kernels: CasADi's generic
symbolic ``solve`` is a QR)."""

from __future__ import annotations

import casadi as ca


def cholesky_factor(A: ca.SX) -> list:
    """The lower factor ``L`` (rows of SX scalars) of ``A = L Lᵀ``, ``A`` symmetric positive definite,
    unrolled (n³/6 operations; CasADi's generic symbolic ``solve`` is a QR)."""
    n = A.size1()
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = A[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), ca.SX(0))
        L[j][j] = ca.sqrt(s)
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    return L


def cholesky_solve(A: ca.SX | list, B: ca.SX) -> ca.SX:
    """``A⁻¹ B`` for a symmetric positive-definite ``A`` (or its :func:`cholesky_factor`)."""
    L = A if isinstance(A, list) else cholesky_factor(A)
    n = len(L)
    cols = []
    for c in range(B.size2()):
        y = [None] * n
        for i in range(n):
            y[i] = (B[i, c] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i]
        z = [None] * n
        for i in reversed(range(n)):
            z[i] = (y[i] - sum((L[k][i] * z[k] for k in range(i + 1, n)), ca.SX(0))) / L[i][i]
        cols.append(ca.vertcat(*z))
    return ca.horzcat(*cols)
