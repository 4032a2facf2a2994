"""The architecture, as tests: the import rules between the packages, the backend seam (three backends behind
one protocol, the algorithms indifferent to which), the line-search seam, and the MPC on the public solver API."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import crocoddyl
import numpy as np
import pytest

from crocas import models, ocp

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"ocp": ROOT / "ocp", "models": ROOT / "models", "learned_terminal": ROOT / "learned_terminal", "moto": ROOT / "moto"}


def _imports(path: Path, package: str) -> set[str]:
    """The modules the file ``path`` of ``package`` imports, anywhere in it (relative imports resolved to
    ``crocas.<package>....``): the crocas ones, and pinocchio / torch / example_robot_data."""
    parts = ["crocas", package, *path.relative_to(PACKAGES[package]).with_suffix("").parts]
    home = parts[:-1]                          # the package the file belongs to (or is, for an __init__.py)
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = home[: len(home) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {m for m in found if m.startswith("crocas.") or m.split(".")[0] in ("pinocchio", "torch", "example_robot_data")}


def _files(package: str) -> list[Path]:
    return sorted(PACKAGES[package].rglob("*.py"))


def test_ocp_depends_on_nothing_of_ours_nor_on_pinocchio_or_torch():
    bad = {str(f.relative_to(ROOT)): sorted(m for m in _imports(f, "ocp") if not m.startswith("crocas.ocp"))
           for f in _files("ocp")}
    assert not {k: v for k, v in bad.items() if v}


def test_models_learned_terminal_and_moto_import_one_way():
    """models may use ocp; learned_terminal and moto may use ocp (and models for ready-made tasks);
    nothing imports learned_terminal or moto but themselves; torch only inside learned_terminal."""
    rules = {"models": ("crocas.ocp", "crocas.models"),
             "learned_terminal": ("crocas.ocp", "crocas.models", "crocas.learned_terminal"),
             "moto": ("crocas.ocp", "crocas.models", "crocas.moto")}
    for package, allowed in rules.items():
        for f in _files(package):
            for m in _imports(f, package):
                if m.startswith("crocas."):
                    assert m.startswith(allowed), f"{f.relative_to(ROOT)} imports {m}"
                if m == "torch":
                    assert package == "learned_terminal", f"{f.relative_to(ROOT)} imports torch"


def test_the_solvers_know_no_backend_by_name():
    """The algorithms (``ocp/solvers``) reach the phases through the backend protocol only."""
    for f in sorted((ROOT / "ocp" / "solvers").glob("*.py")):
        for m in _imports(f, "ocp"):
            assert not m.startswith(("crocas.ocp.backend.compiled", "crocas.ocp.backend.interpreted", "crocas.ocp.backend.reference")), \
                f"{f.relative_to(ROOT)} imports {m}"


def _problem(T: int = 30) -> ocp.ShootingProblem:
    return ocp.ShootingProblem(np.array([-1.0, -1.0, 1.0]), [models.unicycle()] * T, models.unicycle(terminal=True))


def _crocoddyl(T: int = 30) -> crocoddyl.ShootingProblem:
    return crocoddyl.ShootingProblem(np.array([-1.0, -1.0, 1.0]), [crocoddyl.ActionModelUnicycle()] * T, crocoddyl.ActionModelUnicycle())


@pytest.mark.parametrize("backend", ["compiled", "interpreted", "reference"])
def test_each_backend_gives_crocoddyls_iterates(backend):
    log, theirs_log = ocp.CallbackLogger(), crocoddyl.CallbackLogger()
    res = ocp.SolverFDDP(_problem(), callbacks=[log], backend=backend).solve()
    theirs = crocoddyl.SolverFDDP(_crocoddyl())
    theirs.setCallbacks([theirs_log])
    theirs.solve([], [], 100)
    assert res.converged and res.iterations == theirs.iter
    np.testing.assert_allclose(log.costs, theirs_log.costs, rtol=1e-10)
    np.testing.assert_allclose(log.steps, theirs_log.steps, rtol=0)
    np.testing.assert_allclose(res.xs, np.array(theirs.xs), atol=1e-9)


def test_default_line_search_is_backtracking_bit_for_bit():
    """``Backtracking(alphas)`` given explicitly, or by default: the same iterates to the last bit."""
    a = ocp.SolverFDDP(_problem()).solve()
    b = ocp.SolverFDDP(_problem(), line_search=ocp.Backtracking(tuple(2.0**-n for n in range(10)))).solve()
    assert a.iterations == b.iterations
    np.testing.assert_array_equal(a.xs, b.xs)
    np.testing.assert_array_equal(a.us, b.us)


@pytest.mark.parametrize("solver", [ocp.SolverDDP, ocp.SolverFDDP])
def test_the_interpolating_line_search_converges_to_the_same_optimum(solver):
    """The other strategy behind the seam: Armijo backtracking by quadratic interpolation reaches
    Crocoddyl's optimum on the unicycle and on the Panda reaching from a gravity-compensation warm start."""
    theirs = crocoddyl.SolverFDDP(_crocoddyl())
    theirs.solve([], [], 100)
    res = solver(_problem(), line_search=ocp.Interpolation()).solve(maxiter=200)
    assert res.converged and res.cost == pytest.approx(theirs.cost, rel=1e-7)
    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    p = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=40, armature=models.PANDA_ARMATURE)
    xs, us = models.gravity_compensation(p)
    ref = solver(p).solve(xs, us, maxiter=200, is_feasible=True)
    alt = solver(p, line_search=ocp.Interpolation()).solve(xs, us, maxiter=200, is_feasible=True)
    assert ref.converged and alt.converged and alt.cost == pytest.approx(ref.cost, rel=1e-6)


