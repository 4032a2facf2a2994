/* crocas.ocp.codegen.compile_batched: @FN@ over n nodes (input @NIN@, "n") on the threads of input
   @NIN@ + 1 (both set at load too, for the sizes), node k reading and writing the k-th column block of
   every input and output. */
#include <stdlib.h>
#ifdef _OPENMP
#include <omp.h>
#endif
#define EXPORT __attribute__ ((visibility ("default")))
#define NIN @NIN@
#define NOUT @NOUT@
#define NODE_ARG @NODE_ARG@
#define NODE_RES @NODE_RES@
#define NODE_IW @NODE_IW@
#define NODE_W @NODE_W@
static casadi_int shape_n = 1, shape_threads = 1;
static casadi_int *sp_in[NIN + 2], *sp_out[NOUT];
static casadi_int nnz_in[NIN], nnz_out[NOUT];
static const char* names_in[NIN + 2] = {@NAMES_IN@, "n", "threads"};
static const char* names_out[NOUT] = {@NAMES_OUT@};
static casadi_int sp_scalar[3] = {1, 1, 1};

/* the sparsity of n copies of base side by side (base: CasADi's compressed format or {r, c, 1} if dense) */
static casadi_int *repeat_sparsity(const casadi_int *base, casadi_int n, casadi_int *nnz) {
  const casadi_int r = base[0], c = base[1];
  if (base[2] == 1) {   /* the dense shorthand (a compressed pattern has colind[0] = 0 there) */
    casadi_int *s = (casadi_int *) malloc(3 * sizeof(casadi_int));
    s[0] = r; s[1] = c * n; s[2] = 1;
    *nnz = r * c;
    return s;
  }
  const casadi_int *colind = base + 2, *row = base + 3 + c, nz = colind[c];
  casadi_int *s = (casadi_int *) malloc((3 + c * n + nz * n) * sizeof(casadi_int));
  s[0] = r; s[1] = c * n;
  casadi_int *ci = s + 2, *ri = s + 3 + c * n;
  for (casadi_int k = 0; k < n; ++k) {
    for (casadi_int j = 0; j < c; ++j) ci[j + k * c] = colind[j] + k * nz;
    for (casadi_int i = 0; i < nz; ++i) ri[i + k * nz] = row[i];
  }
  ci[c * n] = nz * n;
  *nnz = nz;
  return s;
}
EXPORT void @NAME@_set_shape(const long long *v, int count) {
  if (count > 0 && v[0] >= 1) shape_n = v[0];
  if (count > 1 && v[1] >= 1) shape_threads = v[1];
  for (int i = 0; i < NIN; ++i) { free(sp_in[i]); sp_in[i] = repeat_sparsity(@FN@_sparsity_in(i), shape_n, &nnz_in[i]); }
  for (int i = 0; i < NOUT; ++i) { free(sp_out[i]); sp_out[i] = repeat_sparsity(@FN@_sparsity_out(i), shape_n, &nnz_out[i]); }
  sp_in[NIN] = sp_in[NIN + 1] = sp_scalar;
}
EXPORT int @NAME@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const long n = (long) arg[NIN][0];
  const int threads = (int) arg[NIN + 1][0];   /* at most the count its work vectors were sized for */
  int failed = 0;
#pragma omp parallel for num_threads(threads) schedule(static) reduction(|| : failed) if (threads > 1)
  for (long k = 0; k < n; ++k) {
    int tid = 0;
#ifdef _OPENMP
    tid = omp_get_thread_num();
#endif
    const casadi_real* a[NODE_ARG];
    casadi_real* r[NODE_RES];
    for (int i = 0; i < NIN; ++i) a[i] = arg[i] ? arg[i] + k * nnz_in[i] : 0;
    for (int i = 0; i < NOUT; ++i) r[i] = res[i] ? res[i] + k * nnz_out[i] : 0;
    if (@FN@(a, r, iw + tid * NODE_IW, w + tid * NODE_W, 0)) failed = 1;
  }
  return failed;
}
@STUBS@
EXPORT const casadi_int* @NAME@_sparsity_in(casadi_int i) { return (i >= 0 && i <= NIN + 1) ? sp_in[i] : 0; }
EXPORT const casadi_int* @NAME@_sparsity_out(casadi_int i) { return (i >= 0 && i < NOUT) ? sp_out[i] : 0; }
EXPORT int @NAME@_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {
  if (sz_arg) *sz_arg = NIN + 2;
  if (sz_res) *sz_res = NOUT;
  if (sz_iw) *sz_iw = NODE_IW * shape_threads;
  if (sz_w) *sz_w = NODE_W * shape_threads;
  return 0;
}
