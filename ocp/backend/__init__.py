"""Solver backends: the phases of a DDP-family iteration (derivatives, backward pass, forward pass) over a
whole horizon, behind one protocol (:mod:`~crocas.ocp.backend.protocol`) — ``"compiled"`` (C, the default), ``"interpreted"``
(CasADi's virtual machine) and ``"reference"`` (NumPy, node by node: the readable oracle)."""

from __future__ import annotations

import os

from .compiled import CompiledBackend
from .constraints import ConstraintPass
from .interpreted import InterpretedBackend
from .protocol import BACKWARD_OUTPUTS, BLOWUP, DERIVATIVES, EQ_SOLVERS, VARIANTS, Backend, Workspace
from .reference import ReferenceBackend
from .reference.stagewise_qp import BackwardError, StagewiseQP

#: Backends by the name ``SolverOptions.backend`` takes.
BACKENDS: dict[str, type[Backend]] = {b.name: b for b in (CompiledBackend, InterpretedBackend, ReferenceBackend)}


def resolve_backend(backend: str | None, codegen: bool | None, problem) -> str:
    """The backend a solver of ``problem`` runs on: ``backend`` if given; else ``"compiled"`` if ``codegen``
    is True, ``"interpreted"`` if it is False; else (both None) ``"compiled"`` unless the problem has numeric
    (Python callback) models — which cannot be code-generated — or the environment sets ``CROCAS_CODEGEN=0``.
    A compiled backend for a problem with callbacks is refused."""
    if backend is not None and codegen is not None and (backend == "compiled") != bool(codegen):
        raise ValueError(f"backend, codegen: expected one of them, or two that agree; got backend={backend!r}, codegen={codegen!r}")
    if backend is None and codegen is not None:
        backend = "compiled" if codegen else "interpreted"
    if backend is None:
        env = os.environ.get("CROCAS_CODEGEN", "1").strip().lower()
        if env not in ("0", "1", "false", "true", "no", "yes", ""):
            raise ValueError(f"CROCAS_CODEGEN: expected 0 or 1, got {env!r}")
        return "interpreted" if env in ("0", "false", "no") or problem.has_callbacks else "compiled"
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {sorted(BACKENDS)}, got {backend!r}")
    if backend == "compiled" and problem.has_callbacks:
        raise ValueError("codegen: expected False for a problem with numeric (callback) action models, got True "
                         "(backend='compiled'; use 'interpreted' or 'reference')")
    return backend


def make_backend(name: str, problem, clamp: bool = False, nthreads: int = 1, boxqp: str = "active_set",
                 variants: tuple[str, ...] = ("riccati",)) -> Backend:
    """The backend ``name`` (see :data:`BACKENDS`) for ``problem``, its Functions built (and compiled)."""
    return BACKENDS[name](problem, clamp=clamp, nthreads=nthreads, boxqp=boxqp, variants=variants)


def make_constraint_pass(name: str, problem) -> ConstraintPass:
    """The constraint rows of ``problem`` (:mod:`~crocas.ocp.backend.constraints`) on the backend ``name``: compiled
    kernels (one library per node model), CasADi's ``map``, or node by node."""
    if name == "compiled":
        from .compiled.codegen import compile_batched

        return ConstraintPass(problem, name, kernel=lambda fn, n: (compile_batched(fn)(n, raw=True), {"n": n, "threads": 1}))
    return ConstraintPass(problem, name)


def make_stagewise_qp(name: str, problem, nc: int, options) -> StagewiseQP:
    """The constrained SQP's stagewise ADMM QP for ``problem`` with ``nc`` rows per node on the backend ``name``: C
    (:mod:`~crocas.ocp.backend.compiled.stagewise_qp`) or NumPy (the interpreted backend uses the reference's; a
    problem without controls too)."""
    if name == "compiled" and problem.nu > 0:
        from .compiled.stagewise_qp import CompiledStagewiseQP

        return CompiledStagewiseQP(problem.T, problem.ndx, problem.nu, nc, options)
    return StagewiseQP(problem.T, problem.ndx, problem.nu, nc, options)


__all__ = ["BACKENDS", "BACKWARD_OUTPUTS", "BLOWUP", "Backend", "CompiledBackend", "DERIVATIVES", "EQ_SOLVERS", "InterpretedBackend",
           "ReferenceBackend", "VARIANTS", "Workspace", "BackwardError", "ConstraintPass", "StagewiseQP",
           "make_backend", "make_constraint_pass", "make_stagewise_qp", "resolve_backend"]
