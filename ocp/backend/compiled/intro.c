/* The equality-constrained backward pass (Crocoddyl 3.2's SolverIntro; crocas.ocp.backend.reference.intro in NumPy)
   for ndx = @N@, nu = @M@, at most NC = @NC@ equality rows per node and the horizon T of input 17.
   Inputs: Fx Fu Lx Lu Lxx Lxu Luu Lx_T Lxx_T fs preg infeas h Hx Hu rows method T; outputs BACKWARD_OUTPUTS.
   method 0: null space (Householder QR of Hu^T: Y its first nh columns, Z the others; Hu Y = R^T),
   method 1: Schur complement Hu Quu^-1 Hu^T. ok = 0: a reduced Hessian is not positive definite (or a value blew
   up); ok = -1: some node's Hu is rank deficient (the caller falls back to the rank-revealing NumPy pass). */
#define NC @NC@
#define NC1 (NC > 0 ? NC : 1)

/* Householder QR of A (M x nh, column-major, overwritten by R in its upper triangle); Q (M x M) explicit.
   Returns 0 when |R_jj| <= eps * M * max |R_ii| for some j (rank deficient). */
static int householder_q(double *A, int nh, double *Q) {
  double v[M1], rmax = 0.0;
  for (int j = 0; j < M * M; ++j) Q[j] = 0.0;
  for (int j = 0; j < M; ++j) Q[j + j * M] = 1.0;
  for (int j = 0; j < nh; ++j) {
    double nrm = 0.0;
    for (int i = j; i < M; ++i) nrm += A[i + j * M] * A[i + j * M];
    nrm = sqrt(nrm);
    const double alpha = A[j + j * M] > 0 ? -nrm : nrm;
    double vn = 0.0;
    for (int i = j; i < M; ++i) { v[i] = A[i + j * M]; }
    v[j] -= alpha;
    for (int i = j; i < M; ++i) vn += v[i] * v[i];
    if (vn > 0.0) {
      for (int c = j; c < nh; ++c) {          /* A[j:, c] -= 2 v (v . A[j:, c]) / vn */
        double s = 0.0;
        for (int i = j; i < M; ++i) s += v[i] * A[i + c * M];
        s *= 2.0 / vn;
        for (int i = j; i < M; ++i) A[i + c * M] -= s * v[i];
      }
      double w[M1];                          /* Q[:, j:] -= 2 (Q[:, j:] v) v^T / vn, column by column */
      for (int r = 0; r < M; ++r) w[r] = 0.0;
      for (int i = j; i < M; ++i) {
        const double vi = v[i], *qi = Q + i * M;
        for (int r = 0; r < M; ++r) w[r] += qi[r] * vi;
      }
      for (int i = j; i < M; ++i) {
        const double f = 2.0 * v[i] / vn;
        double *qi = Q + i * M;
        for (int r = 0; r < M; ++r) qi[r] -= f * w[r];
      }
    }
    if (fabs(A[j + j * M]) > rmax) rmax = fabs(A[j + j * M]);
  }
  for (int j = 0; j < nh; ++j)
    if (!(fabs(A[j + j * M]) > 2.220446049250313e-16 * M * rmax)) return 0;
  return 1;
}

/* [K k] of node q on h + Hx dx + Hu du = 0 (nh rows, Hu: nh x M, Hx: nh x N, column-major leading dim nh) into
   q->R; 1, or 0 (not positive definite), or -1 (Hu rank deficient) */
