r"""Run-time parameters: named constants of a model that change without rebuilding or recompiling.

A :class:`Parameter` is a named CasADi symbol with a default value. It goes wherever a constant
goes — a residual's target or reference, an activation's weights or bounds, a cost weight, a
constant inside dynamics written by hand — and every compiled node Function then takes it as an
input: ``calc_fn(x, u, p)``, ``diff_fn(x, u, p)``, where ``p`` stacks the node's parameters (in
the model's :attr:`~crocas.ocp.actions.base.NodeArguments.parameters` order, each flattened column-major).
A :class:`~crocas.ocp.ShootingProblem` keeps one value of every parameter per node
(:meth:`~crocas.ocp.ShootingProblem.set_parameter`), so a new target along the horizon, a new weight
or a new ``x0`` reaches the solvers' compiled kernels as data: nothing is rebuilt.

Within a problem a parameter is known by its **name**: nodes whose models declare parameters of the
same name and shape share that name (each node still holds its own value). Residuals whose target is
not given as a Parameter create one (``auto``); it is named after the cost or constraint item it is
first added to — ``"<item>.<role>"``, e.g. ``"reach.target"`` or ``"x_reg.xref"`` — or after its role
alone if it never is.

>>> import casadi as ca
>>> w = Parameter("w", 2, [1.0, 3.0])
>>> x = ca.SX.sym("x", 2)
>>> e = ca.dot(w, x * x)          # a Parameter is a CasADi expression (``w.sym``)
>>> parameters_in([e], [x])[0] is w
True
"""

from __future__ import annotations

import itertools
import re
from typing import Any, Iterable, Sequence

import casadi as ca
import numpy as np

from .validation import as_matrix, as_vector

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.\-]*$")
_counter = itertools.count()
#: element hash of every scalar symbol of every Parameter → the Parameter. Strong references: an
#: expression may outlive the Python name of the Parameter written inline in it (``x * Parameter(...)``),
#: and keeping the Parameter keeps its symbols, so a hash (a node address) is never reused.
_REGISTRY: dict[int, "Parameter"] = {}


