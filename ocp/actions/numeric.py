"""Action models known only through the numeric protocol, exposed to solvers as CasADi callbacks.

A simulator, a torch network or any Python code that implements ``calc`` and ``calc_diff`` on NumPy
arrays becomes a node of a :class:`~crocas.ocp.ShootingProblem`: :class:`NumericActionModel` wraps
both methods in ``casadi.Callback`` objects, so that ``calc_fn`` / ``diff_fn`` have the same
signatures as a :class:`~crocas.ocp.SymbolicActionModel`'s and can be mapped over the horizon. The
price: such nodes are evaluated by Python (node by node inside the map) and cannot be code-generated.
"""

from __future__ import annotations

import inspect
import threading
from abc import abstractmethod
from contextlib import AbstractContextManager, contextmanager, nullcontext
from typing import Iterator, Sequence

import casadi as ca
import numpy as np

from ..validation import casadi_name, integer
from ..constraints import Constraints
from ..parameters import Parameter, stacked_default
from ..states import StateAbstract
from .base import ActionData, ActionModelAbstract
from .names import CALC_OUTPUTS, DIFF_OUTPUTS, NODE_INPUTS

#: Per thread, the stack of error lists of the enclosing :func:`numeric_errors` blocks: where a numeric
#: model's exception inside a CasADi call is recorded (the models themselves are never written to).
_SINKS = threading.local()


class ModelEvaluationError(RuntimeError):
    """A numeric action model raised while a problem or a solver evaluated it.

    ``model`` is the model's name, ``node`` the node index where it could be located (None when
    it could not, e.g. inside a line-search trial), ``x`` the state it was evaluated at and
    ``__cause__`` the model's own exception."""

    def __init__(self, message: str, model: str, node: int | None, x: np.ndarray):
        super().__init__(message)
        self.model, self.node, self.x = model, node, x


