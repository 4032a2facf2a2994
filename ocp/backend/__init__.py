"""Solver backends: the phases of a DDP-family iteration (derivatives, backward pass, forward pass) over a
whole horizon, behind one protocol (:mod:`~crocas.ocp.backend.protocol`) — ``"compiled"`` (C, the default), ``"interpreted"``
(CasADi's virtual machine) and ``"reference"`` (NumPy, node by node: the readable oracle)."""

from __future__ import annotations

import os

from .compiled import CompiledBackend
from .interpreted import InterpretedBackend
from .protocol import BACKWARD_OUTPUTS, BLOWUP, DERIVATIVES, VARIANTS, Backend, Workspace
from .reference import ReferenceBackend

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


__all__ = ["BACKENDS", "BACKWARD_OUTPUTS", "BLOWUP", "Backend", "CompiledBackend", "DERIVATIVES", "InterpretedBackend",
           "ReferenceBackend", "VARIANTS", "Workspace", "make_backend", "resolve_backend"]
