/* The stagewise QP of the constrained SQP by ADMM (crocas.ocp.backend.compiled.stagewise_qp) for ndx = @N@,
   nu = @M@, @NC@ constraint rows per node, any horizon: the C of crocas.ocp.backend.reference.stagewise_qp
   (its docstring states the algorithm), iteration for iteration. Column-major arrays, stacked per node. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define N @N@
#define M @M@
#define NC @NC@

/* options, in the order of crocas.ocp.backend.compiled.stagewise_qp.OPTIONS */
enum { O_SIGMA, O_ALPHA, O_EPS_ABS, O_EPS_REL, O_RHO_MIN, O_RHO_MAX, O_ADAPT, O_MAX_ITERS, O_INTERVAL, O_EQ_GUESS,
       O_RESET_Y, O_RESET_RHO, O_HEURISTIC, O_RHO_BASE, O_COUNT };

typedef struct {
  int T;
  const double *Fx, *Fu, *Lx, *Lu, *Lxx, *Lxu, *Luu, *LxT, *LxxT, *fs, *g, *Gx, *Gu, *lb, *ub;
} Data;

typedef struct {
  double *dx, *du, *dxt, *dut, *y, *z, *rho_vec, *Vx, *Vxx, *K, *k, *Lr, *Vxx_fs, *zr, *zp;
  /* transposed copies for the ADMM iterations' products A^T x, as column updates (they vectorise; dot products of
     length N do not): Fx^T (N x N), Fu^T (M x N), Gx^T (N x NC, T + 1 nodes), Gu^T (M x NC), K^T (N x M) */
  double *FxT, *FuT, *GxT, *GuT, *KT;
  double rho, norms[4];   /* primal, dual, primal_rel, dual_rel */
  int stale;              /* the factors predate the penalties (rho changed since the last full sweep) */
} State;

static void penalties(const Data *d, State *s, double rho, double rho_min) {
  int rows = NC * (d->T + 1);
  for (int i = 0; i < rows; ++i) {
    double lo = d->lb[i], hi = d->ub[i];
    if (lo == -INFINITY && hi == INFINITY) s->rho_vec[i] = rho_min;
    else if (fabs(lo - hi) <= 1e-6) s->rho_vec[i] = 1e3 * rho;
    else if (lo < hi) s->rho_vec[i] = rho;
  }
  s->stale = 1;
}

/* L L^T = A (M x M, lower triangle written into L); 0 when a pivot is not > 0 (or NaN) */
static int cholesky(const double *A, double *L) {
  for (int j = 0; j < M; ++j) {
    double s = A[j + j * M];
    for (int c = 0; c < j; ++c) s -= L[j + c * M] * L[j + c * M];
    if (!(s > 0.0)) return 0;
    double dj = sqrt(s);
    L[j + j * M] = dj;
    for (int i = j + 1; i < M; ++i) {
      double v = A[i + j * M];
      for (int c = 0; c < j; ++c) v -= L[i + c * M] * L[j + c * M];
      L[i + j * M] = v / dj;
    }
  }
  return 1;
}

static void chol_solve(const double *L, double *b) {
  for (int i = 0; i < M; ++i) {
    double v = b[i];
    for (int c = 0; c < i; ++c) v -= L[i + c * M] * b[c];
    b[i] = v / L[i + i * M];
  }
  for (int i = M - 1; i >= 0; --i) {
    double v = b[i];
    for (int r = i + 1; r < M; ++r) v -= L[r + i * M] * b[r];
    b[i] = v / L[i + i * M];
  }
}

/* b <- (L L^T)^-1 b for Lr: L with the reciprocals of its diagonal */
static void chol_solve_recip(const double *restrict Lr, double *restrict b) {
  for (int i = 0; i < M; ++i) {
    double v = b[i];
    for (int c = 0; c < i; ++c) v -= Lr[i + c * M] * b[c];
    b[i] = v * Lr[i + i * M];
  }
  for (int i = M - 1; i >= 0; --i) {
    double v = b[i];
    for (int r = i + 1; r < M; ++r) v -= Lr[r + i * M] * b[r];
    b[i] = v * Lr[i + i * M];
  }
}

