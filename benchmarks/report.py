"""Write ``benchmarks/README.md`` — and the "Current numbers" table of the top-level README — from the results in
``benchmarks/results/*.json``: every table is rendered from a JSON file the benchmark scripts wrote, the text
around it says what is measured and how to read it (it carries no numbers of its own and no dates: re-running a
benchmark and this script updates the pages).

Run:  python benchmarks/report.py          (rewrites both)
      python benchmarks/report.py --check  (exit 1 if either is not what the JSON gives)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
PAGE = HERE / "README.md"
README = HERE.parent / "README.md"


def load(name: str) -> dict | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def ms(s: float) -> str:
    return f"{1e3 * s:.2f} ms" if s < 1 else f"{s:.2f} s"


def us(s: float) -> str:
    return f"{1e6 * s:.0f} µs" if s < 1e-3 else ms(s)


def ratio(x: float) -> str:
    return f"**{x:.2f}**"


def source(name: str) -> str:
    return f"(`benchmarks/results/{name}.json`)"


# ---- sections --------------------------------------------------------------------------------------------
def small_problems() -> str:
    d = load("small_problems")
    rows = [[r["problem"], r["solver"].upper(), r["iterations"], us(r["per_iter_s"]), us(r["crocoddyl_per_iter_s"]),
             ratio(r["ratio_per_iter"]), f"{r['phases_s']['calc_diff']['ratio']:.2f} / {r['phases_s']['backward']['ratio']:.2f} / "
             f"{r['phases_s']['forward']['ratio']:.2f}"] for r in d["rows"]]
    return ("### Small problems\n\n`python benchmarks/small_problems.py` — the unicycle (T = 200) and a dense random LQR (nx = 37, "
            "nu = 12, N = 100): time per iteration, and the ratio of each phase (derivatives / backward / forward). The unicycle's "
            "phases are mostly fixed costs per call (its derivatives and forward pass are a few µs of C and ~20 µs of Python "
            "around them); the LQR's derivatives and rollout are dense 37 × 49 products, which CasADi's SX code evaluates "
            "one scalar at a time where Crocoddyl's hand-written LQR model calls Eigen " + source("small_problems") + ".\n\n"
            + table(["problem", "solver", "iterations", "crocas / iteration", "Crocoddyl / iteration", "ratio", "phase ratios"], rows))


def arm() -> str:
    d = load("arm_vs_crocoddyl")
    s, m = d["summary"], d["meta"]
    ph = s["phases_s"]
    rows = [["per FDDP iteration", ms(s["median_per_iter_s"]), ms(s["crocoddyl_median_per_iter_s"]), ratio(s["ratio_per_iter"])]]
    for key, label in (("calc_diff", "derivatives over the horizon"), ("backward", "backward pass"), ("forward", "forward pass (one rollout)")):
        if key in ph:
            rows.append([label, ms(ph[key]["crocas"]), ms(ph[key]["crocoddyl"]), f"{ph[key]['crocas'] / ph[key]['crocoddyl']:.2f}"])
    return (f"### Arm reaching\n\n`python benchmarks/arm_vs_crocoddyl.py` — the Panda reaching (T = {m['T']}, dt = {m['dt']}), FDDP "
            f"from gravity compensation, {m['starts']} random starts, {m['threads']} thread(s) each; same iterations on "
            f"{s['same_iterations']} starts, costs equal to {s['max_rel_cost_diff']:.1e} (relative). One-off: the solver's kernels "
            f"compile in {s['codegen_compile_s']:.1f} s into an empty cache {source('arm_vs_crocoddyl')}.\n\n"
            + table(["median over starts", "crocas", "Crocoddyl", "ratio"], rows))


def _mpc_rows(d: dict) -> list[list[str]]:
    a, b, r = d["summary"]["crocas"], d["summary"]["crocoddyl"], d["ratio_crocas_over_crocoddyl"]
    rows = [["whole step, median", f"{a['step_ms_median']:.2f} ms", f"{b['step_ms_median']:.2f} ms", ratio(r["step_ms_median"])],
            ["whole step, p99", f"{a['step_ms_p99']:.2f} ms", f"{b['step_ms_p99']:.2f} ms", f"{r['step_ms_p99']:.2f}"],
            ["solve only, median", f"{a['solve_ms_median']:.2f} ms", f"{b['solve_ms_median']:.2f} ms", f"{r['solve_ms_median']:.2f}"],
            ["solve only, p99", f"{a['solve_ms_p99']:.2f} ms", f"{b['solve_ms_p99']:.2f} ms", f"{r['solve_ms_p99']:.2f}"],
            ["tracking error after 1 s, median / max", f"{a['error_mm_median_after_1s']:.3f} / {a['error_mm_max_after_1s']:.2f} mm",
             f"{b['error_mm_median_after_1s']:.3f} / {b['error_mm_max_after_1s']:.2f} mm", ""]]
    if "recovery_s" in a:
        rows.append(["push: peak error / back under 3 mm after it", f"{a['push_peak_mm']:.1f} mm / {a['recovery_s']:.2f} s",
                     f"{b['push_peak_mm']:.1f} mm / {b['recovery_s']:.2f} s", ""])
    return rows


def mpc() -> str:
    d = load("mpc_vs_crocoddyl")
    head = ["per control step", "crocas", "Crocoddyl", "ratio"]
    text = (f"### MPC\n\n`python benchmarks/mpc_vs_crocoddyl.py` — the MPC of `examples/mpc_reaching.py` (the Panda tracking a "
            f"target on a circle, a push, T = {d['horizon']}, dt = {d['dt']} s, {d['maxiter']} FDDP iteration per step, the plant "
            f"numeric Pinocchio), {d['steps']} steps; Crocoddyl updates its references through its own API in the same loop. The "
            f"two closed loops differ by {d['closed_loop_gap_mm']:.1e} mm {source('mpc_vs_crocoddyl')}.\n\n" + table(head, _mpc_rows(d)))
    if (RESULTS / "mpc_vs_crocoddyl_mujoco.json").exists():
        m = load("mpc_vs_crocoddyl_mujoco")
        text += (f"\n\nThe same loop on MuJoCo (`--plant mujoco`: `models.simulation.MujocoPlant` at 1 kHz, its own integrator "
                 f"and joint limits); the two closed loops differ by {m['closed_loop_gap_mm']:.1e} mm "
                 f"{source('mpc_vs_crocoddyl_mujoco')}.\n\n" + table(head, _mpc_rows(m)))
    if (RESULTS / "mpc_vs_crocoddyl_mujoco_1000hz.json").exists():
        k = load("mpc_vs_crocoddyl_mujoco_1000hz")
        text += (f"\n\nThe same loop on MuJoCo at 1 kHz (`--plant mujoco --rate 1000`: a solve every 1 ms on the same 10 ms "
                 f"nodes, each warm start the previous solution moved on by a tenth of a node, interpolated, for both), "
                 f"{k['steps']} steps; the two closed loops differ by {k['closed_loop_gap_mm']:.1e} mm "
                 f"{source('mpc_vs_crocoddyl_mujoco_1000hz')}.\n\n" + table(head, _mpc_rows(k)))
        r = k.get("crocas_realtime")
        if r:
            text += (f"\n\nIn real-time mode (`--realtime`: crocas alone, each step's measured compute time as the loop's "
                     f"latency): {r['status']}, solve {r['solve_ms_median']:.2f} / {r['solve_ms_p99']:.2f} ms (median / p99), "
                     f"whole step p99 {r['step_ms_p99']:.2f} ms, {r['missed_deadlines']} of {r['steps']} deadlines of 1 ms "
                     f"missed (the same run's Crocoddyl step median above tells the host's speed: it varies ~2× between "
                     f"runs); tracking error after 1 s median {r['error_mm_median_after_1s']:.2f} mm"
                     + (f", push peak {r['push_peak_mm']:.1f} mm, back under 3 mm {r['recovery_s']:.2f} s after it" if "recovery_s" in r else "")
                     + ".")
    return text


def closed_loop() -> str:
    d = load("mpc_closed_loop")
    rows = []
    for r in d["rows"]:
        for name, label in (("crocas", "crocas"), ("crocoddyl", "Crocoddyl")):
            c = r[name]
            rows.append([f"{r['robot']} (T = {r['horizon']})", label, f"{c['solve_ms_median']:.2f} / {c['solve_ms_p99']:.2f} ms",
                         f"{c['compute_ms_median']:.2f} / {c['compute_ms_p99']:.2f} ms", f"{100 * c['steps_over_period']:.1f} %",
                         f"{c['distance_m']:.2f} m", f"{100 * c['push_peak_m']:.1f} / {100 * c['drift_after_push_m']:.1f} cm",
                         f"{c['tilt_max_deg']:.1f}°", c["status"],
                         ratio(r["ratio_solve_median"]) if name == "crocas" else f"{r['ratio_solve_p99']:.2f} (p99)"])
    head = ["robot", "controller", "solve median / p99", "control step median / p99", "steps over 10 ms", "walked",
            "push peak / 1 s after", "tilt max", "status", "solve ratio"]
    gaps = ", ".join(f"{r['robot']} {r['closed_loop_gap_m']:.1e} m" for r in d["rows"])
    return ("### Legged MPC in MuJoCo\n\n`python benchmarks/mpc_closed_loop.py` — the trot of `examples/mpc_trot.py` "
            f"({d['rows'][0]['duration_s']:.0f} s at 1 kHz in MuJoCo: forward, a lateral push at 4 s, a turn from 7 to 10 s), "
            "driven through the same `models.simulation.ClosedLoop` by crocas' `ocp.MPC` and by the same MPC written with "
            "Crocoddyl's API (one FDDP iteration per 10 ms step, the same re-planned parameters, "
            f"{d['repeats']} interleaved repeats, medians). The two closed loops' bases stay within {gaps} "
            f"{source('mpc_closed_loop')}.\n\n" + table(head, rows) + _legged_realtime(d))


def _legged_realtime(d: dict) -> str:
    rows = [[r["robot"], c["status"], f"{c['distance_m']:.2f} m", f"{100 * c['push_peak_m']:.1f} / {100 * c['drift_after_push_m']:.1f} cm",
             f"{c['tilt_max_deg']:.1f}°", f"{c['solve_ms_median']:.2f} / {c['solve_ms_p99']:.2f} ms", f"{c['compute_ms_p99']:.2f} ms",
             f"{c['missed_deadlines']} of {c['deadlines']}"]
            for r in d["rows"] if (c := r.get("crocas_realtime"))]
    if not rows:
        return ""
    return ("\n\nThen crocas alone in real-time mode (`--realtime` of the example: each step's measured compute time as the "
            "loop's latency):\n\n" + table(["robot", "status", "walked", "push peak / 1 s after", "tilt max",
                                            "solve median / p99", "control step p99", "deadlines missed"], rows))


def box() -> str:
    d = load("box_vs_crocoddyl")
    t = d["per_iteration_s"]
    rows = [[k, ms(v)] for k, v in t.items()]
    return (f"### Box-FDDP\n\n`python benchmarks/box_vs_crocoddyl.py` — the Panda with a torque limit, {d['iterations']} "
            f"Box-FDDP iterations from gravity compensation on {d['starts']} starts (T = {d['T']}): ratio "
            f"{ratio(d['ratio_crocas_over_crocoddyl'])} per iteration {source('box_vs_crocoddyl')}.\n\n"
            + table(["per iteration (median)", "time"], rows))


def ipopt() -> str:
    d = load("ipopt_vs_fddp")
    rows = [[r["case"], r["solver"], f"{r['time_s']:.3g} s", r["iterations"], f"{r['cost']:.6g}", f"{r['violation']:.0e}"] for r in d["rows"]]
    s = d["summary"]
    return (f"### IPOPT and fatrop on the same transcription\n\n`python benchmarks/ipopt_vs_fddp.py` — the Panda reaching "
            f"(T = {d['meta']['T']}), unconstrained and with a torque limit; FDDP is {s['fddp_speedup_over_ipopt']:.0f}× faster "
            f"than IPOPT at the same cost (relative difference {s['relative_cost_difference']:.1e}). Box-FDDP stops at its "
            f"`th_stop` far above the NLP optimum, as Crocoddyl's does {source('ipopt_vs_fddp')}.\n\n"
            + table(["case", "solver", "time", "iterations", "cost", "violation"], rows))


def constrained() -> str:
    d = load("constrained_vs_csqp")
    def ip(r, key, fmt):
        return fmt(r[key]) if key in r else "—"

    rows = [[r["problem"], f"{r['iterations']} / {r['iterations_mim']}", "yes" if r["same_iterations"] else "no",
             f"{r['per_iter_ms']:.3g} ms", f"{r['per_iter_mim_ms']:.3g} ms",
             f"{ratio(r['ratio'])} ({ratio(r['ratio_range'][0])}–{ratio(r['ratio_range'][1])})",
             ip(r, "ipopt_over_csqp", lambda v: ("" if r.get("ipopt_finished", True) else "≥ ") + f"{v:.0f}×"),
             ip(r, "cost_rel_to_referee", lambda v: f"{v:.1e}"), ip(r, "violation", lambda v: f"{v:.0e}"),
             (("—" if not r.get("ipopt_finished", True) else f"{r['ipopt_cost']:.4f}")
              + (f" ({r['referee_cost']:.4f})" if r.get("referee_status", "CONVERGED") == "CONVERGED" else " (no optimum)"))
             if "ipopt_cost" in r else "—"] for r in d["rows"]]
    def unfinished(r):   # IPOPT's own words (its message) for why it stopped: a wall-time stop bounds the ratio
        if r.get("ipopt_message") == "Maximum_WallTime_Exceeded":
            return "stopped at the wall-time limit"
        return f"ended {r.get('ipopt_status', '?')} ({r.get('ipopt_message') or 'no message'})"

    stopped = [f"\n- {r['problem']}: IPOPT from the warm start {unfinished(r)} "
               f"({r['ipopt_ms'] / 1e3:.0f} s, {r['ipopt_iterations']} iterations) without converging; its ratio is a lower bound."
               for r in d["rows"] if "ipopt_ms" in r and not r.get("ipopt_finished", True)]
    notes = "".join(f"\n- {r['problem']}: {r['note']}." for r in d["rows"] if r.get("note")) + "".join(stopped)
    return ("### Constrained SQP against mim-solvers' CSQP\n\n`python benchmarks/constrained_vs_csqp.py` — `ocp.SolverCSQP` "
            "(compiled) and mim-solvers 0.3's CSQP (one thread) on mim-solvers' `examples/ur5.py` problem, the same with a "
            "torque box, Crocoddyl's quadrotor with a thrust box and mim-solvers' `examples/solo12.py` (N = 40, friction cones "
            f"that bind), termination tolerance {d['termination_tol']:g}, interleaved over {d['rounds']} rounds: time per SQP "
            "iteration and the median of the per-round ratios (range). IPOPT solves the same transcription from the same "
            "warm start (its time over CSQP's, within a wall-time limit; on ur5 it stops at another local optimum); the "
            "optimum's referee is IPOPT polishing the CSQP solution (the CSQP cost relative to it) " + source("constrained_vs_csqp") + ".\n\n"
            + table(["problem", "SQP iterations (crocas / mim)", "same ADMM iterations", "crocas / iteration",
                     "mim-solvers / iteration", "ratio", "IPOPT / CSQP", "cost vs optimum", "violation",
                     "IPOPT cost from the warm start (optimum)"], rows) + (notes + "\n" if notes else ""))


def intro() -> str:
    d = load("intro_vs_crocoddyl")
    rows = [[r["problem"], r["T"], r["rows_per_node"], f"{r['iterations']} / {r['iterations_crocoddyl']}",
             f"{r['per_iter_ms']:.3g} ms", f"{r['per_iter_crocoddyl_ms']:.3g} ms",
             f"{ratio(r['ratio'])} ({ratio(r['ratio_range'][0])}–{ratio(r['ratio_range'][1])})"] for r in d["rows"]]
    return ("### Equality-constrained FDDP against Crocoddyl's SolverIntro\n\n`python benchmarks/intro_vs_crocoddyl.py` — "
            "`ocp.SolverIntro` (compiled) and Crocoddyl 3.2's `SolverIntro` on Crocoddyl's inverse-dynamics examples (the "
            "three free ones as shipped, the first phase of the two gait ones), Crocoddyl's defaults (LuNull), one thread each, "
            f"interleaved over {d['rounds']} rounds: time per iteration and the median of the per-round ratios (range) "
            + source("intro_vs_crocoddyl") + ".\n\n"
            + table(["problem", "T", "equality rows per node (max)", "iterations (crocas / Crocoddyl)", "crocas / iteration",
                     "Crocoddyl / iteration", "ratio"], rows))


def locomotion() -> str:
    d = load("locomotion_vs_crocoddyl")
    rows = []
    for r in d["rows"]:
        ph = r["phases_s"]
        rows.append([r["gait"], r["T"], r.get("distinct_models", ""), f"{r['iterations']} / {r['crocoddyl_iterations']}",
                     ms(r["per_iter_s"]), ms(r["crocoddyl_per_iter_s"]), ratio(r["ratio_per_iter"]),
                     " / ".join(f"{ph[k]['crocas'] / ph[k]['crocoddyl']:.2f}" for k in ("derivatives", "backward", "forward")),
                     f"{r['compile_s']:.1f} s"])
    return ("### Legged locomotion\n\n`python benchmarks/locomotion_vs_crocoddyl.py [--cached]` — Crocoddyl's example gaits "
            "built by both libraries (ANYmal, the Talos legs), FDDP from the quasi-static warm start, one thread each; the "
            "one-off compile into an empty cache first " + source("locomotion_vs_crocoddyl") + ". The compile seconds are "
            "absolute, so they move with the shared host's load, as Crocoddyl's own time per iteration in the same run "
            "shows; the ratios do not.\n\n"
            + table(["gait", "T", "node models", "iterations (crocas / Crocoddyl)", "crocas / iteration", "Crocoddyl / iteration",
                     "ratio", "phase ratios (derivatives / backward / forward)", "cold compile"], rows))


def robustness() -> str:
    d = load("robustness")
    rows = []
    for key, e in d["summary"].items():
        cell = lambda w: f"{e[w]['converged']} / {e[w]['max_iter']} / {e[w]['reg_max']} / {e[w]['absurd']}"  # noqa: E731
        rows.append([key, e["starts"], cell("crocas"), cell("crocoddyl"), f"{100 * e['status_agreement']:.0f} %",
                     e.get("roundoff_sensitive", 0)])
    o = d["overall"]
    rows.append([f"**all ({o['solves']} solves)**", o["starts"], f"**{o['absurd_crocas']} absurd**", f"{o['absurd_crocoddyl']} absurd",
                 f"**{100 * o['status_agreement']:.1f} %**", ""])
    return ("### Robustness over whole joint ranges\n\n`python benchmarks/robustness.py` (part of `make conformance`) — "
            "`models.reaching_problem` (T = 200) on four arms from starts drawn over the *whole* joint range, DDP and FDDP with "
            "200 iterations at most, crocas (compiled) and Crocoddyl on the same starts. \"Absurd\": a cost above 1e6 × the "
            "warm start's or a non-finite state; \"round-off sensitive\": a disagreement where crocas also disagrees with "
            f"itself when only the round-off changes. Unexplained disagreements: {o['unexplained_disagreements']} "
            + source("robustness") + ".\n\n"
            + table(["robot / solver", "starts", "crocas conv / max-iter / reg-max / absurd",
                     "Crocoddyl conv / max-iter / reg-max / absurd", "status agreement", "round-off sensitive"], rows))


def sensitivities() -> str:
    d = load("sensitivities")
    if not d:
        return ""
    acc = []
    for r in d["rows"]:
        for a in r["accuracy"]:
            acc.append([r["problem"], a["parameter"], a["entries"], f"{a['fd_rel_error']:.1e}",
                        f"{a['ipopt_rel_error']:.1e}" if "ipopt_rel_error" in a else "—"])
    cost = []
    for r in d["rows"]:
        cost.append([f"{r['problem']} (T = {r['T']})", us(r["fddp_per_iteration_s"]), us(r["adjoint_s"]),
                     f"{us(r['sensitivities_build_s'])} + {us(r['gradient_s'])}", ratio(r["adjoint_in_fddp_iterations"]),
                     ms(r["ipopt_solve_and_gradient_s"]) if "ipopt_solve_and_gradient_s" in r else "—",
                     f"{r['ipopt_over_adjoint']:.0f}× ({r['ipopt_gradient_over_adjoint']:.0f}×)" if "ipopt_over_adjoint" in r else "—",
                     r["sensitivity_backend"]])
    return ("### Solution sensitivities\n\n`python benchmarks/sensitivities.py` — `ocp.Sensitivities` at an FDDP solution against "
            "central differences of re-solves and against CasADi's IPOPT-based parametric sensitivities of the same NLP (max "
            "relative error; IPOPT's do not exist on the ANYmal's quaternion states), and the cost of the adjoint gradient of a "
            "loss of the whole trajectory (building the sensitivities at the solution, then one backward pass) in FDDP iterations "
            "and against IPOPT's solve + reverse sensitivity (in brackets: its sensitivity part alone) " + source("sensitivities")
            + ".\n\n" + table(["problem", "parameter", "entries", "vs finite differences", "vs IPOPT"], acc) + "\n"
            + table(["problem", "FDDP iteration", "adjoint", "build + gradient", "adjoint / FDDP iteration",
                     "IPOPT solve + gradient", "IPOPT / adjoint", "kernels"], cost))


def _dpvp_flags(settings: dict, name: bool = True) -> str:
    """The ``dpvp_horizon.py`` flags of a run that differ from the defaults, from the settings its JSON records
    (``name``: with its ``--name``)."""
    flags = []
    if settings.get("horizons") not in (None, [5, 10, 20, 50, 100]):
        flags.append("--horizons " + " ".join(map(str, settings["horizons"])))
    for key in ("samples", "velocity", "margin"):
        if settings.get(key) is not None:
            flags.append(f"--{key} {settings[key]:g}")
    if settings.get("value_net"):
        flags.append("--value-net " + " ".join(settings["value_net"]))
    if settings.get("augment"):
        flags.append(f"--augment {settings['augment']:g}" + (" --augment-from trajectory" if settings.get("augment_from") == "trajectory" else "")
                     + (" --augment-targets long" if settings.get("augment_targets") == "long" else ""))
    if settings.get("th_stop") is not None:
        flags.append(f"--th-stop {settings['th_stop']:g}")
    if settings.get("refine"):
        flags.append(f"--refine {settings['refine']}")
    if settings.get("seed"):
        flags.append(f"--seed {settings['seed']}")
    if name:
        flags.append(f"--name {settings.get('name', 'dpvp_horizon')}")
    return " ".join(flags)


#: the runs of the Panda claim: one configuration, one JSON per seed
DPVP_PANDA_CLAIM = tuple(f"dpvp_horizon_panda_refine_s{s}" for s in range(5))
#: the Panda runs of ``benchmarks/dpvp_horizon.py`` in the variants table (each ``--name``'s JSON)
DPVP_PANDA_VARIANTS = ("dpvp_horizon_panda", "dpvp_horizon_panda_augment", "dpvp_horizon_panda_augment_trajectory",
                       "dpvp_horizon_panda_v2", "dpvp_horizon_panda_elu14", "dpvp_horizon_panda_elu14_n1000",
                       "dpvp_horizon_panda_elu14_n1000_augment", "dpvp_horizon_panda_wide",
                       "dpvp_horizon_panda_elu14_augment_long", "dpvp_horizon_panda_elu14_augment_long_s1",
                       "dpvp_horizon_panda_elu14_augment_long_s2", "dpvp_horizon_panda_elu14_augment_long_n500_s1",
                       "dpvp_horizon_panda_elu14_augment_long_n500_s2") + DPVP_PANDA_CLAIM + ("dpvp_horizon_panda_refine_s0_th1e-5",)


def dpvp() -> str:
    out = ["### ∂PVP (`make bench-learning`)\n"]
    d = load("dpvp_arm")
    if d:
        ev = d["evaluation"]
        rows = [[k.split("@")[0], k.split("@")[1], f"{v['mean_iterations']:.2f}", f"{v['converged']}/{v['starts']}"] for k, v in ev.items()]
        out.append("`python benchmarks/dpvp_arm.py` — ∂PVP on the Panda reaching: DDP iterations from fresh starts with the "
                   "task's terminal (DDP), the learned terminal with the gravity warm start, and both networks (∂PVP) "
                   + source("dpvp_arm") + ".\n\n" + table(["method", "th_stop", "mean iterations", "converged"], rows))
    d = load("dpvp_horizon")
    if d:
        rows = []
        for res in d["results"]:
            by = {}
            for r in res["rows"]:
                by.setdefault(r["T"], {})[r["terminal"]] = r["excess_median"]
            for T, e in sorted(by.items()):
                rows.append([res["system"], T] + [f"{100 * e[k]:.1f} %" if k in e else "" for k in ("none", "hand", "learned")])
        out.append("`python benchmarks/dpvp_horizon.py` — the learned value as a longer horizon: closed-loop MPC at horizon T with "
                   "no terminal, the hand-written one or the learned Vⁿ; median excess of the closed-loop cost over the long-horizon "
                   "optimum " + source("dpvp_horizon") + ".\n\n" + table(["system", "T", "none", "hand", "learned"], rows))
    variants = [(name, load(name)) for name in DPVP_PANDA_VARIANTS if (RESULTS / f"{name}.json").exists()]
    variants = [(name, v["results"][0], v.get("settings", {})) for name, v in variants if v["results"][0].get("value_extension")]
    if variants:
        rows = []
        for name, res, settings in variants:
            at = {(r["T"], r["terminal"]): r["excess_median"] for r in res["rows"]}
            step = {r["terminal"]: r for r in res["rows"] if r["T"] == 10}
            cost = ("—" if not {"learned", "none"} <= set(step) else
                    f"{1e3 * step['learned']['step_time_median_s']:.2f} / {1e3 * step['none']['step_time_median_s']:.2f} ms, "
                    f"{step['learned']['step_iterations_mean']:.1f} / {step['none']['step_iterations_mean']:.1f}")
            ext = {e["n"]: e["ratio_median"] for e in res["value_extension"]}
            net, aug = _dpvp_net(res), _dpvp_augmentation(res)
            pct = lambda key: f"{100 * at[key]:.1f} %" if key in at else "—"  # noqa: E731
            xt = res.get("terminal_states")
            margin = 0.2 if res.get("margin") is None else res["margin"]
            starts = f"q: limits less {100 * margin:.0f} %, v: ±{res.get('velocity') or 0.5:g} rad/s"
            rows.append([net, res["samples_per_iteration"], starts, aug, pct((10, "none")),
                         pct((5, "learned")), pct((10, "learned")), pct((20, "learned")), f"{ext[2]:.2f}",
                         f"{ext[max(ext)]:.2f} (n = {max(ext)})",
                         "—" if not xt else f"{xt['ratio_median']:.2g} (|v_T| {xt['v_max_median']:.1f} rad/s)", cost,
                         f"`{_dpvp_flags(settings)}`"])
        out.append("The Panda, variants of the loop (`--value-net`, `--samples`, `--velocity`, `--margin`, `--augment`, `--augment-targets`, "
                   "`--refine`, `--seed`; `--th-stop`: the MPC steps'): the same study, "
                   "the value extension measured directly — the median over held-out states of Vⁿ / V(x, n·T) (1 = the learned "
                   "value is the n·T-node value it stands for) — and where the learned value is used: at the final state x_T of "
                   "the learned-terminal OCP (T = 10) from the held-out rest starts, Vⁿ(x_T) / V(x_T, n·T) and the fastest joint "
                   "velocity there " + ", ".join(source(n) for n, _, _ in variants) + ". The step times are those of the run "
                   "that made each row: the `--refine 2` rows with the learned terminal's derivatives compiled at -O3 (matrix "
                   "loops, `compiled.compact`), the others at -O1, about 2× slower per FDDP iteration on this network.\n\n"
                   + table(["value network", "OCPs per iteration", "training starts", "augmentation",
                            "T = 10, no terminal", "T = 5, learned", "T = 10, learned", "T = 20, learned", "V² / V(x, 2T)",
                            "Vⁿ / V(x, nT), last n", "Vⁿ(x_T) / V(x_T, nT)",
                            "T = 10 MPC step, learned / none: median time, mean FDDP iterations", "flags (with `--systems panda`)"], rows))
    d = load("dpvp_unicycle")
    if d:
        its = d["per_iteration"]
        rows = [[r["iteration"], f"{r['error_validation']:.3f}", f"{r['error_of_V_nT']:.3f}",
                 "—" if r["bellman_residual"] is None else f"{r['bellman_residual']:.3f}"] for r in its]
        out.append("`python benchmarks/dpvp_unicycle.py` — the unicycle (T = 4): relative error of the learned Vⁿ and of the "
                   "exact V(x, nT) it stands for, against V(x, 1000) " + source("dpvp_unicycle") + ".\n\n"
                   + table(["iteration", "learned Vⁿ vs V(x, 1000)", "V(x, nT) vs V(x, 1000)", "Bellman residual"], rows))
    d = load("dpvp_throughput")
    if d:
        rows = [[k, f"{v['iteration_1']['ocps_per_s']:.1f}", f"{v['iteration_2']['ocps_per_s']:.1f}"] for k, v in d["summary"].items()]
        out.append("`python benchmarks/dpvp_throughput.py` — ∂PVP data generation on the Panda (OCPs solved per second, "
                   "iteration 1 without terminal, iteration 2 with the learned one) " + source("dpvp_throughput") + ".\n\n"
                   + table(["configuration", "iteration 1 OCPs/s", "iteration 2 OCPs/s"], rows))
    return "\n".join(out)


def moto() -> str:
    out = ["### MOTO (`make bench-learning`)\n"]
    for name, what in (("moto_paper_double15", "the double link in the paper's setting (M = 200, no sample reuse, 15 seeds)"),
                       ("moto_swingup", "the double and quad links at M = 10 / 20 with sample reuse, and the ablations"),
                       ("moto_M_sweep", "the M sweep (the paper's Fig. 2c)")):
        d = load(name)
        if not d:
            continue
        rows = []
        for key, v in d["summary"].items():
            rows.append([key, v.get("seeds", ""), v.get("rollouts", ""), f"{v['final_cost_median']:.3g}" if v.get("final_cost_median") is not None else "—",
                         f"{v['final_success_rate']:.2f}" if v.get("final_success_rate") is not None else "—",
                         v.get("seeds_swung_up", "")])
        out.append(f"`python benchmarks/moto_swingup.py` — {what}: evaluation cost of the policy mean after the budget, median "
                   f"over seeds {source(name)}.\n\n" + table(["task, method, M", "seeds", "rollouts", "final cost (median)",
                                                             "final success rate", "seeds swung up"], rows))
    return "\n".join(out)


def _ci(stat: dict, name: str) -> str:
    lo, hi = stat[f"{name}_ci"]
    return f"{stat[name]:.3g} [{lo:.3g}, {hi:.3g}]"


def _moto_statistics(d: dict) -> str:
    """One row per configuration: the final cost's mean, median and geometric mean over seeds with
    their bootstrap intervals, the success rate, and the mean difference to GPS on the same task and M."""
    level = int(100 * d["summary"][next(iter(d["summary"]))]["final_cost"].get("level", 0.9))
    rows = []
    for key, v in d["summary"].items():
        f, vs = v["final_cost"], d["against_gps"].get(key)
        rows.append([key, v["seeds"], v["rollouts"], _ci(f, "mean"), _ci(f, "median"), _ci(f, "geomean"),
                     f"{v['final_success_rate']:.2f}",
                     "—" if vs is None else f"{vs['mean_difference']:+.3g} [{vs['ci'][0]:+.3g}, {vs['ci'][1]:+.3g}]"])
    return table(["task, method, M", "seeds", "rollouts", f"final cost: mean [{level} %]", "median", "geometric mean",
                  "success rate", "mean − GPS's"], rows)


def _limit(task: str) -> str:
    """``"double"`` → ``|τ| ≤ 10``, ``"double25"`` → ``|τ| ≤ 25`` (the task names of ``benchmarks/moto_swingup.py``)."""
    for stem, default in (("double", "10"), ("quad", "25")):
        if task.startswith(stem):
            return f"|τ| ≤ {task[len(stem):] or default}"
    return task


def _verdict(c: dict) -> str:
    lo, hi = c["ci"]
    return "lower than GPS's" if hi < 0 else "higher than GPS's" if lo > 0 else "not distinguishable from GPS's"


def moto_protocol() -> str:
    """The paper-protocol runs: the M = 200 double link at both torque limits and the ε × ridge × M sweep."""
    out = []
    d = load("moto_paper_protocol")
    if d:
        out.append("`python benchmarks/moto_swingup.py --protocol paper --double-limits 10 25 --M 200 --seeds 15 --rollouts 30000 "
                   "--eval 25 --eval-every 2000 --moto-std 5 --gps-std 5 --methods MOTO \"MOTO b0.5\" GPS` — the double link under "
                   "the paper's own protocol (`moto.PROTOCOLS[\"paper\"]`: no terminal cost, wrapped angles, no sample reuse), "
                   "M = 200 at both of its torque limits: the final evaluation cost over seeds, its mean (the paper's statistic), "
                   "median and geometric mean with 90 % bootstrap intervals, and the mean difference to GPS " + source("moto_paper_protocol")
                   + ".\n\n" + _moto_statistics(d))
    d = load("moto_paper_protocol_quad")
    if d:
        out.append("`python benchmarks/moto_swingup.py --protocol paper --seeds 0 --quad --quad-limits 15 --quad-M 400 --extra-seeds 15 "
                   "--extra-rollouts 30000 --eval 25 --eval-every 2000 --moto-std 5 --gps-std 5 --methods MOTO GPS` — the quad link "
                   "under the paper's protocol, M = 400 with the reduced torque limit, statistics as above "
                   + source("moto_paper_protocol_quad") + ".\n\n" + _moto_statistics(d))
    d = load("moto_M_sweep_paper")
    if d:
        best = [[slot, key.split(" ε=")[1].rsplit(" M=", 1)[0] if " ε=" in key else "—", _ci(d["summary"][key]["final_cost"], "mean"),
                 _ci(d["summary"][key]["final_cost"], "median")] for slot, key in d["best"].items()]
        out.append("`python benchmarks/moto_swingup.py --protocol paper-reuse --M 20 10 5 --seeds 15 --rollouts 3000 --eval 25 "
                   "--eval-every 100 --kl 0.1 0.05 0.025 --ridge 1e-6 1e-3 1e-2 --methods MOTO GPS --schedule-from 20 "
                   "--finished-only` — the paper's M sweep (its Fig. 2c) on its task with sample reuse "
                   "(`moto.PROTOCOLS[\"paper-reuse\"]`), every ε × ridge per M as the paper tuned ε per M; the best per M "
                   "(lowest mean final cost), then all " + source("moto_M_sweep_paper") + "."
                   + (" Not run (seeds missing), for time: " + ", ".join(f"{k} ({n})" for k, n in d["not_run"].items()) + "."
                      if d.get("not_run") else "") + "\n\n"
                   + table(["task, method, M", "best ε, ridge", "final cost: mean [90 %]", "median"], best) + "\n"
                   + _moto_statistics(d))
    return "\n".join(out)


def _against_gps(claim: str, setting: str, d: dict, key: str) -> str:
    """One README claim: configuration ``key`` of result ``d`` against GPS on the same task and M — both means with
    their intervals, the difference's interval and its verdict, the medians, the learners that diverged."""
    c = d["against_gps"][key]
    v, w = d["summary"][key], d["summary"][c["against"]]
    f, g = v["final_cost"], w["final_cost"]
    return (f"- **{claim}** ({setting}, {f['n']} seeds): MOTO's mean final cost {_ci(f, 'mean')} vs GPS's {_ci(g, 'mean')} — "
            f"difference {c['mean_difference']:+.3g} [{c['ci'][0]:+.3g}, {c['ci'][1]:+.3g}]: {_verdict(c)} (medians "
            f"{f['median']:.3g} vs {g['median']:.3g}; {len(v['errors'])} of {f['n']} MOTO and {len(w['errors'])} GPS learners "
            "diverged, keeping their last policy).")


