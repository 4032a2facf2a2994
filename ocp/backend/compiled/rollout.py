r"""The forward pass as C: a loop over the nodes that calls each node model's compiled rollout step.

:func:`~crocas.ocp.backend.interpreted.kernels.forward_function` folds the rollout step of every node group with
``mapaccum``; code-generated whole, its sizes (the horizon T, the groups) are part of the library,
so another horizon or another arrangement of the same models is another gcc run. Here the generated code of each
distinct running model's :func:`~crocas.ocp.backend.steps.rollout_step` and of the terminal
:func:`~crocas.ocp.backend.steps.terminal_step` is compiled once with a small hand-written loop
over the nodes (same maths, same order of the sums): the library depends on the set of models only.
The horizon and the sizes of the stacked parameters are set when it is loaded
(:func:`~crocas.ocp.backend.compiled.codegen.compile_source` ``shape``), which model runs at node t is an input
(``nodes``), and each node's parameters start where the previous node's end (as in
:class:`~crocas.ocp.ShootingProblem`'s ``ps``).
"""

from __future__ import annotations

import hashlib

import casadi as ca
import numpy as np

from ...problem import ShootingProblem
from ..protocol import BLOWUP
from ..steps import rollout_step, state_functions, terminal_step
from .codegen import CFLAGS, compile_object, compile_source, external_api, fill, template, with_fixed_inputs

#: Inputs and outputs of the compiled pass (:func:`~crocas.ocp.backend.interpreted.kernels.forward_function`'s,
#: then ``nodes`` and ``T``, which :func:`forward_external` fixes).
_INPUTS = (("xs", "NX", "T + 1"), ("us", "NU", "T"), ("K", "NU", "T * NDX"), ("k", "NU", "T"), ("fs", "NDX", "T + 1"),
           ("Vxx", "NDX", "(T + 1) * NDX"), ("x0", "NX", "1"), ("alpha", "1", "1"), ("c", "1", "1"), ("infeas", "1", "1"),
           ("ps", "NP", "1"), ("nodes", "1", "T"), ("T", "1", "1"))
_OUTPUTS = (("xs_try", "NX", "T + 1"), ("us_try", "NU", "T"), ("cost", "1", "1"), ("finite", "1", "1"), ("dv", "1", "1"))

_DRIVER = template("rollout.c")


def forward_steps(problem: ShootingProblem, clamp: bool = False) -> tuple[list[ca.Function], list, dict[int, int]]:
    """The rollout step of each distinct running model structure of ``problem`` and the terminal step,
    each named after its code's digest (so its compiled object serves every library that links it); one
    model of each structure (models of one graph share a step); and, per running node model (by ``id``),
    the index of its step (node t's ``nodes`` entry). In an order of their own (the digests), not of first
    appearance: any arrangement of the models is one library."""
    integrate, difference = state_functions(problem.state)
    digest = lambda f: hashlib.sha256(f.serialize().encode()).hexdigest()[:16]  # noqa: E731
    # one step per distinct *structure*: two models of the same graph (other default parameters, say)
    # share one compiled step (and must: two objects exporting one symbol do not link)
    by_digest: dict[str, object] = {}
    key_of: dict[int, str] = {}
    for n in {id(g.node): g.node for g in problem.groups}.values():
        key_of[id(n)] = digest(rollout_step(n, integrate, difference, clamp, name="step"))
        by_digest.setdefault(key_of[id(n)], n)
    keys = sorted(by_digest)
    distinct = [by_digest[k] for k in keys]
    index = {node: keys.index(k) for node, k in key_of.items()}
    fns = [rollout_step(n, integrate, difference, clamp, name=f"crocas_rollout_{k}") for k, n in zip(keys, distinct)]
    terminal = digest(terminal_step(problem.terminal_model, integrate, difference, name="step"))
    fns.append(terminal_step(problem.terminal_model, integrate, difference, name=f"crocas_terminal_{terminal}"))
    return fns, distinct, index


def forward_source(problem: ShootingProblem, fns: list[ca.Function], distinct: list) -> str:
    """The C source of ``problem``'s forward pass over the compiled steps ``fns`` of :func:`forward_steps`
    (declared here, linked from their objects). It depends on the set of node models, not on T or on
    how the nodes are arranged."""
    values = {
        "NX": problem.nx, "NDX": problem.ndx, "NU": problem.nu, "NMODELS": len(distinct),
        "NODE_ARG": max(max(f.sz_arg() for f in fns), 11), "NODE_RES": max(max(f.sz_res() for f in fns), 5),
        "NODE_IW": max(f.sz_iw() for f in fns), "NODE_W": max(f.sz_w() for f in fns), "BLOWUP": repr(float(BLOWUP)),
        "STEPS": ", ".join(f.name() for f in fns[:-1]), "NPARAM": ", ".join(str(n.nparam) for n in distinct),
        "TERMINAL": fns[-1].name(),
        "DECLARE": "\n".join(f"int {f.name()}(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);" for f in fns),
    }
    driver = fill(_DRIVER, values)
    work = "NODE_W + NX * (T + 1) + NU * T + 2 * NX"
    api = external_api("ddp_forward", _INPUTS, _OUTPUTS, shape=("T", "NP"), sz_w=work, sz_iw="NODE_IW")
    return driver + api


def forward_external(problem: ShootingProblem, clamp: bool = False, steps: tuple | None = None,
                     objects: list | None = None, raw: bool = False) -> ca.Function | tuple[ca.Function, dict]:
    """The compiled forward pass of ``problem`` (cached per set of node models: one library for
    every horizon and arrangement of them), a drop-in for ``compile_function(forward_function(problem, clamp))``.
    ``steps``: :func:`forward_steps`' result if the caller has it, with ``objects`` the compiled objects of
    its functions if the caller compiled them (concurrently, say); else they are compiled here (each
    cached: a step shared with another set of models is compiled once). ``raw``: the library's Function and
    its fixed inputs ``(fn, {"nodes": …, "T": T})``, for ``BufferedFunction(fn, fixed)`` (no copies)."""
    fns, distinct, index = forward_steps(problem, clamp) if steps is None else steps
    if objects is None:
        objects = [compile_object(f) for f in fns]
    nodes = np.array([[index[id(g.node)] for g in problem.groups for _ in range(g.size)]], dtype=float)
    ext = compile_source(forward_source(problem, fns, distinct), "ddp_forward", flags=CFLAGS,
                         shape=[problem.T, problem.ps.size], objects=objects)
    fixed = {"nodes": nodes, "T": problem.T}
    return (ext, fixed) if raw else with_fixed_inputs(ext, {"nodes": ca.DM(nodes), "T": problem.T})
