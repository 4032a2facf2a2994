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

from ..codegen import compile_source, external_api, with_fixed_inputs
from .boxqp import ALPHAS
from .kernels import BACKWARD_OUTPUTS, BLOWUP

_INPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "fs", "preg", "infeas", "T")
_BOX_INPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "preg", "us", "u_lb", "u_ub", "limited", "k_prev", "T")

#: Helpers and the per-node pieces both passes share (sizes are compile-time constants).
_PRELUDE = r"""
#include <math.h>
#include <string.h>
#define casadi_real double
#define casadi_int long long int
#define N @N@
#define M @M@
#define M1 (M > 0 ? M : 1)
#define BLOWUP @BLOWUP@
#define EXPORT __attribute__ ((visibility ("default")))
#define SZ_VX (N * (T + 1))
#define SZ_VXX (N * N * (T + 1))
#define OUT(i, scratch) (res[i] ? res[i] : (scratch))

/* C (r x c) += A (r x n) B (n x c), column-major; the inner loop runs down a column (vectorised). */
static inline void gemm_acc(double *restrict C, const double *restrict A, const double *restrict B, int r, int n, int c) {
  for (int j = 0; j < c; ++j)
    for (int k = 0; k < n; ++k) {
      const double b = B[k + j * n];
      for (int i = 0; i < r; ++i) C[i + j * r] += A[i + k * r] * b;
    }
}
/* C (n x n) += P for a symmetric product P = A (n x k) B (k x n): P's lower triangle (i >= j) is
   computed in S (n x n scratch) and added to both triangles of C (which need not be symmetric) */
static inline void gemm_acc_sym(double *restrict C, const double *restrict A, const double *restrict B, int n, int kk,
                                double *restrict S) {
  for (int j = 0; j < n; ++j) {
    for (int i = j; i < n; ++i) S[i + j * n] = 0.0;
    for (int k = 0; k < kk; ++k) {
      const double b = B[k + j * kk];
      for (int i = j; i < n; ++i) S[i + j * n] += A[i + k * n] * b;
    }
  }
  for (int j = 0; j < n; ++j) {
    C[j + j * n] += S[j + j * n];
    for (int i = j + 1; i < n; ++i) { C[i + j * n] += S[i + j * n]; C[j + i * n] += S[i + j * n]; }
  }
}
static inline void transpose(double *restrict D, const double *restrict S, int r, int c) {
  for (int j = 0; j < c; ++j) for (int i = 0; i < r; ++i) D[j + i * c] = S[i + j * r];
}
static int below(const double *x, int n) {           /* every |x| < BLOWUP (false for NaN) */
  for (int i = 0; i < n; ++i) if (!(fabs(x[i]) < BLOWUP)) return 0;
  return 1;
}
/* lower Cholesky factor of the n x n block A (leading dimension lda) into L (n x n); 0 if a pivot is <= 0 or NaN */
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
/* X <- A^-1 X for the nc right-hand sides stored as the rows of X (nc x n, column-major: X[c + i * nc]),
   A = L L^T; each substitution step updates all right-hand sides at once (contiguous, vectorised) */
static void chol_solve_rows(const double *L, int n, double *restrict X, int nc) {
  for (int i = 0; i < n; ++i) {
    double *xi = X + i * nc;
    for (int k = 0; k < i; ++k) {
      const double l = L[i + k * n], *xk = X + k * nc;
      for (int c = 0; c < nc; ++c) xi[c] -= l * xk[c];
    }
    const double d = L[i + i * n];
    for (int c = 0; c < nc; ++c) xi[c] /= d;
  }
  for (int i = n - 1; i >= 0; --i) {
    double *xi = X + i * nc;
    for (int k = i + 1; k < n; ++k) {
      const double l = L[k + i * n], *xk = X + k * nc;
      for (int c = 0; c < nc; ++c) xi[c] -= l * xk[c];
    }
    const double d = L[i + i * n];
    for (int c = 0; c < nc; ++c) xi[c] /= d;
  }
}
static void chol_solve(const double *L, int n, double *x) {   /* x <- A^-1 x */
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

typedef struct {      /* one node's Q-function and gains */
  double A[N * N], B[N * M1], FxT[N * N], FuT[M1 * N], L[M1 * M1], R[M1 * (N + 1)], Rt[(N + 1) * M1];
  double Qx[N], Qu[M1], Qxx[N * N], Qxu[N * M1], Quu[M1 * M1], quuk[M1], V[N * N];
} Node;

/* Qx, Qu, Qxx, Qxu, Quu of node t from its derivatives and the next node's V'x, V'xx */
static void q_terms(Node *q, const double *Fx, const double *Fu, const double *Lx, const double *Lu, const double *Lxx,
                    const double *Lxu, const double *Luu, const double *Vxp, const double *Vxxp, double preg) {
  memset(q->A, 0, sizeof(double) * N * N);
  memset(q->B, 0, sizeof(double) * N * M);
  gemm_acc(q->A, Vxxp, Fx, N, N, N);
  gemm_acc(q->B, Vxxp, Fu, N, N, M);
  transpose(q->FxT, Fx, N, N);
  transpose(q->FuT, Fu, N, M);
  for (int i = 0; i < N; ++i) q->Qx[i] = Lx[i];
  gemm_acc(q->Qx, q->FxT, Vxp, N, N, 1);
  for (int i = 0; i < M; ++i) q->Qu[i] = Lu[i];
  gemm_acc(q->Qu, q->FuT, Vxp, M, N, 1);
  memcpy(q->Qxx, Lxx, sizeof(double) * N * N);
  gemm_acc_sym(q->Qxx, q->FxT, q->A, N, N, q->V);   /* Fx^T V'xx Fx is symmetric (V: scratch until value_update) */
  memcpy(q->Qxu, Lxu, sizeof(double) * N * M);
  gemm_acc(q->Qxu, q->FxT, q->B, N, N, M);
  memcpy(q->Quu, Luu, sizeof(double) * M * M);
  gemm_acc(q->Quu, q->FuT, q->B, M, N, M);
  for (int i = 0; i < M; ++i) q->Quu[i + i * M] += preg;
}

/* [K k] = Quu^-1 [Qxu^T Qu] into q->R (K: M x N, then k); 0 if Quu is not positive definite */
static int unconstrained_gains(Node *q) {
  if (!cholesky(q->Quu, M, q->L, M)) return 0;
  for (int i = 0; i < M; ++i) {   /* row i of [Qxu^T Qu] is column i of Qxu, then Qu[i] */
    memcpy(q->Rt + i * (N + 1), q->Qxu + i * N, sizeof(double) * N);
    q->Rt[N + i * (N + 1)] = q->Qu[i];
  }
  chol_solve_rows(q->L, M, q->Rt, N + 1);
  transpose(q->R, q->Rt, N + 1, M);
  return 1;
}

/* Vx = Qx - K^T Qu, Vxx = sym(Qxx - Qxu K) + preg I, Quuk = Quu k; accumulates Qu.k and -k.Quuk */
static void value_update(Node *q, double preg, double *Vx, double *Vxx, double *dg_u, double *dq_u) {
  const double *K = q->R, *k = q->R + N * M;
  for (int i = 0; i < M; ++i) {
    double s = 0.0;
    for (int c = 0; c < M; ++c) s += q->Quu[i + c * M] * k[c];
    q->quuk[i] = s;
  }
  for (int i = 0; i < N; ++i) {
    double s = q->Qx[i];
    for (int j = 0; j < M; ++j) s -= K[j + i * M] * q->Qu[j];
    Vx[i] = s;
  }
  /* sym(Qxx - Qxu K) = sym(Qxx) - Qxu Quu^-1 Qxu^T: the lower triangle, mirrored (Crocoddyl
     symmetrises the full difference; the two differ by round-off) */
  for (int j = 0; j < N; ++j)
    for (int i = j; i < N; ++i) q->V[i + j * N] = 0.5 * (q->Qxx[i + j * N] + q->Qxx[j + i * N]);
  for (int j = 0; j < N; ++j)
    for (int l = 0; l < M; ++l) {
      const double b = K[l + j * M];
      for (int i = j; i < N; ++i) q->V[i + j * N] -= q->Qxu[i + l * N] * b;
    }
  for (int j = 0; j < N; ++j) {
    Vxx[j + j * N] = q->V[j + j * N] + preg;
    for (int i = j + 1; i < N; ++i) Vxx[i + j * N] = Vxx[j + i * N] = q->V[i + j * N];
  }
  for (int i = 0; i < M; ++i) { *dg_u += q->Qu[i] * k[i]; *dq_u -= k[i] * q->quuk[i]; }
}

/* the per-node outputs K, k, Qx, Qu, Qxx, Qxu, Quu, Quuk (res[2..9]) of node t */
static void write_node(casadi_real **res, int t, const Node *q) {
  if (res[2]) memcpy(res[2] + t * M * N, q->R, sizeof(double) * M * N);
  if (res[3]) memcpy(res[3] + t * M, q->R + N * M, sizeof(double) * M);
  if (res[4]) memcpy(res[4] + t * N, q->Qx, sizeof(double) * N);
  if (res[5]) memcpy(res[5] + t * M, q->Qu, sizeof(double) * M);
  if (res[6]) memcpy(res[6] + t * N * N, q->Qxx, sizeof(double) * N * N);
  if (res[7]) memcpy(res[7] + t * N * M, q->Qxu, sizeof(double) * N * M);
  if (res[8]) memcpy(res[8] + t * M * M, q->Quu, sizeof(double) * M * M);
  if (res[9]) memcpy(res[9] + t * M, q->quuk, sizeof(double) * M);
}
"""