def moto_claims() -> str:
    """The README's MOTO claims (between its ``moto`` markers), each with its statistic."""
    lines = []
    d = load("moto_paper_protocol")
    if d:
        for key in d["against_gps"]:
            if " MOTO M=" not in key:
                continue
            lines.append(_against_gps(f"(a) double link, M = 200, {_limit(key.split()[0])}", "the paper's protocol", d, key))
    q, old = load("moto_paper_protocol_quad"), load("moto_paper_quad15_long")
    if q:
        for key in q["against_gps"]:
            lines.append(_against_gps("(b) quad link, M = 400, |τ| ≤ 15",
                                      f"the paper's protocol, {q['settings']['extra_rollouts']} rollouts", q, key))
    elif old:
        m, g = old["summary"]["quad15 MOTO M=400"], old["summary"]["quad15 GPS M=400"]
        lines.append(f"- **(b) quad link, M = 400, |τ| ≤ 15** ({m['seeds']} seeds, the earlier protocol: terminal cost, no sample "
                     f"reuse): median final cost MOTO {m['final_cost_median']:.3g} vs GPS {g['final_cost_median']:.3g}, success "
                     f"{m['final_success_rate']:.0%} vs {g['final_success_rate']:.0%}.")
    d = load("moto_M_sweep_paper")
    if d:
        per_m = {}
        for slot, key in d["best"].items():
            if " MOTO " in f" {slot} ":
                per_m[int(slot.rsplit("M=", 1)[1])] = d["summary"][key]["final_cost"]
        ms = sorted(per_m, reverse=True)
        means = [per_m[m]["mean"] for m in ms]
        holds = all(a > b for a, b in zip(means, means[1:]))
        n = min(v["n"] for v in per_m.values())
        lines.append(f"- **(c) smaller M is more sample-efficient** ({d['settings']['rollouts']} rollouts, the paper's task with sample "
                     f"reuse, {_limit('double')}, best ε and ridge per M, {n} seeds): mean final cost " + ", ".join(f"M = {m}: {_ci(per_m[m], 'mean')}" for m in ms)
                     + (" — holds (the mean falls with M)." if holds else " — does not reproduce over the whole range: "
                        + ", ".join(f"M = {a} → {b}: {'lower' if per_m[b]['mean'] < per_m[a]['mean'] else 'higher'}"
                                    for a, b in zip(ms, ms[1:])) + "."))
    return "\n".join(lines) + "\n"


