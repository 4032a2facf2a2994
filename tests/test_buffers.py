"""In-place evaluation (ocp/backend/buffers.py) against CasADi's own ``Function.call``."""

import casadi as ca
import numpy as np
import pytest

from crocas import models, ocp
from crocas.ocp.backend.buffers import BufferedFunction


def example_function():
    x, y, s = ca.SX.sym("x", 3, 4), ca.SX.sym("y", 4), ca.SX.sym("s")
    return ca.Function("f", [x, y, s], [ca.mtimes(x, y) * s, ca.sin(x).T, ca.sumsqr(x) + s], ["x", "y", "s"], ["a", "b", "c"])


def test_in_place_evaluation_equals_call_with_bound_and_owned_inputs_and_two_output_sets():
    f = example_function()
    ev = BufferedFunction(f)
    rng = np.random.default_rng(0)
    first = second = None
    for trial in range(3):
        X, Y, s = rng.normal(size=(3, 4)), rng.normal(size=4), rng.normal()
        ref = f.call({"x": X, "y": Y, "s": s})
        ev.bind("x", np.asfortranarray(X))
        ev.inputs["y"][:, 0] = Y
        ev.inputs["s"][0, 0] = s
        into = None if trial == 0 else (second if trial == 2 else ev.allocate_outputs())
        out = ev.call(into=into)
        for k in ("a", "b", "c"):
            assert out[k].shape == ref[k].shape
            np.testing.assert_array_equal(out[k], np.asarray(ref[k]))
        if trial == 0:
            first = {k: v.copy() for k, v in out.items()}
            first_arrays = out
        elif trial == 1:
            second = out
            # the first set was not written by the second call
            for k in first:
                np.testing.assert_array_equal(first_arrays[k], first[k])


def test_binding_refuses_arrays_casadi_would_misread():
    ev = BufferedFunction(example_function())
    with pytest.raises(ValueError, match="x: expected a column-major contiguous float64 array"):
        ev.bind("x", np.zeros((3, 4)))          # row-major: CasADi would read it transposed
    with pytest.raises(ValueError, match="x: expected a column-major"):
        ev.bind("x", np.zeros((3, 4), dtype=np.float32, order="F"))
    with pytest.raises(ValueError, match=r"x: expected an array of shape \(3, 4\), got \(4, 3\)"):
        ev.bind("x", np.zeros((4, 3), order="F"))
    with pytest.raises(ValueError, match=r"x: expected a column-major"):
        ev.bind("x", np.zeros((3, 8), order="F")[:, ::2])   # strided view
    ev.bind("y", np.ones(4))   # a flat vector for a column input is fine
    assert ev.call()["a"].shape == (3, 1)
    outputs = ev.allocate_outputs()
    with pytest.raises(ValueError, match=r"b: expected a column-major contiguous float64 array of shape \(4, 3\)"):
        ev.bind_outputs({**outputs, "b": np.zeros((4, 3))})   # row-major
    X = np.asfortranarray(np.random.default_rng(3).normal(size=(3, 4)))
    ev.bind("x", X)
    big = np.zeros((4, 10), order="F")
    ev.bind_outputs({**outputs, "b": big[:, 2:5]})   # a column block of a larger array: written in place
    ev.call()
    np.testing.assert_array_equal(big[:, 2:5], np.sin(X).T)
    assert not big[:, :2].any() and not big[:, 5:].any()


def test_fixed_inputs_equal_the_wrapped_function_and_unknown_names_are_refused():
    """``BufferedFunction(fn, fixed)`` (how the compiled backend evaluates its size-generic libraries, no copies)
    gives what the Function of ``with_fixed_inputs`` (an MX wrapper) gives, on the compiled backward pass."""
    from types import SimpleNamespace

    from crocas.ocp.backend.compiled.riccati import backward_external

    T, ndx, nu = 7, 5, 3
    shape = SimpleNamespace(T=T, ndx=ndx, nu=nu)
    wrapped, (raw, fixed) = backward_external(shape), backward_external(shape, raw=True)
    assert fixed == {"T": T} and "T" in raw.name_in() and "T" not in wrapped.name_in()
    rng = np.random.default_rng(5)
    args = {}
    for name in wrapped.name_in():
        r, c = wrapped.sparsity_in(name).shape
        args[name] = rng.normal(size=(r, c)) * 0.1
    Fx = np.hstack([np.eye(ndx) + 0.1 * rng.normal(size=(ndx, ndx)) for _ in range(T)])
    spd = lambda n, k: np.hstack([np.eye(n) * 2.0 for _ in range(k)])  # noqa: E731
    args.update(Fx=Fx, Lxx=spd(ndx, T), Luu=spd(nu, T), Lxx_T=spd(ndx, 1), preg=np.array([[1e-6]]), infeas=np.array([[1.0]]))
    ref = wrapped.call(args)
    ev = BufferedFunction(raw, fixed)
    for name, a in args.items():
        ev.inputs[name][...] = a
    out = ev.call()
    assert out["ok"].item() == 1.0
    for name in wrapped.name_out():
        np.testing.assert_array_equal(out[name], np.asarray(ref[name]))
    with pytest.raises(ValueError, match=r"fixed: expected input names of f .*got 'n'"):
        BufferedFunction(example_function(), {"n": 3})


