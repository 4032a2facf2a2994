#include <math.h>
#define casadi_real double
#define casadi_int long long int
#define EXPORT __attribute__ ((visibility ("default")))
#define NX @NX@
#define NDX @NDX@
#define NU @NU@
#define NMODELS @NMODELS@
#define NODE_ARG @NODE_ARG@
#define NODE_RES @NODE_RES@
#define NODE_IW @NODE_IW@
#define NODE_W @NODE_W@
#define BLOWUP @BLOWUP@
#define AT(p, off) ((p) ? (p) + (off) : 0)
typedef int (*node_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
@DECLARE@
static const node_fn steps[NMODELS] = {@STEPS@};
static const int nparam[NMODELS] = {@NPARAM@};

static int all_below(const double *x, long n) {   /* every |x| < BLOWUP (false for NaN) */
  for (long i = 0; i < n; ++i) if (!(fabs(x[i]) < BLOWUP)) return 0;
  return 1;
}

/* The forward pass (crocas.ocp.solvers.rollout_c) over T nodes (input 12), node t running model nodes[t]. */
EXPORT int ddp_forward(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const long T = (long) arg[12][0];
  const casadi_real *xs = arg[0], *us = arg[1], *K = arg[2], *k = arg[3], *fs = arg[4], *Vxx = arg[5], *x0 = arg[6];
  const casadi_real *ps = arg[10], *nodes = arg[11];
  casadi_real *X = res[0] ? res[0] : w + NODE_W, *U = res[1] ? res[1] : w + NODE_W + NX * (T + 1);
  casadi_real *carry = w + NODE_W + NX * (T + 1) + NU * T, *xnext = carry + NX;
  const casadi_real* a[NODE_ARG];
  casadi_real* r[NODE_RES];
  double cost = 0.0, dv = 0.0, c_t, dv_t;
  long off = 0;
  for (int i = 0; i < NX; ++i) carry[i] = x0 ? x0[i] : 0.0;
  for (long t = 0; t < T; ++t) {
    const int m = (int) nodes[t];
    if (m < 0 || m >= NMODELS) return 1;
    a[0] = carry; a[1] = AT(xs, t * NX); a[2] = AT(us, t * NU); a[3] = AT(k, t * NU); a[4] = AT(K, t * NU * NDX);
    a[5] = AT(fs, t * NDX); a[6] = AT(Vxx, t * NDX * NDX); a[7] = arg[7]; a[8] = arg[8]; a[9] = arg[9]; a[10] = AT(ps, off);
    r[0] = xnext; r[1] = X + t * NX; r[2] = U + t * NU; r[3] = &c_t; r[4] = &dv_t;
    c_t = dv_t = 0.0;   /* a step writes only its outputs' nonzeros */
    if (steps[m](a, r, iw, w, 0)) return 1;
    cost += c_t;
    dv += dv_t;
    for (int i = 0; i < NX; ++i) carry[i] = xnext[i];
    off += nparam[m];
  }
  a[0] = carry; a[1] = AT(xs, T * NX); a[2] = AT(fs, T * NDX); a[3] = AT(Vxx, T * NDX * NDX);
  a[4] = arg[7]; a[5] = arg[8]; a[6] = arg[9]; a[7] = AT(ps, off);
  r[0] = X + T * NX; r[1] = &c_t; r[2] = &dv_t;
  c_t = dv_t = 0.0;
  if (@TERMINAL@(a, r, iw, w, 0)) return 1;
  cost += c_t;
  dv += dv_t;
  if (res[2]) res[2][0] = cost;
  if (res[3]) res[3][0] = all_below(&cost, 1) && all_below(X, NX * (T + 1)) ? 1.0 : 0.0;
  if (res[4]) res[4][0] = dv;
  return 0;
}