def _dpvp_net(res: dict) -> str:
    """A ``dpvp_horizon.py`` result's value network, in words."""
    net = res.get("value_net") or {}
    return (f"{net.get('activation', 'tanh')}, residual {net.get('residual_dim', 3)}"
            + (f", hidden {'×'.join(map(str, net['hidden']))}" if net.get("hidden") else ""))


def _dpvp_augmentation(res: dict) -> str:
    """A ``dpvp_horizon.py`` result's augmentation and refinement, in words."""
    aug = "—" if not res.get("augment") else (f"{100 * res['augment']:.0f} % from {res['augment_from']} states"
                                             + (", long-horizon targets" if res.get("augment_targets") == "long" else ""))
    return aug + (f"; {res['refine']} refinement rounds" if res.get("refine") else "")


def _excess_at_10(res: dict) -> dict[str, float]:
    """A ``dpvp_horizon.py`` result's median excess at T = 10, per terminal."""
    return {r["terminal"]: r["excess_median"] for r in res["rows"] if r["T"] == 10}


def dpvp_claims() -> str:
    """The README's ∂PVP claim (between its ``dpvp`` markers): MPC at T = 10 with the learned value against no terminal,
    the median excess over the long-horizon optimum, per system and, for the Panda, per seed of its claimed configuration."""
    lines = []
    d = load("dpvp_horizon")
    if d:
        parts = [f"{res['system']} {100 * e['learned']:.1f} % vs {100 * e['none']:.1f} %"
                 for res in d["results"] if res["system"] != "panda" for e in [_excess_at_10(res)] if "learned" in e]
        lines.append("- **The learned value as a longer horizon** (`python benchmarks/dpvp_horizon.py`; closed-loop MPC at T = 10, "
                     "median over 50 held-out starts of the excess over the long-horizon optimum, learned terminal vs none): "
                     + ", ".join(parts) + ".")
    runs = [load(name) for name in DPVP_PANDA_CLAIM if (RESULTS / f"{name}.json").exists()]
    if runs:
        seeds = [r["settings"]["seed"] for r in runs]
        e = [_excess_at_10(r["results"][0]) for r in runs]
        met = sum(x["learned"] <= 0.05 and x["learned"] <= 0.5 * x["none"] for x in e)
        res = runs[0]["results"][0]
        same = {k: v for k, v in runs[0]["settings"].items() if k not in ("seed", "name")}
        for r in runs[1:]:
            if {k: v for k, v in r["settings"].items() if k not in ("seed", "name")} != same:
                raise ValueError(f"{r['settings']['name']}: the Panda claim's runs must differ only in --seed and --name")
        others = []
        for name, what in (("dpvp_horizon_panda_elu14_augment_long", "without the refinement rounds"),
                           ("dpvp_horizon_panda", "with the paper's network and targets")):
            o = load(name)
            if o:
                others.append(f"{what} {100 * _excess_at_10(o['results'][0])['learned']:.1f} % (seed {o['settings'].get('seed', 0)})")
        lines.append(f"- **The Panda** ({res['dpvp_iterations']} iterations × {res['samples_per_iteration']} OCPs of T = {res['train_T']}, "
                     f"value network {_dpvp_net(res)}, augmentation {_dpvp_augmentation(res)}; {len(runs[0]['results'][0]['rows'][0]['excess'])} "
                     f"held-out starts: "
                     f"`--systems panda {_dpvp_flags(dict(runs[0]['settings'], seed=0), name=False)} --seed s`): learned "
                     + ", ".join(f"{100 * x['learned']:.1f} %" for x in e) + " vs none " + ", ".join(f"{100 * x['none']:.1f} %" for x in e)
                     + f" (seeds {', '.join(map(str, seeds))}) — within 5 % and at most half of none on {met} of {len(e)} seeds"
                     + ("; " + "; ".join(others) if others else "") + ".")
    return "\n".join(lines) + "\n"