_BACKWARD = r"""
/* The DDP backward pass (crocas.ocp.solvers.riccati_c) for ndx = @N@, nu = @M@ and the horizon T of input 12. */
EXPORT int @NAME@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const int T = (int) arg[12][0];
  const double *Fx = arg[0], *Fu = arg[1], *Lx = arg[2], *Lu = arg[3], *Lxx = arg[4], *Lxu = arg[5], *Luu = arg[6];
  const double *LxT = arg[7], *LxxT = arg[8], *fs = arg[9];
  const double preg = arg[10] ? arg[10][0] : 0.0, infeas = arg[11] ? arg[11][0] : 0.0;
  double *Vx = OUT(0, w), *Vxx = OUT(1, w + SZ_VX);
  Node *q = (Node *) (w + SZ_VX + SZ_VXX);
  double dg_u = 0.0, dq_u = 0.0, dg_f = 0.0, dq_f = 0.0, Vfs[N];
  int ok = 1;
  double *VxT = Vx + T * N, *VxxT = Vxx + T * N * N;
  const double *fsT = fs + T * N;
  for (int i = 0; i < N * N; ++i) VxxT[i] = LxxT[i];
  for (int i = 0; i < N; ++i) VxxT[i + i * N] += preg;
  for (int i = 0; i < N; ++i) {
    double s = 0.0;
    for (int c = 0; c < N; ++c) s += VxxT[i + c * N] * fsT[c];
    VxT[i] = LxT[i] + infeas * s;
  }
  for (int t = T - 1; t >= 0; --t) {
    q_terms(q, Fx + t * N * N, Fu + t * N * M, Lx + t * N, Lu + t * M, Lxx + t * N * N, Lxu + t * N * M, Luu + t * M * M,
            Vx + (t + 1) * N, Vxx + (t + 1) * N * N, preg);
    if (!unconstrained_gains(q)) { ok = 0; break; }
    double *vx = Vx + t * N, *vxx = Vxx + t * N * N;
    const double *f = fs + t * N;
    value_update(q, preg, vx, vxx, &dg_u, &dq_u);
    for (int i = 0; i < N; ++i) {
      double s = 0.0;
      for (int c = 0; c < N; ++c) s += vxx[i + c * N] * f[c];
      Vfs[i] = s;
    }
    for (int i = 0; i < N; ++i) vx[i] += infeas * Vfs[i];
    for (int i = 0; i < N; ++i) { dg_f -= vx[i] * f[i]; dq_f += f[i] * Vfs[i]; }
    write_node(res, t, q);
  }
  ok = ok && below(Vx, SZ_VX) && below(Vxx, SZ_VXX);
  for (int i = 0; i < N; ++i) {
    double v = 0.0;
    for (int c = 0; c < N; ++c) v += VxxT[i + c * N] * fsT[c];
    dg_f -= VxT[i] * fsT[i];
    dq_f += fsT[i] * v;
  }
  if (res[10]) res[10][0] = ok ? 1.0 : 0.0;
  if (res[11]) res[11][0] = dg_u;
  if (res[12]) res[12][0] = dq_u;
  if (res[13]) res[13][0] = dg_f;
  if (res[14]) res[14][0] = dq_f;
  return 0;
}
"""

