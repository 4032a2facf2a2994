r"""The compiled backend's stagewise QP of the constrained SQP: ``stagewise_qp.c``, the ADMM of
:mod:`crocas.ocp.backend.reference.stagewise_qp` (whose docstring states it) as C for fixed ``(ndx, nu, nc)``,
any horizon — every ADMM iteration of a QP in one call, on the state arrays of the NumPy class (which the
solver reads the same way). Compiled once per size and cached like every kernel (keyed by its source)."""

from __future__ import annotations

import ctypes

import numpy as np

from ..reference.stagewise_qp import BackwardError, StagewiseQP
from .codegen import CFLAGS_LOOPS, fill, source_library, template

#: The loops' flags plus reassociation, so that gcc vectorises the dot products (Aᵀx) of the sweeps; no
#: finite-math assumption: the rows' bounds are ±inf.
CFLAGS_QP = CFLAGS_LOOPS + ("-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math")

#: The options array of the C, in its order (``enum`` in ``stagewise_qp.c``).
OPTIONS = ("sigma", "alpha", "eps_abs", "eps_rel", "rho_min", "rho_max", "adaptive_rho_tolerance", "max_qp_iters",
           "rho_update_interval", "equality_qp_initial_guess", "reset_y", "reset_rho", "update_rho_with_heuristic",
           "rho_sparse")

_DATA = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "Lx_T", "Lxx_T")
_PTR = ctypes.POINTER(ctypes.c_double)


def qp_library(ndx: int, nu: int, nc: int):
    """The compiled QP for these sizes and its KKT residual (ctypes functions)."""
    name = f"csqp_qp_{ndx}_{nu}_{nc}"
    src = fill(template("stagewise_qp.c"), {"N": ndx, "M": nu, "NC": nc, "NAME": name})
    lib = ctypes.CDLL(str(source_library(src, name, CFLAGS_QP)))
    fn, kkt = getattr(lib, name), getattr(lib, f"{name}_kkt")
    fn.argtypes = [ctypes.c_int, ctypes.POINTER(_PTR), ctypes.POINTER(_PTR), _PTR, _PTR]
    fn.restype = ctypes.c_int
    kkt.argtypes = [ctypes.c_int, ctypes.POINTER(_PTR), ctypes.POINTER(_PTR), _PTR]
    kkt.restype = ctypes.c_double
    return fn, kkt


def _ptr(a: np.ndarray):
    """A float64, column-major contiguous array's data pointer (anything else is refused: the C would read it with
    the wrong strides)."""
    if a.dtype != np.float64 or not (a.flags.f_contiguous or (a.flags.c_contiguous and a.ndim == 1)):
        raise ValueError(f"array: expected float64 column-major contiguous data for the compiled QP, got {a.dtype}, "
                         f"shape {a.shape}, F-contiguous {a.flags.f_contiguous}")
    return a.ctypes.data_as(_PTR)


class CompiledStagewiseQP(StagewiseQP):
    """:class:`~crocas.ocp.backend.reference.stagewise_qp.StagewiseQP` with :meth:`solve` in C."""

    def __init__(self, T: int, ndx: int, nu: int, nc: int, options):
        super().__init__(T, ndx, nu, nc, options)
        self._fn, self._kkt_fn = qp_library(ndx, nu, nc)
        self._data_key, self._data = None, None
        self._Lr = np.zeros(max(nu * nu * T, 1))   # the C's Cholesky factors of Quu (reciprocal diagonals)
        self._scal = np.zeros(7)
        self._opts = np.array([float(getattr(options, k)) for k in OPTIONS])
        state = (self.dx, self.du, self.dxt, self.dut, self.y, self.z, self.rho_vec, self.Vx, self.Vxx, self.K, self.k,
                 self._Lr, self._Vxx_fs)
        self._keep = state
        self._state = (_PTR * len(state))(*[_ptr(a) for a in state])

    def solve(self, d: dict, fs: np.ndarray, c: dict, lb: np.ndarray, ub: np.ndarray, preg: float, dreg: float) -> int:
        data = self._pointers(d, fs, c, lb, ub)
        self._opts[:] = [float(getattr(self.o, k)) for k in OPTIONS]   # the options as they are now (a dataclass)
        s = self._scal
        s[0], s[1], s[2] = self.rho, preg, dreg
        s[3:] = self.norm_primal, self.norm_dual, self.norm_primal_rel, self.norm_dual_rel
        it = self._fn(self.T, data, self._state, _ptr(self._opts), _ptr(s))
        self.rho = float(s[0])
        self.norm_primal, self.norm_dual, self.norm_primal_rel, self.norm_dual_rel = map(float, s[3:])
        if it == -2:
            raise MemoryError("the compiled QP could not allocate its scratch memory")
        if it < 0:
            raise BackwardError("a Quu of the QP's sweep is not positive definite (or a value is not finite)")
        self.iters = it
        return it

    def _pointers(self, d, fs, c, lb, ub):
        """The data pointers of the C (rebuilt only when an array is another one: the backends' are persistent;
        the arrays are kept referenced, so an id cannot be reused while it is in the key)."""
        arrays = [d[k] for k in _DATA] + [fs, c["g"], c["Gx"], c["Gu"], lb, ub]
        key = tuple(map(id, arrays))
        if key != self._data_key:
            self._data_arrays = arrays
            self._data = (_PTR * len(arrays))(*[_ptr(np.asarray(a)) for a in arrays])
            self._data_key = key
        return self._data

    def kkt(self, d, fs, c, lam: np.ndarray) -> float:
        """``λₜ = Vxₜ + Vxxₜ δxₜ`` into ``lam`` (ndx, T+1) and the largest stationarity residual and gap (the
        solver adds the violation) of the last :meth:`solve`."""
        return float(self._kkt_fn(self.T, self._pointers(d, fs, c, self._data_arrays[-2], self._data_arrays[-1]),
                                  self._state, _ptr(lam)))