def headline() -> str:
    """The README's short table of current numbers (between its ``numbers`` markers)."""
    rows = []
    for r in load("small_problems")["rows"]:
        rows.append([f"{r['problem']}, {r['solver'].upper()}", "per iteration", f"{r['ratio_per_iter']:.2f}"])
    a = load("arm_vs_crocoddyl")["summary"]
    rows.append(["Panda reaching T = 200, FDDP", "per iteration", f"{a['ratio_per_iter']:.2f}"])
    m = load("mpc_vs_crocoddyl")["ratio_crocas_over_crocoddyl"]
    rows.append(["Panda MPC, 1 FDDP iteration per step", "per step (median / p99)", f"{m['step_ms_median']:.2f} / {m['step_ms_p99']:.2f}"])
    k = load("mpc_vs_crocoddyl_mujoco_1000hz")["ratio_crocas_over_crocoddyl"]
    rows.append(["Panda MPC at 1 kHz in MuJoCo", "solve (median / p99)", f"{k['solve_ms_median']:.2f} / {k['solve_ms_p99']:.2f}"])
    for r in load("mpc_closed_loop")["rows"]:
        rows.append([f"{r['robot']} trot MPC in MuJoCo (T = {r['horizon']})", "solve (median / p99)",
                     f"{r['ratio_solve_median']:.2f} / {r['ratio_solve_p99']:.2f}"])
    rows.append(["Panda with a torque limit, Box-FDDP", "per iteration", f"{load('box_vs_crocoddyl')['ratio_crocas_over_crocoddyl']:.2f}"])
    for r in load("locomotion_vs_crocoddyl")["rows"]:
        rows.append([f"gait {r['gait']} (T = {r['T']}), FDDP", "per iteration (cold compile)", f"{r['ratio_per_iter']:.2f} ({r['compile_s']:.0f} s)"])
    o = load("robustness")["overall"]
    rows.append([f"4 arms, {o['starts']} random starts × DDP/FDDP", "same status as Crocoddyl", f"{100 * o['status_agreement']:.1f} %"])
    for r in load("constrained_vs_csqp")["rows"]:
        rows.append([f"{r['problem']} (T = {r['T']}), CSQP vs mim-solvers' CSQP", "per SQP iteration (same iterations)",
                     f"{r['ratio']:.2f}"])
    for r in load("intro_vs_crocoddyl")["rows"]:
        rows.append([f"{r['problem']} (T = {r['T']}), SolverIntro", "per iteration (same iterations)", f"{r['ratio']:.2f}"])
    return table(["problem", "measure", "crocas / peer"], rows) + realtime_sentence()