class _ProtocolCallback(ca.Callback):
    """``(x, u, p) -> outputs`` of ``model.calc`` (``which="calc"``) or ``model.calc_diff`` (``"diff"``)."""

    def __init__(self, model: "NumericActionModel", which: str):
        ca.Callback.__init__(self)
        self.model, self.which = model, which
        nx, ndx, nu = model.nx, model.ndx, model.nu
        shapes = {"xnext": (nx, 1), "cost": (1, 1), "Fx": (ndx, ndx), "Fu": (ndx, nu), "Lx": (ndx, 1),
                  "Lu": (nu, 1), "Lxx": (ndx, ndx), "Lxu": (ndx, nu), "Luu": (nu, nu)}
        self.names_out = CALC_OUTPUTS if which == "calc" else DIFF_OUTPUTS
        self.shapes_out = [shapes[n] for n in self.names_out]
        self.shapes_in = [(nx, 1), (nu, 1), (model.nparam, 1)]
        self.construct(casadi_name(f"{model.name}_{which}_callback"), {})

    def get_n_in(self) -> int:
        return 3

    def get_n_out(self) -> int:
        return len(self.names_out)

    def get_name_in(self, i: int) -> str:
        return NODE_INPUTS[i]

    def get_name_out(self, i: int) -> str:
        return self.names_out[i]

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(*self.shapes_in[i])

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(*self.shapes_out[i])

    def eval(self, arg):
        x, u, p = (np.asarray(a, dtype=float).reshape(-1) for a in arg)
        try:
            return self._eval(x, u, p)
        except Exception as exc:  # recorded for numeric_errors(); CasADi only sees a RuntimeError
            for sink in getattr(_SINKS, "stack", [])[-1:]:
                sink.append((self.model, exc, x.copy()))
            raise

    def _eval(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> list[ca.DM]:
        m = self.model
        if self.which == "calc":
            out = m.calc(x, u, p=p)
            if not (isinstance(out, (tuple, list)) and len(out) == 2):
                raise ValueError(f"calc of numeric model {m.name!r}: expected a pair (xnext, cost), got {type(out).__name__}")
            values = dict(zip(CALC_OUTPUTS, out))
        else:
            data = m.calc_diff(x, u, p=p)
            missing = [n for n in self.names_out if not hasattr(data, n)]
            if missing:
                raise ValueError(f"calc_diff of numeric model {m.name!r}: expected a data object with {list(self.names_out)}, "
                                 f"got {type(data).__name__} without {missing}")
            values = {n: getattr(data, n) for n in self.names_out}
        result = []
        for n, shape in zip(self.names_out, self.shapes_out):
            try:
                arr = np.asarray(values[n], dtype=float)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{self.which} of numeric model {m.name!r}: {n} is not numeric ({values[n]!r})") from exc
            if arr.size != shape[0] * shape[1] or (shape[1] > 1 and arr.shape != shape):
                want = shape[0] if shape[1] == 1 else shape
                raise ValueError(f"{self.which} of numeric model {m.name!r}: expected {n} of shape {want}, got shape {arr.shape}")
            result.append(ca.DM(arr.reshape(shape)))
        return result


def _takes_p(method) -> bool:
    """Whether ``method`` accepts the node's parameters as a keyword ``p`` (the numeric protocol)."""
    try:
        sig = inspect.signature(method)
    except (TypeError, ValueError):
        return False
    return "p" in sig.parameters or any(q.kind is inspect.Parameter.VAR_KEYWORD for q in sig.parameters.values())


class NumericActionModel(ActionModelAbstract):
    """Base class of action models implemented numerically (subclasses write ``calc``/``calc_diff``).

    ``calc_fn`` and ``diff_fn`` are CasADi Functions around callbacks into those methods, with the
    named inputs/outputs of :class:`~crocas.ocp.SymbolicActionModel`, so the model can be used in
    a :class:`~crocas.ocp.ShootingProblem` and by the DDP/FDDP solvers (with ``codegen=False``).
    Such models declare no control bounds and no path constraints; they may declare run-time
    ``parameters`` (their stacked values reach ``calc`` / ``calc_diff`` as ``p``, as for every model).
    """

    is_numeric = True

    def __init__(self, state: StateAbstract, nu: int, name: str = "numeric", parameters: Sequence[Parameter] = ()):
        if not isinstance(state, StateAbstract):
            raise ValueError(f"state: expected an ocp.StateAbstract, got {type(state).__name__}")
        nu = integer(nu, "nu", 0)
        for method in ("calc", "calc_diff"):
            if not _takes_p(getattr(self, method)):
                raise ValueError(f"{method}: expected {type(self).__name__}.{method}(x, u=None, data=None, p=None) — the numeric "
                                 "protocol hands every model its node's parameters p — got a method without p")
        parameters = tuple(parameters)
        if not all(isinstance(q, Parameter) for q in parameters):
            raise ValueError(f"parameters: expected ocp.Parameter objects, got {[type(q).__name__ for q in parameters]}")
        self.state, self.nu, self.name = state, nu, name
        self.u_lb, self.u_ub = np.full(nu, -np.inf), np.full(nu, np.inf)
        self.has_control_limits = False
        self.constraints = Constraints()
        self.ng, self.g_lb, self.g_ub = 0, np.zeros(0), np.zeros(0)
        self.parameters, self.p_default = parameters, stacked_default(parameters)
        x, u, p = ca.MX.sym("x", state.nx), ca.MX.sym("u", nu), ca.MX.sym("p", self.nparam)
        self._callbacks = (_ProtocolCallback(self, "calc"), _ProtocolCallback(self, "diff"))  # keep alive
        names_in = list(NODE_INPUTS)
        self.calc_fn = ca.Function(casadi_name(f"{name}_calc"), [x, u, p], self._callbacks[0](x, u, p), names_in, list(CALC_OUTPUTS))
        self.diff_fn = ca.Function(casadi_name(f"{name}_diff"), [x, u, p], self._callbacks[1](x, u, p), names_in, list(DIFF_OUTPUTS))
        self.constraint_fn = ca.Function(casadi_name(f"{name}_constraints"), [x, u, p], [ca.MX(0, 1)], names_in, ["g"])
        self.constraint_diff_fn = ca.Function(casadi_name(f"{name}_constraints_diff"), [x, u, p],
                                              [ca.MX(0, 1), ca.MX(0, state.ndx), ca.MX(0, nu)], names_in, ["g", "Gx", "Gu"])

    @abstractmethod
    def calc(self, x: np.ndarray, u: np.ndarray | None = None, data: ActionData | None = None,
             p: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Next state (nx,) and cost at ``(x, u)`` and the node's parameters ``p`` (stacked :attr:`parameters`)."""

    @abstractmethod
    def calc_diff(self, x: np.ndarray, u: np.ndarray | None = None, data: ActionData | None = None,
                  p: np.ndarray | None = None) -> ActionData:
        """All of ``xnext, cost, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu`` at ``(x, u)`` and ``p``."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, nx={self.nx}, ndx={self.ndx}, nu={self.nu})"


_NOTHING_TO_TRANSLATE = nullcontext()


def numeric_errors(problem, xs: ca.DM | np.ndarray | None = None) -> AbstractContextManager:
    """Turn an exception raised by a numeric model inside a CasADi call over ``problem`` into one
    short :class:`ModelEvaluationError` naming the model and, when ``xs`` (nx, T+1) locates the
    state it failed at, the node; CasADi's multi-screen trace is dropped (the model's exception
    is the ``__cause__``). A context manager; for symbolic problems (the usual case) one that does nothing."""
    if not problem.numeric_models:   # nothing to translate: no work on the hot path
        return _NOTHING_TO_TRANSLATE
    return _translate_numeric_errors(problem, xs)


@contextmanager
def _translate_numeric_errors(problem, xs) -> Iterator[None]:
    stack = _SINKS.__dict__.setdefault("stack", [])
    errors: list = []
    stack.append(errors)
    try:
        yield
    except RuntimeError:
        if not errors:
            raise
        model, exc, x = errors[0]
        node = None
        if xs is not None:
            X = np.asarray(xs, dtype=float)
            nodes = [t for t, m in enumerate(problem.running_models + [problem.terminal_model]) if m is model]
            node = next((t for t in nodes if np.array_equal(X[:, t], x)), None)
        where = "the terminal node" if node == problem.T else (f"node {node}" if node is not None else "a node")
        raise ModelEvaluationError(
            f"numeric model {model.name!r} raised at {where} (x = {np.array2string(x, precision=4, threshold=12)}): "
            f"{type(exc).__name__}: {exc}", model.name, node, x,
        ) from exc
    finally:
        stack.pop()