def test_line_search_options_are_checked():
    with pytest.raises(ValueError, match="line_search: expected None or an ocp.LineSearchAbstract"):
        ocp.SolverOptions(line_search=[1.0, 0.5])
    with pytest.raises(ValueError, match=r"low, high: expected 0 < low <= high < 1"):
        ocp.Interpolation(low=0.6, high=0.5)
    with pytest.raises(ValueError, match="alphas: expected a non-empty sequence"):
        ocp.Backtracking([])


def test_solver_settings_are_options_only():
    """Every setting is a ``SolverOptions`` field; an unknown keyword is refused by name, and the box solvers'
    own default is their ``default_options``."""
    with pytest.raises(ValueError, match="thstop: not an option of SolverFDDP"):
        ocp.SolverFDDP(_problem(), thstop=1e-3)
    assert ocp.SolverBoxFDDP.default_options().th_stop == 5e-5 and ocp.SolverFDDP.default_options().th_stop == 1e-9
    assert ocp.SolverBoxFDDP(_problem(), boxqp="crocoddyl").options.boxqp == "crocoddyl"
    with pytest.raises(ValueError, match="backend, codegen: expected one of them"):
        ocp.SolverOptions(backend="interpreted", codegen=True)


def test_mpc_goes_through_the_public_solve():
    """A solver subclass that overrides the public ``solve`` is what the MPC runs (it reached into private
    methods before, so an override was silently bypassed)."""
    calls = []

    class Counting(ocp.SolverFDDP):
        def solve(self, *args, **kwargs):
            calls.append(kwargs.get("maxiter"))
            return super().solve(*args, **kwargs)

    p = _problem(10)
    mpc = ocp.MPC(p, Counting, maxiter=2)
    for _ in range(3):
        mpc.step(p.x0)
    assert calls == [2, 2, 2]