def realtime_sentence() -> str:
    """The closed loops' real-time runs (crocas alone, its compute time as the loop's latency), when recorded."""
    parts = []
    d = load("mpc_vs_crocoddyl_mujoco_1000hz")
    k = d.get("crocas_realtime")
    if k:
        parts.append(f"the Panda's MPC at 1 kHz solves in {k['solve_ms_median']:.2f} ms (median) / {k['solve_ms_p99']:.2f} ms "
                     f"(p99), {k['missed_deadlines']} of {k['steps']} deadlines of 1 ms missed (the host's speed that run: "
                     f"Crocoddyl's own step {d['summary']['crocoddyl']['step_ms_median']:.2f} ms median in the side-by-side loop)")
    for r in load("mpc_closed_loop")["rows"]:
        c = r.get("crocas_realtime")
        if c:
            parts.append(f"{r['robot']}'s trot at {r['rate_Hz']:.0f} Hz {c['solve_ms_median']:.2f} / {c['solve_ms_p99']:.2f} ms, "
                         f"{c['missed_deadlines']} of {c['deadlines']} missed ({c['status']}, {c['distance_m']:.2f} m)")
    if not parts:
        return ""
    return ("\nIn real time in MuJoCo (crocas alone, each step's measured compute time as the loop's latency): "
            + "; ".join(parts) + ".\n")


