"""The backward passes of the three backends on random data: the hand-written C (``ocp/backend/compiled``,
what solvers use by default), the CasADi fold (``ocp/backend/interpreted/riccati.py``) and the NumPy reference
(``ocp/backend/reference``) — every output to round-off, and the same failures."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from crocas.ocp.backend import BACKWARD_OUTPUTS, DERIVATIVES
from crocas.ocp.backend import protocol
from crocas.ocp.backend.compiled import box as compiled_box
from crocas.ocp.backend.compiled import riccati as compiled_riccati
from crocas.ocp.backend.interpreted import riccati as interpreted_riccati
from crocas.ocp.backend.reference.box import box_riccati
from crocas.ocp.backend.reference.riccati import riccati as reference_riccati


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
    return compiled_riccati.backward_external(problem), interpreted_riccati.backward_function(problem)


def reference(args: dict) -> tuple[bool, dict]:
    """The NumPy reference pass on the same data (outputs as arrays)."""
    T, ndx, nu = args["fs"].shape[1] - 1, args["fs"].shape[0], args["Lu"].shape[0]
    out = protocol.backward_arrays(T, ndx, nu)
    deriv = {k: np.asfortranarray(np.asarray(args[k], dtype=float).reshape(out_shape))
             for k, out_shape in ((k, protocol.derivative_arrays(T, ndx, nu)[k].shape) for k in DERIVATIVES)}
    ok = reference_riccati(deriv, np.asfortranarray(args["fs"]), args["preg"], bool(args["infeas"]), out)
    return ok, out


@pytest.mark.parametrize("T,ndx,nu", [(1, 1, 1), (7, 4, 2), (12, 14, 7), (5, 6, 0), (9, 37, 12)])
@pytest.mark.parametrize("infeas", [0.0, 1.0])
def test_c_backward_pass_equals_the_casadi_fold(T, ndx, nu, infeas):
    rng = np.random.default_rng(T * 100 + ndx * 10 + nu)
    c, ref = both(T, ndx, nu)
    args = random_inputs(T, ndx, nu, rng)
    args["infeas"] = infeas
    a, b = c.call(args), ref.call(args)
    ok, r = reference(args)
    assert float(a["ok"]) == float(b["ok"]) == 1.0 and ok
    for key in BACKWARD_OUTPUTS:
        x, y, z = np.asarray(a[key]), np.asarray(b[key]), r[key]
        assert x.shape == y.shape == z.shape, key
        tol = 1e-11 * max(1.0, np.abs(z).max(initial=0.0))
        np.testing.assert_allclose(x, z, rtol=1e-11, atol=tol, err_msg=f"compiled {key}")
        np.testing.assert_allclose(y, z, rtol=1e-11, atol=tol, err_msg=f"interpreted {key}")


def test_c_backward_pass_with_controls_that_do_not_move_the_state():
    """Zero columns of Fu (an inverse-dynamics node's contact forces: the C leaves them out of its products with Fu)
    at some nodes, all columns zero at one, none at others: every output equals the fold's and the NumPy pass's."""
    rng = np.random.default_rng(7)
    T, ndx, nu = 6, 9, 5
    c, ref = both(T, ndx, nu)
    args = random_inputs(T, ndx, nu, rng)
    Fu = args["Fu"]
    Fu[:, [1, 3, 4]] = 0.0                   # node 0: controls 1, 3, 4 act on nothing
    Fu[:, nu : 2 * nu] = 0.0                 # node 1: no control acts on the state
    Fu[:, 3 * nu + 2] = 0.0                  # node 3: one control
    Fu[:, 4 * nu : 4 * nu + 4] = 0.0         # node 4: all but the last
    a, b = c.call(args), ref.call(args)
    ok, r = reference(args)
    assert float(a["ok"]) == float(b["ok"]) == 1.0 and ok
    for key in BACKWARD_OUTPUTS:
        tol = 1e-11 * max(1.0, np.abs(r[key]).max(initial=0.0))
        np.testing.assert_allclose(np.asarray(a[key]), r[key], rtol=1e-11, atol=tol, err_msg=f"compiled {key}")
        np.testing.assert_allclose(np.asarray(b[key]), r[key], rtol=1e-11, atol=tol, err_msg=f"interpreted {key}")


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
        assert not reference(args)[0]


def test_box_pass_of_the_three_backends_on_the_panda():
    """The box-constrained pass (box QP per limited node) of each backend on the same iterate: the Panda with
    a torque limit at gravity compensation and along the first iterations of a solve."""
    from crocas import models, ocp

    robot = models.load("panda", locked=list(models.PANDA_LOCKED))
    lim = np.array([87.0, 8.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    p = models.reaching_problem(robot, "panda_hand_tcp", [0.4, 0.2, 0.5], T=30, armature=models.PANDA_ARMATURE,
                                weights={"u_grav": 0.1}, u_bounds=(-lim, lim))
    xs, us = models.gravity_compensation(p)
    solvers = {b: ocp.SolverBoxFDDP(p, backend=b) for b in ("compiled", "interpreted", "reference")}
    lead = solvers["compiled"]
    for maxiter in (0, 1, 3, 6):
        lead.solve(xs, us, maxiter=maxiter, is_feasible=True)
        outs = {}
        for name, s in solvers.items():   # every backend from the lead's iterate and box-QP warm start
            s.set_candidate(lead.backend.workspace.xs.T, lead.backend.workspace.us.T, is_feasible=True)
            s.backend.workspace.k_prev[:, :] = lead.backend.workspace.k_prev
            s.preg = 1e-6
            assert s.calc_diff() and s.backend.backward("box", s.preg, False)
            outs[name] = {k: np.asarray(v) for k, v in s.backend.workspace.back.items()}
        for name in ("compiled", "interpreted"):
            for key in BACKWARD_OUTPUTS:
                ref = outs["reference"][key]
                np.testing.assert_allclose(outs[name][key], ref, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ref).max()),
                                           err_msg=f"{name} {key}")


def degenerate_box(T, nu, rng):
    """Controls and bounds where many limits are active: 40 % of the entries sit exactly on their
    upper bound (no room above), the rest have up to 60 units of room on each side."""
    us = rng.normal(size=(nu, T))
    room_lb, room_ub = rng.uniform(0.0, 60.0, (nu, T)), rng.uniform(0.0, 60.0, (nu, T))
    room_ub[rng.random((nu, T)) < 0.4] = 0.0
    return us, us - room_lb, us + room_ub


@pytest.mark.parametrize("boxqp", ["active_set", "crocoddyl"])
def test_c_box_backward_pass_equals_the_numpy_one_on_degenerate_boxes(boxqp):
    """Both box-QP variants in C against the NumPy pass (``box.py`` + ``boxqp.py``), node by node, on
    random data whose controls sit on their bounds at many nodes — where Crocoddyl's BoxQP and the
    projected Newton differ, so the variant the C code runs is the one asked for."""
    rng = np.random.default_rng(7)
    T, ndx, nu = 30, 8, 6
    f_c = compiled_box.box_backward_external(SimpleNamespace(T=T, ndx=ndx, nu=nu), boxqp)
    differs = 0
    for trial in range(6):
        data = random_inputs(T, ndx, nu, rng)
        # Quu ≈ Luu with eigenvalues over five decades and large gradients pushing against the bounds:
        # the QPs on which Crocoddyl's BoxQP cycles (a few per cent of them)
        Q = [np.linalg.qr(rng.normal(size=(nu, nu)))[0] for _ in range(T)]
        data["Luu"] = np.hstack([q @ np.diag(10.0 ** rng.uniform(-1, 4, nu)) @ q.T for q in Q])
        data["Fu"] *= 0.01
        data["Lu"] *= 100.0
        us, lb, ub = degenerate_box(T, nu, rng)
        k_prev = np.zeros((T, nu))
        limited = (rng.random(T) < 0.8).astype(float)
        c_out = f_c.call({**{k: data[k] for k in DERIVATIVES}, "preg": 1e-6, "us": us, "u_lb": lb,
                          "u_ub": ub, "limited": limited.reshape(1, T), "k_prev": k_prev.T})
        deriv = {k: np.asfortranarray(np.asarray(data[k], dtype=float).reshape(protocol.derivative_arrays(T, ndx, nu)[k].shape))
                 for k in DERIVATIVES}

        def numpy_pass(which):
            out = protocol.backward_arrays(T, ndx, nu)
            ok = box_riccati(deriv, np.asfortranarray(us), np.asfortranarray(lb), np.asfortranarray(ub), limited.astype(bool),
                             np.asfortranarray(k_prev.T.copy()), 1e-6, which, out)
            return ok, out

        ok, ref_out = numpy_pass(boxqp)
        assert float(c_out["ok"]) == 1.0 and ok
        for key in BACKWARD_OUTPUTS:
            ref = np.asarray(ref_out[key])
            np.testing.assert_allclose(np.asarray(c_out[key]), ref, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ref).max()),
                                       err_msg=f"{boxqp} {key}")
        other = "crocoddyl" if boxqp == "active_set" else "active_set"
        ok, other_out = numpy_pass(other)
        assert ok
        differs += not np.allclose(other_out["k"], ref_out["k"], rtol=1e-6, atol=1e-6)
    assert differs >= 2, "the data never separates the two box-QP variants: the test would not notice a swap"


def test_one_compiled_library_serves_every_horizon(tmp_path, monkeypatch):
    """The C passes are compiled per (ndx, nu) only: Functions for different T loaded from the same
    library, and evaluated interleaved, each equal the CasADi fold of its own T; no second gcc run."""
    monkeypatch.setenv("CROCAS_CODEGEN_CACHE", str(tmp_path))
    ndx, nu = 5, 2
    loaded = {T: compiled_riccati.backward_external(SimpleNamespace(T=T, ndx=ndx, nu=nu)) for T in (3, 40, 1, 17)}
    assert len(list(tmp_path.glob("ddp_backward_*.so"))) == 1
    rng = np.random.default_rng(3)
    for T in (40, 3, 17, 1, 40):
        args = random_inputs(T, ndx, nu, rng)
        a, b = loaded[T].call(args), interpreted_riccati.backward_function(SimpleNamespace(T=T, ndx=ndx, nu=nu)).call(args)
        assert a["Vxx"].shape == (ndx, (T + 1) * ndx)
        for key in BACKWARD_OUTPUTS:
            y = np.asarray(b[key])
            np.testing.assert_allclose(np.asarray(a[key]), y, rtol=1e-11, atol=1e-11 * max(1.0, np.abs(y).max(initial=0.0)), err_msg=key)


@pytest.mark.parametrize("infeas", [0.0, 1.0])
def test_c_backward_pass_equals_the_fold_for_a_non_symmetric_cost_hessian(infeas):
    """A node Lxx that is not symmetric (e.g. hand-given Hessian blocks): the C pass, which computes
    the symmetric products on one triangle, still gives the fold's Qxx and its symmetrised Vxx."""
    rng = np.random.default_rng(11)
    T, ndx, nu = 6, 5, 2
    c, ref = both(T, ndx, nu)
    args = random_inputs(T, ndx, nu, rng)
    args["Lxx"] = args["Lxx"] + 0.3 * rng.normal(size=args["Lxx"].shape)
    args["infeas"] = infeas
    a, b = c.call(args), ref.call(args)
    assert float(a["ok"]) == float(b["ok"]) == 1.0
    for key in BACKWARD_OUTPUTS:
        y = np.asarray(b[key])
        np.testing.assert_allclose(np.asarray(a[key]), y, rtol=1e-11, atol=1e-11 * max(1.0, np.abs(y).max(initial=0.0)), err_msg=key)
