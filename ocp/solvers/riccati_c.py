r"""The DDP backward pass as hand-written C for fixed sizes, loaded as a CasADi external Function.

:func:`~crocas.ocp.solvers.kernels.backward_function` folds the Riccati step of
:func:`~crocas.ocp.solvers.kernels.riccati_step` over the horizon in CasADi; code-generated, its
scalar-expanded SX matrix products make a 3 MB C file that takes gcc ~13 s and runs ~3× slower than
Eigen (Crocoddyl). This module writes the same recursion — same inputs, outputs, names and shapes
(``BACKWARD_OUTPUTS``), same maths, round-off aside — as ~200 lines of C with the sizes as
compile-time constants (loops gcc unrolls and vectorises), compiled in about a second and cached like
every other kernel (:mod:`crocas.ocp.codegen`: keyed by the source's hash, verified on load).

Per node (column-major; ``′`` is the next node's)::

    A = V′xx Fx,  B = V′xx Fu
    Qx = Lx + Fxᵀ V′x,  Qu = Lu + Fuᵀ V′x
    Qxx = Lxx + Fxᵀ A,  Qxu = Lxu + Fxᵀ B,  Quu = Luu + Fuᵀ B + μI
    Quu = L Lᵀ (Cholesky; a pivot ≤ 0 or NaN fails the pass: ok = 0)
    [K k] = Quu⁻¹ [Qxuᵀ Qu],  Quuk = Quu k
    Vx = Qx − Kᵀ Qu,  Vxx = sym(Qxx − Qxu K) + μI,  Vx += infeas · Vxx fs

and ``ok`` is 0 when a value of ``Vx``, ``Vxx`` reaches ``BLOWUP`` (or is NaN), as the CasADi version.
"""

from __future__ import annotations

import casadi as ca

from ..codegen import compile_source
from .kernels import BACKWARD_OUTPUTS, BLOWUP

_INPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "fs", "preg", "infeas")

