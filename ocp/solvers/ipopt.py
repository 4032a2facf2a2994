"""Direct multiple shooting of a ShootingProblem, solved by IPOPT (or fatrop) through ``casadi.nlpsol``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import casadi as ca
import numpy as np

from ..validation import integer
from ..problem import ShootingProblem
from .base import SolveResult, SolverStatus
from ..backend.steps import state_functions

_STATUS = {
    "Solve_Succeeded": SolverStatus.CONVERGED,
    "Solved_To_Acceptable_Level": SolverStatus.CONVERGED,
    "Infeasible_Problem_Detected": SolverStatus.INFEASIBLE,
    "Maximum_Iterations_Exceeded": SolverStatus.MAX_ITER,
}


@dataclass
class IpoptOptions:
    """Options of :class:`SolverIpopt`.

    Attributes
    ----------
    tol
        IPOPT's convergence tolerance (``ipopt.tol``).
    constr_viol_tol
        tolerance on the constraint violation (``ipopt.constr_viol_tol``).
    max_iter
        iteration limit.
    hessian
        ``"exact"`` (CasADi's exact Hessian of the Lagrangian) or ``"limited-memory"`` (L-BFGS).
    print_level
        IPOPT's verbosity (0 silent … 5 one line per iteration).
    solver
        ``"ipopt"``, or ``"fatrop"`` (structure-exploiting interior point, when CasADi
        provides it): the NLP is then written stage-wise and expanded to SX for fatrop's
        structure detection.
    extra
        further ``nlpsol`` options, passed through unchanged.
    """

    tol: float = 1e-10
    constr_viol_tol: float = 1e-10
    max_iter: int = 1000
    hessian: Literal["exact", "limited-memory"] = "exact"
    print_level: int = 0
    solver: Literal["ipopt", "fatrop"] = "ipopt"
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("tol", "constr_viol_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a tolerance > 0, got {getattr(self, name)!r}")
        self.max_iter = integer(self.max_iter, "max_iter", 1)
        if self.hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian: expected 'exact' or 'limited-memory', got {self.hessian!r}")
        if self.solver not in ("ipopt", "fatrop"):
            raise ValueError(f"solver: expected 'ipopt' or 'fatrop', got {self.solver!r}")
        if self.solver == "fatrop" and not ca.has_nlpsol("fatrop"):
            raise ValueError("solver: 'fatrop' is not available in this CasADi build")


def manifold_function(state) -> ca.Function | None:
    """``x -> c(x)``: the state's manifold equalities (:meth:`~crocas.ocp.StateAbstract.manifold_residual`), or None
    on a vector space; a state with nx > ndx that does not declare them is refused by name."""
    if state.nx == state.ndx:
        return None
    x = ca.SX.sym("x", state.nx)
    try:
        c = state.manifold_residual(x)
    except NotImplementedError as exc:
        raise ValueError(f"problem: SolverIpopt transcribes the states in coordinates and needs the manifold's "
                         f"equalities: {exc}") from exc
    if c.size1() != state.nx - state.ndx:
        raise ValueError(f"problem: {type(state).__name__}.manifold_residual has {c.size1()} rows, expected nx − ndx = "
                         f"{state.nx - state.ndx}")
    return ca.Function("manifold", [x], [c], ["x"], ["c"])


class SolverIpopt:
    r"""The same :class:`~crocas.ocp.ShootingProblem` as a multiple-shooting NLP::

        min_{X, U}  Σₜ ℓₜ(xₜ, uₜ) + ℓ_T(x_T)
        s.t.        x0 ⊖ x₀ = 0,   fₜ(xₜ, uₜ) ⊖ xₜ₊₁ = 0            (defects, on the manifold)
                    u_lb ≤ uₜ ≤ u_ub                                  (the models' control boxes)
                    g_lb ≤ gₜ(xₜ, uₜ) ≤ g_ub,  g_lb ≤ g_T(x_T) ≤ g_ub  (the models' path constraints)
                    c(xₜ) = 0, t = 0 … T                              (the state manifold: unit quaternions, …)

    The states are coordinates (nx per node) and the defects tangent vectors (ndx): ``c`` (the state's
    ``manifold_residual``, nx − ndx rows) keeps each state on its manifold — without it a free-flyer's quaternion
    norm would be free, and IPOPT would use it to lower the cost. Every constraint the models declare is a hard constraint here. Node groups are evaluated
    with ``Function.map`` as in the problem. ``x0`` and the problem's run-time parameters are
    parameters of the NLP: changing them (``problem.x0 = …``, ``problem.set_parameter``) and
    solving again reuses the transcription. Results mirror the DDP solvers': ``xs, us, cost,
    iter, status`` and a :class:`SolveResult` from :meth:`solve`.
    """

    def __init__(self, problem: ShootingProblem, options: IpoptOptions | None = None, **kwargs):
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected an ocp.ShootingProblem, got {type(problem).__name__}")
        if options is not None and kwargs:
            raise ValueError(f"options, {sorted(kwargs)}: give either an options object or keyword options, not both")
        self.problem = problem
        self.options = options if options is not None else IpoptOptions(**kwargs)
        T, nx, nu = problem.T, problem.nx, problem.nu
        X, U = ca.MX.sym("X", nx, T + 1), ca.MX.sym("U", nu, T)
        P = ca.MX.sym("P", nx + problem.ps.size)  # (x0, ps): the NLP's parameters
        x0, ps = P[:nx, :], P[nx:, :]   # two-index slices keep columns for any sizes
        calc = problem.calc_fn(xs=X, us=U, ps=ps)
        _, difference = state_functions(problem.state)
        defects = ca.horzcat(difference(X[:, 0], x0), difference.map(T)(X[:, 1:], calc["xnext"]))
        g, lbg, ubg = [ca.vec(defects)], [np.zeros(defects.numel())], [np.zeros(defects.numel())]
        # the defects are tangent (ndx rows): the nx − ndx other directions of each state (a quaternion's norm) are
        # pinned by the manifold's own equalities, or IPOPT would move along them to lower the cost
        manifold = manifold_function(problem.state)
        if manifold is not None:
            n = (T + 1) * manifold.size1_out(0)
            g.append(ca.vec(manifold.map(T + 1)(X)))
            lbg.append(np.zeros(n)), ubg.append(np.zeros(n))
        for grp in problem.groups:
            m = grp.node
            if m.ng:
                fn = m.constraint_fn if grp.size == 1 else m.constraint_fn.map(grp.size)
                g.append(ca.vec(fn(X[:, grp.start : grp.stop], U[:, grp.start : grp.stop], problem.group_parameters(ps, grp))))
                lbg.append(np.tile(m.g_lb, grp.size))
                ubg.append(np.tile(m.g_ub, grp.size))
        term = problem.terminal_model
        if term.ng:
            g.append(term.constraint_fn(X[:, T], ca.DM.zeros(term.nu), problem.terminal_parameters(ps)))
            lbg.append(term.g_lb)
            ubg.append(term.g_ub)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        # the padding of nodes with fewer controls than the stacked layout is fixed at 0
        pad = [np.zeros(problem.nu - m.nu) for m in problem.running_models]
        u_lb = np.concatenate([np.concatenate([m.u_lb, z]) for m, z in zip(problem.running_models, pad)])
        u_ub = np.concatenate([np.concatenate([m.u_ub, z]) for m, z in zip(problem.running_models, pad)])
        self._lbw = np.concatenate([np.full(nx * (T + 1), -np.inf), u_lb])
        self._ubw = np.concatenate([np.full(nx * (T + 1), np.inf), u_ub])
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        self._g_fn = ca.Function("ocp_constraints", [w, P], [ca.vertcat(*g)])
        o = self.options
        if o.solver == "fatrop":
            if problem.nx != problem.ndx:   # its stage structure wants x_{t+1} = f(x_t, u_t) in coordinates
                raise ValueError(f"solver: 'fatrop' needs a vector state (its stages' dynamics in coordinates), this "
                                 f"problem's state is a manifold (nx = {nx} > ndx = {problem.ndx}); expected 'ipopt'")
            self._nlp = self._stagewise_fatrop(difference)
        else:
            opts = {
                "print_time": False,
                "ipopt.print_level": o.print_level,
                "ipopt.sb": "yes",
                "ipopt.tol": o.tol,
                "ipopt.constr_viol_tol": o.constr_viol_tol,
                "ipopt.max_iter": o.max_iter,
                "ipopt.hessian_approximation": o.hessian,
                **o.extra,
            }
            self._nlp = ca.nlpsol("ocp_ipopt", "ipopt", {"x": w, "p": P, "f": calc["cost"], "g": ca.vertcat(*g)}, opts)
        self.xs: list[np.ndarray] = []
        self.us: list[np.ndarray] = []
        self.cost, self.iter, self.status, self.stats = float("nan"), 0, None, {}

    def _stagewise_fatrop(self, difference: ca.Function) -> ca.Function:
        """The same NLP ordered stage by stage — w = (x₀, u₀, x₁, …, x_T) with the control boxes as
        variable bounds, per stage the dynamics ``x_{t+1} ⊖ f(x_t, u_t) = 0`` then its other constraints
        (at stage 0 the initial state first) — in the layout fatrop expects, its structure given."""
        p, o = self.problem, self.options
        X = [ca.MX.sym(f"x{t}", p.nx) for t in range(p.T + 1)]
        U = [ca.MX.sym(f"u{t}", m.nu) for t, m in enumerate(p.running_models)]
        P = ca.MX.sym("P", p.nx + p.ps.size)
        off = p.nx + p._p_offset
        w, g, lbg, ubg, eq, cost = [], [], [], [], [], 0
        for t, m in enumerate(p.running_models):
            w += [X[t], U[t]]
            pt = P[int(off[t]) : int(off[t + 1])]
            xnext, c = m.calc_fn(X[t], U[t], pt)
            cost = cost + c
            g.append(difference(xnext, X[t + 1]))
            lbg.append(np.zeros(p.ndx)), ubg.append(np.zeros(p.ndx)), eq.append(np.ones(p.ndx, bool))
            if t == 0:
                g.append(difference(P[: p.nx], X[0]))
                lbg.append(np.zeros(p.ndx)), ubg.append(np.zeros(p.ndx)), eq.append(np.ones(p.ndx, bool))
            if m.ng:
                g.append(m.constraint_fn(X[t], U[t], pt))
                lbg.append(m.g_lb), ubg.append(m.g_ub), eq.append(m.g_lb == m.g_ub)
        w.append(X[p.T])
        term = p.terminal_model
        pT = P[int(off[p.T]) :]
        cost = cost + term.calc_fn(X[p.T], ca.DM.zeros(term.nu), pT)[1]
        if term.ng:
            g.append(term.constraint_fn(X[p.T], ca.DM.zeros(term.nu), pT))
            lbg.append(term.g_lb), ubg.append(term.g_ub), eq.append(term.g_lb == term.g_ub)
        inf = np.full(p.nx, np.inf)
        lbx = np.concatenate([np.concatenate([-inf, m.u_lb]) for m in p.running_models] + [-inf])
        ubx = np.concatenate([np.concatenate([inf, m.u_ub]) for m in p.running_models] + [inf])
        self._fatrop_bounds = (np.concatenate(lbg), np.concatenate(ubg), lbx, ubx)
        # the structure given, not detected: fatrop's detection splits a stage whose path constraints do not
        # involve its controls (state bounds, an obstacle) into two and then refuses the problem
        ng = [(p.ndx if t == 0 else 0) + m.ng for t, m in enumerate(p.running_models)] + [term.ng]
        structure = {"structure_detection": "manual", "N": p.T, "nx": [p.nx] * (p.T + 1),
                     "nu": [m.nu for m in p.running_models] + [0], "ng": ng}
        opts = {**structure, "expand": True, "print_time": False, "equality": np.concatenate(eq).tolist(),
                "fatrop.print_level": o.print_level, "fatrop.tol": o.tol, "fatrop.max_iter": o.max_iter, **o.extra}
        return ca.nlpsol("ocp_fatrop", "fatrop", {"x": ca.vertcat(*w), "p": P, "f": cost, "g": ca.vertcat(*g)}, opts)

    def _parameters(self) -> np.ndarray:
        """The NLP's parameter vector: the problem's current ``x0`` and node parameters."""
        return np.concatenate([self.problem.x0, self.problem.ps])

    @staticmethod
    def _pack(X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Stacked ``(nx, T+1)`` states and ``(nu, T)`` controls as the IPOPT layout ``w = (vec X, vec U)``."""
        return np.concatenate([X.ravel(order="F"), U.ravel(order="F")])

    def constraint_violation(self, xs: np.ndarray, us: np.ndarray) -> float:
        """Largest violation of the defects, control bounds and path constraints at ``(xs, us)``."""
        w = self._pack(*self.problem.stack(xs, us))
        gv = np.asarray(self._g_fn(w, self._parameters())).ravel()
        viol = np.concatenate([self._lbg - gv, gv - self._ubg, self._lbw - w, w - self._ubw])
        return float(max(0.0, np.max(viol))) if viol.size else 0.0

    def parameter_jacobian(self, xs_init=None, us_init=None, directions=None) -> tuple[np.ndarray, np.ndarray]:
        """CasADi's parametric sensitivities of this NLP's solution (``nlpsol`` differentiated: the implicit
        function theorem on IPOPT's KKT system at the solution it finds from the warm start): ``dxs (T+1, nx, n)``
        and ``dus (T, nu, n)`` with respect to the NLP's parameters ``P = (x0, ps)`` (``x0`` first, then the
        problem's stacked node parameters), or along the columns of ``directions`` (``(len(P), n)``: forward
        sensitivities, one KKT solve each) — in coordinates. An independent reference for
        :class:`~crocas.ocp.sensitivities.Sensitivities` (IPOPT only). The active set is the bounds and inequality
        constraints the solution touches (to 1e-8, relative; CasADi alone would take every one with a non-zero
        multiplier, and IPOPT's never are exactly zero). Raises ValueError if IPOPT does not converge, and where the
        KKT matrix is singular: states with a unit-norm constraint the NLP leaves free (quaternions), per-node
        control sizes (the padding)."""
        sol, P = self._parametric_solution(xs_init, us_init)
        p = self.problem
        if directions is None:
            J = ca.jacobian(sol["x"], P)
        else:
            D = np.asarray(directions, dtype=float)
            if D.ndim != 2 or D.shape[0] != P.size1() or not np.all(np.isfinite(D)):
                raise ValueError(f"directions: expected finite values of shape ({P.size1()}, n) (x0 and the problem's "
                                 f"parameters, one column per direction), got shape {D.shape}")
            J = ca.jtimes(sol["x"], P, ca.DM(D))
        J = self._evaluate_sensitivity(ca.Function("ipopt_parameter_jacobian", [P], [J]))
        n = p.nx * (p.T + 1)
        return J[:n].reshape(p.T + 1, p.nx, -1), J[n:].reshape(p.T, p.nu, -1)

    def parameter_gradient(self, dxs, dus, xs_init=None, us_init=None) -> np.ndarray:
        """``dL/dP`` (len(P),) of the loss ``L = Σ dxs·xs + Σ dus·us`` of this NLP's solution by CasADi's reverse
        (adjoint) parametric sensitivity of ``nlpsol``: the reference for
        :meth:`~crocas.ocp.sensitivities.Sensitivities.gradient`."""
        p = self.problem
        try:
            X, U = p.stack(dxs, dus)
        except ValueError as e:
            raise ValueError(f"dxs, dus: {e}") from None
        sol, P = self._parametric_solution(xs_init, us_init)
        g = ca.jtimes(sol["x"], P, ca.DM(self._pack(X, U)), True)
        return self._evaluate_sensitivity(ca.Function("ipopt_parameter_gradient", [P], [g])).ravel()

    def _parametric_solution(self, xs_init, us_init):
        if self.options.solver != "ipopt":
            raise ValueError(f"solver: parametric sensitivities need solver='ipopt', got {self.options.solver!r}")
        p = self.problem
        if not p.uniform_nu:
            raise ValueError(f"problem: per-node control sizes {sorted(set(p.nus))}: the padding variables (fixed at 0, in "
                             "no cost) make IPOPT's KKT matrix singular, so CasADi's sensitivities do not exist here")
        X0, U0 = p.stack(np.tile(p.x0, (p.T + 1, 1)) if xs_init is None else xs_init,
                         np.zeros((p.T, p.nu)) if us_init is None else us_init)
        # solved numerically first (its status is only readable so); then differentiated from that solution with the
        # bounds it does not touch removed: CasADi takes every bound with a non-zero multiplier as active, and
        # IPOPT's multipliers never are exactly zero
        first = self._nlp(x0=np.clip(self._pack(X0, U0), self._lbw, self._ubw), p=self._parameters(),
                          lbx=self._lbw, ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
        stats = self._nlp.stats()
        if not stats.get("success"):
            raise ValueError(f"IPOPT ended {stats.get('return_status')!r}: a point that is not a solution has no "
                             "parametric sensitivities")
        w, g = np.asarray(first["x"]).ravel(), np.asarray(first["g"]).ravel()
        near = lambda v, b: np.abs(v - b) <= 1e-8 * np.maximum(1.0, np.abs(b))  # noqa: E731
        equal = self._lbg == self._ubg
        bounds = {"lbx": np.where(near(w, self._lbw), self._lbw, -np.inf), "ubx": np.where(near(w, self._ubw), self._ubw, np.inf),
                  "lbg": np.where(equal | near(g, self._lbg), self._lbg, -np.inf),
                  "ubg": np.where(equal | near(g, self._ubg), self._ubg, np.inf)}
        P = ca.MX.sym("P", p.nx + p.ps.size)
        return self._nlp(x0=w, p=P, **bounds), P

    def _evaluate_sensitivity(self, fn: ca.Function) -> np.ndarray:
        """``fn(P)`` at the problem's parameters (a singular KKT matrix: a ValueError)."""
        try:
            out = np.asarray(fn(self._parameters()))
        except RuntimeError as e:
            raise ValueError(f"CasADi's parametric sensitivities failed ({str(e).splitlines()[-1]}): IPOPT's KKT matrix is "
                             "singular at this solution (or IPOPT failed)") from e
        return out

    def solve(
        self, xs_init: Sequence[np.ndarray] | np.ndarray | None = None, us_init: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> SolveResult:
        """Solve from the warm start (defaults: ``x0`` at every node, zero controls)."""
        p = self.problem
        P = self._parameters()
        xs0 = np.tile(p.x0, (p.T + 1, 1)) if xs_init is None else xs_init
        us0 = np.zeros((p.T, p.nu)) if us_init is None else us_init
        X0, U0 = p.stack(xs0, us0)
        for name, arr in (("xs_init", X0), ("us_init", U0)):
            if not np.all(np.isfinite(arr)):
                bad = sorted({int(j) for j in np.nonzero(~np.isfinite(arr))[1]})
                raise ValueError(f"{name}: expected finite values, got NaN or inf entries at node(s) {bad[:10]}")
        n = p.nx * (p.T + 1)
        if self.options.solver == "fatrop":
            stages = [np.concatenate([X0[:, t], np.clip(U0[: m.nu, t], m.u_lb, m.u_ub)]) for t, m in enumerate(p.running_models)]
            lbg, ubg, lbx, ubx = self._fatrop_bounds
            sol = self._nlp(x0=np.concatenate(stages + [X0[:, p.T]]), p=P, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx)
            z = np.asarray(sol["x"]).ravel()
            xs, us, i = np.zeros((p.T + 1, p.nx)), np.zeros((p.T, p.nu)), 0
            for t, m in enumerate(p.running_models):   # stage t: (x_t, u_t) of its own sizes
                xs[t], us[t, : m.nu] = z[i : i + p.nx], z[i + p.nx : i + p.nx + m.nu]
                i += p.nx + m.nu
            xs[p.T] = z[i:]
            w = self._pack(xs.T, us.T)
        else:
            w0 = np.clip(self._pack(X0, U0), self._lbw, self._ubw)
            sol = self._nlp(x0=w0, p=P, lbx=self._lbw, ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
            w = np.asarray(sol["x"]).ravel()
            xs = w[:n].reshape(p.T + 1, p.nx)
            us = w[n:].reshape(p.T, p.nu)
        self.stats = self._nlp.stats()
        self.xs = list(xs)
        self.cost, self.iter = float(sol["f"]), int(self.stats.get("iter_count", 0))
        if self.options.solver == "fatrop":
            message = str(self.stats.get("unified_return_status", "unknown"))
            self.status = SolverStatus.CONVERGED if self.stats.get("success") else SolverStatus.FAILED
        else:
            message = str(self.stats.get("return_status", "unknown"))
            self.status = _STATUS.get(message, SolverStatus.FAILED)
        if self.status is SolverStatus.CONVERGED and not np.all(np.isfinite(w)):
            self.status = SolverStatus.NON_FINITE
        iterations = self.stats.get("iterations", {})
        stop = float(iterations["inf_du"][-1]) if iterations and iterations.get("inf_du") else float("nan")
        us = p.controls(us.T)
        self.us = list(us)
        return SolveResult(
            status=self.status, iterations=self.iter, cost=self.cost, stop=stop, xs=xs, us=us,
            is_feasible=self.status is SolverStatus.CONVERGED, message=message,
            constraint_violation=self.constraint_violation(xs, us),
        )
