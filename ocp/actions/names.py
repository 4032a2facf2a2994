"""The names of the node Functions' inputs and outputs, and the record of a node's derivatives: the vocabulary
of the node contract (:mod:`~crocas.ocp.actions.protocol`), in a leaf module every part of ``ocp.actions`` may import."""

from __future__ import annotations

from typing import Any, Mapping, NamedTuple

#: Inputs of every node Function.
NODE_INPUTS = ("x", "u", "p")
#: Outputs of ``calc_fn``.
CALC_OUTPUTS = ("xnext", "cost")
#: Outputs of ``diff_fn`` (the fields of :class:`NodeDerivatives`).
DIFF_OUTPUTS = ("xnext", "cost", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")
#: Outputs of ``constraint_fn``.
CONSTRAINT_OUTPUTS = ("g",)
#: Outputs of ``constraint_diff_fn``: ``g`` and its tangent Jacobians ``Gx`` (ng, ndx), ``Gu`` (ng, nu).
CONSTRAINT_DIFF_OUTPUTS = ("g", "Gx", "Gu")
#: Outputs of a continuous model's (:class:`~crocas.ocp.DifferentialActionModel`) ``diff_fn``: ``xout`` = ẋ (ndx).
DIFFERENTIAL_OUTPUTS = ("xout", "cost", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")


class NodeDerivatives(NamedTuple):
    """The named outputs of a node's ``diff_fn`` (shapes: (nx,), (), (ndx, ndx), (ndx, nu), (ndx,),
    (nu,), (ndx, ndx), (ndx, nu), (nu, nu)); ``NodeDerivatives.of(fn(...))`` reads a call's outputs
    by name, so solvers never depend on their order."""

    xnext: Any
    cost: Any
    Fx: Any
    Fu: Any
    Lx: Any
    Lu: Any
    Lxx: Any
    Lxu: Any
    Luu: Any

    @classmethod
    def of(cls, outputs: Mapping[str, Any]) -> "NodeDerivatives":
        return cls(**{k: outputs[k] for k in cls._fields})