_TEMPLATE = r"""
/* The DDP backward pass (crocas.ocp.solvers.riccati_c) for T = @T@, ndx = @N@, nu = @M@. */
#include <math.h>
#include <string.h>
#define casadi_real double
#define casadi_int long long int
#define T @T@
#define N @N@
#define M @M@
#define BLOWUP @BLOWUP@
#define EXPORT __attribute__ ((visibility ("default")))

/* C (r x c) += A (r x n) B (n x c), column-major; the inner loop runs down a column (vectorised). */
static inline void gemm_acc(double *restrict C, const double *restrict A, const double *restrict B, int r, int n, int c) {
  for (int j = 0; j < c; ++j)
    for (int k = 0; k < n; ++k) {
      const double b = B[k + j * n];
      for (int i = 0; i < r; ++i) C[i + j * r] += A[i + k * r] * b;
    }
}

static inline void transpose(double *restrict D, const double *restrict S, int r, int c) {
  for (int j = 0; j < c; ++j)
    for (int i = 0; i < r; ++i) D[j + i * c] = S[i + j * r];
}

static int below(const double *x, int n) {           /* every |x| < BLOWUP (false for NaN) */
  for (int i = 0; i < n; ++i) if (!(fabs(x[i]) < BLOWUP)) return 0;
  return 1;
}

#define OUT(i, scratch) (res[i] ? res[i] : (scratch))
#define SZ_VX (N * (T + 1))
#define SZ_VXX (N * N * (T + 1))

EXPORT int @NAME@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const double *Fx_ = arg[0], *Fu_ = arg[1], *Lx_ = arg[2], *Lu_ = arg[3], *Lxx_ = arg[4], *Lxu_ = arg[5];
  const double *Luu_ = arg[6], *LxT = arg[7], *LxxT = arg[8], *fs_ = arg[9];
  const double preg = arg[10] ? arg[10][0] : 0.0, infeas = arg[11] ? arg[11][0] : 0.0;
  double *Vx_ = OUT(0, w), *Vxx_ = OUT(1, w + SZ_VX);
  double *tmp = w + SZ_VX + SZ_VXX;
  double *A = tmp, *B = A + N * N, *FxT = B + N * M, *FuT = FxT + N * N, *L = FuT + M * N, *R = L + M * M;
  double *Qx = R + M * (N + 1), *Qu = Qx + N, *Qxx = Qu + M, *Qxu = Qxx + N * N, *Quu = Qxu + N * M;
  double *V = Quu + M * M, *Vfs = V + N * N;
  double min_pivot = 1.0, dg_u = 0.0, dq_u = 0.0, dg_f = 0.0, dq_f = 0.0;
  int ok = 1;
  /* terminal node */
  double *VxT = Vx_ + T * N, *VxxT = Vxx_ + T * N * N;
  const double *fsT = fs_ + T * N;
  for (int i = 0; i < N * N; ++i) VxxT[i] = LxxT[i];
  for (int i = 0; i < N; ++i) VxxT[i + i * N] += preg;
  for (int i = 0; i < N; ++i) {
    double s = 0.0;
    for (int k = 0; k < N; ++k) s += VxxT[i + k * N] * fsT[k];
    VxT[i] = LxT[i] + infeas * s;
  }
  for (int t = T - 1; t >= 0; --t) {
    const double *Fx = Fx_ + t * N * N, *Fu = Fu_ + t * N * M, *Lx = Lx_ + t * N, *Lu = Lu_ + t * M;
    const double *Lxx = Lxx_ + t * N * N, *Lxu = Lxu_ + t * N * M, *Luu = Luu_ + t * M * M, *fs = fs_ + t * N;
    const double *Vxp = Vx_ + (t + 1) * N, *Vxxp = Vxx_ + (t + 1) * N * N;
    double *Vx = Vx_ + t * N, *Vxx = Vxx_ + t * N * N;
    memset(A, 0, sizeof(double) * N * N);
    memset(B, 0, sizeof(double) * N * M);
    gemm_acc(A, Vxxp, Fx, N, N, N);
    gemm_acc(B, Vxxp, Fu, N, N, M);
    transpose(FxT, Fx, N, N);
    transpose(FuT, Fu, N, M);
    for (int i = 0; i < N; ++i) Qx[i] = Lx[i];
    gemm_acc(Qx, FxT, Vxp, N, N, 1);
    for (int i = 0; i < M; ++i) Qu[i] = Lu[i];
    gemm_acc(Qu, FuT, Vxp, M, N, 1);
    memcpy(Qxx, Lxx, sizeof(double) * N * N);
    gemm_acc(Qxx, FxT, A, N, N, N);
    memcpy(Qxu, Lxu, sizeof(double) * N * M);
    gemm_acc(Qxu, FxT, B, N, N, M);
    memcpy(Quu, Luu, sizeof(double) * M * M);
    gemm_acc(Quu, FuT, B, M, N, M);
    for (int i = 0; i < M; ++i) Quu[i + i * M] += preg;
    /* Cholesky Quu = L L^T (lower) */
    for (int j = 0; j < M; ++j) {
      double d = Quu[j + j * M];
      for (int k = 0; k < j; ++k) d -= L[j + k * M] * L[j + k * M];
      if (!(d < min_pivot)) {} else min_pivot = d;
      if (!(d > 0.0)) { ok = 0; break; }
      const double l = sqrt(d);
      L[j + j * M] = l;
      for (int i = j + 1; i < M; ++i) {
        double s = Quu[i + j * M];
        for (int k = 0; k < j; ++k) s -= L[i + k * M] * L[j + k * M];
        L[i + j * M] = s / l;
      }
    }
    if (!ok) break;
    /* R = [Qxu^T Qu] (M x (N+1)); L Y = R; L^T X = Y, in place */
    for (int j = 0; j < N; ++j) for (int i = 0; i < M; ++i) R[i + j * M] = Qxu[j + i * N];
    for (int i = 0; i < M; ++i) R[i + N * M] = Qu[i];
    for (int c = 0; c < N + 1; ++c) {
      double *x = R + c * M;
      for (int i = 0; i < M; ++i) {
        double s = x[i];
        for (int k = 0; k < i; ++k) s -= L[i + k * M] * x[k];
        x[i] = s / L[i + i * M];
      }
      for (int i = M - 1; i >= 0; --i) {
        double s = x[i];
        for (int k = i + 1; k < M; ++k) s -= L[k + i * M] * x[k];
        x[i] = s / L[i + i * M];
      }
    }
    const double *K = R, *k = R + N * M;   /* K: M x N, k: M */
    /* Vx = Qx - K^T Qu;  V = Qxx - Qxu K */
    for (int i = 0; i < N; ++i) {
      double s = Qx[i];
      for (int j = 0; j < M; ++j) s -= K[j + i * M] * Qu[j];
      Vx[i] = s;
    }
    memcpy(V, Qxx, sizeof(double) * N * N);
    for (int j = 0; j < N; ++j)
      for (int l = 0; l < M; ++l) {
        const double b = K[l + j * M];
        for (int i = 0; i < N; ++i) V[i + j * N] -= Qxu[i + l * N] * b;
      }
    for (int j = 0; j < N; ++j)
      for (int i = 0; i < N; ++i) Vxx[i + j * N] = 0.5 * (V[i + j * N] + V[j + i * N]) + (i == j ? preg : 0.0);
    for (int i = 0; i < N; ++i) {
      double s = 0.0;
      for (int c = 0; c < N; ++c) s += Vxx[i + c * N] * fs[c];
      Vfs[i] = s;
    }
    for (int i = 0; i < N; ++i) Vx[i] += infeas * Vfs[i];
    double quuk[M > 0 ? M : 1];
    for (int i = 0; i < M; ++i) {
      double s = 0.0;
      for (int c = 0; c < M; ++c) s += Quu[i + c * M] * k[c];
      quuk[i] = s;
    }
    double a = 0.0, b = 0.0, c2 = 0.0, d2 = 0.0;
    for (int i = 0; i < M; ++i) { a += Qu[i] * k[i]; b += k[i] * quuk[i]; }
    for (int i = 0; i < N; ++i) { c2 += Vx[i] * fs[i]; d2 += fs[i] * Vfs[i]; }
    dg_u += a; dq_u -= b; dg_f -= c2; dq_f += d2;
    /* the per-node outputs */
    if (res[2]) memcpy(res[2] + t * M * N, K, sizeof(double) * M * N);
    if (res[3]) memcpy(res[3] + t * M, k, sizeof(double) * M);
    if (res[4]) memcpy(res[4] + t * N, Qx, sizeof(double) * N);
    if (res[5]) memcpy(res[5] + t * M, Qu, sizeof(double) * M);
    if (res[6]) memcpy(res[6] + t * N * N, Qxx, sizeof(double) * N * N);
    if (res[7]) memcpy(res[7] + t * N * M, Qxu, sizeof(double) * N * M);
    if (res[8]) memcpy(res[8] + t * M * M, Quu, sizeof(double) * M * M);
    if (res[9]) memcpy(res[9] + t * M, quuk, sizeof(double) * M);
  }
  ok = ok && min_pivot > 0.0 && below(Vx_, SZ_VX) && below(Vxx_, SZ_VXX);
  if (ok) {
    double s = 0.0, q = 0.0;
    for (int i = 0; i < N; ++i) {
      s += VxT[i] * fsT[i];
      double v = 0.0;
      for (int c = 0; c < N; ++c) v += VxxT[i + c * N] * fsT[c];
      q += fsT[i] * v;
    }
    dg_f -= s; dq_f += q;
  }
  if (res[10]) res[10][0] = ok ? 1.0 : 0.0;
  if (res[11]) res[11][0] = dg_u;
  if (res[12]) res[12][0] = dq_u;
  if (res[13]) res[13][0] = dg_f;
  if (res[14]) res[14][0] = dq_f;
  return 0;
}

static const casadi_int sp_in[12][3] = {
  {N, T * N, 1}, {N, T * M, 1}, {N, T, 1}, {M, T, 1}, {N, T * N, 1}, {N, T * M, 1}, {M, T * M, 1},
  {N, 1, 1}, {N, N, 1}, {N, T + 1, 1}, {1, 1, 1}, {1, 1, 1}};
static const casadi_int sp_out[15][3] = {
  {N, T + 1, 1}, {N, (T + 1) * N, 1}, {M, T * N, 1}, {M, T, 1}, {N, T, 1}, {M, T, 1}, {N, T * N, 1},
  {N, T * M, 1}, {M, T * M, 1}, {M, T, 1}, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}};
static const char* names_in[12] = {@NAMES_IN@};
static const char* names_out[15] = {@NAMES_OUT@};

EXPORT int @NAME@_checkout(void) { return 0; }
EXPORT void @NAME@_release(int mem) {}
EXPORT void @NAME@_incref(void) {}
EXPORT void @NAME@_decref(void) {}
EXPORT casadi_int @NAME@_n_in(void) { return 12; }
EXPORT casadi_int @NAME@_n_out(void) { return 15; }
EXPORT casadi_real @NAME@_default_in(casadi_int i) { return 0; }
EXPORT const char* @NAME@_name_in(casadi_int i) { return (i >= 0 && i < 12) ? names_in[i] : 0; }
EXPORT const char* @NAME@_name_out(casadi_int i) { return (i >= 0 && i < 15) ? names_out[i] : 0; }
EXPORT const casadi_int* @NAME@_sparsity_in(casadi_int i) { return (i >= 0 && i < 12) ? sp_in[i] : 0; }
EXPORT const casadi_int* @NAME@_sparsity_out(casadi_int i) { return (i >= 0 && i < 15) ? sp_out[i] : 0; }
EXPORT int @NAME@_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {
  if (sz_arg) *sz_arg = 12;
  if (sz_res) *sz_res = 15;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = SZ_VX + SZ_VXX + 6 * N * N + 4 * N * M + 2 * M * M + M * (N + 1) + 3 * N + 2 * M + 8;
  return 0;
}
"""


def backward_source(T: int, ndx: int, nu: int, name: str = "ddp_backward") -> str:
    """The C source of the backward pass for these sizes (see the module docstring)."""
    quote = lambda names: ", ".join(f'"{n}"' for n in names)  # noqa: E731
    values = {"T": T, "N": ndx, "M": nu, "BLOWUP": repr(float(BLOWUP)), "NAME": name,
              "NAMES_IN": quote(_INPUTS), "NAMES_OUT": quote(BACKWARD_OUTPUTS)}
    src = _TEMPLATE
    for key, value in values.items():
        src = src.replace(f"@{key}@", str(value))
    return src


def backward_external(problem) -> ca.Function:
    """The compiled backward pass of ``problem`` (cached), a drop-in for
    ``compiled(backward_function(problem), True)``."""
    return compile_source(backward_source(problem.T, problem.ndx, problem.nu), "ddp_backward")