/* out = A^T x for A (rows x cols); out += when acc */
static inline void mtv(const double *restrict A, const double *restrict x, int rows, int cols, double *restrict out, int acc) {
  for (int j = 0; j < cols; ++j) {
    double v = 0.0;
    for (int i = 0; i < rows; ++i) v += A[i + j * rows] * x[i];
    out[j] = acc ? out[j] + v : v;
  }
}

/* out (rows) += A x for A (rows x cols) */
static inline void mv_acc(const double *restrict A, const double *restrict x, int rows, int cols, double *restrict out) {
  for (int j = 0; j < cols; ++j) for (int i = 0; i < rows; ++i) out[i] += A[i + j * rows] * x[j];
}

/* out = A x for A (rows x cols) */
static inline void mv(const double *restrict A, const double *restrict x, int rows, int cols, double *restrict out) {
  for (int i = 0; i < rows; ++i) out[i] = 0.0;
  mv_acc(A, x, rows, cols, out);
}

static void transpose_to(double *restrict D, const double *restrict S, int rows, int cols) {   /* D = S^T */
  for (int j = 0; j < cols; ++j) for (int i = 0; i < rows; ++i) D[j + i * cols] = S[i + j * rows];
}

/* the full sweep (new factors); constrained: with the sigma and rho terms */
static int sweep(const Data *d, State *s, const double *o, double preg, double dreg, int constrained) {
  const int T = d->T;
  const double sg = constrained ? o[O_SIGMA] : 0.0;
  double *VxT = s->Vx + T * N, *VxxT = s->Vxx + T * N * N;
  double dual[NC > 0 ? NC : 1], A[N * N], B[N * M > 0 ? N * M : 1], vx[N], Qx[N], Qu[M > 0 ? M : 1];
  double Qxx[N * N], Qxu[N * M > 0 ? N * M : 1], Quu[M * M > 0 ? M * M : 1], rG[NC * N > 0 ? NC * N : 1];
  memcpy(VxxT, d->LxxT, sizeof(double) * N * N);
  memcpy(VxT, d->LxT, sizeof(double) * N);
  if (constrained) {
    const double *GxT = d->Gx + T * NC * N, *y = s->y + T * NC, *z = s->z + T * NC, *r = s->rho_vec + T * NC;
    for (int i = 0; i < N; ++i) { VxxT[i + i * N] += sg; VxT[i] -= sg * s->dx[T * N + i]; }
    for (int j = 0; j < N; ++j) for (int i = 0; i < NC; ++i) rG[i + j * NC] = r[i] * GxT[i + j * NC];
    for (int j = 0; j < N; ++j) for (int i = 0; i <= j; ++i) {   /* symmetric: the upper triangle, mirrored */
      double v = 0.0;
      for (int c = 0; c < NC; ++c) v += GxT[c + i * NC] * rG[c + j * NC];
      VxxT[i + j * N] += v;
      if (i != j) VxxT[j + i * N] += v;
    }
    for (int c = 0; c < NC; ++c) dual[c] = y[c] - r[c] * z[c];
    mtv(GxT, dual, NC, N, VxT, 1);
  }
  for (int i = 0; i < N; ++i) VxxT[i + i * N] += preg;
  for (int t = T - 1; t >= 0; --t) {
    const double *Fx = d->Fx + t * N * N, *Fu = d->Fu + t * N * M, *Vxx_p = s->Vxx + (t + 1) * N * N;
    double *Vxx_fs = s->Vxx_fs + t * N;
    mv(Vxx_p, d->fs + (t + 1) * N, N, N, Vxx_fs);
    for (int i = 0; i < N; ++i) vx[i] = Vxx_fs[i] + s->Vx[(t + 1) * N + i];
    for (int j = 0; j < N; ++j) mv(Vxx_p, Fx + j * N, N, N, A + j * N);
    for (int j = 0; j < M; ++j) mv(Vxx_p, Fu + j * N, N, N, B + j * N);
    for (int i = 0; i < N; ++i) {
      double v = 0.0;
      for (int c = 0; c < N; ++c) v += Fx[c + i * N] * vx[c];
      Qx[i] = d->Lx[t * N + i] + v;
    }
    for (int i = 0; i < M; ++i) {
      double v = 0.0;
      for (int c = 0; c < N; ++c) v += Fu[c + i * N] * vx[c];
      Qu[i] = d->Lu[t * M + i] + v;
    }
    for (int j = 0; j < N; ++j) for (int i = 0; i <= j; ++i) {   /* Lxx + Fx' Vxx' Fx: symmetric */
      double v = 0.0;
      for (int c = 0; c < N; ++c) v += Fx[c + i * N] * A[c + j * N];
      Qxx[i + j * N] = d->Lxx[t * N * N + i + j * N] + v;
      Qxx[j + i * N] = Qxx[i + j * N];
    }
    for (int j = 0; j < M; ++j) for (int i = 0; i < N; ++i) {
      double v = 0.0;
      for (int c = 0; c < N; ++c) v += Fx[c + i * N] * B[c + j * N];
      Qxu[i + j * N] = d->Lxu[t * N * M + i + j * N] + v;
    }
    for (int j = 0; j < M; ++j) for (int i = 0; i <= j; ++i) {
      double v = 0.0;
      for (int c = 0; c < N; ++c) v += Fu[c + i * N] * B[c + j * N];
      Quu[i + j * M] = d->Luu[t * M * M + i + j * M] + v;
      Quu[j + i * M] = Quu[i + j * M];
    }
    if (constrained) {
      const double *Gx = d->Gx + t * NC * N, *Gu = d->Gu + t * NC * M, *y = s->y + t * NC, *z = s->z + t * NC;
      const double *r = s->rho_vec + t * NC;
      double rGu[NC * M > 0 ? NC * M : 1];
      for (int c = 0; c < NC; ++c) dual[c] = y[c] - r[c] * z[c];
      for (int i = 0; i < N; ++i) { Qx[i] -= sg * s->dx[t * N + i]; Qxx[i + i * N] += sg; }
      for (int i = 0; i < M; ++i) { Qu[i] -= sg * s->du[t * M + i]; Quu[i + i * M] += sg; }
      mtv(Gu, dual, NC, M, Qu, 1);
      for (int j = 0; j < M; ++j) for (int i = 0; i < NC; ++i) rGu[i + j * NC] = r[i] * Gu[i + j * NC];
      for (int j = 0; j < M; ++j) for (int i = 0; i <= j; ++i) {
        double v = 0.0;
        for (int c = 0; c < NC; ++c) v += Gu[c + i * NC] * rGu[c + j * NC];
        Quu[i + j * M] += v;
        if (i != j) Quu[j + i * M] += v;
      }
      if (t > 0) {
        mtv(Gx, dual, NC, N, Qx, 1);
        for (int j = 0; j < N; ++j) for (int i = 0; i < NC; ++i) rG[i + j * NC] = r[i] * Gx[i + j * NC];
        for (int j = 0; j < N; ++j) for (int i = 0; i <= j; ++i) {
          double v = 0.0;
          for (int c = 0; c < NC; ++c) v += Gx[c + i * NC] * rG[c + j * NC];
          Qxx[i + j * N] += v;
          if (i != j) Qxx[j + i * N] += v;
        }
        for (int j = 0; j < M; ++j) for (int i = 0; i < N; ++i) {
          double v = 0.0;
          for (int c = 0; c < NC; ++c) v += Gx[c + i * NC] * rGu[c + j * NC];
          Qxu[i + j * N] += v;
        }
      }
    }
    for (int i = 0; i < M; ++i) Quu[i + i * M] += dreg;
    double L[M * M > 0 ? M * M : 1], *K = s->K + t * M * N, *k = s->k + t * M;
    if (M > 0) {
      if (!cholesky(Quu, L)) return 0;
      for (int j = 0; j < N; ++j) {   /* K = Quu^-1 Qxu^T: column j of K is row j of Qxu */
        double col[M > 0 ? M : 1];
        for (int i = 0; i < M; ++i) col[i] = Qxu[j + i * N];
        chol_solve(L, col);
        for (int i = 0; i < M; ++i) K[i + j * M] = col[i];
      }
      for (int i = 0; i < M; ++i) k[i] = Qu[i];
      chol_solve(L, k);
      /* for the ADMM iterations on these factors: L with the reciprocals of its diagonal (their solves multiply,
         no divisions; an explicit inverse would lose the accuracy of the triangular solves when Quu is ill
         conditioned, as the equality rows' penalties 1e3 rho make it) and K^T */
      double *Lr = s->Lr + t * M * M;   /* the lower triangle (cholesky leaves L's upper one unwritten), zeros above */
      for (int j = 0; j < M; ++j)
        for (int i = 0; i < M; ++i) Lr[i + j * M] = i > j ? L[i + j * M] : (i == j ? 1.0 / L[i + i * M] : 0.0);
      transpose_to(s->KT + t * N * M, K, M, N);
    }
    double *Vx = s->Vx + t * N, *Vxx = s->Vxx + t * N * N;
    for (int i = 0; i < N; ++i) {
      double v = 0.0;
      for (int c = 0; c < M; ++c) v += K[c + i * M] * Qu[c];
      Vx[i] = Qx[i] - v;
    }
    /* Vxx = Qxx - Qxu K, symmetric (Qxu Quu^-1 Qxu'): the upper triangle, mirrored (mim-solvers averages the two
       triangles: the same to round-off) */
    for (int j = 0; j < N; ++j) for (int i = 0; i <= j; ++i) {
      double v = 0.0;
      for (int c = 0; c < M; ++c) v += Qxu[i + c * N] * K[c + j * M];
      Vxx[i + j * N] = Qxx[i + j * N] - v;
      Vxx[j + i * N] = Vxx[i + j * N];
    }
    for (int i = 0; i < N; ++i) Vxx[i + i * N] += preg;
    for (int i = 0; i < N * N; ++i) if (!isfinite(Vxx[i])) return 0;
  }
  return 1;
}