def test_importing_the_core_does_not_load_pinocchio_or_torch():
    out = subprocess.run([sys.executable, "-c", "import sys, crocas.ocp; print('pinocchio' in sys.modules, 'torch' in sys.modules)"],
                         capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["False", "False"], out.stderr


# ---- the node contract (ocp/actions/protocol.py), enforced ------------------------------------------------
def _raw_model(name="raw"):
    import casadi as ca

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    return ocp.ActionModel(x, u, next_state=x + 0.1 * ca.vertcat(x[1], u), residual=ca.vertcat(x, u), name=name)


@pytest.mark.parametrize("breach, match", [
    ("diff_outputs_renamed", r"running_models\[1\] \('bad'\): expected diff_fn outputs named \('xnext', 'cost', 'Fx'"),
    ("calc_input_shape", r"expected calc_fn input 'x' of shape \(2, 1\), got \(3, 1\)"),
    ("free_symbol", r"calc_fn has free symbols"),
    ("bounds_shape", r"expected u_lb of shape \(1,\), got \(2,\)"),
    ("limits_flag", r"has_control_limits = True contradicts its bounds"),
    ("constraints_missing", r"expected constraints to be an ocp.Constraints"),
])
def test_a_model_breaking_the_node_contract_is_refused_when_the_problem_is_declared(breach, match):
    import casadi as ca

    good, bad = _raw_model(), _raw_model("bad")
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 0)
    if breach == "diff_outputs_renamed":
        outs = bad.diff_fn(x, u, p)
        bad.diff_fn = ca.Function("d", [x, u, p], outs, ["x", "u", "p"], ["xnext", "cost", "Fx", "Fu", "gx", "Lu", "Lxx", "Lxu", "Luu"])
    elif breach == "calc_input_shape":
        x3 = ca.SX.sym("x", 3)
        bad.calc_fn = ca.Function("c", [x3, u, p], [x3[:2], ca.sumsqr(x3)], ["x", "u", "p"], ["xnext", "cost"])
    elif breach == "free_symbol":
        w = ca.SX.sym("w")
        bad.calc_fn = ca.Function("c", [x, u, p], [x, w * ca.sumsqr(x)], ["x", "u", "p"], ["xnext", "cost"], {"allow_free": True})
    elif breach == "bounds_shape":
        bad.u_lb = np.zeros(2)
    elif breach == "limits_flag":
        bad.has_control_limits = True
    elif breach == "constraints_missing":
        bad.constraints = None
    with pytest.raises(ValueError, match=match):
        ocp.ShootingProblem(np.zeros(2), [good, bad, good], good)


def test_a_residual_reading_another_dynamics_forces_is_refused_even_undeclared():
    """A cost on the forces of dynamics A in a node of dynamics B — the residual says it reads A (refused
    by name), or it does not say so (an ExpressionResidual of A's force expression): refused both ways."""
    import casadi as ca

    robot = models.load("solo12")
    feet = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
    a = models.ContactFwdDynamics(robot, [models.Contact3D(robot, f) for f in feet])
    b = models.ContactFwdDynamics(robot, [models.Contact3D(robot, f) for f in feet[:3]])
    declared = ocp.Costs().add("f", models.ContactForce(a, "FL_FOOT"), 1.0)
    with pytest.raises(ValueError, match="reads the quantities of"):
        ocp.IntegratedActionModel(b, declared, dt=0.01)

    class Force(ocp.ResidualAbstract):     # reads a dynamics' force without declaring ``dynamics``
        def __init__(self, dyn):
            self.nr, self.nx, self.nu, self._dyn = 3, dyn.state.nx, dyn.nu, dyn

        def expr(self, x, u):
            return self._dyn.force(x, u, "FL_FOOT")

    with pytest.raises(ValueError, match=r"read the quantities \(forces, accelerations\) of ContactFwdDynamics"):
        ocp.IntegratedActionModel(b, ocp.Costs().add("f", Force(a), 1.0), dt=0.01)
    ocp.IntegratedActionModel(b, ocp.Costs().add("f", Force(b), 1.0), dt=0.01)   # the node's own forces: fine
    del ca


def test_write_outputs_refuses_an_unknown_field():
    from crocas.ocp.actions.base import write_outputs

    data = _raw_model().create_data()
    with pytest.raises(ValueError, match=r"outputs: \['Gx'\] are no fields of ActionData"):
        write_outputs(data, {"Fx": np.eye(2), "Gx": np.eye(2)})