def test_sparse_outputs_are_refused_by_name():
    x = ca.SX.sym("x", 2)
    f = ca.Function("g", [x], [ca.diag(x)], ["x"], ["D"])
    with pytest.raises(ValueError, match="sparse output 'D'"):
        BufferedFunction(f)


@pytest.mark.parametrize("codegen", [False, True])
def test_a_failed_backward_pass_keeps_the_previous_gains(codegen):
    """``backward_pass`` returning False leaves K, k, Vx, Vxx of the last successful pass (the
    pass writes into a second set of arrays; a negative regularisation makes every Quu indefinite)."""
    rng = np.random.default_rng(1)
    d = models.random_lqr(4, 2, rng)
    problem = ocp.ShootingProblem(rng.standard_normal(4), [models.lqr(d)] * 12, models.lqr(d, terminal=True))
    solver = ocp.SolverFDDP(problem, codegen=codegen)
    solver.solve(maxiter=1)
    solver.calc_diff()
    assert solver.backward_pass()
    before = {k: [a.copy() for a in getattr(solver, k)] for k in ("K", "k", "Vx", "Vxx", "Quu")}
    solver.preg = -1e6
    assert not solver.backward_pass()
    for k, arrays in before.items():
        for a, b in zip(getattr(solver, k), arrays):
            np.testing.assert_array_equal(a, b, err_msg=k)
    solver.preg = 1e-3   # and the next successful pass replaces them
    assert solver.backward_pass()
    assert not np.array_equal(solver.Vxx[-1], before["Vxx"][-1])


def test_output_sets_in_any_order_with_rebound_inputs_equal_direct_calls():
    """Random sequences of input rebinds, in-place input writes, new, reused and partly reused output sets (more
    than ``MAX_SETS``), input arrays bound again after others (a solver's alternating buffers, some rewritten in
    place meanwhile): every call's outputs equal ``fn``'s own, and no other output set is written."""
    f = example_function()
    ev = BufferedFunction(f)
    rng = np.random.default_rng(7)
    sets = [ev.outputs]
    pool = [np.asfortranarray(rng.normal(size=(3, 4))) for _ in range(3)]
    for step in range(400):
        op = rng.integers(5)
        if op == 0:
            ev.bind("x", np.asfortranarray(rng.normal(size=(3, 4))))
        elif op == 4:
            a = pool[rng.integers(len(pool))]
            if rng.random() < 0.5:
                a[...] = rng.normal(size=(3, 4))
            ev.bind("x", a)
        elif op == 1:
            ev.inputs["y"][:, 0] = rng.normal(size=4)
            ev.inputs["s"][0, 0] = rng.normal()
        elif op == 2 and len(sets) < 2 * BufferedFunction.MAX_SETS:
            sets.append(ev.allocate_outputs() if rng.random() < 0.7 else {**sets[rng.integers(len(sets))], "c": np.zeros((1, 1), order="F")})
        into = sets[rng.integers(len(sets))]
        before = [{k: v.copy() for k, v in s.items()} for s in sets]
        out = ev.call(into=into)
        assert out is into
        ref = f.call({"x": ev._bound["x"], "y": ev._bound["y"], "s": ev._bound["s"]})
        for k in ("a", "b", "c"):
            np.testing.assert_array_equal(out[k], np.asarray(ref[k]), err_msg=f"step {step} {k}")
        for s, b in zip(sets, before):   # arrays not in the set just written are unchanged
            for k, v in s.items():
                if not any(v is into[n] for n in into):
                    np.testing.assert_array_equal(v, b[k], err_msg=f"step {step}: another set's {k} was written")
