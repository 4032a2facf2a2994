"""learned_terminal (∂PVP): export vs autograd, adapters, Sobolev training, the loop, resume, errors."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import torch
from torch import nn

from crocas import learned_terminal as lt
from crocas import models, ocp


def _random_value_net(nx: int, seed: int = 0, **kw) -> lt.ResidualValueNet:
    torch.manual_seed(seed)
    net = lt.ResidualValueNet(nx, **kw)
    X = torch.randn(50, nx, dtype=torch.float64) * 2 + 1
    net.fit_normalisation(X, (X**2).sum(1) * 5)
    return net


def _fd_gradient(f, x, h=1e-6):
    return np.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(x.size)])


def test_casadi_export_matches_torch_autograd_and_finite_differences():
    net = _random_value_net(3, hidden=(16, 16, 16))
    state = ocp.StateVector(3)
    gn, tt = lt.GaussNewtonTerminal(net, state), lt.TorchTerminal(net, state)
    rng = np.random.default_rng(1)
    for x in rng.normal(size=(5, 3)):
        d1, d2 = gn.calc_diff(x), tt.calc_diff(x)
        with torch.no_grad():
            v = float(net(torch.as_tensor(x)[None])[0])
            R = net.residual(torch.as_tensor(x)[None])[0].numpy()
        J = torch.autograd.functional.jacobian(lambda z: net.residual(z[None])[0], torch.as_tensor(x)).numpy()
        assert d1.cost == pytest.approx(v, rel=1e-12) and d2.cost == pytest.approx(v, rel=1e-12)
        np.testing.assert_allclose(d1.Lx, 2 * J.T @ R, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(d1.Lxx, 2 * J.T @ J, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(d2.Lx, d1.Lx, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(d2.Lxx, d1.Lxx, rtol=1e-10, atol=1e-12)
        fd = _fd_gradient(lambda z: gn.calc(z)[1], x)
        np.testing.assert_allclose(d1.Lx, fd, rtol=1e-6, atol=1e-6 * max(1.0, abs(v)))


@pytest.mark.parametrize("layer", [nn.Tanh(), nn.ReLU(), nn.ELU(alpha=0.7), nn.Softplus(beta=2.0), nn.Sigmoid(),
                                   nn.LeakyReLU(0.1), nn.Identity()])
def test_every_supported_layer_exports_exactly(layer):
    torch.manual_seed(3)
    seq = nn.Sequential(nn.Linear(4, 8), layer, nn.Sequential(nn.Linear(8, 5), nn.Tanh()), nn.Linear(5, 2)).double()
    f = lt.to_function(seq, 4)
    X = torch.randn(20, 4, dtype=torch.float64) * 3
    with torch.no_grad():
        ref = seq(X).numpy()
    got = np.asarray(f.map(20)(X.numpy().T)).T
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_trajectory_net_export_matches_forward():
    torch.manual_seed(0)
    net = lt.TrajectoryNet(3, horizon=4, out_dim=2, hidden=(8,) * 6)
    net.fit_normalisation(torch.randn(10, 3, dtype=torch.float64), torch.randn(10, 4, 2, dtype=torch.float64) * 4)
    x = torch.randn(3, dtype=torch.float64)
    with torch.no_grad():
        ref = net(x).numpy().ravel()
    np.testing.assert_allclose(np.asarray(lt.to_function(net, 3)(x.numpy())).ravel(), ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("parametric", [False, True])
def test_matrix_terminal_functions_equal_the_scalar_model(parametric):
    """GaussNewtonTerminal evaluates the network as MX matrix products (compact C); every output of
    its calc_fn/diff_fn equals the scalar SX action model built from the same residual, on a
    manifold state (kinova, nx = 15, ndx = 12: Lx, Lxx in the tangent space)."""
    import casadi as ca

    from crocas.learned_terminal.export import residual_expression
    from crocas.ocp.actions.protocol import DIFF_OUTPUTS

    robot = models.load("kinova")
    state = models.StateMultibody(robot)
    net = _random_value_net(state.nx, seed=3, hidden=(16, 16))
    term = lt.GaussNewtonTerminal(net, state, weight=2.5, parametric=parametric)
    x, u = ca.SX.sym("x", state.nx), ca.SX.sym("u", 0)
    params: dict = {}
    R = residual_expression(net, x, params if parametric else None, prefix="learned_terminal.")
    scalar = ocp.ActionModel(x, u, next_state=x, residual=np.sqrt(5.0) * R, state=state)
    assert [q.name for q in scalar.parameters] == [q.name for q in term.parameters]
    assert term.diff_fn.is_a("MXFunction") and term.diff_fn.n_instructions() < 0.05 * scalar.diff_fn.n_instructions()
    dx, xx = ca.SX.sym("dx", state.ndx), ca.SX.sym("x", state.nx)
    integrate = ca.Function("integrate", [xx, dx], [state.integrate(xx, dx)])
    rng = np.random.default_rng(0)
    for _ in range(3):   # whole turns of the continuous joints, arbitrary velocities
        xr = np.asarray(integrate(state.zero(), rng.uniform(-np.pi, np.pi, state.ndx))).ravel()
        a = term.diff_fn(xr, [], term.p_default)
        b = scalar.diff_fn(xr, [], scalar.p_default)
        for name, va, vb in zip(DIFF_OUTPUTS, a, b):
            assert va.shape == vb.shape, name
            np.testing.assert_allclose(np.asarray(va), np.asarray(vb), rtol=1e-12, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(np.asarray(term.calc_fn(xr, [], term.p_default)[1]), np.asarray(b[1]), rtol=1e-12)


def test_both_adapters_give_the_same_ddp_iterates():
    net = _random_value_net(3, seed=2, hidden=(16, 16, 16))
    state = ocp.StateVector(3)
    run = models.unicycle()
    results = []
    for term in (lt.GaussNewtonTerminal(net, state), lt.TorchTerminal(net, state)):
        solver = ocp.SolverFDDP(ocp.ShootingProblem([1.0, -0.5, 0.3], [run] * 15, term))
        log = ocp.CallbackLogger()
        solver.callbacks.append(log)
        results.append((solver.solve(maxiter=50), log))
    (r1, l1), (r2, l2) = results
    assert r1.iterations == r2.iterations and r1.iterations > 1
    np.testing.assert_allclose(r1.xs, r2.xs, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(r1.us, r2.us, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(l1.costs, l2.costs, rtol=1e-10)


def test_codegen_is_refused_for_callback_models():
    net = _random_value_net(3)
    problem = ocp.ShootingProblem([1.0, 0, 0], [models.unicycle()] * 5, lt.TorchTerminal(net, ocp.StateVector(3)))
    with pytest.raises(ValueError, match="codegen"):
        ocp.SolverDDP(problem, codegen=True)


def test_sobolev_training_recovers_a_known_quadratic_value():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 3))
    P = A @ A.T + np.eye(3)
    X = rng.uniform(-2, 2, size=(400, 3))
    V, dV = np.einsum("ni,ij,nj->n", X, P, X), 2 * X @ P
    net = lt.ResidualValueNet(3, hidden=(32, 32, 32))
    report = lt.sobolev_fit(net, X, V, dV, lt.TrainOptions(epochs=3000, lr=3e-3, patience=300, seed=0))
    assert report.val_loss and report.best_val < 1e-2
    Xt = rng.uniform(-1.8, 1.8, size=(200, 3))
    v, g = net.value_and_gradient(torch.as_tensor(Xt))
    Vt, dVt = np.einsum("ni,ij,nj->n", Xt, P, Xt), 2 * Xt @ P
    rel_v = np.linalg.norm(v.detach().numpy() - Vt) / np.linalg.norm(Vt)
    rel_g = np.linalg.norm(g.detach().numpy() - dVt) / np.linalg.norm(dVt)
    assert rel_v < 0.03 and rel_g < 0.06, (rel_v, rel_g)
    # the gradient term matters: value-only training on the same budget fits the gradient worse
    net0 = lt.ResidualValueNet(3, hidden=(32, 32, 32))
    lt.sobolev_fit(net0, X, V, dV, lt.TrainOptions(epochs=3000, lr=3e-3, patience=300, seed=0, gradient_weight=0.0))
    g0 = net0.value_and_gradient(torch.as_tensor(Xt))[1].detach().numpy()
    assert np.linalg.norm(g0 - dVt) / np.linalg.norm(dVt) > rel_g


SMALL = dict(samples_per_iter=120, n_validation=24, workers=2, progress=False,
             value_net={"hidden": (32, 32, 32)}, state_net={"hidden": (32,) * 6}, control_net={"hidden": (32,) * 6},
             value_training=lt.TrainOptions(epochs=1500, lr=3e-3, patience=200),
             trajectory_training=lt.TrainOptions(epochs=200, patience=50, lr=3e-3))


#: a one-iteration loop that only has to produce files and networks, not good ones
TINY = {**SMALL, "samples_per_iter": 20, "workers": 1,
        "value_training": lt.TrainOptions(epochs=5), "trajectory_training": lt.TrainOptions(epochs=5)}


def test_two_dpvp_iterations_reduce_the_value_error_and_resume_exactly(tmp_path):
    task = lt.unicycle_task(horizon=3)
    loop = task.loop(tmp_path / "a", **SMALL)
    X = loop.validation_x0
    V_long = task.reference_values(X, 1000)
    loop.run(1)
    err1 = np.mean(np.abs(loop.value(X) - V_long)) / np.mean(V_long)
    V1_short = task.reference_values(X, 3)
    history = loop.run(2)
    err2 = np.mean(np.abs(loop.value(X) - V_long)) / np.mean(V_long)
    assert [h["iteration"] for h in history] == [1, 2]
    assert history[0]["bellman_residual"] is None and history[1]["bellman_residual"] > 0
    # iteration 1 learns V_T (T = 3), iteration 2 approaches V_2T: closer to V_1000
    assert np.mean(np.abs(loop.value(X) - V1_short)) > 0 and err2 < 0.7 * err1, (err1, err2)

    # interrupted after iteration 1 (fresh object = new process), and once more after iteration 2's
    # OCPs were solved but before its training: both resume to the same networks and history
    b = task.loop(tmp_path / "b", **SMALL)
    b.run(1)
    del b
    c = task.loop(tmp_path / "b", **SMALL)
    assert c.iteration == 1
    c._data(2)  # solve iteration 2 and checkpoint its dataset, then "crash"
    del c
    d = task.loop(tmp_path / "b", **SMALL)
    d.run(2)
    for key in loop.value_net.state_dict():
        torch.testing.assert_close(d.value_net.state_dict()[key], loop.value_net.state_dict()[key], rtol=0, atol=0)
    assert [{k: v for k, v in h.items() if not k.endswith("_time")} for h in d.history] == \
        [{k: v for k, v in h.items() if not k.endswith("_time")} for h in history]
    xs, us = d.warm_start(X[0])
    assert len(xs) == 4 and len(us) == 3 and np.allclose(xs[0], X[0])
    # checkpoints are plain weights-only files
    ck = torch.load(tmp_path / "b" / "iter_002.pt", weights_only=True)
    assert ck["format"] == lt.FORMAT and ck["version"] == lt.VERSION


def test_checkpoint_of_another_task_or_version_is_refused(tmp_path):
    task = lt.unicycle_task(horizon=3)
    opts = TINY
    loop = task.loop(tmp_path, **opts)
    loop.run(1)
    with pytest.raises(ValueError, match="task"):
        lt.DPVP(task.make_problem, task.sample_x0, 3, 20, tmp_path, task_name="other", progress=False)
    ck = torch.load(tmp_path / "iter_001.pt", weights_only=True)
    ck["version"] = lt.VERSION + 1
    torch.save(ck, tmp_path / "iter_001.pt")
    with pytest.raises(ValueError, match="version"):
        task.loop(tmp_path, **opts)


def test_bad_input_is_refused():
    state = ocp.StateVector(3)
    with pytest.raises(ValueError, match="nx = 3"):
        lt.GaussNewtonTerminal(lt.ResidualValueNet(4), state)
    with pytest.raises(ValueError, match="nx = 3"):
        lt.TorchTerminal(nn.Sequential(nn.Linear(5, 2)), state)
    bad = lt.ResidualValueNet(3)
    with torch.no_grad():
        bad.body[0].weight[0, 0] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        lt.GaussNewtonTerminal(bad, state)
    with pytest.raises(ValueError, match="cannot export layer"):
        lt.GaussNewtonTerminal(nn.Sequential(nn.Linear(3, 3), nn.GELU()), state)

    class Blowup(nn.Module):
        def forward(self, x):
            return torch.log(x[:, :1] - 10.0)  # NaN for x < 10

    tt = lt.TorchTerminal(nn.Sequential(nn.Linear(3, 3), Blowup()), state)
    with pytest.raises(ValueError, match="non-finite residual"):
        tt.calc(np.zeros(3))
    with pytest.raises(ValueError, match="X"):
        lt.sobolev_fit(lt.ResidualValueNet(3), np.zeros((10, 2)), np.zeros(10), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="V"):
        lt.sobolev_fit(lt.ResidualValueNet(3), np.zeros((10, 3)), np.full(10, np.nan), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="epochs"):
        lt.TrainOptions(epochs=0)
    with pytest.raises(ValueError, match="nx = 3"):
        lt.ResidualValueNet(3)(torch.zeros(2, 4, dtype=torch.float64))
    task = lt.unicycle_task(horizon=3)
    with pytest.raises(ValueError, match="sample_x0"):
        lt.DPVP(task.make_problem, lambda rng, n: np.zeros((n, 2)), 3, 10, "/tmp/unused-dpvp", progress=False)
    with pytest.raises(ValueError, match="horizon"):
        lt.DPVP(task.make_problem, task.sample_x0, 5, 10, "/tmp/unused-dpvp", progress=False)


def test_non_finite_warm_start_prediction_is_refused(tmp_path):
    task = lt.unicycle_task(horizon=3)
    opts = TINY
    loop = task.loop(tmp_path, **opts)
    loop.run(1)
    with torch.no_grad():
        loop.control_net.y_scale.fill_(float("inf"))
    with pytest.raises(ValueError, match="non-finite"):
        loop.warm_start(np.zeros(3))


@pytest.mark.parametrize("make", [lt.pendulum_task, lt.cartpole_task])
def test_classical_tasks_run_an_iteration_and_use_the_learned_terminal(tmp_path, make):
    task = make(horizon=10)
    loop = task.loop(tmp_path, **{**TINY, "samples_per_iter": 12})
    history = loop.run(1)
    assert history[0]["failed"] == 0
    x0 = task.sample_x0(np.random.default_rng(5), 1)[0]
    res = ocp.SolverFDDP(task.make_problem(x0, loop.terminal())).solve(*loop.warm_start(x0), maxiter=300)
    assert res.converged and np.isfinite(res.cost)
    # the solution is one of the OCP with the learned terminal: its cost includes V(x_T)
    problem = task.make_problem(x0, loop.terminal())
    assert problem.calc(res.xs, res.us) == pytest.approx(res.cost, rel=1e-10)
    assert loop.value(res.xs[-1:])[0] == pytest.approx(problem.terminal_model.calc(res.xs[-1])[1], rel=1e-9)


def test_resuming_with_another_task_definition_is_refused_naming_what_differs(tmp_path):
    """Same task name and folder, another dt, seed or sample count: refused, and the message says
    which part of the definition differs (it used to resume silently)."""
    lt.pendulum_task(horizon=3).loop(tmp_path, **TINY).run(1)
    with pytest.raises(lt.CheckpointMismatch, match=r"dt: \[0\.05\] \(this loop: \[0\.04\]\)") as info:
        lt.pendulum_task(horizon=3, dt=0.04).loop(tmp_path, **TINY)
    assert "models:" in str(info.value)
    with pytest.raises(lt.CheckpointMismatch, match=r"seed: 0 \(this loop: 1\)"):
        lt.pendulum_task(horizon=3).loop(tmp_path, **{**TINY, "seed": 1})
    with pytest.raises(lt.CheckpointMismatch, match=r"samples_per_iter: 20 \(this loop: 21\)"):
        lt.pendulum_task(horizon=3).loop(tmp_path, **{**TINY, "samples_per_iter": 21})
    with pytest.raises(lt.CheckpointMismatch, match=r"value_net:"):
        lt.pendulum_task(horizon=3).loop(tmp_path, **{**TINY, "value_net": {"hidden": (8, 8, 8)}})
    assert lt.pendulum_task(horizon=3).loop(tmp_path, **TINY).iteration == 1      # the same definition resumes


@pytest.mark.parametrize("where", ["terminal", "trajectory"])
def test_augmentation_starts_from_the_states_the_previous_ocps_reached(tmp_path, where):
    """``augment=0.25``: from iteration 2 on, a quarter of the starts are states of iteration 1's solutions (their
    final states, or states at nodes 1..T), the rest the sampler's draws as without augmentation; the fingerprint
    records it (resuming without it is refused), a resumed run draws the same starts, the history counts them."""
    task = lt.pendulum_task(horizon=3)
    loop = task.loop(tmp_path / "aug", **TINY, augment=0.25, augment_from=where)
    loop.run(2)
    d1 = torch.load(tmp_path / "aug" / "data_001.pt", weights_only=True)["data"]
    d2 = torch.load(tmp_path / "aug" / "data_002.pt", weights_only=True)["data"]
    plain = lt.pendulum_task(horizon=3).loop(tmp_path / "plain", **TINY)
    np.testing.assert_array_equal(d2["x0"][:15].numpy(), plain._starts(2)[:15])    # 20 - round(0.25 * 20) draws
    assert not np.isin(d2["x0"][15:].numpy(), plain._starts(2)).all()
    reached = d1["xs"][d1["ok"].bool()].numpy()
    pool = reached[:, -1] if where == "terminal" else reached[:, 1:].reshape(-1, reached.shape[-1])
    for x in d2["x0"][15:].numpy():
        assert np.any(np.all(pool == x, axis=1)), "an augmented start is not a reached state"
    np.testing.assert_array_equal(d1["x0"].numpy(), plain._starts(1))            # iteration 1: no augmentation
    assert [h["augmented"] for h in loop.history] == [0, 5]
    np.testing.assert_array_equal(task.loop(tmp_path / "aug", **TINY, augment=0.25, augment_from=where)._starts(2),
                                  d2["x0"].numpy())
    with pytest.raises(lt.CheckpointMismatch, match="augment"):
        task.loop(tmp_path / "aug", **TINY)
    for bad in (1.0, -0.1, True, "half"):
        with pytest.raises(ValueError, match="augment: expected"):
            task.loop(tmp_path / "bad", **TINY, augment=bad)
    with pytest.raises(ValueError, match="augment_from: expected 'terminal' or 'trajectory'"):
        task.loop(tmp_path / "bad", **TINY, augment=0.1, augment_from="nodes")


def test_long_horizon_targets_at_the_augmented_starts_are_the_values_they_stand_for(tmp_path):
    """``augment_targets="long"``: iteration 2's augmented starts get the cost and ``Vx[0]`` of the 2·T-node OCP without
    terminal — checked against FDDP solves of the task's own long problem (the cost) and central differences of those
    optimal costs in x0 (the gradient, by the envelope theorem); their trajectory data are that solution's first T
    nodes; the other starts keep the Bellman targets; the fingerprint records the option."""
    task = lt.pendulum_task(horizon=3)
    opts = {**TINY, "augment": 0.25, "solver_options": {"th_stop": 1e-14}}
    loop = task.loop(tmp_path / "long", **opts, augment_targets="long")
    loop.run(2)
    bellman = task.loop(tmp_path / "bellman", **opts)
    bellman.run(2)
    d2 = torch.load(tmp_path / "long" / "data_002.pt", weights_only=True)["data"]
    b2 = torch.load(tmp_path / "bellman" / "data_002.pt", weights_only=True)["data"]
    assert bool(d2["ok"].all())
    np.testing.assert_array_equal(d2["x0"].numpy(), b2["x0"].numpy())        # the same starts
    np.testing.assert_allclose(d2["cost"][:15].numpy(), b2["cost"][:15].numpy(), rtol=1e-10)   # Bellman targets there
    solver = ocp.SolverFDDP(task.reference_problem(d2["x0"][0].numpy(), 6, lt.zero_terminal(task.default_terminal.state)),
                            th_stop=1e-14)

    def V(x):
        solver.problem.x0 = x
        res = solver.solve(maxiter=500)
        assert res.status == ocp.SolverStatus.CONVERGED
        return res

    for i in range(15, 20):
        x = d2["x0"][i].numpy()
        res = V(x)
        assert abs(float(d2["cost"][i]) - res.cost) <= 1e-9 * abs(res.cost)
        np.testing.assert_allclose(d2["Vx0"][i].numpy(), _fd_gradient(lambda y: V(y).cost, x), rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(d2["xs"][i].numpy(), np.asarray(res.xs)[:4], atol=1e-8)
        np.testing.assert_allclose(d2["us"][i].numpy(), np.asarray(res.us)[:3], atol=1e-8)
        assert abs(float(d2["cost"][i]) - float(b2["cost"][i])) > 1e-6 * abs(res.cost)   # not the Bellman target
    assert [h["long_targets"] for h in loop.history] == [0, 5]
    with pytest.raises(lt.CheckpointMismatch, match="long targets"):
        task.loop(tmp_path / "long", **opts)
    with pytest.raises(ValueError, match="augment_targets: expected 'bellman'"):
        task.loop(tmp_path / "bad", **TINY, augment=0.1, augment_targets="exact")
    with pytest.raises(ValueError, match="augment_targets: 'long' .* needs augment > 0, got augment=0"):
        task.loop(tmp_path / "bad", **TINY, augment_targets="long")
    with pytest.raises(ValueError, match=r"augment: expected a fraction that leaves at least one of the 2 starts"):
        task.loop(tmp_path / "bad", **{**TINY, "samples_per_iter": 2}, augment=0.75)


def test_refinement_rounds_fit_the_value_where_its_own_ocps_end(tmp_path, monkeypatch):
    """``refine=1``: after fitting V¹, the OCPs with V¹ itself as terminal from the iteration's starts are solved (their
    final states checked against OCPs solved here with the network the loop without refinement trains — the same
    seed and data give the same network), the long-horizon targets there are V(x_T, T) (FDDP on the task's own
    problem), V¹ is refitted and is closer to them than before; a resumed run reloads the round and trains the same
    network; the fingerprint records the option."""
    task = lt.pendulum_task(horizon=3)
    opts = {**TINY, "value_training": lt.TrainOptions(epochs=300, lr=3e-3, patience=100), "solver_options": {"th_stop": 1e-14}}
    plain = task.loop(tmp_path / "plain", **opts)
    plain.run(1)
    loop = task.loop(tmp_path / "refine", **opts, refine=1)
    loop.run(1)
    rd = torch.load(tmp_path / "refine" / "refine_001_1.pt", weights_only=True)["data"]
    d1 = torch.load(tmp_path / "refine" / "data_001.pt", weights_only=True)["data"]
    assert bool(rd["ok"].all()) and len(rd["x0"]) == 20
    short = ocp.SolverFDDP(task.make_problem(d1["x0"][0].numpy(), lt.GaussNewtonTerminal(plain.value_net, task.default_terminal.state)),
                           th_stop=1e-14)
    long = ocp.SolverFDDP(task.reference_problem(d1["x0"][0].numpy(), 3, lt.zero_terminal(task.default_terminal.state)), th_stop=1e-14)
    xT, V_ref = [], []
    for x0 in d1["x0"].numpy():
        short.problem.x0 = x0
        xT.append(np.asarray(short.solve(maxiter=200).xs[-1]))
        long.problem.x0 = xT[-1]
        V_ref.append(long.solve(maxiter=200).cost)
    np.testing.assert_allclose(rd["x0"].numpy(), np.array(xT), atol=1e-7)
    np.testing.assert_allclose(rd["cost"].numpy(), V_ref, rtol=1e-8)
    np.testing.assert_allclose(rd["V_hat"].numpy(), plain.value(np.array(xT)), rtol=1e-6, atol=1e-9)
    before, after = np.abs(rd["V_hat"].numpy() - V_ref), np.abs(loop.value(rd["x0"].numpy()) - V_ref)
    assert after.mean() < before.mean(), (after.mean(), before.mean())
    assert loop.history[0]["refinement_ratios"] == [pytest.approx(float(np.median(rd["V_hat"].numpy() / np.array(V_ref))))]
    assert loop.history[0]["refinement_failed"] == [0]
    weights = {k: v.clone() for k, v in loop.value_net.state_dict().items()}
    loop_module = importlib.import_module("crocas.learned_terminal.loop")
    solves = []

    def counted(*args, **kwargs):
        solves.append(args[2][0][0] if args[2] else None)
        return run_tasks(*args, **kwargs)

    run_tasks = loop_module.run_tasks
    monkeypatch.setattr(loop_module, "run_tasks", counted)
    for tamper in (False, True):    # resumed: the round is reloaded — unless made by other weights, then solved again
        if tamper:
            saved = torch.load(tmp_path / "refine" / "refine_001_1.pt", weights_only=True)
            torch.save({**saved, "weights": "another network"}, tmp_path / "refine" / "refine_001_1.pt")
        (tmp_path / "refine" / "iter_001.pt").unlink()
        solves.clear()
        again = task.loop(tmp_path / "refine", **opts, refine=1)
        again.run(1)
        assert len(solves) == (2 if tamper else 0), solves   # the OCPs with V¹, then the long-horizon targets
        for key, value in again.value_net.state_dict().items():
            torch.testing.assert_close(value, weights[key], rtol=0, atol=0)
    with pytest.raises(lt.CheckpointMismatch, match="refine"):
        task.loop(tmp_path / "refine", **opts)
    with pytest.raises(ValueError, match="refine"):
        task.loop(tmp_path / "bad", **TINY, refine=-1)


def test_damaged_latest_iteration_falls_back_to_the_previous_one(tmp_path):
    task = lt.pendulum_task(horizon=3)
    loop = task.loop(tmp_path, **TINY)
    loop.run(2)
    reference = {k: v.clone() for k, v in loop.value_net.state_dict().items()}
    data = (tmp_path / "iter_002.pt").read_bytes()
    (tmp_path / "iter_002.pt").write_bytes(data[: len(data) // 2])              # truncated
    with pytest.warns(RuntimeWarning, match=r"iter_002\.pt: cannot be read.*falling back to iteration 1"):
        again = task.loop(tmp_path, **TINY)
    assert again.iteration == 1 and (tmp_path / "iter_002.pt.damaged").exists()
    again.run(2)                                                                  # redoes iteration 2 from data_002
    for key, value in again.value_net.state_dict().items():
        torch.testing.assert_close(value, reference[key], rtol=0, atol=0)


def test_unreadable_checkpoint_is_a_clear_error(tmp_path):
    from crocas.learned_terminal import checkpoint

    path = tmp_path / "iter_001.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(lt.DamagedCheckpoint, match=r"iter_001\.pt: cannot be read"):
        checkpoint.load(path, checkpoint.header("t", 1, 1, 1))


def test_dpvp_swaps_the_value_weights_into_one_solver(tmp_path, monkeypatch):
    """From iteration 2 on the learned terminal is parametric: iteration 3 solves its OCPs with the
    solver built at iteration 2 (no CasADi Function built, nothing compiled — the weights are data),
    and its results equal solves on a freshly built, non-parametric terminal with the same network."""
    import casadi as ca

    task = lt.unicycle_task(horizon=3)
    loop = task.loop(tmp_path, **{**SMALL, "workers": 1, "samples_per_iter": 40})
    loop.run(2)
    solver = loop._learned[1]
    built = []
    original = ca.Function.__init__
    monkeypatch.setattr(ca.Function, "__init__", lambda f, *a, **k: (built.append(1), original(f, *a, **k))[1])
    data = loop._data(3)
    monkeypatch.undo()
    assert not built and loop._learned[1] is solver
    x0s = data["x0"].numpy()[:5]
    XS, US = loop._predict(x0s)
    for i, x0 in enumerate(x0s):
        fresh = type(solver)(task.make_problem(x0, lt.GaussNewtonTerminal(loop.value_net, loop.state)), options=loop.solver_options)
        res = fresh.solve(list(XS[i]), list(US[i]), maxiter=loop.maxiter)
        assert res.cost == pytest.approx(float(data["cost"][i]), rel=1e-10)
        np.testing.assert_allclose(res.xs, data["xs"][i].numpy(), rtol=0, atol=1e-10)
    other = _random_value_net(3, seed=5, hidden=(32, 32))
    with pytest.raises(ValueError, match="expected the architecture this terminal was built from|entries"):
        loop._learned[0].load_weights(solver.problem, other)


def test_mpc_with_the_learned_value_beats_the_same_horizon_without_it(tmp_path):
    """The receding-horizon use of the learned value (paper App. A.3): unicycle, horizon 3, closed loop
    for 40 steps from held-out starts with one DDP solve per step; the closed-loop cost (running costs
    along the executed trajectory) with the learned terminal is below the one without terminal cost."""
    task = lt.unicycle_task(horizon=3)
    loop = task.loop(tmp_path, **SMALL)
    loop.run(2)
    run = task.running(1)[0]
    costs = {True: [], False: []}
    for x0 in loop.validation_x0[:6]:
        for learned in (True, False):
            mpc = loop.mpc(x0, maxiter=10, learned_terminal=learned)
            x, total = x0.copy(), 0.0
            for _ in range(40):
                u = mpc.step(x)
                x, c = run.calc(x, u)
                total += c
            costs[learned].append(total)
            assert mpc.problem.terminal_model.nu == 0 and len(mpc.results) == 40
    learned, plain = np.array(costs[True]), np.array(costs[False])
    assert np.median(learned) < np.median(plain), (learned, plain)
    assert np.mean(learned < plain) >= 0.5
    with pytest.raises(ValueError, match="x0: expected a vector of size 3"):
        loop.mpc(np.zeros(2))


def test_reference_values_survive_a_diverging_warm_start_rollout():
    """On unstable dynamics (x' = 10³x + u) the zero-control rollout overflows: the warm start falls
    back to x0 repeated (FDDP closes the gaps) and the value is the LQ optimum, the same as FDDP from
    another infeasible start."""
    import casadi as ca

    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    run = ocp.ActionModel(x, u, next_state=1e3 * x + u, residual=ca.vertcat(x, u))
    state = run.state
    task = lt.DPVPTask("unstable", 3, lambda T: [run] * T, lt.zero_terminal(state), lambda rng, n: rng.normal(size=(n, 1)))
    problem = task.reference_problem(np.array([1.0]), 200)
    (xs, us), = task.reference_warm_starts(problem)
    assert np.all(np.isfinite(xs)) and np.allclose(xs, 1.0) and not np.all(np.isfinite(problem.rollout(us)))
    V = task.reference_values(np.array([[1.0]]), 200)[0]
    res = ocp.SolverFDDP(problem).solve([np.zeros(1)] * 201, [np.zeros(1)] * 200, maxiter=100)
    assert res.status == ocp.SolverStatus.CONVERGED and V == pytest.approx(res.cost, rel=1e-9)
