"""∂PVP executors: the process pool and Ray give the same dataset, also when a worker is killed."""

from __future__ import annotations

import os
import pickle
import signal

import numpy as np
import pytest
import torch

from crocas import learned_terminal as lt

#: two iterations of a small unicycle loop: iteration 2 runs with the learned terminal, whose
#: weights the Ray workers swap into the solver they rebuilt, and 4 of its starts over 2·T nodes without
#: terminal (the long-horizon targets: another problem the workers build)
LOOP = dict(samples_per_iter=16, n_validation=8, workers=2, progress=False, augment=0.25, augment_targets="long",
            value_net={"hidden": (16, 16)}, state_net={"hidden": (16, 16)}, control_net={"hidden": (16, 16)},
            value_training=lt.TrainOptions(epochs=30), trajectory_training=lt.TrainOptions(epochs=30))
KEYS = ("x0", "ok", "iterations", "cost", "Vx0", "xs", "us")


def _warm_start(marker=None, driver: int | None = None):
    """The unicycle's default warm start (x0 everywhere, zero controls); with a ``marker`` path, the
    first worker process (not the driver) calling it kills itself by its pid, once."""
    def warm_start(problem):
        if marker is not None and os.getpid() != driver and not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return [problem.x0.copy() for _ in range(problem.T + 1)], np.zeros((problem.T, problem.nu))
    return warm_start


def _run(folder, executor, warm_start) -> list[dict]:
    loop = lt.unicycle_task(horizon=3).loop(folder, executor=executor, default_warm_start=warm_start, **LOOP)
    loop.run(2)
    return [torch.load(folder / f"data_{n:03d}.pt", weights_only=True)["data"] for n in (1, 2)]


def _assert_same(a: list[dict], b: list[dict]) -> None:
    for da, db in zip(a, b):
        for key in KEYS:
            np.testing.assert_allclose(da[key].double().numpy(), db[key].double().numpy(), rtol=0, atol=1e-12, err_msg=key)


def test_ray_and_the_process_pool_give_the_same_dataset_even_when_a_worker_dies(tmp_path, monkeypatch):
    reference = _run(tmp_path / "pool", "process", _warm_start())
    assert all(bool(d["ok"].all()) for d in reference)
    # a Ray worker killed by its pid during iteration 1: Ray retries its task, the run completes
    marker = tmp_path / "killed_ray"
    pickled = []   # the problem recipe (make_problem and the warm start: the heavy part) is pickled once per run
    original = lt.executors.SolveJob.problem_recipe
    monkeypatch.setattr(lt.executors.SolveJob, "problem_recipe", lambda job: pickled.append(1) or original(job))
    ray_runs = _run(tmp_path / "ray", lt.RayExecutor(num_cpus=2, init_kwargs={"object_store_memory": 100 * 2**20}),
                    _warm_start(marker, os.getpid()))
    assert marker.exists() and len(pickled) == 1
    _assert_same(ray_runs, reference)
    # a pool worker killed the same way: the tasks not returned go to a fresh pool
    marker = tmp_path / "killed_pool"
    with pytest.warns(RuntimeWarning, match="worker process died"):
        pool_runs = _run(tmp_path / "pool_killed", "process", _warm_start(marker, os.getpid()))
    assert marker.exists()
    _assert_same(pool_runs, reference)
    import ray
    assert not ray.is_initialized()   # the cluster started for the run is shut down after it


def test_an_existing_ray_cluster_through_its_address(tmp_path):
    """RayExecutor(address=...) connects to a running cluster (started here with `ray start
    --block`), solves there, disconnects after the run and leaves the cluster up; once that cluster
    is gone, a local RayExecutor starts its own."""
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    import ray

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    ray_cli = Path(sys.executable).with_name("ray")
    head = subprocess.Popen([str(ray_cli), "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
                             "--include-dashboard=false", "--disable-usage-stats"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        address = f"127.0.0.1:{port}"
        for _ in range(240):   # the head is up when its GCS port accepts connections (<= 2 min)
            with socket.socket() as sock:
                if sock.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        loop = lt.unicycle_task(horizon=3).loop(tmp_path / "cluster", executor=lt.RayExecutor(address=address),
                                                default_warm_start=_warm_start(), **LOOP)
        loop.run(1)
        assert not ray.is_initialized() and head.poll() is None
        reference = lt.unicycle_task(horizon=3).loop(tmp_path / "pool", default_warm_start=_warm_start(), **LOOP)
        reference.run(1)
        load = lambda folder: [torch.load(folder / "data_001.pt", weights_only=True)["data"]]  # noqa: E731
        _assert_same(load(tmp_path / "cluster"), load(tmp_path / "pool"))
    finally:
        head.terminate()
        head.wait(timeout=60)
    # the dead cluster is still "the last one started" in Ray's temp dir: a local executor must start
    # its own instead of trying to connect to it
    with lt.RayExecutor(num_cpus=1):
        assert ray.is_initialized() and ray.cluster_resources().get("CPU") == 1
    assert not ray.is_initialized()


def test_ready_made_tasks_pickle_as_their_factory_call():
    """A Ray worker receives ``task.make_problem`` pickled: the call that built the task, not its graphs."""
    task = lt.cartpole_task(horizon=7, dt=0.02)
    blob = pickle.dumps(task.make_problem)
    assert len(blob) < 1000
    again = pickle.loads(blob)
    x0 = np.array([0.1, 0.2, 0.0, 0.0])
    a, b = task.make_problem(x0, None), again(x0, None)
    assert b.T == 7 and b.running_models[0].dt == 0.02
    us = [np.array([0.3])] * 7
    np.testing.assert_allclose(b.rollout(us), a.rollout(us), rtol=0, atol=0)


def test_bad_executor_arguments_are_refused(tmp_path):
    task = lt.unicycle_task(horizon=3)
    with pytest.raises(ValueError, match="executor: expected 'process', 'ray' or an Executor"):
        task.loop(tmp_path, executor="threads", **LOOP)
    with pytest.raises(ValueError, match="address: expected a Ray cluster address"):
        lt.RayExecutor(address=6379)
    with pytest.raises(ValueError, match="max_retries: expected an integer >= 0"):
        lt.RayExecutor(max_retries=-1)
    with pytest.raises(ValueError, match="workers: expected an integer >= 1"):
        task.loop(tmp_path, **{**LOOP, "workers": 0})
