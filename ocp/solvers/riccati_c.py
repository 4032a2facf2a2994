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
from .boxqp import ALPHAS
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
    ``compile_function(backward_function(problem))``."""
    return compile_source(backward_source(problem.T, problem.ndx, problem.nu), "ddp_backward")


_BOX_INPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "preg", "us", "u_lb", "u_ub", "limited", "k_prev")

_BOX_TEMPLATE = r"""
/* The box-constrained DDP backward pass (crocas.ocp.solvers.riccati_c) for T = @T@, ndx = @N@, nu = @M@:
   on the nodes with control limits, the gains come from Crocoddyl's BoxQP (projected Newton, Tassa
   et al. 2014), as ocp/solvers/box.py and boxqp.py do in NumPy. Feasible iterates only: no gap terms. */
#include <math.h>
#include <string.h>
#define casadi_real double
#define casadi_int long long int
#define T @T@
#define N @N@
#define M @M@
#define BLOWUP @BLOWUP@
#define QP_MAXITER 100
#define QP_TH_ACCEPT 0.1
#define QP_TH_GRAD 1e-5
#define NALPHA @NALPHA@
#define EXPORT __attribute__ ((visibility ("default")))
static const double alphas[NALPHA] = {@ALPHAS@};

static inline void gemm_acc(double *restrict C, const double *restrict A, const double *restrict B, int r, int n, int c) {
  for (int j = 0; j < c; ++j)
    for (int k = 0; k < n; ++k) {
      const double b = B[k + j * n];
      for (int i = 0; i < r; ++i) C[i + j * r] += A[i + k * r] * b;
    }
}
static inline void transpose(double *restrict D, const double *restrict S, int r, int c) {
  for (int j = 0; j < c; ++j) for (int i = 0; i < r; ++i) D[j + i * c] = S[i + j * r];
}
static int below(const double *x, int n) {
  for (int i = 0; i < n; ++i) if (!(fabs(x[i]) < BLOWUP)) return 0;
  return 1;
}
/* lower Cholesky factor of the n x n block A (leading dimension lda) into L (n x n); 0 if not PD */
static int cholesky(const double *A, int lda, double *L, int n) {
  for (int j = 0; j < n; ++j) {
    double d = A[j + j * lda];
    for (int k = 0; k < j; ++k) d -= L[j + k * n] * L[j + k * n];
    if (!(d > 0.0)) return 0;
    const double l = sqrt(d);
    L[j + j * n] = l;
    for (int i = j + 1; i < n; ++i) {
      double s = A[i + j * lda];
      for (int k = 0; k < j; ++k) s -= L[i + k * n] * L[j + k * n];
      L[i + j * n] = s / l;
    }
  }
  return 1;
}
/* x <- A^-1 x from the Cholesky factor L (n x n) */
static void chol_solve(const double *L, int n, double *x) {
  for (int i = 0; i < n; ++i) {
    double s = x[i];
    for (int k = 0; k < i; ++k) s -= L[i + k * n] * x[k];
    x[i] = s / L[i + i * n];
  }
  for (int i = n - 1; i >= 0; --i) {
    double s = x[i];
    for (int k = i + 1; k < n; ++k) s -= L[k + i * n] * x[k];
    x[i] = s / L[i + i * n];
  }
}
static void chol_inverse(const double *L, int n, double *Inv) {   /* Inv (n x n) = A^-1 */
  for (int c = 0; c < n; ++c) {
    double *x = Inv + c * n;
    for (int i = 0; i < n; ++i) x[i] = (i == c) ? 1.0 : 0.0;
    chol_solve(L, n, x);
  }
}
static double qp_value(const double *H, const double *q, const double *x) {
  double f = 0.0;
  for (int j = 0; j < M; ++j) {
    double hx = 0.0;
    for (int i = 0; i < M; ++i) hx += H[j + i * M] * x[i];   /* (Hx)_j, H symmetric up to round-off: as numpy x @ H @ x */
    f += 0.5 * x[j] * hx + q[j] * x[j];
  }
  return f;
}
/* min 1/2 x'Hx + q'x, lb <= x <= ub from xinit; x, the free set (free[0..nf)), is_clamped, and
   Hff_inv (nf_inv x nf_inv, of the last Newton step); returns 0 when a free block is not PD. */
