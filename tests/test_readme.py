"""The README's "declare your own OCP" walkthrough runs as written and converges."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_walkthrough_runs(capsys):
    code = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[0]
    scope: dict = {}
    exec(compile(code, str(README), "exec"), scope)
    assert scope["result"].converged
    np.testing.assert_allclose(scope["result"].xs[-1], [np.pi, 0.0], atol=0.01)
    assert "CONVERGED" in capsys.readouterr().out
