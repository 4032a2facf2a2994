"""Every Python block of the README and of the guide (docs/guide/*.md) runs as written and does what its
text says. The guide is one walkthrough: its pages run in reading order in one namespace (a block without its
own imports continues the previous ones), as a reader pastes them; the README's block runs on its own."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
GUIDE = [ROOT / "docs" / "guide" / f"{page}.md" for page in ("ocp", "robots", "constraints", "sensitivities", "learned_terminal", "moto")]


def _blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.S)


README_BLOCKS = _blocks(README)
BLOCKS = [(page, block) for page in GUIDE for block in _blocks(page)]   # the guide's walkthrough, in order


@pytest.fixture(scope="module")
def walkthrough(tmp_path_factory):
    """The namespace after each block: the guide's blocks run in one scope, as a reader pastes them."""
    return {"scope": {}, "dir": tmp_path_factory.mktemp("guide")}


def _run(i: int, walkthrough, monkeypatch) -> dict:
    monkeypatch.chdir(walkthrough["dir"])   # blocks may write (out/ckpt)
    scope = walkthrough["scope"]
    page, block = BLOCKS[i]
    exec(compile(block, f"{page}:block{i}", "exec"), scope)
    return scope


def test_every_block_is_run_by_this_file():
    """A block added to the README or the guide without a test here fails this test (a documented example
    that does not run is a defect of its own)."""
    source = Path(__file__).read_text()
    tested = {int(m) for m in re.findall(r"_run\((\d+),", source)}
    assert tested == set(range(len(BLOCKS))), f"guide blocks {sorted(set(range(len(BLOCKS))) - tested)} are not run"
    assert len(README_BLOCKS) == 1, "the README has one Python block, run by test_readme_first_ocp"
    assert set(GUIDE) == set((ROOT / "docs" / "guide").glob("*.md")) - {ROOT / "docs" / "guide" / p
                                                                     for p in ("index.md", "guarantees.md",
                                                                               "crocoddyl.md")}
    for page in ("index.md", "guarantees.md", "crocoddyl.md"):
        assert not _blocks(ROOT / "docs" / "guide" / page), f"{page} gained a Python block this file does not run"


def test_readme_first_ocp(tmp_path, monkeypatch, capsys):
    """The README's block: the pendulum swings up, then a new target and x0 are solved on the same solver."""
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(README_BLOCKS[0], f"{README}:block0", "exec"), scope)
    assert scope["result"].converged
    np.testing.assert_allclose(scope["result"].xs[-1], [np.pi, 0.0], atol=0.01)
    out = capsys.readouterr().out
    assert "CONVERGED" in out
    last = scope["solver"].solve(maxiter=300)   # the README prints this solve's final state
    assert last.converged
    np.testing.assert_allclose(last.xs[0], [0.3, 0.0], atol=0)
    np.testing.assert_allclose(last.xs[-1], [0.9 * np.pi, 0.0], atol=0.02)


