"""Watch multibody motions in the browser: meshcat through Pinocchio's MeshcatVisualizer."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
import time
from typing import Sequence

import numpy as np

from .robot import Robot


class Viewer:
    """A meshcat scene showing ``robot``; the server listens on 127.0.0.1 only.

    >>> viewer = Viewer(robot)          # doctest: +SKIP
    >>> print(viewer.url)               # open it in a browser
    >>> viewer.play(result.xs, dt=0.03)
    >>> viewer.close()
    """

    def __init__(self, robot: Robot, timeout: float = 20.0):
        import meshcat
        from pinocchio.visualize import MeshcatVisualizer

        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        if robot.visual_model is None:
            raise ValueError(f"robot: {robot.name!r} has no visual model (meshes) to show")
        self.robot = robot
        self._proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "crocas.models.meshcat_server"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        )
        urls = {}
        deadline = time.monotonic() + timeout
        while len(urls) < 2:
            line = self._proc.stdout.readline().strip()
            if "=" in line:
                key, value = line.split("=", 1)
                urls[key] = value
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise RuntimeError(f"the meshcat server did not start: {self._proc.stderr.read()[-2000:]}")
        self.zmq_url, self.url = urls["zmq_url"], urls["web_url"]
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
            self.meshcat = meshcat.Visualizer(zmq_url=self.zmq_url)
        self._viz = MeshcatVisualizer(robot.model, robot.collision_model, robot.visual_model)
        self._viz.initViewer(viewer=self.meshcat, open=False)
        self._viz.loadViewerModel(rootNodeName=robot.name)
        self.display(robot.q0)

    def display(self, q: np.ndarray) -> None:
        """Show configuration ``q`` (nq,)."""
        self._viz.display(np.asarray(q, dtype=float)[: self.robot.nq])

    def play(self, xs: Sequence[np.ndarray] | np.ndarray, dt: float, speed: float = 1.0) -> None:
        """Animate the states ``xs`` (their first nq entries) at ``speed`` × real time."""
        for x in np.asarray(xs, dtype=float):
            t0 = time.perf_counter()
            self.display(x)
            time.sleep(max(0.0, dt / speed - (time.perf_counter() - t0)))

    def close(self) -> None:
        """Stop the server."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        for stream in (self._proc.stdout, self._proc.stderr):
            if stream:
                stream.close()

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
