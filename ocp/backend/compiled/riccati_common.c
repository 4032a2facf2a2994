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

/* Dense products, column-major, register blocked: a block of 8 rows x 4 columns of C stays in eight vector
   registers while k runs (gcc's vector extensions: AVX/AVX-512 with -march=native, SSE pairs without). Every
   entry of C is accumulated over k in order 0, 1, ..., n - 1, as a plain triple loop would. */
typedef double vd4 __attribute__((vector_size(32), aligned(8)));
static inline vd4 ld4(const double *p) { vd4 v; memcpy(&v, p, sizeof v); return v; }
static inline void st4(double *p, vd4 v) { memcpy(p, &v, sizeof v); }

/* C (r x c) += A (r x n) B (n x c) on the rows i >= first(j) of each column j, where first(j) is 0, or with
   lower != 0 the first row of the 8-row block holding row j (at least the lower triangle of a square C) */
static inline void gemm_acc_rows(double *restrict C, const double *restrict A, const double *restrict B, int r, int n, int c,
                                 int lower) {
  for (int j = 0; j + 4 <= c; j += 4) {
    const double *b0 = B + j * n, *b1 = b0 + n, *b2 = b1 + n, *b3 = b2 + n;
    double *c0 = C + j * r, *c1 = c0 + r, *c2 = c1 + r, *c3 = c2 + r;
    int i = lower ? (j / 8) * 8 : 0;
    for (; i + 8 <= r; i += 8) {
      vd4 x00 = ld4(c0 + i), x01 = ld4(c1 + i), x02 = ld4(c2 + i), x03 = ld4(c3 + i);
      vd4 x10 = ld4(c0 + i + 4), x11 = ld4(c1 + i + 4), x12 = ld4(c2 + i + 4), x13 = ld4(c3 + i + 4);
      for (int k = 0; k < n; ++k) {
        const vd4 a0 = ld4(A + i + k * r), a1 = ld4(A + i + 4 + k * r);
        const double s0 = b0[k], s1 = b1[k], s2 = b2[k], s3 = b3[k];
        x00 += a0 * s0; x01 += a0 * s1; x02 += a0 * s2; x03 += a0 * s3;
        x10 += a1 * s0; x11 += a1 * s1; x12 += a1 * s2; x13 += a1 * s3;
      }
      st4(c0 + i, x00); st4(c1 + i, x01); st4(c2 + i, x02); st4(c3 + i, x03);
      st4(c0 + i + 4, x10); st4(c1 + i + 4, x11); st4(c2 + i + 4, x12); st4(c3 + i + 4, x13);
    }
    for (; i + 4 <= r; i += 4) {
      vd4 x0 = ld4(c0 + i), x1 = ld4(c1 + i), x2 = ld4(c2 + i), x3 = ld4(c3 + i);
      for (int k = 0; k < n; ++k) {
        const vd4 a = ld4(A + i + k * r);
        x0 += a * b0[k]; x1 += a * b1[k]; x2 += a * b2[k]; x3 += a * b3[k];
      }
      st4(c0 + i, x0); st4(c1 + i, x1); st4(c2 + i, x2); st4(c3 + i, x3);
    }
    for (; i < r; ++i) {
      double x0 = c0[i], x1 = c1[i], x2 = c2[i], x3 = c3[i];
      for (int k = 0; k < n; ++k) {
        const double a = A[i + k * r];
        x0 += a * b0[k]; x1 += a * b1[k]; x2 += a * b2[k]; x3 += a * b3[k];
      }
      c0[i] = x0; c1[i] = x1; c2[i] = x2; c3[i] = x3;
    }
  }
  for (int jj = c - c % 4; jj < c; ++jj) {   /* the last c mod 4 columns, one at a time */
    const double *b = B + jj * n;
    double *cc = C + jj * r;
    for (int k = 0; k < n; ++k) {
      const double s = b[k];
      for (int i = lower ? (jj / 8) * 8 : 0; i < r; ++i) cc[i] += A[i + k * r] * s;
    }
  }
}
/* C (r x c) += A (r x n) B (n x c) */
static inline void gemm_acc(double *restrict C, const double *restrict A, const double *restrict B, int r, int n, int c) {
  gemm_acc_rows(C, A, B, r, n, c, 0);
}
/* C (n x n) += P for a symmetric product P = A (n x k) B (k x n): P's lower triangle (i >= j) is
   computed in S (n x n scratch) and added to both triangles of C (which need not be symmetric) */