static int constrained_gains(Node *q, const double *h, const double *Hx, const double *Hu, int nh, int method) {
  double *K = q->R, *k = q->R + N * M;
  if (nh == 0) return unconstrained_gains(q);
  if (nh > M) return -1;   /* more rows than controls: Hu cannot have full row rank */
  if (method == 1) {   /* Schur: k0, K0 then the correction Quu^-1 Hu^T S^-1 (h - Hu k0, Hx - Hu K0) */
    double W[M1 * NC1], S[NC1 * NC1], LS[NC1 * NC1], E[NC1 * (N + 1)];
    if (!unconstrained_gains(q)) return 0;
    for (int r = 0; r < nh; ++r) for (int i = 0; i < M; ++i) W[r + i * nh] = Hu[r + i * nh];   /* rows of W^T: Hu */
    chol_solve_rows(q->L, M, W, nh);                       /* W (as nh x M rows) = (Quu^-1 Hu^T)^T */
    for (int a = 0; a < nh; ++a)
      for (int b = 0; b < nh; ++b) {
        double s = 0.0;
        for (int i = 0; i < M; ++i) s += Hu[a + i * nh] * W[b + i * nh];
        S[a + b * nh] = s;
      }
    if (!cholesky(S, nh, LS, nh)) return 0;
    for (int r = 0; r < nh; ++r) {                         /* E = [Hx - Hu K0, h - Hu k0] as rows (nh x (N+1)) */
      for (int c = 0; c < N; ++c) {
        double s = Hx[r + c * nh];
        for (int i = 0; i < M; ++i) s -= Hu[r + i * nh] * K[i + c * M];
        E[r + c * nh] = s;
      }
      double s = h[r];
      for (int i = 0; i < M; ++i) s -= Hu[r + i * nh] * k[i];
      E[r + N * nh] = s;
    }
    for (int c = 0; c <= N; ++c) chol_solve(LS, nh, E + c * nh);   /* S^-1 E, column by column */
    for (int c = 0; c <= N; ++c)
      for (int i = 0; i < M; ++i) {
        double s = 0.0;
        for (int r = 0; r < nh; ++r) s += W[r + i * nh] * E[r + c * nh];
        q->R[i + c * M] += s;
      }
    return 1;
  }
  /* null space */
  double A[M1 * NC1], Q[M1 * M1], PT[(N + 1) * NC1], QuuZ[M1 * M1], Qzz[M1 * M1], Lz[M1 * M1], G[M1 * (N + 1)];
  for (int i = 0; i < M; ++i) for (int r = 0; r < nh; ++r) A[i + r * M] = Hu[r + i * nh];   /* A = Hu^T (M x nh) */
  if (!householder_q(A, nh, Q)) return -1;
  const int nz = M - nh;
  /* P = (Hu Y)^-1 [Hx h] = R^-T [Hx h], as its transpose PT ((N+1) x nh): forward substitution on the rows of P,
     each a column of PT (column updates over the N + 1 right-hand sides) */
  for (int r = 0; r < nh; ++r) {
    double *p = PT + r * (N + 1);
    for (int c = 0; c < N; ++c) p[c] = Hx[r + c * nh];
    p[N] = h[r];
    for (int a = 0; a < r; ++a) {
      const double l = A[a + r * M], *pa = PT + a * (N + 1);
      for (int c = 0; c <= N; ++c) p[c] -= l * pa[c];
    }
    const double d = A[r + r * M];
    for (int c = 0; c <= N; ++c) p[c] /= d;
  }
  /* [Kz kz] = Y P (M x (N+1)) */
  double P[NC1 * (N + 1)];
  transpose(P, PT, N + 1, nh);
  memset(q->R, 0, sizeof(double) * M * (N + 1));
  gemm_acc(q->R, Q, P, M, nh, N + 1);
  if (nz == 0) return 1;
  const double *Z = Q + nh * M;
  double ZT[M1 * M1], RT[(N + 1) * M1], GT[(N + 1) * M1];
  memset(QuuZ, 0, sizeof(double) * M * nz);
  gemm_acc(QuuZ, q->Quu, Z, M, M, nz);                      /* Quu Z (M x nz) */
  transpose(ZT, Z, M, nz);
  memset(Qzz, 0, sizeof(double) * nz * nz);
  gemm_acc(Qzz, ZT, QuuZ, nz, M, nz);                       /* Qzz = Z^T Quu Z */
  if (!cholesky(Qzz, nz, Lz, nz)) return 0;
  /* G^T = ([Qxu^T Qu] - Quu [Kz kz])^T Z = [Qxu; Qu^T] Z - [Kz kz]^T (Quu Z), (N+1) x nz */
  double *X = q->Rt;                                        /* [Qxu; Qu^T] ((N+1) x M); Rt: scratch here */
  for (int i = 0; i < M; ++i) {
    memcpy(X + i * (N + 1), q->Qxu + i * N, sizeof(double) * N);
    X[N + i * (N + 1)] = q->Qu[i];
  }
  memset(GT, 0, sizeof(double) * (N + 1) * nz);
  gemm_acc(GT, X, Z, N + 1, M, nz);
  transpose(RT, q->R, M, N + 1);
  for (int i = 0; i < M * nz; ++i) QuuZ[i] = -QuuZ[i];
  gemm_acc(GT, RT, QuuZ, N + 1, M, nz);
  chol_solve_rows(Lz, nz, GT, N + 1);                        /* G^T <- G^T Qzz^-1 (the N+1 right-hand sides at once) */
  transpose(G, GT, N + 1, nz);
  gemm_acc(q->R, Z, G, M, nz, N + 1);                        /* [K k] += Z G */
  return 1;
}

/* Vx = Qx - Qxu k - K^T (Qu - Quu k), Vxx = sym(Qxx + K^T Quu K - 2 Qxu K) + preg I (the constrained step's value);
   Quuk = Quu k; accumulates Qu.k and -k.Quuk */
