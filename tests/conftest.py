"""Test-session settings.

Solvers compile their kernels by default (``SolverOptions.codegen=None``). The suite builds several
hundred distinct node models, each a one-off gcc run of 0.3–5 s, so it runs them interpreted unless a
test asks for ``codegen=True`` (the compiled paths are tested against the interpreted ones there);
``test_problem_and_costs.py`` checks the default itself with this variable unset.
"""

import os

os.environ.setdefault("CROCAS_CODEGEN", "0")
