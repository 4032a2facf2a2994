"""Solution sensitivities: accuracy against finite differences of re-solves and against CasADi's IPOPT-based
parametric sensitivities of the same NLP, and the cost of the adjoint gradient against FDDP iterations and
against CasADi/IPOPT — the unicycle, the Panda reaching (target, weights, x0) and an ANYmal trot (CoM target,
swing height), in one run.

Per problem: FDDP solves it to the round-off floor from its usual warm start; then

- **accuracy** — for every parameter (all its nodes moved together; the swing height as the direction that
  scales every swing-foot target's rise), ``Sensitivities.jacobian`` against central differences of FDDP
  re-solves warm-started from the solution (relative to the largest entry), and against
  ``SolverIpopt.parameter_jacobian`` (CasADi differentiating ``nlpsol``; not on the ANYmal: its NLP's
  variables are quaternion coordinates whose norm the problem leaves free, so IPOPT's KKT matrix is singular
  and its sensitivities do not exist);
- **cost** — one FDDP iteration (a solve from the warm start divided by its iterations), the adjoint gradient
  of a random linear loss of the whole trajectory (``Sensitivities`` built at the solution, then
  ``gradient``: what the torch layer's backward costs), and CasADi/IPOPT's reverse sensitivity of the same loss
  from the same solution (``SolverIpopt.parameter_gradient``, which re-solves first: its IPOPT solve alone is
  timed too and subtracted). Each of ``--repeats`` rounds times every measurement once, back to back; ratios are
  medians of the per-round ratios (the shared host's speed drifts between blocks of repeats).

Run:  python benchmarks/sensitivities.py [--repeats 5] [--cases unicycle panda anymal] [--out benchmarks/results]
Writes sensitivities.json and sensitivities.png and prints a table.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from crocas import models, ocp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_time  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---- the problems: (problem, warm start, parameters to check, sensitivity backend) -----------------------------
def unicycle_case():
    import casadi as ca

    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    goal, w = ocp.Parameter("goal", 3, [1.0, 0.5, 0.0]), ocp.Parameter("w", 1, [1.0])
    xn = x + 0.1 * ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1])
    run = ocp.ActionModel(x, u, xn, cost=0.5 * w * ca.sumsqr(x - goal) + 0.05 * ca.sumsqr(u), name="bench_uni")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=50 * ca.sumsqr(x - goal), name="bench_uni_T")
    p = ocp.ShootingProblem([0.0, 0.0, 0.3], [run] * 50, term)
    return p, ([p.x0] * 51, None, False), [("goal", None), ("w", None), ("x0", None)], None


def panda_case():
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    p = _example("ioc_reaching").make_problem(robot, T=50)
    xs0, us0 = models.gravity_compensation(p)
    return p, (xs0, us0, True), [("reach.target", None), ("w_reach", None), ("w_x_reg", None), ("x0", None)], None


def anymal_case():
    robot = models.load("anymal")
    builder = models.QuadrupedGaits(robot, ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"))
    height = 0.1
    gait = builder.trotting(builder.x_default.copy(), 0.15, height, 1e-2, 10, 2)
    p = gait.problem
    # the swing height: every swing-foot target rises by dz ∝ the height: d(target)/d(height) = dz / height
    swing = []
    for name in p.parameter_names:
        if name.endswith("_footTrack.target"):
            q, ts = p._parameter_nodes(name, None)
            values = p.get_parameter(name)
            ground = values[:, 2].min()
            d = np.zeros_like(values)
            d[:, 2] = (values[:, 2] - ground) / height
            swing.append((name, d))
    xs0 = [p.x0] * (p.T + 1)
    us0 = p.quasi_static(xs0[:-1])
    # the contact dynamics' exact Hessians (1.5–3.1 M instructions per node model) are above COMPILE_LIMIT: evaluated
    # by CasADi's virtual machine, the rest compiled
    return p, (xs0, us0, False), [("comTrack.target", None), ("swing height", swing), ("x0", None)], None


CASES = {"unicycle": unicycle_case, "panda": panda_case, "anymal": anymal_case}


def solve(p, warm, th_stop=1e-20, maxiter=500):
    s = ocp.SolverFDDP(p, th_stop=th_stop)
    r = s.solve(warm[0], warm[1], maxiter=maxiter, is_feasible=warm[2])
    return s, r


def jacobian(S, name, spec):
    """The sensitivity of the solution (coordinates) to ``name``: a parameter (all nodes together), x0, or the
    swing height (the sum over the feet's target parameters of the derivative along ``spec``'s directions)."""
    if spec is None:
        return S.jacobian(name, coordinates=True)
    parts = [S.jacobian(n, coordinates=True, direction=d) for n, d in spec]
    return ocp.SolutionJacobian(name, sum(j.xs for j in parts), sum(j.us for j in parts), True)


def perturbed(p, name, spec, entry, h):
    """Apply ``+h`` along entry ``entry`` of ``name``; returns the undo."""
    if name == "x0":
        base = p.x0.copy()
        x, dx = p.state.integrate, None
        import casadi as ca

        xs_, d_ = ca.SX.sym("x", p.nx), ca.SX.sym("d", p.ndx)
        f = ca.Function("i", [xs_, d_], [x(xs_, d_)])
        dx = np.zeros(p.ndx)
        dx[entry] = h
        p.x0 = np.asarray(f(base, dx)).ravel()
        return lambda: setattr(p, "x0", base)
    if spec is None:
        base = p.get_parameter(name)
        new = base.copy()
        new[:, entry] += h
        p.set_parameter(name, new)
        return lambda: p.set_parameter(name, base)
    bases = [(n, p.get_parameter(n)) for n, _ in spec]
    for (n, base), (_, d) in zip(bases, spec):
        p.set_parameter(n, base + h * d)
    return lambda: [p.set_parameter(n, b) for n, b in bases]


def finite_differences(p, name, spec, size, sol, h):
    cols_x, cols_u = [], []
    for i in range(size):
        out = []
        for sign in (1.0, -1.0):
            undo = perturbed(p, name, spec, i, sign * h)
            _, r = solve(p, (sol.xs, sol.us, False), th_stop=1e-24, maxiter=200)
            undo()
            X, U = p.stack(r.xs, r.us)   # controls padded to the stacked nu (a gait's touch-down nodes have none)
            out.append((X.T, U.T))
        cols_x.append((out[0][0] - out[1][0]) / (2 * h))
        cols_u.append((out[0][1] - out[1][1]) / (2 * h))
    return np.stack(cols_x, -1), np.stack(cols_u, -1)


def ipopt_directions(p, name, spec, size):
    """The columns of ``P = (x0, ps)`` that ``name`` moves (x0: its coordinates; this is for vector states)."""
    D = np.zeros((p.nx + p.ps.size, size))
    if name == "x0":
        D[: p.nx, :] = np.eye(p.nx)
    else:
        for i in range(size):
            D[p.nx + p._index[name][:, i], i] = 1.0
    return D


def rel(a, b) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def run_case(name: str, repeats: int) -> dict:
    build = CASES[name]
    t0 = time.perf_counter()
    p, warm, params, sens_backend = build()
    s, r = solve(p, warm)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    S = ocp.Sensitivities(p, s.xs, s.us, status=r.status, backend=sens_backend)
    first_build = time.perf_counter() - t0
    print(f"{name}: T = {p.T}, {r.status.name} in {r.iterations} iterations (setup {setup:.1f} s, first sensitivities "
          f"{first_build:.1f} s incl. building/compiling their kernels), residual {S.residual:.1e}", flush=True)
    rows = []
    ip = ocp.SolverIpopt(p, tol=1e-12, constr_viol_tol=1e-12) if name != "anymal" else None
    for pname, spec in params:
        J = jacobian(S, pname, spec)
        size = J.xs.shape[2]
        scale = 1.0 if pname in ("x0", "swing height") else max(1.0, float(np.abs(p.get_parameter(pname)).max()))
        h = 1e-5 * scale
        fx, fu = finite_differences(p, pname, spec, size, r, h)
        row = {"parameter": pname, "entries": size, "fd_rel_error": max(rel(J.xs, fx), rel(J.us, fu)), "h": h}
        if ip is not None:
            dX, dU = ip.parameter_jacobian(s.xs, s.us, directions=ipopt_directions(p, pname, spec, size))
            row["ipopt_rel_error"] = max(rel(J.xs, dX), rel(J.us, dU))
        rows.append(row)
        print(f"  {pname:>16}: vs finite differences {row['fd_rel_error']:.1e}"
              + (f", vs IPOPT {row['ipopt_rel_error']:.1e}" if "ipopt_rel_error" in row else ""), flush=True)
    # cost
    rng = np.random.default_rng(0)
    gx, gu = rng.standard_normal((p.T + 1, p.nx)), rng.standard_normal((p.T, p.nu))
    its = []

    s2 = ocp.SolverFDDP(p, th_stop=1e-9)

    def fddp():
        res = s2.solve(warm[0], warm[1], maxiter=500, is_feasible=warm[2])
        its.append(res.iterations)

    def adjoint():
        ocp.Sensitivities(p, s.xs, s.us, backend=sens_backend).gradient(gx, gu)

    # interleaved, round by round (the host's speed drifts between blocks of repeats): the ratios are medians of
    # per-round ratios, the times medians of the rounds
    calls = {"fddp": fddp, "build": lambda: ocp.Sensitivities(p, s.xs, s.us, backend=sens_backend),
             "gradient": lambda: S.gradient(gx, gu), "adjoint": adjoint}
    if ip is not None:
        calls.update(ipopt_solve=lambda: ip.solve(s.xs, s.us), ipopt_gradient=lambda: ip.parameter_gradient(gx, gu, s.xs, s.us))
    rounds = {k: [] for k in calls}
    for _ in range(repeats):
        for k, fn in calls.items():
            rounds[k].append(median_time(fn, 1))
    t = {k: np.asarray(v) for k, v in rounds.items()}
    n_it = max(1, int(np.median(its)))
    med = lambda v: float(np.median(v))  # noqa: E731
    t_iter, t_build, t_grad = med(t["fddp"]) / n_it, med(t["build"]), med(t["gradient"])
    out = {"problem": name, "T": p.T, "nx": p.nx, "nu": p.nu, "fddp_iterations": n_it,
           "fddp_per_iteration_s": t_iter, "sensitivities_build_s": t_build, "gradient_s": t_grad,
           "adjoint_s": med(t["adjoint"]), "adjoint_in_fddp_iterations": med(t["adjoint"] / (t["fddp"] / n_it)),
           "sensitivity_backend": _kernel_backends(S), "accuracy": rows}
    if ip is not None:
        part = np.maximum(t["ipopt_gradient"] - t["ipopt_solve"], 0.0)
        out.update(ipopt_solve_s=med(t["ipopt_solve"]), ipopt_solve_and_gradient_s=med(t["ipopt_gradient"]),
                   ipopt_gradient_s=med(part), ipopt_over_adjoint=med(t["ipopt_gradient"] / t["adjoint"]),
                   ipopt_gradient_over_adjoint=med(part / t["adjoint"]))
        G = S.gradient(gx, gu, per_node=True)
        ref = ip.parameter_gradient(gx, gu, s.xs, s.us)
        mine, keep = np.zeros(p.ps.size), np.ones(p.ps.size, bool)
        for pn in p.parameter_names:
            if p._params[pn].allowed is not None:   # a switch: no derivative (not in G)
                keep[p._index[pn]] = False
                continue
            mine[p._index[pn]] = np.asarray(G[pn]).reshape(p._index[pn].shape)
        keep = np.concatenate([np.ones(len(G["x0"]), bool), keep])
        out["adjoint_vs_ipopt_rel_error"] = rel(np.concatenate([G["x0"], mine])[keep], np.asarray(ref)[keep])
    print(f"  FDDP {1e3 * t_iter:.3f} ms/iteration; adjoint {1e3 * out['adjoint_s']:.3f} ms (build {1e3 * t_build:.3f} + "
          f"gradient {1e3 * t_grad:.3f}) = {out['adjoint_in_fddp_iterations']:.1f} FDDP iterations"
          + (f"; IPOPT solve+gradient {1e3 * out['ipopt_solve_and_gradient_s']:.1f} ms ({out['ipopt_over_adjoint']:.0f}x the "
             f"adjoint; its gradient part {out['ipopt_gradient_over_adjoint']:.0f}x), adjoint vs IPOPT's "
             f"{out['adjoint_vs_ipopt_rel_error']:.1e}" if ip is not None else ""), flush=True)
    return out


def _kernel_backends(S) -> str:
    """How the node kernels of ``S`` ran: compiled, interpreted or both (above the compile limit)."""
    from crocas.ocp.sensitivities.solution import _NODE_KERNELS

    kinds = {k.compiled for m in S.problem.distinct_models + tuple(g.node for g in S.problem.groups)
             for entry in _NODE_KERNELS.get(m, {}).values() for k in entry.values() if k is not None}
    return {frozenset({True}): "compiled", frozenset({False}): "interpreted"}.get(frozenset(kinds), "compiled; Hessians interpreted")


def plot(path: Path, results: list[dict]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    labels, fd, ipo = [], [], []
    for r in results:
        for a in r["accuracy"]:
            labels.append(f"{r['problem']}\n{a['parameter']}")
            fd.append(a["fd_rel_error"])
            ipo.append(a.get("ipopt_rel_error", np.nan))
    idx = np.arange(len(labels))
    ax[0].bar(idx - 0.2, fd, 0.4, label="vs finite differences of re-solves")
    ax[0].bar(idx + 0.2, ipo, 0.4, label="vs CasADi/IPOPT sensitivities")
    ax[0].axhline(1e-6, color="k", ls="--", lw=1, label="target 1e-6")
    ax[0].set_yscale("log")
    ax[0].set_xticks(idx, labels, fontsize=7)
    ax[0].set(ylabel="max relative error", title="sensitivity accuracy")
    ax[0].legend(fontsize=8)
    names = [r["problem"] for r in results]
    ax[1].bar(np.arange(len(names)) - 0.2, [r["adjoint_in_fddp_iterations"] for r in results], 0.4, label="adjoint / FDDP iteration")
    ax[1].bar(np.arange(len(names)) + 0.2, [r.get("ipopt_over_adjoint", np.nan) for r in results], 0.4,
              label="IPOPT solve+gradient / adjoint")
    ax[1].axhline(2, color="C0", ls="--", lw=1, label="target ≤ 2 iterations")
    ax[1].axhline(100, color="C1", ls="--", lw=1, label="target ≥ 100×")
    ax[1].set_yscale("log")
    ax[1].set_xticks(np.arange(len(names)), names)
    ax[1].set(title="cost of the adjoint gradient")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    results = [run_case(c, args.repeats) for c in args.cases]
    data = {"meta": {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
                     "repeats": args.repeats}, "rows": results}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sensitivities.json").write_text(json.dumps(data, indent=1))
    print(f"wrote {args.out / 'sensitivities.json'}, plot {plot(args.out / 'sensitivities.png', results)}")
    return data


if __name__ == "__main__":
    main()
