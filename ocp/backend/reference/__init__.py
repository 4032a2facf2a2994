r"""The reference backend: every phase in NumPy, node by node, calling each node model's own Functions.

Slow (a Python loop over the nodes in each phase) and meant to be read: it is the oracle the tests hold
the compiled and interpreted backends to. The node derivatives are each model's ``diff_fn`` (the
definition of the model), the gaps and the rollout use the state's ``integrate`` / ``difference``, and the
backward passes are :mod:`~crocas.ocp.backend.reference.riccati`, :mod:`~crocas.ocp.backend.reference.box` and
:mod:`~crocas.ocp.backend.reference.intro`.
"""

from __future__ import annotations

import numpy as np

from ..protocol import BLOWUP, Backend, backward_arrays, derivative_arrays
from ..steps import state_functions
from .box import box_riccati
from .intro import intro_riccati
from .riccati import riccati


def _vector(v) -> np.ndarray:
    return np.asarray(v, dtype=float).reshape(-1)


class ReferenceBackend(Backend):
    """See the module docstring."""

    name = "reference"

    def __init__(self, problem, clamp: bool = False, nthreads: int = 1, boxqp: str = "active_set",
                 variants: tuple[str, ...] = ("riccati",)):
        super().__init__(problem, clamp, nthreads, boxqp, variants)
        p = problem
        self._integrate, self._difference = state_functions(p.state)
        #: each running node's (model as the solvers see it, its first parameter index); the terminal's
        self._nodes = [(g.node, t) for g in p.groups for t in range(g.start, g.stop)]
        self._deriv = derivative_arrays(p.T, p.ndx, p.nu)
        self._sets = [backward_arrays(p.T, p.ndx, p.nu), backward_arrays(p.T, p.ndx, p.nu)]
        self._u_lb, self._u_ub, self._limited = self.limits()

    def _p(self, t: int) -> np.ndarray:
        p = self.problem
        return p.ps_view[p._p_offset[t] : p._p_offset[t + 1]]

    # ---- phases ------------------------------------------------------------------------------
    def derivatives(self) -> bool:
        p, ws, d = self.problem, self.workspace, self._deriv
        ndx, nu = p.ndx, p.nu
        xs, us = ws.xs, ws.us
        fs = np.zeros((ndx, p.T + 1), order="F")
        fs[:, 0] = _vector(self._difference(xs[:, 0], p.x0))
        cost = 0.0
        for node, t in self._nodes:
            out = node.diff_fn(x=xs[:, t], u=us[:, t], p=self._p(t))
            cost += float(out["cost"])
            fs[:, t + 1] = _vector(self._difference(xs[:, t + 1], out["xnext"]))
            for name, w in (("Fx", ndx), ("Fu", nu), ("Lxx", ndx), ("Lxu", nu), ("Luu", nu)):
                d[name][:, t * w : (t + 1) * w] = np.asarray(out[name], dtype=float).reshape(-1, w) if w else 0.0
            d["Lx"][:, t], d["Lu"][:, t] = _vector(out["Lx"]), _vector(out["Lu"])
        term = p.terminal_model
        out = term.diff_fn(x=xs[:, p.T], u=np.zeros(term.nu), p=self._p(p.T))
        cost += float(out["cost"])
        d["Lx_T"][:, 0], d["Lxx_T"][:, :] = _vector(out["Lx"]), np.asarray(out["Lxx"], dtype=float)
        ws.cost, ws.fs, ws.deriv = cost, fs, d
        ws.ffeas = float(np.max(np.abs(fs))) if fs.size else 0.0
        return bool(np.isfinite(cost) and np.isfinite(fs).all() and all(np.isfinite(a).all() for a in d.values()))

    def backward(self, variant: str, preg: float, infeas: bool) -> bool:
        self._check_variant(variant)
        ws = self.workspace
        out = self._sets[1] if ws.back is self._sets[0] else self._sets[0]
        if variant == "riccati":
            ok = riccati(ws.deriv, ws.fs, preg, infeas, out)
            if ok:
                ws.k_prev[:, :] = out["k"]
        elif variant == "box":
            ok = box_riccati(ws.deriv, ws.us, self._u_lb, self._u_ub, self._limited, ws.k_prev, preg, self.boxqp, out)
        else:   # "intro"
            ok = intro_riccati(ws.deriv, ws.fs, preg, infeas, ws.eq, out)
        if ok:
            ws.back = out
        return ok

    def forward(self, alpha: float, from_x0: bool, infeas: bool) -> bool:
        p, ws, b = self.problem, self.workspace, self.workspace.back
        c = 0.0 if from_x0 else 1.0
        ndx = p.ndx
        X, U = np.zeros((p.nx, p.T + 1), order="F"), np.zeros((p.nu, p.T), order="F")
        x = np.asarray(p.x0, dtype=float)
        cost = dv = 0.0

        def shifted(x, t):   # x̂ = x ⊕ (α−1)c·fsₜ, and FDDP's dv term −fsᵀVxx (xs ⊖ x̂)
            x_hat = _vector(self._integrate(x, (alpha - 1.0) * c * ws.fs[:, t]))
            Vxx = b["Vxx"][:, t * ndx : (t + 1) * ndx]
            return x_hat, -(1.0 if infeas else 0.0) * ws.fs[:, t] @ Vxx @ _vector(self._difference(x_hat, ws.xs[:, t]))

        for node, t in self._nodes:
            x_hat, dv_t = shifted(x, t)
            u = ws.us[:, t] - alpha * b["k"][:, t] - b["K"][:, t * ndx : (t + 1) * ndx] @ _vector(self._difference(ws.xs[:, t], x_hat))
            if self.clamp and node.has_control_limits:
                u = np.minimum(np.maximum(u, node.u_lb), node.u_ub)
            out = node.calc_fn(x=x_hat, u=u, p=self._p(t))
            X[:, t], U[:, t] = x_hat, u
            cost, dv = cost + float(out["cost"]), dv + dv_t
            x = _vector(out["xnext"])
        x_hat, dv_t = shifted(x, p.T)
        term = p.terminal_model
        X[:, p.T] = x_hat
        cost += float(term.calc_fn(x=x_hat, u=np.zeros(term.nu), p=self._p(p.T))["cost"])
        dv += dv_t
        ws.xs_try, ws.us_try, ws.cost_try, ws.dv = X, U, cost, dv
        return bool(abs(cost) < BLOWUP and np.all(np.abs(X) < BLOWUP))
