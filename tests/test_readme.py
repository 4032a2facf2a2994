"""The README's "declare your own OCP" walkthrough runs as written and converges."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_walkthrough_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    scope: dict = {}
    exec(compile(blocks[0], str(README), "exec"), scope)
    assert scope["result"].converged
    np.testing.assert_allclose(scope["result"].xs[-1], [np.pi, 0.0], atol=0.01)
    assert "CONVERGED" in capsys.readouterr().out
    # run-time parameters: a new target and x0 on the same solver
    exec(compile(blocks[1], str(README), "exec"), scope)
    assert scope["result"].converged
    np.testing.assert_allclose(scope["result"].xs[-1], [0.9 * np.pi, 0.0], atol=0.02)
    exec(compile(blocks[2], str(README), "exec"), scope)   # declaring parameters
    ocp = scope["ocp"]
    model = ocp.IntegratedActionModel(scope["dyn"], scope["running"], dt=0.1, integrator="euler")
    names = [q.name for q in model.parameters]
    assert "damping" in names
    p = model.stack_parameters({"damping": 0.3})
    x, u = np.array([0.4, 2.0]), np.array([1.0])
    np.testing.assert_allclose(model.calc(x, u, p=p)[0], x + 0.1 * np.array([2.0, 1.0 - 0.3 * 2.0 - 9.81 * np.sin(0.4)]),
                               rtol=0, atol=1e-14)
    assert [q.name for q in ocp.IntegratedActionModel(scope["dyn"], scope["terminal"], dt=0.0).parameters] == \
        ["x.xref", "w_final"]


def test_readme_contacts_snippet_runs():
    """The "Contacts and locomotion" snippet declares working models: a contact node whose friction-cone
    cost reads the node's own force, and a touch-down node with no control."""
    block = next(b for b in re.findall(r"```python\n(.*?)```", README.read_text(), re.S) if "ContactFwdDynamics" in b)
    scope: dict = {}
    exec(compile(block, str(README), "exec"), scope)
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