static inline void gemm_acc_sym(double *restrict C, const double *restrict A, const double *restrict B, int n, int kk,
                                double *restrict S) {
  memset(S, 0, sizeof(double) * n * n);
  gemm_acc_rows(S, A, B, n, kk, n, 1);
  for (int j = 0; j < n; ++j) {
    C[j + j * n] += S[j + j * n];
    for (int i = j + 1; i < n; ++i) { C[i + j * n] += S[i + j * n]; C[j + i * n] += S[i + j * n]; }
  }
}
static inline void transpose(double *restrict D, const double *restrict S, int r, int c) {
  for (int j = 0; j < c; ++j) for (int i = 0; i < r; ++i) D[j + i * c] = S[i + j * r];
}
static int below(const double *x, int n) {           /* every |x| < BLOWUP (false for NaN) */
  int ok = 1;
  for (int i = 0; i < n; ++i) ok &= fabs(x[i]) < BLOWUP;   /* no early exit: the loop vectorises */
  return ok;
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
  double Qx[N], Qu[M1], quuk[M1], V[N * N];
  double *Qxx, *Qxu, *Quu;   /* the node's blocks of the Qxx, Qxu, Quu outputs, or the storage below if not requested */
  double Qxx_[N * N], Qxu_[N * M1], Quu_[M1 * M1];
  double Fc[N * M1], Pc[N * M1], Sc[M1 * M1];   /* q_terms' scratch for the nonzero columns of Fu */
} Node;

/* point q's Qxx, Qxu, Quu at node t's blocks of the outputs res[6..8] (computed in place), where requested */
static void bind_node(Node *q, casadi_real **res, int t) {
  q->Qxx = res[6] ? res[6] + t * N * N : q->Qxx_;
  q->Qxu = res[7] ? res[7] + t * N * M : q->Qxu_;
  q->Quu = res[8] ? res[8] + t * M * M : q->Quu_;
}

/* Qx, Qu, Qxx, Qxu, Quu of node t from its derivatives and the next node's V'x, V'xx. The columns of Fu that are
   zero (controls that do not move the state: an inverse-dynamics node's contact forces) are left out of the products
   with it: their Qxu and Quu entries are Lxu's and Luu's, their Qu Lu's (exactly what the products would add to
   them, zeros, for finite V'xx; a non-finite V'xx makes Qxx non-finite, which the pass reports either way). */
static void q_terms(Node *q, const double *Fx, const double *Fu, const double *Lx, const double *Lu, const double *Lxx,
                    const double *Lxu, const double *Luu, const double *Vxp, const double *Vxxp, double preg) {
  int cols[M1], m = 0;
  for (int j = 0; j < M; ++j) {
    const double *f = Fu + j * N;
    int zero = 1;
    for (int i = 0; i < N; ++i) zero &= f[i] == 0.0;
    if (!zero) cols[m++] = j;
  }
  memset(q->A, 0, sizeof(double) * N * N);
  gemm_acc(q->A, Vxxp, Fx, N, N, N);
  transpose(q->FxT, Fx, N, N);
  for (int i = 0; i < N; ++i) q->Qx[i] = Lx[i];
  gemm_acc(q->Qx, q->FxT, Vxp, N, N, 1);
  memcpy(q->Qxx, Lxx, sizeof(double) * N * N);
  gemm_acc_sym(q->Qxx, q->FxT, q->A, N, N, q->V);   /* Fx^T V'xx Fx is symmetric (V: scratch until value_update) */
  memcpy(q->Qxu, Lxu, sizeof(double) * N * M);
  memcpy(q->Quu, Luu, sizeof(double) * M * M);
  for (int i = 0; i < M; ++i) q->Qu[i] = Lu[i];
  if (m == M) {
    memset(q->B, 0, sizeof(double) * N * M);
    gemm_acc(q->B, Vxxp, Fu, N, N, M);
    transpose(q->FuT, Fu, N, M);
    gemm_acc(q->Qu, q->FuT, Vxp, M, N, 1);
    gemm_acc(q->Qxu, q->FxT, q->B, N, N, M);
    gemm_acc(q->Quu, q->FuT, q->B, M, N, M);
  } else if (m > 0) {   /* on the m nonzero columns: Fc = Fu[:, cols] (N x m), B = V'xx Fc, then scattered */
    double *Fc = q->Fc, *P = q->Pc, *S = q->Sc;
    for (int a = 0; a < m; ++a) memcpy(Fc + a * N, Fu + cols[a] * N, sizeof(double) * N);
    memset(q->B, 0, sizeof(double) * N * m);
    gemm_acc(q->B, Vxxp, Fc, N, N, m);
    transpose(q->FuT, Fc, N, m);
    double qu[M1];   /* each product accumulated onto its L term, in the order of the full product */
    for (int a = 0; a < m; ++a) {
      const int ca = cols[a];
      qu[a] = Lu[ca];
      memcpy(P + a * N, Lxu + ca * N, sizeof(double) * N);
      for (int b = 0; b < m; ++b) S[b + a * m] = Luu[cols[b] + ca * M];
    }
    gemm_acc(qu, q->FuT, Vxp, m, N, 1);
    gemm_acc(P, q->FxT, q->B, N, N, m);
    gemm_acc(S, q->FuT, q->B, m, N, m);
    for (int a = 0; a < m; ++a) {
      const int ca = cols[a];
      q->Qu[ca] = qu[a];
      memcpy(q->Qxu + ca * N, P + a * N, sizeof(double) * N);
      for (int b = 0; b < m; ++b) q->Quu[cols[b] + ca * M] = S[b + a * m];
    }
  }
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
  memset(q->A, 0, sizeof(double) * N * N);   /* A: scratch (the lower triangle of Qxu K) */
  gemm_acc_rows(q->A, q->Qxu, K, N, M, N, 1);
  for (int j = 0; j < N; ++j)
    for (int i = j; i < N; ++i) q->V[i + j * N] = 0.5 * (q->Qxx[i + j * N] + q->Qxx[j + i * N]) - q->A[i + j * N];
  for (int j = 0; j < N; ++j) {
    Vxx[j + j * N] = q->V[j + j * N] + preg;
    for (int i = j + 1; i < N; ++i) Vxx[i + j * N] = Vxx[j + i * N] = q->V[i + j * N];
  }
  for (int i = 0; i < M; ++i) { *dg_u += q->Qu[i] * k[i]; *dq_u -= k[i] * q->quuk[i]; }
}