def sensitivity_headline() -> str:
    """The README's table of the sensitivities' numbers (between its ``sensitivities`` markers)."""
    d = load("sensitivities")
    rows = []
    for r in d["rows"]:
        worst_fd = max(a["fd_rel_error"] for a in r["accuracy"])
        ip = [a["ipopt_rel_error"] for a in r["accuracy"] if "ipopt_rel_error" in a]
        rows.append([f"{r['problem']} (T = {r['T']})", ", ".join(a["parameter"] for a in r["accuracy"]), f"{worst_fd:.0e}",
                     f"{max(ip):.0e}" if ip else "—", f"{r['adjoint_in_fddp_iterations']:.1f}",
                     f"{r['ipopt_over_adjoint']:.0f}×" if "ipopt_over_adjoint" in r else "—"])
    return table(["problem", "parameters", "error vs re-solves", "error vs IPOPT", "adjoint in FDDP iterations",
                  "IPOPT solve + gradient / adjoint"], rows)


def _between(text: str, name: str, body: str) -> str:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    a, b = text.index(start) + len(start), text.index(end)
    return text[:a] + "\n" + body + text[b:]


def readme(text: str) -> str:
    """``text`` (the README) with its numbers blocks rewritten."""
    text = _between(_between(_between(text, "numbers", headline()), "sensitivities", sensitivity_headline()), "moto", moto_claims())
    return _between(text, "dpvp", dpvp_claims())


