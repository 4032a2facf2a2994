"""Tutorial 1 — a first optimal control problem.

A damped pendulum swings up: declare its dynamics as CasADi expressions, a running cost (a state target, a
control cost and a barrier on the torque) and a terminal cost, discretise with RK4, and solve with FDDP. Then
change the target and the initial state at run time: nothing is rebuilt or recompiled.

Run:  python docs/tutorials/t01_first_ocp.py [--T 150]
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np

from crocas import ocp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--T", type=int, default=150, help="horizon (running nodes of 20 ms)")
    args = parser.parse_args(argv)

    # 1. Continuous dynamics ẋ = f(x, u) of x = (θ, θ̇), written with CasADi symbols. ``ocp.Dynamics`` knows the
    #    state (a plain vector here) and the control size from the symbols.
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    dyn = ocp.Dynamics(x, u, ca.vertcat(x[1], u[0] - 0.1 * x[1] - 9.81 * ca.sin(x[0])))

    # 2. Costs are named, weighted, activated residuals (Crocoddyl's CostModelSum). ``StateResidual`` is
    #    x ⊖ x*; its target becomes the run-time parameter "x.xref" (named after the item).
    target = ocp.StateResidual(dyn.state, [np.pi, 0.0])
    running = ocp.Costs().add("x", target, 1e-2).add("u", ocp.ControlResidual(1), 1e-2)
    running.add("u_lim", ocp.ControlResidual(1), 10.0, ocp.QuadraticBarrier([-5.0], [5.0]))   # soft |u| ≤ 5
    terminal = ocp.Costs().add("x", target, 100.0)

    # 3. Discrete nodes: RK4 steps of 20 ms; dt = 0 makes the terminal model (its cost only).
    model = ocp.IntegratedActionModel(dyn, running, dt=0.02, integrator="rk4")
    final = ocp.IntegratedActionModel(dyn, terminal, dt=0.0)
    problem = ocp.ShootingProblem(np.zeros(2), [model] * args.T, final)

    # 4. FDDP (Crocoddyl's semantics). The first solver of a model compiles its kernels to C, once (cached).
    solver = ocp.SolverFDDP(problem, callbacks=[ocp.CallbackVerbose()])
    first = solver.solve(maxiter=300)
    print(f"swing-up: {first.status.name}, cost {first.cost:.4f}, final state {np.round(first.xs[-1], 3)}")

    # 5. Run-time parameters: a new target and a new x0 reach the compiled kernels as data.
    problem.set_parameter("x.xref", [0.9 * np.pi, 0.0])
    problem.x0 = [0.3, 0.0]
    second = solver.solve(maxiter=300)
    print(f"new target: {second.status.name}, final state {np.round(second.xs[-1], 3)}")
    return {"first": first, "second": second}


if __name__ == "__main__":
    main()