/* the sweep on the factors already computed: Vx and k only */
static void sweep_vectors(const Data *d, State *s, const double *o) {
  const int T = d->T;
  const double sg = o[O_SIGMA];
  double dual[NC > 0 ? NC : 1], vx[N], Qx[N], Qu[M > 0 ? M : 1], kl[M > 0 ? M : 1], vn[N];
  {
    const double *y = s->y + T * NC, *z = s->z + T * NC, *r = s->rho_vec + T * NC;
    for (int i = 0; i < N; ++i) vn[i] = d->LxT[i] - sg * s->dx[T * N + i];
    for (int c = 0; c < NC; ++c) dual[c] = y[c] - r[c] * z[c];
    mv_acc(s->GxT + T * N * NC, dual, N, NC, vn);
    memcpy(s->Vx + T * N, vn, sizeof vn);
  }
  for (int t = T - 1; t >= 0; --t) {
    const double *y = s->y + t * NC, *z = s->z + t * NC, *r = s->rho_vec + t * NC;
    const double *restrict f = s->Vxx_fs + t * N, *restrict lx = d->Lx + t * N, *restrict lu = d->Lu + t * M;
    const double *restrict xt = s->dx + t * N, *restrict ut = s->du + t * M;
    for (int i = 0; i < N; ++i) vx[i] = f[i] + vn[i];
    for (int c = 0; c < NC; ++c) dual[c] = y[c] - r[c] * z[c];
    for (int i = 0; i < N; ++i) Qx[i] = lx[i] - sg * xt[i];
    if (t > 0) mv_acc(s->GxT + t * N * NC, dual, N, NC, Qx);
    mv_acc(s->FxT + t * N * N, vx, N, N, Qx);
    for (int i = 0; i < M; ++i) Qu[i] = lu[i] - sg * ut[i];
    mv_acc(s->GuT + t * M * NC, dual, M, NC, Qu);
    mv_acc(s->FuT + t * M * N, vx, M, N, Qu);
    if (M > 0) {   /* Quu^-1 Qu */
      memcpy(kl, Qu, sizeof(double) * M);
      chol_solve_recip(s->Lr + t * M * M, kl);
    }
    memcpy(vn, Qx, sizeof vn);                          /* Vx = Qx - K^T Qu */
    for (int c = 0; c < M; ++c) for (int i = 0; i < N; ++i) vn[i] -= s->KT[t * N * M + i + c * N] * Qu[c];
    memcpy(s->k + t * M, kl, sizeof(double) * M);
    memcpy(s->Vx + t * N, vn, sizeof vn);
  }
}