class _Scaled(ocp.NumericActionModel):
    """x' = s·x with a run-time parameter s: the numeric protocol hands the node's p to calc/calc_diff."""

    def __init__(self):
        super().__init__(ocp.StateVector(2), nu=0, name="scaled", parameters=(ocp.Parameter("s", 1, 0.5),))

    def calc(self, x, u=None, data=None, p=None):
        s = self._check_p(p)[0]
        return s * np.asarray(x, dtype=float), float(np.dot(x, x))

    def calc_diff(self, x, u=None, data=None, p=None):
        s = self._check_p(p)[0]
        d = self.create_data()
        d.xnext[:], d.cost = s * np.asarray(x, dtype=float), float(np.dot(x, x))
        d.Fx[:, :], d.Lx[:], d.Lxx[:, :] = s * np.eye(2), 2 * np.asarray(x, dtype=float), 2 * np.eye(2)
        return d


def test_numeric_models_take_the_node_parameters_and_are_never_written_to():
    m = _Scaled()
    problem = ocp.ShootingProblem(np.ones(2), [m] * 3, m)
    problem.set_parameter("s", np.array([[0.5], [0.25], [2.0], [1.0]]))
    xs = problem.rollout([np.zeros(0)] * 3)
    np.testing.assert_allclose(xs[-1], np.ones(2) * 0.5 * 0.25 * 2.0)
    before = {k: v for k, v in vars(m).items() if not k.startswith("__")}
    assert ocp.SolverFDDP(problem).solve().converged
    assert vars(m).keys() == before.keys() and all(vars(m)[k] is v for k, v in before.items())

    class NoP(ocp.NumericActionModel):
        def calc(self, x, u=None, data=None):
            return x, 0.0

        def calc_diff(self, x, u=None, data=None, p=None):
            return self.create_data()

    with pytest.raises(ValueError, match=r"calc: expected NoP.calc\(x, u=None, data=None, p=None\)"):
        NoP(ocp.StateVector(2), 0)


def test_a_differential_model_is_not_a_node():
    dyn = models.PendulumDynamics()
    dam = ocp.DifferentialActionModel(dyn, ocp.Costs())
    with pytest.raises(ValueError, match="expected a symbolic"):
        ocp.ShootingProblem(np.zeros(2), [dam] * 3, dam)


@pytest.mark.parametrize("module", ["crocas.models", "crocas.models.systems", "crocas.moto", "crocas.ocp"])
def test_robot_free_parts_do_not_load_pinocchio(module):
    """``import crocas.moto`` and the robot-free systems (``models.unicycle()`` included) never load Pinocchio
    (+1 s, and a C++ library a robot-free user does not need)."""
    code = f"import sys, {module}; import crocas.models as m; m.unicycle(); m.lqr(m.random_lqr(2, 1, __import__('numpy').random.default_rng(0)))\n" \
           "print('pinocchio' in sys.modules, 'example_robot_data' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["False", "False"], out.stderr


def test_systems_import_nothing_of_multibody():
    for f in sorted((ROOT / "models" / "systems").glob("*.py")):
        for m in _imports(f, "models"):
            assert not m.startswith(("crocas.models.multibody", "crocas.models.tasks", "crocas.models.viewer")) and \
                m.split(".")[0] not in ("pinocchio", "example_robot_data"), f"{f.relative_to(ROOT)} imports {m}"


def test_no_import_cycles_between_modules():
    """The module-level imports between crocas' modules form no cycle (imports inside functions aside)."""
    graph: dict[str, set[str]] = {}
    for package in PACKAGES:
        for f in _files(package):
            parts = ["crocas", package, *f.relative_to(PACKAGES[package]).with_suffix("").parts]
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            tree = ast.parse(f.read_text())
            deps = set()
            for node in tree.body:   # module level only
                if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("crocas")):
                    home = parts[:-1]
                    base = ".".join(home[: len(home) - (node.level - 1)] + ([node.module] if node.module else [])) \
                        if node.level else node.module
                    deps.add(base)
                    deps.update(f"{base}.{a.name}" for a in node.names)
            graph[name] = deps
    edges = {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}
    # a package importing its own submodules (its __init__ re-exporting) is not a cycle of interest
    edges = {m: {d for d in ds if not d.startswith(m + ".")} for m, ds in edges.items()}
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for d in edges[m]:
            if state.get(d) == 1:
                pytest.fail(f"import cycle: {' -> '.join(path[path.index(d):] + [d])}")
            if d not in state:
                visit(d, path + [d])
        state[m] = 2

    for m in edges:
        if m not in state:
            visit(m, [m])
