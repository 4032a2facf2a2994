r"""The compiled backend's ``"box"`` backward pass: hand-written C (``box.c`` over ``riccati_common.c``) for
fixed sizes, any horizon — the Riccati recursion with the box-QP gains at the nodes with control limits
(the exact active-set QP, or Crocoddyl 3.2's ``BoxQP`` as written), as
:mod:`crocas.ocp.backend.reference.box` does in NumPy. Feasible iterates only: no gap terms.
"""

from __future__ import annotations

import casadi as ca

from .codegen import compile_source, template, with_fixed_inputs
from .riccati import source

_BOX_INPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "preg", "us", "u_lb", "u_ub", "limited", "k_prev", "T")
_BOX_BACKWARD = template("box.c")

#: ``boxqp=`` names (as :data:`~crocas.ocp.backend.reference.boxqp.BOX_QPS`) → the C box-QP functions.
_BOX_QP_C = {"active_set": "box_qp", "crocoddyl": "box_qp_crocoddyl"}


def box_backward_source(ndx: int, nu: int, name: str = "ddp_box_backward", boxqp: str = "active_set") -> str:
    """The C source of the box-constrained backward pass for these sizes, any horizon (inputs
    ``_BOX_INPUTS``, outputs ``BACKWARD_OUTPUTS``; the gap terms are zero: it runs on feasible
    iterates only), with the box-QP variant ``boxqp``."""
    return source(_BOX_BACKWARD, _BOX_INPUTS, ndx, nu, name, _BOX_QP_C[boxqp])


def box_backward_external(problem, boxqp: str = "active_set", raw: bool = False) -> ca.Function | tuple[ca.Function, dict]:
    """The compiled box-constrained backward pass of ``problem`` with the box QP ``boxqp`` (cached
    per ``(ndx, nu, boxqp)``); ``raw``: ``(fn, fixed inputs)`` as :func:`~.riccati.backward_external`."""
    ext = compile_source(box_backward_source(problem.ndx, problem.nu, boxqp=boxqp), "ddp_box_backward", shape=[problem.T])
    return (ext, {"T": problem.T}) if raw else with_fixed_inputs(ext, {"T": problem.T})
