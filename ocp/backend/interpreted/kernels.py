r"""The interpreted backend's horizon Functions (CasADi, evaluated in CasADi's virtual machine).

- :func:`derivatives_function`: every node's derivatives (batched ``map`` per node group) plus the
  gaps ``fs₀ = x0 ⊖ xs₀``, ``fsₜ₊₁ = f(xsₜ, usₜ) ⊖ xsₜ₊₁`` and their ∞-norm;
- :func:`forward_function`: the (gap-closing) nonlinear rollout, :func:`~crocas.ocp.backend.steps.rollout_step`
  folded with ``mapaccum`` per node group, for one step length;
- the backward pass is :mod:`~crocas.ocp.backend.interpreted.riccati` (the Riccati step folded over the reversed horizon).

Like Crocoddyl's ``raiseIfNaN``, a pass fails when a value reaches ``BLOWUP`` (1e30), not only when it is
NaN or inf: an exploding rollout is a failed trial, never an accepted step.
"""

from __future__ import annotations

import casadi as ca

from ...validation import casadi_name
from ...problem import ShootingProblem
from ..protocol import BLOWUP, DERIVATIVES
from ..steps import all_below, all_finite, rollout_step, state_functions, terminal_step

def derivatives_function(problem: ShootingProblem, nthreads: int = 1) -> ca.Function:
    """``(xs, us, x0, ps) -> (cost, fs, ffeas, finite, *DERIVATIVES)``; ``ps`` are the stacked
    node parameters (see :class:`~crocas.ocp.ShootingProblem`); ``nthreads`` threads evaluate the
    nodes of each group. (Compiled, the same pass is :mod:`crocas.ocp.backend.compiled.derivatives`.)"""
    T = problem.T
    xs, us, ps = problem._symbols()
    x0 = ca.MX.sym("x0", problem.nx)
    d = (problem.diff_fn if nthreads == 1 else problem.diff_function(nthreads=nthreads))(xs=xs, us=us, ps=ps)
    _, difference = state_functions(problem.state)
    fs = ca.horzcat(difference(xs[:, 0], x0), difference.map(T)(xs[:, 1:], d["xnext"]))
    cost = ca.sum2(d["costs"]) + d["cost_T"]
    names = list(DERIVATIVES)
    derivs = [ca.densify(d[n]) for n in names]   # dense: the solvers evaluate into dense arrays
    finite = all_finite(cost, fs, *derivs)
    return ca.Function(
        "ddp_derivatives",
        [xs, us, x0, ps],
        [cost, fs, ca.mmax(ca.fabs(fs)), finite] + derivs,
        ["xs", "us", "x0", "ps"],
        ["cost", "fs", "ffeas", "finite"] + names,
    )


def forward_function(problem: ShootingProblem, clamp: bool = False) -> ca.Function:
    """The whole forward pass: ``(xs, us, K, k, fs, Vxx, x0, alpha, c, infeas, ps) ->
    (xs_try, us_try, cost, finite, dv)``, with ``dv = −Σ fsᵀ Vxx (xs ⊖ x̂)`` over all nodes."""
    T, nx, ndx, nu = problem.T, problem.nx, problem.ndx, problem.nu
    S = ca.MX.sym
    xs, us, ps = problem._symbols()
    K, k = S("K", nu, T * ndx), S("k", nu, T)
    fs, Vxx, x0 = S("fs", ndx, T + 1), S("Vxx", ndx, (T + 1) * ndx), S("x0", nx)
    alpha, c, infeas = S("alpha"), S("c"), S("infeas")
    integrate, difference = state_functions(problem.state)
    carry = x0
    xs_try, us_try, costs, dvs = [], [], [], []
    for g in problem.groups:
        a, b = g.start, g.stop
        fold = rollout_step(g.node, integrate, difference, clamp).mapaccum(casadi_name(g.node.name + "_fold"), g.size, 1)
        xn, xt, ut, ct, dv = fold(
            carry, xs[:, a:b], us[:, a:b], k[:, a:b], K[:, a * ndx : b * ndx], fs[:, a:b],
            Vxx[:, a * ndx : b * ndx], alpha, c, infeas, problem.group_parameters(ps, g),
        )
        carry = xn[:, -1]
        xs_try.append(xt)
        us_try.append(ut)
        costs.append(ct)
        dvs.append(dv)
    x_T, cost_T, dv_T = terminal_step(problem.terminal_model, integrate, difference)(
        carry, xs[:, T], fs[:, T], Vxx[:, T * ndx :], alpha, c, infeas, problem.terminal_parameters(ps))
    X, U = ca.horzcat(*xs_try, x_T), ca.horzcat(*us_try)
    cost = ca.sum2(ca.horzcat(*costs)) + cost_T
    dv = ca.sum2(ca.horzcat(*dvs)) + dv_T
    return ca.Function(
        "ddp_forward",
        [xs, us, K, k, fs, Vxx, x0, alpha, c, infeas, ps],
        [X, U, cost, all_below(BLOWUP, cost, X), dv],
        ["xs", "us", "K", "k", "fs", "Vxx", "x0", "alpha", "c", "infeas", "ps"],
        ["xs_try", "us_try", "cost", "finite", "dv"],
    )
