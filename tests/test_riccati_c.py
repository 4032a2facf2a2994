"""The hand-written C backward pass (``ocp/solvers/riccati_c.py``, what ``codegen=True`` solvers use)
against the CasADi fold it replaces, on random data: every output to round-off, and the same failures."""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from crocas.ocp.solvers import kernels, riccati_c


def random_inputs(T, ndx, nu, rng, scale=1.0):
    def spd(n):
        A = rng.normal(size=(n, n))
        return A @ A.T / max(n, 1) + 0.1 * np.eye(n)
    Fx = np.hstack([np.eye(ndx) + 0.1 * rng.normal(size=(ndx, ndx)) for _ in range(T)])
    Fu = rng.normal(size=(ndx, T * nu))
    Lxx = np.hstack([spd(ndx) for _ in range(T)])
    Luu = np.hstack([spd(nu) for _ in range(T)]) if nu else np.zeros((0, 0))
    Lxu = 0.1 * rng.normal(size=(ndx, T * nu))
    return dict(Fx=scale * Fx, Fu=Fu, Lx=rng.normal(size=(ndx, T)), Lu=rng.normal(size=(nu, T)), Lxx=Lxx, Lxu=Lxu,
                Luu=Luu, Lx_T=rng.normal(size=(ndx, 1)), Lxx_T=spd(ndx), fs=rng.normal(size=(ndx, T + 1)), preg=1e-6, infeas=1.0)


def both(T, ndx, nu):
    problem = SimpleNamespace(T=T, ndx=ndx, nu=nu)
    return riccati_c.backward_external(problem), kernels.backward_function(problem)


@pytest.mark.parametrize("T,ndx,nu", [(1, 1, 1), (7, 4, 2), (12, 14, 7), (5, 6, 0), (9, 37, 12)])
@pytest.mark.parametrize("infeas", [0.0, 1.0])
def test_c_backward_pass_equals_the_casadi_fold(T, ndx, nu, infeas):
    rng = np.random.default_rng(T * 100 + ndx * 10 + nu)
    c, ref = both(T, ndx, nu)
    args = random_inputs(T, ndx, nu, rng)
    args["infeas"] = infeas
    a, b = c.call(args), ref.call(args)
    assert float(a["ok"]) == float(b["ok"]) == 1.0
    for key in kernels.BACKWARD_OUTPUTS:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.shape == y.shape, key
        np.testing.assert_allclose(x, y, rtol=1e-11, atol=1e-11 * max(1.0, np.abs(y).max(initial=0.0)), err_msg=key)


def test_c_backward_pass_fails_where_the_fold_fails():
    rng = np.random.default_rng(1)
    T, ndx, nu = 6, 4, 2
    c, ref = both(T, ndx, nu)
    indefinite = random_inputs(T, ndx, nu, rng)
    indefinite["Luu"][:, 2 * nu : 3 * nu] = -50.0 * np.eye(nu)       # node 2: Quu not positive definite
    huge = random_inputs(T, ndx, nu, rng, scale=1e9)                   # V grows past BLOWUP
    nan = random_inputs(T, ndx, nu, rng)
    nan["Lx"][0, 3] = np.nan
    for args in (indefinite, huge, nan):
        assert float(c.call(args)["ok"]) == float(ref.call(args)["ok"]) == 0.0


def test_c_box_backward_pass_equals_the_numpy_one():
    """The box-constrained pass (box QP per limited node) in C against ``box.py``'s NumPy loop, on the
    Panda with a torque limit at gravity compensation and along the first iterations of a solve."""
    from crocas import models, ocp

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    lim = np.array([87.0, 8.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    p = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=30, armature=models.PANDA_ARMATURE,
                                weights={"u_grav": 0.1}, u_bounds=(-lim, lim))
    xs, us = models.gravity_compensation(p)
    compiled = ocp.SolverBoxFDDP(p, codegen=True)
    compared = 0
    for maxiter in (0, 1, 3, 6):
        compiled.solve(xs, us, maxiter=maxiter, is_feasible=True)
        compiled.calc_diff()
        k_prev = compiled._k_prev.copy()
        assert compiled._box_backward_pass()
        c_out = {k: np.asarray(v) for k, v in compiled._back.items()}
        f_box, compiled._f_box = compiled._f_box, None    # the NumPy pass on the same data
        compiled._k_prev = k_prev
        assert compiled._box_backward_pass()
        np_out = {k: np.asarray(v) for k, v in compiled._back.items()}
        compiled._f_box = f_box
        for key in kernels.BACKWARD_OUTPUTS:
            np.testing.assert_allclose(c_out[key], np_out[key], rtol=1e-9, atol=1e-9 * max(1.0, np.abs(np_out[key]).max()), err_msg=key)
        compared += 1
    assert compared == 4
