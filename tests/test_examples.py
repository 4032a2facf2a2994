"""The examples run end to end, converge, and write their plots."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name,args,png,target", [
    ("unicycle", ["--T", "60"], "unicycle.png", np.zeros(3)),
    ("cartpole_swingup", [], "cartpole.png", np.zeros(4)),
    ("arm_reaching", ["--T", "60", "--no-viewer"], "panda_reaching.png", None),
    ("arm_reaching", ["--robot", "talos_arm", "--no-viewer"], "talos_arm_reaching.png", None),
    ("arm_constrained", ["--T", "60", "--no-viewer"], "arm_constrained.png", None),
])
def test_example_runs_and_plots(tmp_path, capsys, name, args, png, target):
    res = load(name).main(args + ["--out", str(tmp_path)])
    if name == "arm_constrained":  # BoxFDDP (torque limits) then IPOPT (torque limits + obstacle)
        box, ipopt = res["box_fddp"], res["ipopt"]
        assert box.converged and ipopt.converged and ipopt.constraint_violation < 1e-7
        assert np.abs(ipopt.us[:, 1]).max() <= 8.0 + 1e-7
        out = capsys.readouterr().out
        ipopt_row = next(line for line in out.splitlines() if line.startswith("IPOPT"))
        assert float(ipopt_row.split()[-1]) >= -1e-6  # clearance column: outside the obstacle
        assert (tmp_path / png).stat().st_size > 10_000
        return
    assert res.converged
    if target is not None:
        assert np.abs(res.xs[-1] - target).max() < 0.05
    out = capsys.readouterr().out
    assert "CONVERGED" in out and "iter" in out
    if name == "arm_reaching":
        error = float(out.split("error ")[1].split(" m")[0])
        assert error < 1e-3
    assert (tmp_path / png).stat().st_size > 10_000