static int box_qp(const double *H, const double *q, const double *lb, const double *ub, const double *xinit,
                  double *x, int *free_, int *nf_out, int *is_clamped, double *Hff_inv, int *nf_inv) {
  double g[M > 0 ? M : 1], dx[M > 0 ? M : 1], xn[M > 0 ? M : 1], Hff[M * M > 0 ? M * M : 1], L[M * M > 0 ? M * M : 1], rhs[M > 0 ? M : 1];
  for (int i = 0; i < M; ++i) x[i] = fmin(fmax(xinit[i], lb[i]), ub[i]);
  *nf_inv = 0;
  int nf = 0;
  for (int it = 0; it < QP_MAXITER; ++it) {
    double gmax = 0.0;
    int gnan = 0;
    for (int i = 0; i < M; ++i) {
      double s = q[i];
      for (int k = 0; k < M; ++k) s += H[i + k * M] * x[k];
      g[i] = s;
      if (isnan(s)) gnan = 1; else if (fabs(s) > gmax) gmax = fabs(s);
    }
    nf = 0;
    for (int j = 0; j < M; ++j) {
      is_clamped[j] = (x[j] == lb[j] && g[j] > 0.0) || (x[j] == ub[j] && g[j] < 0.0);
      if (!is_clamped[j]) free_[nf++] = j;
    }
    *nf_out = nf;
    if ((!gnan && gmax <= QP_TH_GRAD) || nf == 0) {
      if (it == 0) {
        for (int b = 0; b < nf; ++b) for (int a = 0; a < nf; ++a) Hff[a + b * nf] = H[free_[a] + free_[b] * M];
        if (!cholesky(Hff, nf, L, nf)) return 0;
        chol_inverse(L, nf, Hff_inv);
        *nf_inv = nf;
      }
      return 1;
    }
    for (int b = 0; b < nf; ++b) for (int a = 0; a < nf; ++a) Hff[a + b * nf] = H[free_[a] + free_[b] * M];
    if (!cholesky(Hff, nf, L, nf)) return 0;
    chol_inverse(L, nf, Hff_inv);
    *nf_inv = nf;
    for (int a = 0; a < nf; ++a) {
      double s = -q[free_[a]];
      for (int c = 0; c < M; ++c) if (is_clamped[c]) s -= H[free_[a] + c * M] * x[c];
      rhs[a] = s;
    }
    chol_solve(L, nf, rhs);
    double dmax = 0.0;
    int dnan = 0;
    for (int i = 0; i < M; ++i) dx[i] = 0.0;
    for (int a = 0; a < nf; ++a) {
      dx[free_[a]] = rhs[a] - x[free_[a]];
      if (isnan(dx[free_[a]])) dnan = 1; else if (fabs(dx[free_[a]]) > dmax) dmax = fabs(dx[free_[a]]);
    }
    if (!dnan && dmax < QP_TH_GRAD) return 1;
    const double f_old = qp_value(H, q, x);
    for (int ia = 0; ia < NALPHA; ++ia) {
      const double alpha = alphas[ia];
      for (int i = 0; i < M; ++i) xn[i] = fmin(fmax(x[i] + alpha * dx[i], lb[i]), ub[i]);
      const double f_new = qp_value(H, q, xn);
      double gd = 0.0;
      for (int i = 0; i < M; ++i) gd += g[i] * (x[i] - xn[i]);
      if (f_old - f_new > QP_TH_ACCEPT * gd) { memcpy(x, xn, sizeof(double) * M); break; }
    }
  }
  return 1;
}

#define OUT(i, scratch) (res[i] ? res[i] : (scratch))
#define SZ_VX (N * (T + 1))
#define SZ_VXX (N * N * (T + 1))