_BOX_BACKWARD = r"""
/* The box-constrained DDP backward pass (crocas.ocp.solvers.riccati_c) for ndx = @N@, nu = @M@ and the horizon T
   of input 15:
   on the nodes with control limits, the gains come from a box QP (the exact active-set solver, or
   Crocoddyl 3.2's BoxQP), as ocp/solvers/box.py and boxqp.py do in NumPy. Feasible iterates only: no gap terms. */
#define QP_MAXITER 100
#define QP_TH_ACCEPT 0.1
#define QP_TH_GRAD 1e-5
#define NALPHA @NALPHA@
static const double alphas[NALPHA] = {@ALPHAS@};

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
    for (int i = 0; i < M; ++i) hx += H[j + i * M] * x[i];
    f += 0.5 * x[j] * hx + q[j] * x[j];
  }
  return f;
}
static void qp_gradient(const double *H, const double *q, const double *x, double *g) {   /* g = q + H x */
  for (int i = 0; i < M; ++i) {
    double s = q[i];
    for (int k = 0; k < M; ++k) s += H[i + k * M] * x[k];
    g[i] = s;
  }
}
static void free_block(const double *H, const int *free_, int nf, double *Hff) {   /* Hff = H[free, free] */
  for (int b = 0; b < nf; ++b) for (int a = 0; a < nf; ++a) Hff[a + b * nf] = H[free_[a] + free_[b] * M];
}
/* min 1/2 x'Hx + q'x, lb <= x <= ub from xinit by the primal active-set method of boxqp.py box_qp: x, the
   free set (free_[0..nf)), is_clamped (the working set) and Hff_inv (nf x nf) of the final free
   set; 0 when a free block is not positive definite. */
static int box_qp(const double *H, const double *q, const double *lb, const double *ub, const double *xinit,
                  double *x, int *free_, int *nf_out, int *is_clamped, double *Hff_inv) {
  double g[M1], Hff[M1 * M1], L[M1 * M1], xs[M1];
  for (int i = 0; i < M; ++i) x[i] = fmin(fmax(xinit[i], lb[i]), ub[i]);
  qp_gradient(H, q, x, g);
  for (int i = 0; i < M; ++i) is_clamped[i] = (x[i] == lb[i] && g[i] > 0.0) || (x[i] == ub[i] && g[i] < 0.0);
  int optimal_on_free = 0, nf = 0;
  for (int it = 0; it < 10 * M + 10; ++it) {
    nf = 0;
    for (int j = 0; j < M; ++j) if (!is_clamped[j]) free_[nf++] = j;
    if (optimal_on_free || nf == 0) {   /* release the bound with the most negative multiplier, or stop */
      double gmax = 0.0, lam_min = INFINITY;
      int release = -1;
      qp_gradient(H, q, x, g);
      for (int i = 0; i < M; ++i) if (fabs(g[i]) > gmax) gmax = fabs(g[i]);
      for (int i = 0; i < M; ++i) {
        if (!is_clamped[i]) continue;
        const double lam = x[i] == lb[i] ? g[i] : -g[i];
        if (lam < lam_min) { lam_min = lam; release = i; }
      }
      if (release < 0 || !(lam_min < -1e-12 * fmax(1.0, gmax))) break;
      is_clamped[release] = 0;
      optimal_on_free = 0;
      continue;
    }
    free_block(H, free_, nf, Hff);
    if (!cholesky(Hff, nf, L, nf)) return 0;
    for (int a = 0; a < nf; ++a) {
      double s = -q[free_[a]];
      for (int c = 0; c < M; ++c) if (is_clamped[c]) s -= H[free_[a] + c * M] * x[c];
      xs[a] = s;
    }
    chol_solve(L, nf, xs);
    double step = 1.0;
    int block = -1;
    for (int a = 0; a < nf; ++a) {
      const int i = free_[a];
      const double p = xs[a] - x[i];
      const double room = p < 0.0 ? (lb[i] - x[i]) / p : (p > 0.0 ? (ub[i] - x[i]) / p : INFINITY);
      if (room < step) { step = room; block = a; }
    }
    if (block < 0) {
      for (int a = 0; a < nf; ++a) x[free_[a]] = xs[a];
      optimal_on_free = 1;
    } else {
      const int i = free_[block];
      const int down = xs[block] - x[i] < 0.0;
      for (int a = 0; a < nf; ++a) x[free_[a]] += step * (xs[a] - x[free_[a]]);
      x[i] = down ? lb[i] : ub[i];
      is_clamped[i] = 1;
    }
  }
  nf = 0;
  for (int j = 0; j < M; ++j) if (!is_clamped[j]) free_[nf++] = j;
  *nf_out = nf;
  free_block(H, free_, nf, Hff);
  if (!cholesky(Hff, nf, L, nf)) return 0;
  chol_inverse(L, nf, Hff_inv);
  return 1;
}

/* Crocoddyl 3.2's BoxQP::solve as written (ocp/solvers/boxqp.py box_qp_crocoddyl): a Newton step on the
   free set of every iteration, the line search against the gradient with its free entries negated, and
   a stop when the free gradient before the step was at most th_grad; free set and Hff_inv of the last
   iteration. Same outputs as box_qp. */
static int box_qp_crocoddyl(const double *H, const double *q, const double *lb, const double *ub, const double *xinit,
                            double *x, int *free_, int *nf_out, int *is_clamped, double *Hff_inv) {
  double g[M1], dx[M1], xn[M1], Hff[M1 * M1], L[M1 * M1], qf[M1];
  for (int i = 0; i < M; ++i) x[i] = fmin(fmax(xinit[i], lb[i]), ub[i]);
  for (int it = 0; it < QP_MAXITER; ++it) {
    int nf = 0;
    qp_gradient(H, q, x, g);
    for (int j = 0; j < M; ++j) {
      is_clamped[j] = (x[j] == lb[j] && g[j] > 0.0) || (x[j] == ub[j] && g[j] < 0.0);
      if (!is_clamped[j]) free_[nf++] = j;
    }
    *nf_out = nf;
    free_block(H, free_, nf, Hff);
    if (!cholesky(Hff, nf, L, nf)) return 0;
    chol_inverse(L, nf, Hff_inv);
      double qmax = 0.0;
    int qnan = 0;
    for (int a = 0; a < nf; ++a) {   /* the free gradient q_f + H_ff x_f + H_fc x_c = g on the free set */
      qf[a] = g[free_[a]];
      if (isnan(qf[a])) qnan = 1; else if (fabs(qf[a]) > qmax) qmax = fabs(qf[a]);
    }
    for (int i = 0; i < M; ++i) dx[i] = 0.0;
    for (int a = 0; a < nf; ++a) dx[a] = -qf[a];
    chol_solve(L, nf, dx);
    for (int a = nf - 1; a >= 0; --a) { const double v = dx[a]; dx[a] = 0.0; dx[free_[a]] = v; }
    for (int a = 0; a < nf; ++a) g[free_[a]] = -qf[a];
    const double f_old = qp_value(H, q, x);
    for (int ia = 0; ia < NALPHA; ++ia) {
      for (int i = 0; i < M; ++i) xn[i] = fmin(fmax(x[i] + alphas[ia] * dx[i], lb[i]), ub[i]);
      const double f_new = qp_value(H, q, xn);
      double gd = 0.0;
      for (int i = 0; i < M; ++i) gd += g[i] * (x[i] - xn[i]);
      if (f_old - f_new > QP_TH_ACCEPT * gd) { memcpy(x, xn, sizeof(double) * M); break; }
    }
    if (nf == 0 || (!qnan && qmax <= QP_TH_GRAD)) return 1;
  }
  return 1;
}

/* the box QP's gains at a limited node: K = Quu_ff^-1 Qux on the free controls, k = -x, clamped Qu zeroed */
static int box_gains(Node *q, const double *us, const double *lb_, const double *ub_, const double *k_prev) {
  double lb[M1], ub[M1], x[M1], Hinv[M1 * M1], Quu_inv[M1 * M1];
  int free_[M1], is_clamped[M1], nf = 0;
  for (int i = 0; i < M; ++i) { lb[i] = lb_[i] - us[i]; ub[i] = ub_[i] - us[i]; }
  if (!@BOXQP@(q->Quu, q->Qu, lb, ub, k_prev, x, free_, &nf, is_clamped, Hinv)) return 0;
  /* the free block's inverse (for Crocoddyl's BoxQP: of its last iteration's free set) */
  memset(Quu_inv, 0, sizeof(double) * M * M);
  for (int b = 0; b < nf; ++b) for (int a = 0; a < nf; ++a) Quu_inv[free_[a] + free_[b] * M] = Hinv[a + b * nf];
  double *K = q->R, *k = q->R + N * M;
  memset(K, 0, sizeof(double) * M * N);
  for (int j = 0; j < N; ++j)
    for (int l = 0; l < M; ++l) {
      const double b = q->Qxu[j + l * N];
      for (int i = 0; i < M; ++i) K[i + j * M] += Quu_inv[i + l * M] * b;
    }
  for (int i = 0; i < M; ++i) k[i] = -x[i];
  for (int i = 0; i < M; ++i) if (is_clamped[i]) q->Qu[i] = 0.0;
  return 1;
}

EXPORT int @NAME@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const int T = (int) arg[15][0];
  const double *Fx = arg[0], *Fu = arg[1], *Lx = arg[2], *Lu = arg[3], *Lxx = arg[4], *Lxu = arg[5], *Luu = arg[6];
  const double *LxT = arg[7], *LxxT = arg[8];
  const double preg = arg[9] ? arg[9][0] : 0.0;
  const double *us = arg[10], *u_lb = arg[11], *u_ub = arg[12], *limited = arg[13], *k_prev = arg[14];
  double *Vx = OUT(0, w), *Vxx = OUT(1, w + SZ_VX);
  Node *q = (Node *) (w + SZ_VX + SZ_VXX);
  double dg_u = 0.0, dq_u = 0.0;
  int ok = 1;
  for (int i = 0; i < N * N; ++i) Vxx[T * N * N + i] = LxxT[i];
  for (int i = 0; i < N; ++i) Vxx[T * N * N + i + i * N] += preg;
  for (int i = 0; i < N; ++i) Vx[T * N + i] = LxT[i];
  for (int t = T - 1; t >= 0; --t) {
    q_terms(q, Fx + t * N * N, Fu + t * N * M, Lx + t * N, Lu + t * M, Lxx + t * N * N, Lxu + t * N * M, Luu + t * M * M,
            Vx + (t + 1) * N, Vxx + (t + 1) * N * N, preg);
    const int gains = limited[t] != 0.0 ? box_gains(q, us + t * M, u_lb + t * M, u_ub + t * M, k_prev + t * M)
                                        : unconstrained_gains(q);
    if (!gains) { ok = 0; break; }
    value_update(q, preg, Vx + t * N, Vxx + t * N * N, &dg_u, &dq_u);
    if (!(below(Vx + t * N, N) && below(Vxx + t * N * N, N * N))) { ok = 0; break; }
    write_node(res, t, q);
  }
  if (res[10]) res[10][0] = ok ? 1.0 : 0.0;
  if (res[11]) res[11][0] = dg_u;
  if (res[12]) res[12][0] = dq_u;
  if (res[13]) res[13][0] = 0.0;
  if (res[14]) res[14][0] = 0.0;
  return 0;
}
"""