static void rollout(const Data *d, const State *s, double *dx, double *du) {
  /* on local copies of the state and control (they alias no matrix: the loops vectorise without checks) */
  double x[N], u[M > 0 ? M : 1], xn[N];
  memcpy(x, dx, sizeof x);
  for (int t = 0; t < d->T; ++t) {
    const double *restrict Fx = d->Fx + t * N * N, *restrict Fu = d->Fu + t * N * M, *restrict K = s->K + t * M * N;
    const double *restrict k = s->k + t * M, *restrict f = d->fs + (t + 1) * N;
    for (int i = 0; i < M; ++i) u[i] = -k[i];
    for (int c = 0; c < N; ++c) for (int i = 0; i < M; ++i) u[i] -= K[i + c * M] * x[c];
    for (int i = 0; i < N; ++i) xn[i] = f[i];
    for (int j = 0; j < N; ++j) for (int i = 0; i < N; ++i) xn[i] += Fx[i + j * N] * x[j];
    for (int j = 0; j < M; ++j) for (int i = 0; i < N; ++i) xn[i] += Fu[i + j * N] * u[j];
    memcpy(du + t * M, u, sizeof(double) * M);
    memcpy(dx + (t + 1) * N, xn, sizeof xn);
    memcpy(x, xn, sizeof x);
  }
}