HEAD = """# Benchmarks

Each script in this folder solves the same problems with crocas and with its peer (Crocoddyl 3.2.1, IPOPT, GPS) in
one run, checks that both reach the same answer (iterations, cost), prints a table and writes JSON (and a plot)
to `benchmarks/results/`. Times are medians of repeats on this project's shared 2-core machine, one thread each
unless a row says otherwise: compare the **ratios** (crocas / peer: below 1 is faster), not the times. `make bench`
runs the small-problem, arm, MPC and box scripts; the others run on their own (minutes to an hour).

This page is written by `python benchmarks/report.py` from the JSON files: every number below is in one of them.

"""


def page() -> str:
    sections = [small_problems, arm, mpc, closed_loop, box, ipopt, constrained, intro, locomotion, robustness, sensitivities, dpvp,
                moto, moto_protocol]
    body = "## Against Crocoddyl, mim-solvers and IPOPT\n\n" + "\n".join(f() for f in sections[:10]) + "\n## Sensitivities\n\n" + \
        sections[10]() + "\n## Learning\n\n" + "\n".join(f() for f in sections[11:])
    return HEAD + body


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    pages = {PAGE: page(), README: readme(README.read_text())}
    if args.check:
        stale = [str(p) for p, text in pages.items() if not p.exists() or p.read_text() != text]
        if stale:
            print(f"{', '.join(stale)}: not what benchmarks/results/*.json give; run python benchmarks/report.py", file=sys.stderr)
            return 1
        return 0
    for path, text in pages.items():
        path.write_text(text)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
