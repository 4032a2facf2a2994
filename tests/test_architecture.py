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
