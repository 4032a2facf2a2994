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
    bind_node(q, res, t);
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
