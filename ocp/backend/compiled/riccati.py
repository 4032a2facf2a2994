r"""The DDP backward pass as hand-written C for fixed sizes, loaded as a CasADi external Function.

:func:`~crocas.ocp.backend.interpreted.riccati.backward_function` folds the Riccati step of
:func:`~crocas.ocp.backend.interpreted.riccati.riccati_step` over the horizon in CasADi; code-generated,
its scalar-expanded SX matrix products make a C file of megabytes, slow to compile and to run. The compiled
backend's ``"riccati"`` variant writes the same recursion — same inputs, outputs, names and shapes
(``BACKWARD_OUTPUTS``), same maths, round-off aside — as ~250 lines of C with the sizes as
compile-time constants (the dense products register blocked, 8 rows × 4 columns of the result in vector
registers; ``Qxx``, ``Qxu``, ``Quu`` computed in place in the outputs), compiled in about a second and cached like
every other kernel (:mod:`crocas.ocp.backend.compiled.codegen`: keyed by the source's hash, verified on load).
The C is ``riccati_common.c`` (the per-node pieces the box variant shares) and ``riccati.c``.

Per node (column-major; ``′`` is the next node's)::

    A = V′xx Fx,  B = V′xx Fu
    Qx = Lx + Fxᵀ V′x,  Qu = Lu + Fuᵀ V′x
    Qxx = Lxx + Fxᵀ A,  Qxu = Lxu + Fxᵀ B,  Quu = Luu + Fuᵀ B + μI
    Quu = L Lᵀ (Cholesky; a pivot ≤ 0 or NaN fails the pass: ok = 0)
    [K k] = Quu⁻¹ [Qxuᵀ Qu],  Quuk = Quu k
    Vx = Qx − Kᵀ Qu,  Vxx = sym(Qxx − Qxu K) + μI,  Vx += infeas · Vxx fs

and ``ok`` is 0 when a value of ``Vx``, ``Vxx`` reaches ``BLOWUP`` (or is NaN), as the CasADi version.
"""

from __future__ import annotations

import casadi as ca

from ..protocol import BACKWARD_OUTPUTS, BLOWUP, BOXQP_ALPHAS
from .codegen import compile_source, external_api, fill, template, with_fixed_inputs

_INPUTS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T", "fs", "preg", "infeas", "T")

#: Helpers and the per-node pieces both passes share (sizes are compile-time constants).
_PRELUDE = template("riccati_common.c")

_BACKWARD = template("riccati.c")


_SHAPES = {  # (rows, cols) of every input and output, as C expressions of T, N, M
    "Fx": ("N", "T * N"), "Fu": ("N", "T * M"), "Lx": ("N", "T"), "Lu": ("M", "T"), "Lxx": ("N", "T * N"),
    "Lxu": ("N", "T * M"), "Luu": ("M", "T * M"), "Lx_T": ("N", "1"), "Lxx_T": ("N", "N"), "fs": ("N", "T + 1"),
    "preg": ("1", "1"), "infeas": ("1", "1"), "us": ("M", "T"), "u_lb": ("M", "T"), "u_ub": ("M", "T"),
    "limited": ("1", "T"), "k_prev": ("M", "T"),
    "Vx": ("N", "T + 1"), "Vxx": ("N", "(T + 1) * N"), "K": ("M", "T * N"), "k": ("M", "T"), "Qx": ("N", "T"),
    "Qu": ("M", "T"), "Qxx": ("N", "T * N"), "Qxu": ("N", "T * M"), "Quu": ("M", "T * M"), "Quuk": ("M", "T"),
    "ok": ("1", "1"), "dg_u": ("1", "1"), "dq_u": ("1", "1"), "dg_f": ("1", "1"), "dq_f": ("1", "1"), "T": ("1", "1"),
    "h": ("NC", "T + 1"), "Hx": ("NC", "(T + 1) * N"), "Hu": ("NC", "T * M"), "rows": ("NC", "T + 1"), "method": ("1", "1"),
}


def source(body: str, inputs: tuple[str, ...], ndx: int, nu: int, name: str, boxqp: str = "box_qp", nc: int = 0) -> str:
    """``riccati_common.c`` + ``body`` for these sizes (``nc``: the equality rows per node of the ``"intro"``
    variant) with CasADi's external API for ``inputs`` (names of :data:`_SHAPES`) and ``BACKWARD_OUTPUTS``."""
    values = {"N": ndx, "M": nu, "NC": nc, "BLOWUP": repr(float(BLOWUP)), "NAME": name, "BOXQP": boxqp,
              "NALPHA": len(BOXQP_ALPHAS), "ALPHAS": ", ".join(repr(a) for a in BOXQP_ALPHAS)}
    src = fill(_PRELUDE + body, values)
    rows = lambda keys: [(k, *_SHAPES[k]) for k in keys]  # noqa: E731
    work = "SZ_VX + SZ_VXX + (sizeof(Node) + sizeof(double) - 1) / sizeof(double)"   # V, Vxx when not requested, one Node
    return src + external_api(name, rows(inputs), rows(BACKWARD_OUTPUTS), shape=("T",), sz_w=work)


def backward_source(ndx: int, nu: int, name: str = "ddp_backward") -> str:
    """The C source of the backward pass for these sizes, any horizon (inputs ``_INPUTS``, outputs
    ``BACKWARD_OUTPUTS``)."""
    return source(_BACKWARD, _INPUTS, ndx, nu, name)


def backward_external(problem, raw: bool = False) -> ca.Function | tuple[ca.Function, dict]:
    """The compiled backward pass of ``problem`` (cached per ``(ndx, nu)``: one library for every
    horizon), a drop-in for ``compile_function(backward_function(problem))``; ``raw``: the library's
    Function and its fixed inputs instead, ``(fn, {"T": T})``, for ``BufferedFunction(fn, fixed)`` (no copies)."""
    ext = compile_source(backward_source(problem.ndx, problem.nu), "ddp_backward", shape=[problem.T])
    return (ext, {"T": problem.T}) if raw else with_fixed_inputs(ext, {"T": problem.T})