_SHAPES = {  # (rows, cols) of every input and output, as C expressions of T, N, M
    "Fx": ("N", "T * N"), "Fu": ("N", "T * M"), "Lx": ("N", "T"), "Lu": ("M", "T"), "Lxx": ("N", "T * N"),
    "Lxu": ("N", "T * M"), "Luu": ("M", "T * M"), "Lx_T": ("N", "1"), "Lxx_T": ("N", "N"), "fs": ("N", "T + 1"),
    "preg": ("1", "1"), "infeas": ("1", "1"), "us": ("M", "T"), "u_lb": ("M", "T"), "u_ub": ("M", "T"),
    "limited": ("1", "T"), "k_prev": ("M", "T"),
    "Vx": ("N", "T + 1"), "Vxx": ("N", "(T + 1) * N"), "K": ("M", "T * N"), "k": ("M", "T"), "Qx": ("N", "T"),
    "Qu": ("M", "T"), "Qxx": ("N", "T * N"), "Qxu": ("N", "T * M"), "Quu": ("M", "T * M"), "Quuk": ("M", "T"),
    "ok": ("1", "1"), "dg_u": ("1", "1"), "dq_u": ("1", "1"), "dg_f": ("1", "1"), "dq_f": ("1", "1"), "T": ("1", "1"),
}