EXPORT int @NAME@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const double *Fx_ = arg[0], *Fu_ = arg[1], *Lx_ = arg[2], *Lu_ = arg[3], *Lxx_ = arg[4], *Lxu_ = arg[5];
  const double *Luu_ = arg[6], *LxT = arg[7], *LxxT = arg[8];
  const double preg = arg[9] ? arg[9][0] : 0.0;
  const double *us_ = arg[10], *lb_ = arg[11], *ub_ = arg[12], *limited = arg[13], *kprev_ = arg[14];
  double *Vx_ = OUT(0, w), *Vxx_ = OUT(1, w + SZ_VX);
  double *tmp = w + SZ_VX + SZ_VXX;
  double *A = tmp, *B = A + N * N, *FxT = B + N * M, *FuT = FxT + N * N, *L = FuT + M * N, *R = L + M * M;
  double *Qx = R + M * (N + 1), *Qu = Qx + N, *Qxx = Qu + M, *Qxu = Qxx + N * N, *Quu = Qxu + N * M;
  double *V = Quu + M * M, *Quu_inv = V + N * N, *Hinv = Quu_inv + M * M;
  double dg_u = 0.0, dq_u = 0.0;
  int ok = 1;
  double *VxT = Vx_ + T * N, *VxxT = Vxx_ + T * N * N;
  for (int i = 0; i < N * N; ++i) VxxT[i] = LxxT[i];
  for (int i = 0; i < N; ++i) VxxT[i + i * N] += preg;
  for (int i = 0; i < N; ++i) VxT[i] = LxT[i];
  for (int t = T - 1; t >= 0; --t) {
    const double *Fx = Fx_ + t * N * N, *Fu = Fu_ + t * N * M, *Lx = Lx_ + t * N, *Lu = Lu_ + t * M;
    const double *Lxx = Lxx_ + t * N * N, *Lxu = Lxu_ + t * N * M, *Luu = Luu_ + t * M * M;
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
    double *K = R, *k = R + N * M;
    if (limited[t] != 0.0) {
      double lb[M > 0 ? M : 1], ub[M > 0 ? M : 1], x[M > 0 ? M : 1];
      int free_[M > 0 ? M : 1], is_clamped[M > 0 ? M : 1], nf = 0, nf_inv = 0;
      for (int i = 0; i < M; ++i) { lb[i] = lb_[i + t * M] - us_[i + t * M]; ub[i] = ub_[i + t * M] - us_[i + t * M]; }
      if (!box_qp(Quu, Qu, lb, ub, kprev_ + t * M, x, free_, &nf, is_clamped, Hinv, &nf_inv)) { ok = 0; break; }
      /* as Crocoddyl: the free block of the last Newton step, indexed by the final free set */
      memset(Quu_inv, 0, sizeof(double) * M * M);
      const int nfi = nf < nf_inv ? nf : nf_inv;
      for (int b = 0; b < nfi; ++b) for (int a = 0; a < nfi; ++a) Quu_inv[free_[a] + free_[b] * M] = Hinv[a + b * nf_inv];
      memset(K, 0, sizeof(double) * M * N);
      for (int j = 0; j < N; ++j)              /* K = Quu_inv Qxu^T */
        for (int l = 0; l < M; ++l) {
          const double b = Qxu[j + l * N];
          for (int i = 0; i < M; ++i) K[i + j * M] += Quu_inv[i + l * M] * b;
        }
      for (int i = 0; i < M; ++i) k[i] = -x[i];
      for (int i = 0; i < M; ++i) if (is_clamped[i]) Qu[i] = 0.0;
    } else {
      if (!cholesky(Quu, M, L, M)) { ok = 0; break; }
      for (int j = 0; j < N; ++j) for (int i = 0; i < M; ++i) R[i + j * M] = Qxu[j + i * N];
      for (int i = 0; i < M; ++i) R[i + N * M] = Qu[i];
      for (int c = 0; c < N + 1; ++c) chol_solve(L, M, R + c * M);
    }
    double quuk[M > 0 ? M : 1];
    for (int i = 0; i < M; ++i) {
      double s = 0.0;
      for (int c = 0; c < M; ++c) s += Quu[i + c * M] * k[c];
      quuk[i] = s;
    }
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
    if (!(below(Vx, N) && below(Vxx, N * N))) { ok = 0; break; }
    for (int i = 0; i < M; ++i) { dg_u += Qu[i] * k[i]; dq_u -= k[i] * quuk[i]; }
    if (res[2]) memcpy(res[2] + t * M * N, K, sizeof(double) * M * N);
    if (res[3]) memcpy(res[3] + t * M, k, sizeof(double) * M);
    if (res[4]) memcpy(res[4] + t * N, Qx, sizeof(double) * N);
    if (res[5]) memcpy(res[5] + t * M, Qu, sizeof(double) * M);
    if (res[6]) memcpy(res[6] + t * N * N, Qxx, sizeof(double) * N * N);
    if (res[7]) memcpy(res[7] + t * N * M, Qxu, sizeof(double) * N * M);
    if (res[8]) memcpy(res[8] + t * M * M, Quu, sizeof(double) * M * M);
    if (res[9]) memcpy(res[9] + t * M, quuk, sizeof(double) * M);
  }
  if (res[10]) res[10][0] = ok ? 1.0 : 0.0;
  if (res[11]) res[11][0] = dg_u;
  if (res[12]) res[12][0] = dq_u;
  if (res[13]) res[13][0] = 0.0;
  if (res[14]) res[14][0] = 0.0;
  return 0;
}

