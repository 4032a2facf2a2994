"""Argument checks shared by the declarations — public, for models written outside crocas too: every
failure is a ``ValueError`` that names the argument, what was expected and what was given. A leaf module
(NumPy and CasADi only)."""

from __future__ import annotations

import numbers
import re
from typing import Any

import casadi as ca
import numpy as np


def integer(value: Any, name: str, minimum: int | None = None, what: str = "an integer") -> int:
    """Return ``value`` as a Python ``int`` (any integral number, NumPy's included; not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        bound = f" >= {minimum}" if minimum is not None else ""
        raise ValueError(f"{name}: expected {what}{bound}, got {value!r} ({type(value).__name__})")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name}: expected {what} >= {minimum}, got {v}")
    return v


def real(value: Any, name: str) -> float:
    """Return ``value`` as a Python float (any real number, NumPy's included; not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: expected a number, got {value!r} ({type(value).__name__})")
    return float(value)


def as_vector(value: Any, name: str, size: int | None = None, finite: bool = True) -> np.ndarray:
    """Return ``value`` as a 1-D float array, checking its size and finiteness."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a vector of numbers, got {value!r}") from exc
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a vector, got an array of shape {arr.shape}")
    if size is not None and arr.size != size:
        raise ValueError(f"{name}: expected a vector of size {size}, got size {arr.size}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got {arr.tolist()}")
    return arr


def as_matrix(value: Any, name: str, shape: tuple[int, int]) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array of the given shape."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and shape[1] == 1:
        arr = arr.reshape(-1, 1)
    if arr.shape != tuple(shape):
        raise ValueError(f"{name}: expected a matrix of shape {tuple(shape)}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got non-finite entries")
    return arr


def positive(value: Any, name: str, strict: bool = True) -> float:
    """Return ``value`` as a float that is > 0 (``strict``) or >= 0."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a number, got {value!r}") from exc
    if not np.isfinite(v) or (v <= 0 if strict else v < 0):
        raise ValueError(f"{name}: expected a finite number {'>' if strict else '>='} 0, got {v}")
    return v


def column(expr: Any, name: str) -> ca.SX:
    """Return a CasADi expression as an SX column vector."""
    if isinstance(expr, (int, float, np.ndarray, list, tuple, ca.DM)):
        expr = ca.SX(ca.DM(np.asarray(expr, dtype=float)))
    if not isinstance(expr, ca.SX):
        raise ValueError(f"{name}: expected a casadi.SX expression, got {type(expr).__name__}")
    if expr.size2() != 1:
        if expr.size1() == 1:
            expr = expr.T
        else:
            raise ValueError(f"{name}: expected a column vector, got shape {expr.shape}")
    return expr


def symbol(expr: Any, name: str) -> ca.SX:
    """Check that ``expr`` is a purely symbolic SX column vector (or empty)."""
    if not isinstance(expr, ca.SX):
        raise ValueError(f"{name}: expected a casadi.SX symbol, got {type(expr).__name__}")
    if expr.size2() != 1 and expr.numel() > 0:
        raise ValueError(f"{name}: expected a column vector symbol, got shape {expr.shape}")
    if expr.numel() > 0 and not expr.is_valid_input():
        raise ValueError(f"{name}: expected purely symbolic entries (casadi.SX.sym), got {expr}")
    return expr


def distinct_symbols(x: ca.SX, u: ca.SX) -> None:
    """Raise if the symbols ``x`` and ``u`` share an entry (each must be its own ``SX.sym``)."""
    both = ca.vertcat(x, u)
    if both.numel() and len(ca.symvar(both)) < both.numel():
        shared = sorted({str(s) for s in ca.symvar(x)} & {str(s) for s in ca.symvar(u)})
        raise ValueError(
            f"x, u: expected distinct symbols for the state and the control, got entries used in both"
            f"{f' ({shared})' if shared else ''} (declare them as ca.SX.sym('x', nx), ca.SX.sym('u', nu))"
        )


def casadi_name(text: str) -> str:
    """``text`` as a valid CasADi Function name: letters, digits and single underscores, starting
    with a letter (frame and robot names such as ``link_11.0_tip`` or ``iris__rotor_3`` are not)."""
    name = re.sub(r"_+", "_", re.sub(r"[^0-9A-Za-z_]", "_", str(text))).strip("_")
    if not name or not name[0].isalpha():
        name = "f_" + name
    return "f_" + name if name in ("null", "jac", "hess") else name


def dense_dm(arr: np.ndarray) -> ca.DM:
    """A 1-D or 2-D float array as a dense ``casadi.DM`` (faster than ``ca.DM(arr)``,
    which converts element by element through SWIG; this matters on the solvers' hot path)."""
    a = np.asarray(arr, dtype=float)
    rows, cols = (a.size, 1) if a.ndim == 1 else a.shape
    return ca.DM(ca.Sparsity.dense(rows, cols), a.ravel(order="F").tolist())
