"""Tutorial 8 — differentiating the solution: sensitivities, the adjoint gradient and a torch layer.

A converged solution of an OCP is a function of its run-time parameters and of ``x0``. At a strict local
minimum that function is differentiable, and its derivatives come from one linear-quadratic problem around the
solution (the implicit function theorem on the optimality conditions): ``solver.sensitivities()`` builds it
with exact second derivatives. Here, on the unicycle driven to a parametric goal:

1. ``S.jacobian("goal")`` — how every state and control of the solution moves with the goal, checked here
   against re-solving at a nudged goal;
2. ``S.gradient(dL/dxs, dL/dus)`` — the gradient of a loss of the trajectory with respect to every parameter
   and ``x0`` at once, for one Riccati pass;
3. ``OCPLayer`` — the same as a torch layer: here gradient descent through the solver finds the goal that makes
   the unicycle pass through a waypoint at mid-horizon.

The sensitivities are refused (``SensitivityError``) where they do not exist: a solve that did not converge, a
solution that is not a strict minimum, a control at a bound with a zero multiplier, a cost on a kink.

Run:  python docs/tutorials/t08_sensitivities.py
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np
import torch

from crocas import ocp
from crocas.learned_terminal import OCPLayer


def unicycle(T: int) -> ocp.ShootingProblem:
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    goal = ocp.Parameter("goal", 3, [1.0, 1.0, 0.0])                 # a run-time parameter
    xn = x + 0.1 * ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1])
    run = ocp.ActionModel(x, u, xn, cost=0.5 * ca.sumsqr(x - goal) + 0.05 * ca.sumsqr(u), name="t08_run")
    term = ocp.ActionModel(x, ca.SX.sym("u", 0), x, cost=50 * ca.sumsqr(x - goal), name="t08_term")
    return ocp.ShootingProblem([0.0, 0.0, 0.0], [run] * T, term)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--T", type=int, default=30)
    args = parser.parse_args(argv)
    problem = unicycle(args.T)

    # 1. forward sensitivities, against a re-solve
    solver = ocp.SolverFDDP(problem, th_stop=1e-18)        # solve tightly: sensitivities are those of an optimum
    solver.solve(maxiter=200)
    S = solver.sensitivities()
    J = S.jacobian("goal")                                  # J.xs (T+1, 3, 3), J.us (T, 2, 3)
    xs = np.asarray(solver.xs)
    h = 1e-4
    problem.set_parameter("goal", [1.0 + h, 1.0, 0.0])
    nudged = ocp.SolverFDDP(problem, th_stop=1e-18).solve(solver.xs, solver.us, maxiter=200)
    problem.set_parameter("goal", [1.0, 1.0, 0.0])
    predicted = xs + h * J.xs[:, :, 0]
    print(f"goal x + {h}: final state moves by {np.round(nudged.xs[-1] - xs[-1], 7)}, the sensitivity predicts "
          f"{np.round(predicted[-1] - xs[-1], 7)} (error {np.abs(nudged.xs - predicted).max():.1e})")

    # 2. the adjoint: d(mid-horizon distance to a waypoint)/d(everything), one backward pass
    waypoint, mid = np.array([0.3, 0.6]), args.T // 2
    dxs = np.zeros_like(xs)
    dxs[mid, :2] = 2 * (xs[mid, :2] - waypoint)
    grad = S.gradient(dxs, np.zeros((args.T, 2)))
    print(f"d|x_mid - waypoint|²/dgoal = {np.round(grad['goal'], 4)}, d/dx0 = {np.round(grad['x0'], 4)}")

    # 3. a torch layer: find the goal whose optimal path passes through the waypoint at mid-horizon
    layer = OCPLayer(problem, ["goal"])
    goal = torch.tensor([[1.0, 1.0, 0.0]], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([goal], lr=0.1)
    for it in range(120):
        opt.zero_grad()
        xs_t, _ = layer(goal)
        loss = ((xs_t[0, mid, :2] - torch.from_numpy(waypoint)) ** 2).sum()
        loss.backward()
        opt.step()
    miss = float(loss.detach()) ** 0.5
    print(f"after {it + 1} Adam steps through the solver: goal {np.round(goal.detach().numpy()[0], 4)}, "
          f"mid-horizon miss {miss:.2e} m")
    return {"error": float(np.abs(nudged.xs - predicted).max()), "grad": grad, "miss": miss,
            "goal": goal.detach().numpy()[0]}


if __name__ == "__main__":
    main()
