"""The numbered tutorials (``docs/tutorials/tNN_*.py``) run as a reader runs them, and do what their text says."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

TUTORIALS = Path(__file__).resolve().parents[1] / "docs" / "tutorials"


def tutorial(name: str):
    path = TUTORIALS / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_tutorial_is_tested_here():
    tested = {line.split('"')[1] for line in Path(__file__).read_text().splitlines() if line.strip().startswith('out = tutorial("')}
    assert tested == {p.stem for p in TUTORIALS.glob("t[0-9][0-9]_*.py")}


def test_t01_first_ocp():
    out = tutorial("t01_first_ocp").main([])
    assert out["first"].converged and out["second"].converged
    np.testing.assert_allclose(out["first"].xs[-1], [np.pi, 0.0], atol=0.01)
    np.testing.assert_allclose(out["second"].xs[-1], [0.9 * np.pi, 0.0], atol=0.02)


def test_t02_robots():
    import casadi as ca

    out = tutorial("t02_robots").main(["--T", "60"])
    assert out["result"].converged
    robot = out["robot"]
    hand = np.asarray(robot.frame_placement("panda_hand_tcp")(q=ca.DM(out["result"].xs[-1][: robot.nq]))["translation"]).ravel()
    assert np.linalg.norm(hand - out["target"]) < 0.01


def test_t03_contacts():
    out = tutorial("t03_contacts").main(["--knots", "8"])
    assert out["weight"] == pytest.approx(out["mass"] * 9.81, rel=1e-6)     # three feet carry the robot
    result = out["result"]
    assert result.converged
    assert 0.02 < result.xs[-1][0] - result.xs[0][0] < 0.1     # the trot moves the base forward, under a step


def test_t04_mpc():
    out = tutorial("t04_mpc").main(["--steps", "150"])
    errors = out["errors"]
    assert len(out["mpc"].results) == 150 and np.all(np.isfinite(errors))
    assert np.median(errors[75:]) < 0.01                     # within a centimetre of the moving target


def test_t05_constraints():
    out = tutorial("t05_constraints").main([])
    boxed, nlp = out["boxed"], out["nlp"]
    assert np.all(np.abs(boxed.us) <= out["limit"] + 1e-9)
    assert nlp.converged and nlp.constraint_violation < 1e-6 and out["clearance"] >= out["radius"] - 1e-6


def test_t06_learned_terminal(tmp_path):
    out = tutorial("t06_learned_terminal").main(["--iterations", "2", "--samples", "30", "--out", str(tmp_path)])
    assert [h["iteration"] for h in out["history"]] == [1, 2] and out["result"].converged


def test_t07_moto():
    out = tutorial("t07_moto").main(["--iterations", "8"])
    assert out["moto_costs"][-1] < out["moto_costs"][0] and np.all(np.isfinite(out["gps_costs"]))


def test_t08_sensitivities():
    out = tutorial("t08_sensitivities").main([])
    assert out["error"] < 1e-8                        # a re-solve at a nudged goal lands where the sensitivity says
    assert np.all(np.isfinite(out["grad"]["goal"])) and np.abs(out["grad"]["goal"]).max() > 0.1
    assert out["miss"] < 5e-3                         # gradient descent through the solver reaches the waypoint