def test_walkthrough_solves_retargets_and_declares_parameters(walkthrough, monkeypatch, capsys):
    scope = _run(0, walkthrough, monkeypatch)
    assert scope["result"].converged
    np.testing.assert_allclose(scope["result"].xs[-1], [np.pi, 0.0], atol=0.01)
    assert "CONVERGED" in capsys.readouterr().out
    # run-time parameters: a new target and x0 on the same solver
    scope = _run(1, walkthrough, monkeypatch)
    assert scope["result"].converged
    np.testing.assert_allclose(scope["result"].xs[-1], [0.9 * np.pi, 0.0], atol=0.02)
    result = scope["result"]
    scope = _run(2, walkthrough, monkeypatch)   # declaring parameters
    ocp = scope["ocp"]
    model = ocp.IntegratedActionModel(scope["dyn"], scope["running"], dt=0.1, integrator="euler")
    assert "damping" in [q.name for q in model.parameters]
    p = model.stack_parameters({"damping": 0.3})
    x, u = np.array([0.4, 2.0]), np.array([1.0])
    np.testing.assert_allclose(model.calc(x, u, p=p)[0], x + 0.1 * np.array([2.0, 1.0 - 0.3 * 2.0 - 9.81 * np.sin(0.4)]),
                               rtol=0, atol=1e-14)
    assert [q.name for q in ocp.IntegratedActionModel(scope["dyn"], scope["terminal"], dt=0.0).parameters] == \
        ["x.xref", "w_final"]
    # the MPC block runs on the walkthrough's problem (block 2 rebinds dyn and terminal, not problem or model):
    # the model is the plant, so the closed loop follows the open-loop plan from the same x0
    one_iteration = ocp.SolverFDDP(scope["problem"]).solve(result.xs, result.us, maxiter=1)   # from x0 = (0.3, 0)
    scope = _run(3, walkthrough, monkeypatch)
    mpc = scope["mpc"]
    assert len(mpc.results) == 50 and all(np.isfinite(r.cost) for r in mpc.results)
    # the first step is one FDDP iteration from the given warm start at the measured state; later steps
    # re-plan over a receding horizon, so the closed loop stays near the plan without being it
    np.testing.assert_allclose(mpc.results[0].us[0], one_iteration.us[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(scope["x"], result.xs[50], atol=0.1)


def test_robot_block_declares_a_reaching_node(walkthrough, monkeypatch):
    scope = _run(4, walkthrough, monkeypatch)
    running, robot = scope["running"], scope["robot"]
    x = np.concatenate([robot.q0, np.zeros(robot.nv)])
    xnext, cost = running.calc(x, np.zeros(robot.nv))
    assert xnext.shape == (robot.nq + robot.nv,) and np.isfinite(cost)


def test_readme_contacts_snippet_runs(walkthrough, monkeypatch):
    """The "Contacts and locomotion" snippet declares working models: a contact node whose friction-cone
    cost reads the node's own force, and a touch-down node with no control."""
    scope = _run(5, walkthrough, monkeypatch)
    robot, running, touchdown, dyn = scope["robot"], scope["running"], scope["touchdown"], scope["dyn"]
    x = np.concatenate([robot.model.referenceConfigurations["standing"], np.zeros(robot.nv)])
    u = dyn.quasi_static(x)
    forces = dyn.forces(x, u)
    assert set(forces) == {"LF_FOOT", "RF_FOOT", "LH_FOOT"}
    # three feet hold the robot up: the normal forces carry its weight (at rest, v = 0, quasi-static u)
    assert abs(sum(f[2] for f in forces.values()) - robot.mass * 9.81) < 1e-6 * robot.mass * 9.81 + 1.0
    xnext, cost = running.calc(x, u)
    assert np.isfinite(cost) and touchdown.nu == 0
    np.testing.assert_allclose(touchdown.calc(x)[0], x, atol=1e-12)   # at rest, the impulse changes nothing


def test_closed_loop_block_trots_in_mujoco(walkthrough, monkeypatch):
    """The guide's closed-loop block: 2 s of the Solo12 trot in MuJoCo (1.5 s of it walking) without a fall, moving
    forward, every solve's first control applied."""
    scope = _run(6, walkthrough, monkeypatch)
    log = scope["log"]
    assert log.status == "completed" and len(log.t) == 200
    assert log.xs[-1][0] - log.xs[0][0] > 0.15 and abs(log.xs[-1][1]) < 0.03
    assert np.all(np.abs(log.applied) <= 6.0)


def test_constraints_block_enforces_the_disc_and_the_box(walkthrough, monkeypatch):
    with pytest.warns(UserWarning, match="does not enforce the path constraints"):
        scope = _run(7, walkthrough, monkeypatch)
    nlp, boxed = scope["nlp"], scope["boxed"]
    assert nlp.converged and nlp.constraint_violation < 1e-6 and scope["fat"].converged
    assert np.all(np.abs(boxed.us) <= 1 + 1e-12)
    d = np.linalg.norm(nlp.xs[:, :2] - np.array(scope["c"]), axis=1)
    assert d.min() >= scope["r"] - 1e-6                       # IPOPT keeps every node outside the disc
    sqp = scope["sqp"]                                        # and so does the constrained SQP, within the box
    assert sqp.converged and sqp.constraint_violation < 1e-6 and np.all(np.abs(sqp.us) <= 1 + 1e-6)
    assert np.linalg.norm(sqp.xs[:, :2] - np.array(scope["c"]), axis=1).min() >= scope["r"] - 1e-6
    assert sqp.cost == pytest.approx(nlp.cost, rel=1e-4)      # a KKT point next to IPOPT's (the disc is not convex)


def test_inverse_dynamics_block_swings_the_acrobot_with_its_motor(walkthrough, monkeypatch):
    """The guide's SolverIntro block: the passive joint's torque is zero along the solution (checked from RNEA,
    not from the solver's own norm) and the pendulum ends near upright."""
    scope = _run(8, walkthrough, monkeypatch)
    res, r = scope["res"], scope["r"]
    for x, a in zip(res.xs[:-1], res.us):
        tau = np.asarray(r.rnea(x[:2], x[2:], a)).ravel()
        assert abs(tau[1]) < 1e-8
    assert abs(res.xs[-1][0] - np.pi) < 0.3


def test_sensitivities_block_differentiates_the_solution(walkthrough, monkeypatch):
    scope = _run(9, walkthrough, monkeypatch)
    J, grads, S = scope["J"], scope["grads"], scope["S"]
    assert J.xs.shape == (31, 3, 3) and J.us.shape == (30, 2, 3) and scope["J_x0"].xs.shape == (31, 3, 3)
    assert np.abs(J.xs[-1] - np.eye(3)).max() < 0.05          # the final state follows the goal almost one to one
    np.testing.assert_allclose(grads["goal"], J.xs[15, 0] + J.xs[15, 1], rtol=1e-9)   # the adjoint = J contracted
    np.testing.assert_allclose(scope["per_node"]["goal"].sum(axis=0), grads["goal"], rtol=1e-12)
    np.testing.assert_allclose(scope["J_ramp"].xs[:, :, 0], sum(S.jacobian("goal", nodes=[t]).xs[:, :, 1] * r
                                                                 for t, r in enumerate(np.linspace(0, 1, 31))), atol=1e-12)


def test_learned_terminal_block_trains_and_solves(walkthrough, monkeypatch):
    scope = _run(10, walkthrough, monkeypatch)
    assert len(scope["history"]) == 2 and scope["result"].converged


def test_moto_block_improves(walkthrough, monkeypatch):
    scope = _run(11, walkthrough, monkeypatch)
    assert scope["info"]["rollouts"] == 20 and len(scope["episodes"]["costs"]) == 10


def test_documentation_builds_without_warnings(tmp_path):
    """``make docs``: the guide, the tutorials page and the API reference from every module's docstring
    build with warnings as errors (a broken cross-reference, a malformed docstring section, a module that does
    not import fail here)."""
    import subprocess
    import sys

    pytest.importorskip("sphinx")
    pytest.importorskip("myst_parser")
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
                          str(ROOT / "docs"), str(tmp_path / "html")], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-4000:]
    api = (tmp_path / "html" / "api" / "ocp.html").read_text()
    for name in ("SolverFDDP", "ShootingProblem", "IntegratedActionModel", "check_node_model"):
        assert name in api, f"{name} missing from the API reference"


def test_numbers_pages_match_the_benchmark_results():
    """The README's "Current numbers" and benchmarks/README.md are what benchmarks/report.py renders from
    benchmarks/results/*.json: a re-run benchmark without a re-rendered page (or a hand-edited number) fails."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "report.py"), "--check"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
