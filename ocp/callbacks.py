"""Solver callbacks: a Crocoddyl-like verbose table and a logger keeping the history."""

from __future__ import annotations

import sys
from typing import TextIO


class _Table:
    """A table written one line per iteration to ``stream`` (default stdout), the header every ``header_every``
    lines: subclasses give ``HEADER`` and ``row(solver)``."""

    HEADER = ""

    def __init__(self, stream: TextIO | None = None, header_every: int = 10):
        self.stream = stream
        self.header_every = header_every

    def __call__(self, solver) -> None:
        out = self.stream or sys.stdout
        if solver.iter % self.header_every == 0:
            out.write(self.HEADER + "\n")
        out.write(self.row(solver) + "\n")
        out.flush()

    def row(self, solver) -> str:
        raise NotImplementedError


class CallbackVerbose(_Table):
    """Writes one line per iteration (a header every 10 lines), like Crocoddyl's ``CallbackVerbose``.

    Columns: ``iter``, ``cost``, ``stop`` (expected improvement), ``|grad|`` (``|d₀|``), ``preg``, ``step``, ``||ffeas||`` (gaps),
    dV-exp and dV of the accepted (or last tried) step.
    """

    HEADER = "iter     cost         stop        |grad|        preg       step    ||ffeas||    dV-exp        dV"

    def row(self, solver) -> str:
        return (f"{solver.iter:4d}  {solver.cost:.5e}  {solver.stop:.5e}  {abs(solver.d[0]):.5e}  {solver.preg:.3e}"
                f"  {solver.steplength:.4f}  {solver.ffeas:.5e}  {solver.dVexp:.5e}  {solver.dV:.5e}")


class CallbackVerboseCSQP(_Table):
    """One line per iteration of :class:`~crocas.ocp.SolverCSQP` (a header every 10 lines), like mim-solvers'
    ``CallbackVerbose``: ``iter``, ``merit``, ``cost``, ``||gaps||₁``, ``||constraint||₁`` (violation), ``KKT``,
    ``step`` (the step length that led to this iterate), ``qp_iters`` (ADMM iterations of this iteration's QP)
    and the ADMM penalty ``rho``."""

    HEADER = "iter     merit        cost        ||gaps||    ||constraint||     KKT        step   qp_iters     rho"

    def row(self, solver) -> str:
        return (f"{solver.iter:4d}  {solver.merit:.5e}  {solver.cost:.5e}  {solver.gap_norm:.5e}  {solver.constraint_norm:.5e}"
                f"  {solver.KKT:.5e}  {solver.steplength:.4f}  {solver.qp_iters:6d}  {solver.rho:.3e}")


class CallbackLogger:
    """Keeps the per-iteration history (lists) for plots: ``iters, costs, stops, grads, pregs,
    steps, ffeas, dV, dVexp``."""

    FIELDS = ("iters", "costs", "stops", "grads", "pregs", "steps", "ffeas", "dV", "dVexp")

    def __init__(self) -> None:
        for f in self.FIELDS:
            setattr(self, f, [])

    def __call__(self, solver) -> None:
        self.iters.append(solver.iter)
        self.costs.append(solver.cost)
        self.stops.append(solver.stop)
        self.grads.append(float(solver.d[0]))
        self.pregs.append(solver.preg)
        self.steps.append(solver.steplength)
        self.ffeas.append(solver.ffeas)
        self.dV.append(solver.dV)
        self.dVexp.append(solver.dVexp)

    def as_dict(self) -> dict[str, list[float]]:
        return {f: list(getattr(self, f)) for f in self.FIELDS}