static void update_duals(const Data *d, State *s, const double *o, int it) {
  const int T = d->T;
  const int check = it % (int) o[O_INTERVAL] == 0;
  const double al = o[O_ALPHA];
  double pr = 0.0, du_ = 0.0, pr_rel = 0.0, du_rel = 0.0;
  for (int t = 0; t <= T; ++t) {
    const double *Gx = d->Gx + t * NC * N, *Gu = d->Gu + t * NC * M, *g = d->g + t * NC;
    const double *lb = d->lb + t * NC, *ub = d->ub + t * NC, *r = s->rho_vec + t * NC;
    double *y = s->y + t * NC, *z = s->z + t * NC, Gw[NC > 0 ? NC : 1], dz[NC > 0 ? NC : 1];
    mv(Gx, s->dxt + t * N, NC, N, Gw);
    if (t < T) for (int j = 0; j < M; ++j) for (int i = 0; i < NC; ++i) Gw[i] += Gu[i + j * NC] * s->dut[t * M + j];
    for (int i = 0; i < NC; ++i) {
      double zp = z[i], zr = al * Gw[i] + (1.0 - al) * z[i];
      double zn = zr + y[i] / r[i], lo = lb[i] - g[i], hi = ub[i] - g[i];
      zn = zn < lo ? lo : zn;   /* Eigen's cwiseMax then cwiseMin */
      zn = zn > hi ? hi : zn;
      y[i] += r[i] * (zr - zn);
      z[i] = zn;
      dz[i] = r[i] * (zn - zp);
    }
    if (check) {
      if (o[O_HEURISTIC] != 0.0) {
        for (int i = 0; i < NC; ++i) { du_ = fmax(du_, fabs(dz[i])); du_rel = fmax(du_rel, fabs(y[i])); }
      } else {
        for (int j = 0; j < N; ++j) {
          double a = 0.0, b = 0.0;
          for (int i = 0; i < NC; ++i) { a += Gx[i + j * NC] * dz[i]; b += Gx[i + j * NC] * y[i]; }
          du_ = fmax(du_, fabs(a)); du_rel = fmax(du_rel, fabs(b));
        }
        if (t < T) for (int j = 0; j < M; ++j) {
          double a = 0.0, b = 0.0;
          for (int i = 0; i < NC; ++i) { a += Gu[i + j * NC] * dz[i]; b += Gu[i + j * NC] * y[i]; }
          du_ = fmax(du_, fabs(a)); du_rel = fmax(du_rel, fabs(b));
        }
      }
      for (int i = 0; i < NC; ++i) {
        pr = fmax(pr, fabs(Gw[i] - z[i]));
        pr_rel = fmax(pr_rel, fmax(fabs(Gw[i]), fabs(z[i])));
      }
    }
  }
  memcpy(s->dx, s->dxt, sizeof(double) * N * (T + 1));
  memcpy(s->du, s->dut, sizeof(double) * M * T);
  if (check) { s->norms[0] = pr; s->norms[1] = du_; s->norms[2] = pr_rel; s->norms[3] = du_rel; }
}