def _source(body: str, inputs: tuple[str, ...], ndx: int, nu: int, name: str, boxqp: str = "box_qp") -> str:
    values = {"N": ndx, "M": nu, "BLOWUP": repr(float(BLOWUP)), "NAME": name, "BOXQP": boxqp,
              "NALPHA": len(ALPHAS), "ALPHAS": ", ".join(repr(a) for a in ALPHAS)}
    src = _PRELUDE + body
    for key, value in values.items():
        src = src.replace(f"@{key}@", str(value))
    rows = lambda keys: [(k, *_SHAPES[k]) for k in keys]  # noqa: E731
    work = "SZ_VX + SZ_VXX + (sizeof(Node) + sizeof(double) - 1) / sizeof(double)"   # V, Vxx when not requested, one Node
    return src + external_api(name, rows(inputs), rows(BACKWARD_OUTPUTS), shape=("T",), sz_w=work)


def backward_source(ndx: int, nu: int, name: str = "ddp_backward") -> str:
    """The C source of the backward pass for these sizes, any horizon (inputs ``_INPUTS``, outputs
    ``BACKWARD_OUTPUTS``)."""
    return _source(_BACKWARD, _INPUTS, ndx, nu, name)


#: ``boxqp=`` names (as :data:`~crocas.ocp.solvers.boxqp.BOX_QPS`) → the C box-QP functions.
_BOX_QP_C = {"active_set": "box_qp", "crocoddyl": "box_qp_crocoddyl"}