static void intro_value_update(Node *q, double preg, double *Vx, double *Vxx, double *dg_u, double *dq_u) {
  const double *K = q->R, *k = q->R + N * M;
  double r[M1], QuuK[M1 * N];   /* QuuK: W below */
  for (int i = 0; i < M; ++i) {
    double s = 0.0;
    for (int c = 0; c < M; ++c) s += q->Quu[i + c * M] * k[c];
    q->quuk[i] = s;
    r[i] = q->Qu[i] - s;
  }
  for (int i = 0; i < N; ++i) {
    double s = q->Qx[i];
    for (int j = 0; j < M; ++j) s -= q->Qxu[i + j * N] * k[j] + K[j + i * M] * r[j];
    Vx[i] = s;
  }
  /* W = Quu K - 2 Qxu^T (M x N), then Vxx = sym(Qxx + K^T W) = sym(Qxx) + K^T Quu K - Qxu K - (Qxu K)^T */
  transpose(QuuK, q->Qxu, N, M);
  for (int i = 0; i < M * N; ++i) QuuK[i] *= -2.0;
  gemm_acc(QuuK, q->Quu, K, M, M, N);
  transpose(q->FxT, K, M, N);                               /* FxT: scratch (K^T, N x M) */
  memset(q->A, 0, sizeof(double) * N * N);                  /* A: scratch (K^T W) */
  gemm_acc(q->A, q->FxT, QuuK, N, M, N);
  for (int j = 0; j < N; ++j)
    for (int i = j; i < N; ++i)
      q->V[i + j * N] = 0.5 * (q->Qxx[i + j * N] + q->Qxx[j + i * N] + q->A[i + j * N] + q->A[j + i * N]);
  for (int j = 0; j < N; ++j) {
    Vxx[j + j * N] = q->V[j + j * N] + preg;
    for (int i = j + 1; i < N; ++i) Vxx[i + j * N] = Vxx[j + i * N] = q->V[i + j * N];
  }
  for (int i = 0; i < M; ++i) { *dg_u += q->Qu[i] * k[i]; *dq_u -= k[i] * q->quuk[i]; }
}

EXPORT int @NAME@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const int T = (int) arg[17][0];
  const double *Fx = arg[0], *Fu = arg[1], *Lx = arg[2], *Lu = arg[3], *Lxx = arg[4], *Lxu = arg[5], *Luu = arg[6];
  const double *LxT = arg[7], *LxxT = arg[8], *fs = arg[9];
  const double preg = arg[10] ? arg[10][0] : 0.0, infeas = arg[11] ? arg[11][0] : 0.0;
  const double *h = arg[12], *Hx = arg[13], *Hu = arg[14], *rows = arg[15];
  const int method = arg[16] ? (int) arg[16][0] : 0;
  double *Vx = OUT(0, w), *Vxx = OUT(1, w + SZ_VX);
  Node *q = (Node *) (w + SZ_VX + SZ_VXX);
  double dg_u = 0.0, dq_u = 0.0, dg_f = 0.0, dq_f = 0.0;
  double ht[NC1], Hxt[NC1 * N], Hut[NC1 * M1];
  int ok = 1;
  double *VxT = Vx + T * N, *VxxT = Vxx + T * N * N;
  const double *fsT = fs + T * N;
  terminal_value(LxT, LxxT, fsT, preg, infeas, VxT, VxxT);
  for (int t = T - 1; t >= 0; --t) {
    bind_node(q, res, t);
    q_terms(q, Fx + t * N * N, Fu + t * N * M, Lx + t * N, Lu + t * M, Lxx + t * N * N, Lxu + t * N * M, Luu + t * M * M,
            Vx + (t + 1) * N, Vxx + (t + 1) * N * N, preg);
    int nh = 0;
    for (int r = 0; r < NC; ++r) if (rows[r + t * NC] != 0.0) ++nh;
    const double *hn = h + t * NC, *Hxn = Hx + t * N * NC, *Hun = Hu + t * M * NC;   /* every row active: in place */
    if (nh < NC) {
      int a = 0;
      for (int r = 0; r < NC; ++r) {
        if (rows[r + t * NC] == 0.0) continue;
        ht[a] = h[r + t * NC];
        for (int c = 0; c < N; ++c) Hxt[a + c * nh] = Hx[r + (t * N + c) * NC];
        for (int c = 0; c < M; ++c) Hut[a + c * nh] = Hu[r + (t * M + c) * NC];
        ++a;
      }
      hn = ht, Hxn = Hxt, Hun = Hut;
    }
    if (M > 0) {
      const int g = constrained_gains(q, hn, Hxn, Hun, nh, method);
      if (g != 1) { ok = g; break; }
    }
    double *vx = Vx + t * N, *vxx = Vxx + t * N * N;
    const double *f = fs + t * N;
    intro_value_update(q, preg, vx, vxx, &dg_u, &dq_u);
    gap_terms(vx, vxx, f, infeas, &dg_f, &dq_f);
    write_node(res, t, q);
  }
  if (ok == 1) ok = below(Vx, SZ_VX) && below(Vxx, SZ_VXX);
  terminal_gap_terms(VxT, VxxT, fsT, &dg_f, &dq_f);
  if (res[10]) res[10][0] = (double) ok;
  if (res[11]) res[11][0] = dg_u;
  if (res[12]) res[12][0] = dq_u;
  if (res[13]) res[13][0] = dg_f;
  if (res[14]) res[14][0] = dq_f;
  return 0;
}