class Parameter:
    r"""A named run-time constant of shape ``shape`` (an int for a vector, or ``(rows, cols)``).

    ``value`` is its default (what a problem starts with at every node that uses it). The symbol
    ``sym`` (``casadi.SX`` of that shape) is what expressions contain; the Parameter itself converts
    to it (``x - p``, ``ca.dot(p, x)``, ``p[0]`` all work).
    """

    __array_priority__ = 1000  # NumPy defers to our operators (ndarray - Parameter)

    def __init__(self, name: str, shape: int | Sequence[int], value: Any = None, *, auto: bool = False,
                 allowed: Sequence[float] | None = None):
        if not isinstance(name, str) or not _NAME.match(name):
            raise ValueError(f"name: expected a name of letters, digits, '_', '.', '-' starting with a letter, got {name!r}")
        if isinstance(shape, (int, np.integer)) and not isinstance(shape, bool):
            shape = (int(shape), 1)
        try:
            rows, cols = (int(s) for s in shape)  # type: ignore[union-attr]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"shape: expected an int or a pair (rows, cols), got {shape!r}") from exc
        if rows < 1 or cols < 1:
            raise ValueError(f"shape: expected sizes >= 1, got {(rows, cols)}")
        self.name, self.shape, self.auto = name, (rows, cols), bool(auto)
        self.size = rows * cols
        if allowed is not None:
            allowed = tuple(float(a) for a in allowed)
            if not allowed or not all(np.isfinite(allowed)):
                raise ValueError(f"allowed: expected a non-empty sequence of finite numbers (the only values the "
                                 f"parameter may take, e.g. (0.0, 1.0) for a switch), got {allowed!r}")
        #: The only values each entry may take (e.g. ``(0.0, 1.0)`` for a switch), or None for any finite number.
        self.allowed: tuple[float, ...] | None = allowed
        self._order = next(_counter)
        self.sym = ca.SX.sym(name.replace(".", "_").replace("-", "_"), rows, cols)
        self.value = self.check_value(np.zeros(self.shape) if value is None else value, "value")
        for i in range(self.size):
            _REGISTRY[self.sym.nz[i].element_hash()] = self

    def check_value(self, value: Any, name: str | None = None) -> np.ndarray:
        """``value`` as a finite array of this parameter's shape (a vector parameter accepts any
        1-D or column layout of its size); raises ValueError naming ``name`` otherwise."""
        label = name or f"value of parameter {self.name!r}"
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{label}: expected numbers of shape {self._shape_text()}, got {value!r}") from exc
        if self.shape[1] == 1 and arr.size == self.size and arr.ndim <= 2 and (arr.ndim < 2 or 1 in arr.shape):
            arr = arr.reshape(self.shape)
        if arr.shape != self.shape:
            raise ValueError(f"{label}: expected shape {self._shape_text()}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{label}: expected finite values, got {arr.reshape(-1).tolist()}")
        if self.allowed is not None and not np.all(np.isin(arr, self.allowed)):
            raise ValueError(f"{label}: expected each entry to be one of {list(self.allowed)}, got {arr.reshape(-1).tolist()}")
        return arr.copy()

    def flat(self, value: np.ndarray) -> np.ndarray:
        """A value of this shape as the column-major vector that ``p`` stacks."""
        return np.asarray(value, dtype=float).reshape(self.shape).ravel(order="F")

    def unflat(self, vec: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`flat` (vectors come back 1-D)."""
        arr = np.asarray(vec, dtype=float).reshape(self.shape, order="F")
        return arr.reshape(-1) if self.shape[1] == 1 else arr

    def _shape_text(self) -> str:
        return f"({self.size},)" if self.shape[1] == 1 else str(self.shape)

    def rename(self, name: str) -> None:
        """Give an ``auto`` parameter its final name (done by :meth:`~crocas.ocp.Costs.add`)."""
        if not _NAME.match(name):
            raise ValueError(f"name: expected a name of letters, digits, '_', '.', '-', got {name!r}")
        self.name, self.auto = name, False

    # ---- a Parameter is its symbol in expressions ---------------------------------------------------
    def __SX__(self) -> ca.SX:
        return self.sym

    def __getitem__(self, key):
        return self.sym[key]

    def __repr__(self) -> str:
        v = self.value.reshape(-1) if self.shape[1] == 1 else self.value
        return f"Parameter({self.name!r}, shape={self._shape_text()}, value={np.array2string(v, threshold=8)})"


def _binary(op: str):
    def forward(self, other):
        return getattr(self.sym, op)(other.sym if isinstance(other, Parameter) else other)
    forward.__name__ = op
    return forward


for _op in ("add", "sub", "mul", "truediv", "pow", "matmul"):
    setattr(Parameter, f"__{_op}__", _binary(f"__{_op}__"))
    setattr(Parameter, f"__r{_op}__", _binary(f"__r{_op}__"))
Parameter.__neg__ = lambda self: -self.sym  # type: ignore[attr-defined]
Parameter.__pos__ = lambda self: self.sym  # type: ignore[attr-defined]
Parameter.T = property(lambda self: self.sym.T)  # type: ignore[attr-defined]


def constant(value: Any, name: str, size: int | None = None, shape: tuple[int, int] | None = None,
             finite: bool = True) -> "np.ndarray | Parameter":
    """A declaration's constant argument: a :class:`Parameter` (its shape checked) or a NumPy array
    (validated as a vector of ``size`` / matrix of ``shape``)."""
    if isinstance(value, Parameter):
        want = shape if shape is not None else ((size, 1) if size is not None else None)
        if want is not None and value.shape != tuple(want):
            got = value._shape_text()
            raise ValueError(f"{name}: expected a Parameter of shape {want if shape else (size,)}, got {value.name!r} of shape {got}")
        return value
    if shape is not None:
        return as_matrix(value, name, shape)
    return as_vector(value, name, size=size, finite=finite)


def target_parameter(value: Any, name: str, shape: tuple[int, int], role: str | None = None) -> Parameter:
    """A residual's target as a Parameter: ``value`` itself when it is one (its shape checked), else
    an ``auto`` Parameter holding those numbers, called ``role`` (default: ``name``'s last word) until
    :func:`name_auto` names it after the item the residual is added to."""
    size = shape[0] if shape[1] == 1 else None
    value = constant(value, name, size=size, shape=None if size else shape)
    return value if isinstance(value, Parameter) else Parameter(role or name.split()[-1], shape, value, auto=True)


def expression(value: "np.ndarray | Parameter") -> ca.SX | ca.DM:
    """What goes into an expression for a :func:`constant`: the parameter's symbol or a DM."""
    return value.sym if isinstance(value, Parameter) else ca.DM(value)


def default_value(value: "np.ndarray | Parameter") -> np.ndarray:
    """The numeric value of a :func:`constant` (a parameter's default)."""
    return value.value.reshape(-1) if isinstance(value, Parameter) and value.shape[1] == 1 else \
        (value.value if isinstance(value, Parameter) else value)


def name_auto(values: Iterable[Any], item: str) -> None:
    """Name the ``auto`` parameters among ``values`` after the item they are added to."""
    for v in values:
        if isinstance(v, Parameter) and v.auto:
            v.rename(f"{item}.{v.name}")


def parameters_in(exprs: Sequence[ca.SX], inputs: Sequence[ca.SX], what: str = "expression") -> tuple[Parameter, ...]:
    """The Parameters that the expressions ``exprs`` depend on besides the symbols ``inputs``, in
    declaration order. Raises ValueError for any other free symbol, or for two different
    parameters of the same name (a model could not tell them apart)."""
    known = {s.element_hash() for inp in inputs for s in ca.symvar(inp)}
    found: dict[int, Parameter] = {}
    free: list[str] = []
    for e in exprs:
        if not isinstance(e, ca.SX) or e.numel() == 0:
            continue
        for s in ca.symvar(e):
            h = s.element_hash()
            if h in known:
                continue
            p = _REGISTRY.get(h)
            if p is None:
                free.append(str(s))
            else:
                found[id(p)] = p
    if free:
        names = ", ".join(str(i) for i in inputs)
        raise ValueError(f"{what}: expression depends on symbols other than ({names}) and ocp.Parameters: "
                         f"{', '.join(sorted(set(free)))}")
    params = tuple(sorted(found.values(), key=lambda p: p._order))
    by_name: dict[str, Parameter] = {}
    for p in params:
        if p.name in by_name:
            raise ValueError(
                f"{what}: two different parameters are called {p.name!r}; give one of them another name "
                "(e.g. target=ocp.Parameter('other_name', ...))"
            )
        by_name[p.name] = p
    return params


def depends_only_on(expr: ca.SX, allowed: list[ca.SX], name: str) -> None:
    """Raise if ``expr`` contains symbols other than those in ``allowed`` and
    :class:`~crocas.ocp.Parameter` symbols."""
    parameters_in([expr], allowed, name)


def stacked_symbol(params: Sequence[Parameter]) -> ca.SX:
    """``p``: the parameters' symbols flattened column-major and stacked (size Σ sizes)."""
    return ca.vertcat(*[ca.vec(p.sym) for p in params]) if params else ca.SX(0, 1)


def stacked_default(params: Sequence[Parameter], values: dict | None = None) -> np.ndarray:
    """The parameters' default values stacked like :func:`stacked_symbol`, but those given in ``values``
    (``{name: value}``)."""
    values = values or {}
    return np.concatenate([p.flat(values.get(p.name, p.value)) for p in params]) if params else np.zeros(0)


def unstacked(params: Sequence[Parameter], p: np.ndarray) -> dict[str, np.ndarray]:
    """``{name: value}`` of the parameters stacked in ``p`` (the inverse of :func:`stacked_symbol`'s layout)."""
    p = np.asarray(p, dtype=float).reshape(-1)
    out, k = {}, 0
    for q in params:
        out[q.name] = q.unflat(p[k : k + q.size])
        k += q.size
    if k != p.size:
        raise ValueError(f"p: expected {k} values (the stacked parameters {[q.name for q in params]}), got {p.size}")
    return out