def box_backward_source(ndx: int, nu: int, name: str = "ddp_box_backward", boxqp: str = "active_set") -> str:
    """The C source of the box-constrained backward pass for these sizes, any horizon (inputs
    ``_BOX_INPUTS``, outputs ``BACKWARD_OUTPUTS``; the gap terms are zero: it runs on feasible
    iterates only), with the box-QP variant ``boxqp``."""
    return _source(_BOX_BACKWARD, _BOX_INPUTS, ndx, nu, name, _BOX_QP_C[boxqp])


def backward_external(problem) -> ca.Function:
    """The compiled backward pass of ``problem`` (cached per ``(ndx, nu)``: one library for every
    horizon), a drop-in for ``compile_function(backward_function(problem))``."""
    ext = compile_source(backward_source(problem.ndx, problem.nu), "ddp_backward", shape=[problem.T])
    return with_fixed_inputs(ext, {"T": problem.T})


def box_backward_external(problem, boxqp: str = "active_set") -> ca.Function:
    """The compiled box-constrained backward pass of ``problem`` with the box QP ``boxqp`` (cached
    per ``(ndx, nu, boxqp)``)."""
    ext = compile_source(box_backward_source(problem.ndx, problem.nu, boxqp=boxqp), "ddp_box_backward", shape=[problem.T])
    return with_fixed_inputs(ext, {"T": problem.T})
