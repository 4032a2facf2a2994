r"""The compiled backend's ``"intro"`` backward pass: hand-written C (``intro.c`` over ``riccati_common.c``) for
fixed sizes ``(ndx, nu, nc)``, any horizon — Crocoddyl 3.2's ``SolverIntro`` recursion, as
:mod:`crocas.ocp.backend.reference.intro` does in NumPy: per node the step on its equality rows by the null space
of ``Hu`` (Householder QR of ``Huᵀ``: ``"lu_null"`` and ``"qr_null"`` — every basis gives the same step, round-off
aside) or the Schur complement (``"schur"``), and the constrained step's value function.

A node whose ``Hu`` is rank deficient (dependent rows) reports ``ok = −1``; the backend then runs the NumPy pass,
whose rank-revealing decompositions handle it.
"""

from __future__ import annotations

import casadi as ca

from .codegen import compile_source, template, with_fixed_inputs
from .riccati import source

_INTRO_INPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "fs", "preg", "infeas", "h", "Hx", "Hu",
                 "rows", "method", "T")
_INTRO_BACKWARD = template("intro.c")

#: ``eq_solver`` names → the C pass's ``method`` input.
METHODS = {"lu_null": 0.0, "qr_null": 0.0, "schur": 1.0}


def intro_backward_source(ndx: int, nu: int, nc: int, name: str = "ddp_intro_backward") -> str:
    """The C source of the equality-constrained backward pass for these sizes, any horizon (inputs
    ``_INTRO_INPUTS``, outputs ``BACKWARD_OUTPUTS``)."""
    return source(_INTRO_BACKWARD, _INTRO_INPUTS, ndx, nu, name, nc=nc)


def intro_backward_external(problem, nc: int, raw: bool = False) -> ca.Function | tuple[ca.Function, dict]:
    """The compiled equality-constrained backward pass of ``problem`` with ``nc`` rows per node (cached per
    ``(ndx, nu, nc)``); ``raw``: ``(fn, fixed inputs)`` as :func:`~.riccati.backward_external`."""
    ext = compile_source(intro_backward_source(problem.ndx, problem.nu, nc), "ddp_intro_backward", shape=[problem.T])
    return (ext, {"T": problem.T}) if raw else with_fixed_inputs(ext, {"T": problem.T})