static void update_rho(const Data *d, State *s, const double *o, int it) {
  if (it % (int) o[O_INTERVAL] != 0) return;
  double est = sqrt((s->norms[0] * s->norms[3]) / (s->norms[1] * s->norms[2])) * s->rho;
  if (isnan(est)) return;
  est = fmin(fmax(est, o[O_RHO_MIN]), o[O_RHO_MAX]);
  if (est > s->rho * o[O_ADAPT] || est < s->rho / o[O_ADAPT]) {
    s->rho = est;
    penalties(d, s, est, o[O_RHO_MIN]);
  }
}

/* One QP. data: Fx Fu Lx Lu Lxx Lxu Luu Lx_T Lxx_T fs g Gx Gu lb ub; state: dx du dxt dut y z rho_vec Vx Vxx K k
   Lr Vxx_fs; scal: [rho, preg, dreg, norms x4] in/out. Returns the ADMM iterations, or -1 when a Quu is not
   positive definite (or a value not finite), -2 when its scratch memory cannot be allocated. */
int @NAME@(int T, const double **data, double **state, const double *o, double *scal) {
  Data d = {T, data[0], data[1], data[2], data[3], data[4], data[5], data[6], data[7], data[8], data[9], data[10],
            data[11], data[12], data[13], data[14]};
  State s;
  s.dx = state[0]; s.du = state[1]; s.dxt = state[2]; s.dut = state[3]; s.y = state[4]; s.z = state[5];
  s.rho_vec = state[6]; s.Vx = state[7]; s.Vxx = state[8]; s.K = state[9]; s.k = state[10]; s.Lr = state[11];
  s.Vxx_fs = state[12];
  s.rho = scal[0];
  for (int i = 0; i < 4; ++i) s.norms[i] = scal[3 + i];
  const double preg = scal[1], dreg = scal[2];
  s.stale = 1;
  const size_t per = (size_t) N * N + (size_t) M * N + (size_t) N * NC + (size_t) M * NC + (size_t) N * M;
  double *scratch = (double *) malloc(sizeof(double) * (per * (size_t) T + (size_t) N * NC + 1));
  if (!scratch) return -2;
  s.FxT = scratch; s.FuT = s.FxT + (size_t) T * N * N; s.GxT = s.FuT + (size_t) T * M * N;
  s.GuT = s.GxT + (size_t) (T + 1) * N * NC; s.KT = s.GuT + (size_t) T * M * NC;
  for (int t = 0; t < T; ++t) {
    transpose_to(s.FxT + t * N * N, d.Fx + t * N * N, N, N);
    transpose_to(s.FuT + t * M * N, d.Fu + t * N * M, N, M);
    transpose_to(s.GuT + t * M * NC, d.Gu + t * NC * M, NC, M);
  }
  for (int t = 0; t <= T; ++t) transpose_to(s.GxT + t * N * NC, d.Gx + t * NC * N, NC, N);
  if (o[O_RESET_RHO] != 0.0) { s.rho = o[O_RHO_BASE]; penalties(&d, &s, s.rho, o[O_RHO_MIN]); }
  memset(s.z, 0, sizeof(double) * NC * (T + 1));
  if (o[O_RESET_Y] != 0.0) memset(s.y, 0, sizeof(double) * NC * (T + 1));
  int it = -1;
  if (o[O_EQ_GUESS] != 0.0) {
    if (!sweep(&d, &s, o, preg, dreg, 0)) goto done;
    rollout(&d, &s, s.dx, s.du);
  }
  const int interval = (int) o[O_INTERVAL], max_iters = (int) o[O_MAX_ITERS];
  for (it = 1; it <= max_iters; ++it) {
    /* new factors where mim-solvers makes them (every interval) but only if rho changed since the last ones: the
       same factors again would give the same iterate (to round-off) */
    if ((it % interval == 1 || interval == 1) && s.stale) {
      if (!sweep(&d, &s, o, preg, dreg, 1)) { it = -1; goto done; }
      s.stale = 0;
    } else {
      sweep_vectors(&d, &s, o);
    }
    rollout(&d, &s, s.dxt, s.dut);
    update_duals(&d, &s, o, it);
    update_rho(&d, &s, o, it);
    if (it % interval == 0) {
      double tp, td;
      if (fabs(o[O_EPS_REL]) <= 2.220446049250313e-16) { tp = td = o[O_EPS_ABS]; }
      else { tp = o[O_EPS_ABS] + o[O_EPS_REL] * s.norms[2]; td = o[O_EPS_ABS] + o[O_EPS_REL] * s.norms[3]; }
      if (s.norms[0] <= tp && s.norms[1] <= td) break;
    }
  }
done:
  free(scratch);
  scal[0] = s.rho;
  for (int i = 0; i < 4; ++i) scal[3 + i] = s.norms[i];
  return it;
}