/* the per-node outputs K, k, Qx, Qu, Quuk (res[2..5], res[9]) of node t */
static void write_node(casadi_real **res, int t, const Node *q) {
  if (res[2]) memcpy(res[2] + t * M * N, q->R, sizeof(double) * M * N);
  if (res[3]) memcpy(res[3] + t * M, q->R + N * M, sizeof(double) * M);
  if (res[4]) memcpy(res[4] + t * N, q->Qx, sizeof(double) * N);
  if (res[5]) memcpy(res[5] + t * M, q->Qu, sizeof(double) * M);
  /* Qxx, Qxu, Quu: computed in place (bind_node) */
  if (res[9]) memcpy(res[9] + t * M, q->quuk, sizeof(double) * M);
}

/* V_T = (Lx_T + infeas Vxx_T fs_T, Lxx_T + preg I): the terminal node's value */
static void terminal_value(const double *LxT, const double *LxxT, const double *fsT, double preg, double infeas,
                           double *VxT, double *VxxT) {
  for (int i = 0; i < N * N; ++i) VxxT[i] = LxxT[i];
  for (int i = 0; i < N; ++i) VxxT[i + i * N] += preg;
  for (int i = 0; i < N; ++i) {
    double s = 0.0;
    for (int c = 0; c < N; ++c) s += VxxT[i + c * N] * fsT[c];
    VxT[i] = LxT[i] + infeas * s;
  }
}

/* vx += infeas Vxx fs at a node (the value at the end of its gap) and its expected-improvement terms
   dg_f -= vx . fs, dq_f += fs . Vxx fs */
static void gap_terms(double *vx, const double *vxx, const double *f, double infeas, double *dg_f, double *dq_f) {
  double Vfs[N];
  for (int i = 0; i < N; ++i) {
    double s = 0.0;
    for (int c = 0; c < N; ++c) s += vxx[i + c * N] * f[c];
    Vfs[i] = s;
  }
  for (int i = 0; i < N; ++i) vx[i] += infeas * Vfs[i];
  for (int i = 0; i < N; ++i) { *dg_f -= vx[i] * f[i]; *dq_f += f[i] * Vfs[i]; }
}

/* the terminal node's expected-improvement gap terms (its vx already includes infeas Vxx fs) */
static void terminal_gap_terms(const double *VxT, const double *VxxT, const double *fsT, double *dg_f, double *dq_f) {
  for (int i = 0; i < N; ++i) {
    double v = 0.0;
    for (int c = 0; c < N; ++c) v += VxxT[i + c * N] * fsT[c];
    *dg_f -= VxT[i] * fsT[i];
    *dq_f += fsT[i] * v;
  }
}

