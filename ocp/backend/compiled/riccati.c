/* The DDP backward pass (crocas.ocp.solvers.riccati_c) for ndx = @N@, nu = @M@ and the horizon T of input 12. */
EXPORT int @NAME@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const int T = (int) arg[12][0];
  const double *Fx = arg[0], *Fu = arg[1], *Lx = arg[2], *Lu = arg[3], *Lxx = arg[4], *Lxu = arg[5], *Luu = arg[6];
  const double *LxT = arg[7], *LxxT = arg[8], *fs = arg[9];
  const double preg = arg[10] ? arg[10][0] : 0.0, infeas = arg[11] ? arg[11][0] : 0.0;
  double *Vx = OUT(0, w), *Vxx = OUT(1, w + SZ_VX);
  Node *q = (Node *) (w + SZ_VX + SZ_VXX);
  double dg_u = 0.0, dq_u = 0.0, dg_f = 0.0, dq_f = 0.0;
  int ok = 1;
  double *VxT = Vx + T * N, *VxxT = Vxx + T * N * N;
  const double *fsT = fs + T * N;
  terminal_value(LxT, LxxT, fsT, preg, infeas, VxT, VxxT);
  for (int t = T - 1; t >= 0; --t) {
    bind_node(q, res, t);
    q_terms(q, Fx + t * N * N, Fu + t * N * M, Lx + t * N, Lu + t * M, Lxx + t * N * N, Lxu + t * N * M, Luu + t * M * M,
            Vx + (t + 1) * N, Vxx + (t + 1) * N * N, preg);
    if (!unconstrained_gains(q)) { ok = 0; break; }
    double *vx = Vx + t * N, *vxx = Vxx + t * N * N;
    const double *f = fs + t * N;
    value_update(q, preg, vx, vxx, &dg_u, &dq_u);
    gap_terms(vx, vxx, f, infeas, &dg_f, &dq_f);
    write_node(res, t, q);
  }
  ok = ok && below(Vx, SZ_VX) && below(Vxx, SZ_VXX);
  terminal_gap_terms(VxT, VxxT, fsT, &dg_f, &dq_f);
  if (res[10]) res[10][0] = ok ? 1.0 : 0.0;
  if (res[11]) res[11][0] = dg_u;
  if (res[12]) res[12][0] = dq_u;
  if (res[13]) res[13][0] = dg_f;
  if (res[14]) res[14][0] = dq_f;
  return 0;
}