/* The dynamics multipliers lam_t = Vx_t + Vxx_t dxt_t (out: lam, N x (T+1)) and the largest stationarity
   residual and gap, max(|Lx + Fx^T lam' - lam + [t > 0] Gx^T y|, |Lu + Fu^T lam' + Gu^T y|, |fs|) (inf-norms),
   after a QP of @NAME@ (same data and state arrays). */
double @NAME@_kkt(int T, const double **data, double **state, double *lam) {
  const double *Fx = data[0], *Fu = data[1], *Lx = data[2], *Lu = data[3], *LxT = data[7], *fs = data[9];
  const double *Gx = data[11], *Gu = data[12];
  const double *dxt = state[2], *y = state[4], *Vx = state[7], *Vxx = state[8];
  double kkt = 0.0, r[N], ru[M > 0 ? M : 1];
  for (int t = 0; t <= T; ++t) {
    mv(Vxx + t * N * N, dxt + t * N, N, N, lam + t * N);
    for (int i = 0; i < N; ++i) lam[t * N + i] += Vx[t * N + i];
  }
  for (int t = 0; t < T; ++t) {
    const double *ln = lam + (t + 1) * N;
    for (int i = 0; i < N; ++i) r[i] = Lx[t * N + i] - lam[t * N + i];
    mtv(Fx + t * N * N, ln, N, N, r, 1);
    if (t > 0) mtv(Gx + t * NC * N, y + t * NC, NC, N, r, 1);
    for (int i = 0; i < M; ++i) ru[i] = Lu[t * M + i];
    mtv(Fu + t * N * M, ln, N, M, ru, 1);
    mtv(Gu + t * NC * M, y + t * NC, NC, M, ru, 1);
    for (int i = 0; i < N; ++i) kkt = fmax(kkt, fabs(r[i]));
    for (int i = 0; i < M; ++i) kkt = fmax(kkt, fabs(ru[i]));
  }
  for (int i = 0; i < N; ++i) r[i] = LxT[i] - lam[T * N + i];
  mtv(Gx + T * NC * N, y + T * NC, NC, N, r, 1);
  for (int i = 0; i < N; ++i) kkt = fmax(kkt, fabs(r[i]));
  for (int i = 0; i < N * (T + 1); ++i) kkt = fmax(kkt, fabs(fs[i]));
  return kkt;
}