static const casadi_int sp_in[15][3] = {
  {N, T * N, 1}, {N, T * M, 1}, {N, T, 1}, {M, T, 1}, {N, T * N, 1}, {N, T * M, 1}, {M, T * M, 1},
  {N, 1, 1}, {N, N, 1}, {1, 1, 1}, {M, T, 1}, {M, T, 1}, {M, T, 1}, {1, T, 1}, {M, T, 1}};
static const casadi_int sp_out[15][3] = {
  {N, T + 1, 1}, {N, (T + 1) * N, 1}, {M, T * N, 1}, {M, T, 1}, {N, T, 1}, {M, T, 1}, {N, T * N, 1},
  {N, T * M, 1}, {M, T * M, 1}, {M, T, 1}, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}};
static const char* names_in[15] = {@NAMES_IN@};
static const char* names_out[15] = {@NAMES_OUT@};

EXPORT int @NAME@_checkout(void) { return 0; }
EXPORT void @NAME@_release(int mem) {}
EXPORT void @NAME@_incref(void) {}
EXPORT void @NAME@_decref(void) {}
EXPORT casadi_int @NAME@_n_in(void) { return 15; }
EXPORT casadi_int @NAME@_n_out(void) { return 15; }
EXPORT casadi_real @NAME@_default_in(casadi_int i) { return 0; }
EXPORT const char* @NAME@_name_in(casadi_int i) { return (i >= 0 && i < 15) ? names_in[i] : 0; }
EXPORT const char* @NAME@_name_out(casadi_int i) { return (i >= 0 && i < 15) ? names_out[i] : 0; }
EXPORT const casadi_int* @NAME@_sparsity_in(casadi_int i) { return (i >= 0 && i < 15) ? sp_in[i] : 0; }
EXPORT const casadi_int* @NAME@_sparsity_out(casadi_int i) { return (i >= 0 && i < 15) ? sp_out[i] : 0; }
EXPORT int @NAME@_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {
  if (sz_arg) *sz_arg = 15;
  if (sz_res) *sz_res = 15;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = SZ_VX + SZ_VXX + 6 * N * N + 4 * N * M + 4 * M * M + M * (N + 1) + 3 * N + 2 * M + 8;
  return 0;
}
"""


def _fill(template: str, values: dict) -> str:
    for key, value in values.items():
        template = template.replace(f"@{key}@", str(value))
    return template


def box_backward_source(T: int, ndx: int, nu: int, name: str = "ddp_box_backward") -> str:
    """The C source of the box-constrained backward pass for these sizes (inputs ``_BOX_INPUTS``,
    outputs ``BACKWARD_OUTPUTS``; the gap terms are zero: it runs on feasible iterates only)."""
    quote = lambda names: ", ".join(f'"{n}"' for n in names)  # noqa: E731
    return _fill(_BOX_TEMPLATE, {"T": T, "N": ndx, "M": nu, "BLOWUP": repr(float(BLOWUP)), "NAME": name,
                                 "NALPHA": len(ALPHAS), "ALPHAS": ", ".join(repr(a) for a in ALPHAS),
                                 "NAMES_IN": quote(_BOX_INPUTS), "NAMES_OUT": quote(BACKWARD_OUTPUTS)})


def box_backward_external(problem) -> ca.Function:
    """The compiled box-constrained backward pass of ``problem`` (cached)."""
    return compile_source(box_backward_source(problem.T, problem.ndx, problem.nu), "ddp_box_backward")
