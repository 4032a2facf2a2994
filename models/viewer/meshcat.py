"""Watch motions in the browser: robots through Pinocchio's MeshcatVisualizer, the planar n-link
pendulum as meshcat cylinders. Both run crocas' loopback-only meshcat server."""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import subprocess
import sys
import time
import weakref
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from ...ocp.validation import positive
from ..multibody.robot import Robot


def _close_at_exit(ref: "weakref.ref[MeshcatScene]") -> None:
    scene = ref()
    if scene is not None:
        scene.close()


class MeshcatScene:
    """A meshcat server on 127.0.0.1 (a child process) and a connected ``meshcat.Visualizer``
    (``self.meshcat``); ``url`` is the page to open. Subclasses draw and ``display`` states."""

    _proc: subprocess.Popen | None = None

    def _start(self, timeout: float) -> None:
        import meshcat

        self._arrow_scale: dict[str, float] = {}   # add_arrow's scales
        # the server exits by itself when this process ends: close() at interpreter exit, and the
        # server watches its parent pid (covers a killed interpreter too)
        self._proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "crocas.models.viewer.server", "--parent", str(os.getpid())],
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
        atexit.register(_close_at_exit, weakref.ref(self))
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
            self.meshcat = meshcat.Visualizer(zmq_url=self.zmq_url)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called (or the server died)."""
        return self._proc is None or self._proc.poll() is not None

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError(f"{type(self).__name__}: the viewer is closed (its meshcat server stopped); create a new one")

    def display(self, x: np.ndarray) -> None:
        raise NotImplementedError

    def play(self, xs: Sequence[np.ndarray] | np.ndarray, dt: float, speed: float = 1.0,
             markers: dict[str, np.ndarray] | None = None,
             arrows: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        """Animate the states ``xs`` at ``speed`` × real time; ``markers`` maps a marker's name (see
        :meth:`add_marker`) to its positions (len(xs), 3), and ``arrows`` an arrow's name (see :meth:`add_arrow`) to
        its origins and vectors ((len(xs), 3) each, e.g. contact points and forces), moved along with the states."""
        self._check_open()
        dt, speed = positive(dt, "dt"), positive(speed, "speed")
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or len(xs) == 0:
            raise ValueError(f"xs: expected a sequence of states (N, nx) with N >= 1, got an array of shape {xs.shape}")
        tracks = {}
        for name, pts in (markers or {}).items():
            pts = np.asarray(pts, dtype=float)
            if pts.shape != (len(xs), 3):
                raise ValueError(f"markers[{name!r}]: expected positions of shape {(len(xs), 3)}, got {pts.shape}")
            tracks[name] = pts
        vectors = {}
        for name, pair in (arrows or {}).items():
            if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
                raise ValueError(f"arrows[{name!r}]: expected a pair (origins, vectors), got {type(pair).__name__}")
            origins, vecs = (np.asarray(a, dtype=float) for a in pair)
            if origins.shape != (len(xs), 3) or vecs.shape != (len(xs), 3):
                raise ValueError(f"arrows[{name!r}]: expected origins and vectors of shape {(len(xs), 3)}, got "
                                 f"{origins.shape} and {vecs.shape}")
            vectors[name] = (origins, vecs)
        for i, x in enumerate(xs):
            t0 = time.perf_counter()
            self.display(x)
            for name, pts in tracks.items():
                self.move_marker(name, pts[i])
            for name, (origins, vecs) in vectors.items():
                self.move_arrow(name, origins[i], vecs[i])
            time.sleep(max(0.0, dt / speed - (time.perf_counter() - t0)))

    # ---- what examples draw besides the robot ----------------------------------------------------------
    def add_marker(self, name: str, position: Sequence[float], radius: float = 0.02, color: int = 0xE03020,
                   opacity: float = 0.9) -> None:
        """A sphere called ``name`` at ``position`` (a target, a contact point, ...)."""
        import meshcat.geometry as g

        self._check_open()
        self.meshcat[f"markers/{name}"].set_object(g.Sphere(float(radius)),
                                                   g.MeshLambertMaterial(color=color, opacity=opacity, transparent=opacity < 1))
        self.move_marker(name, position)

    def move_marker(self, name: str, position: Sequence[float]) -> None:
        """Move the marker ``name`` to ``position`` (3,)."""
        import meshcat.transformations as tf

        self._check_open()
        self.meshcat[f"markers/{name}"].set_transform(tf.translation_matrix(np.asarray(position, dtype=float).reshape(3)))

    def add_arrow(self, name: str, color: int = 0x20A040, radius: float = 0.005, scale: float = 1.0) -> None:
        """An arrow called ``name`` (a thin cylinder, drawn by :meth:`move_arrow`); a vector ``v`` is drawn
        ``scale · v`` long (e.g. metres per newton for forces)."""
        import meshcat.geometry as g

        self._check_open()
        self._arrow_scale[name] = positive(scale, "scale")
        self.meshcat[f"arrows/{name}"].set_object(g.Cylinder(1.0, float(radius)), g.MeshLambertMaterial(color=color))
        self.move_arrow(name, np.zeros(3), np.zeros(3))

    def move_arrow(self, name: str, origin: Sequence[float], vector: Sequence[float]) -> None:
        """Draw the arrow ``name`` from ``origin`` (3,) along ``vector`` (3,), scaled (a zero vector hides it)."""
        self._check_open()
        scale = self._arrow_scale.get(name)
        if scale is None:
            raise ValueError(f"name: no arrow called {name!r}; add it with add_arrow first")
        o, v = np.asarray(origin, dtype=float).reshape(3), scale * np.asarray(vector, dtype=float).reshape(3)
        length = float(np.linalg.norm(v))
        # meshcat's cylinder is along its y axis, centred: rotate y onto v, stretch it to the length, centre it
        y = v / length if length > 1e-12 else np.array([0.0, 1.0, 0.0])
        a = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
        x = np.cross(y, a)
        x /= np.linalg.norm(x)
        z = np.cross(x, y)
        M = np.eye(4)
        M[:3, 0], M[:3, 1], M[:3, 2] = x, y * max(length, 1e-9), z
        M[:3, 3] = o + 0.5 * v
        self.meshcat[f"arrows/{name}"].set_transform(M)

    def add_path(self, name: str, points: Sequence[Sequence[float]] | np.ndarray, color: int = 0x2060D0, width: float = 2.0) -> None:
        """A polyline called ``name`` through ``points`` (N, 3), e.g. an end-effector path."""
        import meshcat.geometry as g

        self._check_open()
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
            raise ValueError(f"points: expected an array of shape (N >= 2, 3), got {pts.shape}")
        self.meshcat[f"paths/{name}"].set_object(g.Line(g.PointsGeometry(pts.T.astype(np.float32)),
                                                        g.LineBasicMaterial(color=color, linewidth=float(width))))

    def frame_camera(self, target: Sequence[float], position: Sequence[float]) -> None:
        """Point meshcat's camera at ``target`` from ``position`` (world coordinates, z up)."""
        import meshcat.transformations as tf

        self._check_open()
        target, position = np.asarray(target, dtype=float).reshape(3), np.asarray(position, dtype=float).reshape(3)
        rel = position - target
        self.meshcat["/Cameras/default"].set_transform(tf.translation_matrix(target))
        # the camera sits in meshcat's y-up "rotated" frame: world (x, y, z) is (x, z, -y) there
        self.meshcat["/Cameras/default/rotated/<object>"].set_property("position", [float(rel[0]), float(rel[2]), float(-rel[1])])

    def close(self) -> None:
        """Stop the server (idempotent); later ``display``/``play`` calls raise."""
        if self._proc is None:
            return
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        for stream in (self._proc.stdout, self._proc.stderr):
            if stream:
                stream.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Viewer(MeshcatScene):
    """A meshcat scene showing ``robot``; the server listens on 127.0.0.1 only.

    >>> viewer = Viewer(robot)          # doctest: +SKIP
    >>> print(viewer.url)               # open it in a browser
    >>> viewer.play(result.xs, dt=0.03)
    >>> viewer.close()
    """

    def __init__(self, robot: Robot, timeout: float = 20.0):
        from pinocchio.visualize import MeshcatVisualizer

        if not isinstance(robot, Robot):
            raise ValueError(f"robot: expected a crocas.models.Robot, got {type(robot).__name__}")
        if robot.visual_model is None:
            raise ValueError(f"robot: {robot.name!r} has no visual model (meshes) to show")
        self.robot = robot
        self._start(timeout)
        self._viz = MeshcatVisualizer(robot.model, robot.collision_model, robot.visual_model)
        self._viz.initViewer(viewer=self.meshcat, open=False)
        self._viz.loadViewerModel(rootNodeName=robot.name)
        self.display(robot.q0)
        self.frame_robot()

    def frame_robot(self, q: np.ndarray | None = None, distance: float = 2.2) -> None:
        """Frame the robot at ``q`` (default ``q0``): the camera looks at the middle of its frames
        from ``distance`` × their extent (meshcat's default view shows a 7-DoF arm small)."""
        import pinocchio as pin

        q = self.robot.q0 if q is None else np.asarray(q, dtype=float)[: self.robot.nq]
        data = self.robot.model.createData()
        pin.framesForwardKinematics(self.robot.model, data, q)
        pts = np.array([f.translation for f in data.oMf])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre, extent = 0.5 * (lo + hi), max(float(np.linalg.norm(hi - lo)), 0.3)
        self.frame_camera(centre, centre + distance * extent * np.array([0.75, 0.55, 0.35]))

    def display(self, q: np.ndarray) -> None:
        """Show configuration ``q`` (nq,) — or the configuration part of a state ``x = (q, v)`` (nq + nv,)."""
        self._check_open()
        self._viz.display(_configuration(q, self.robot.nq, self.robot.nq + self.robot.nv, "q"))


def _configuration(q, nq: int, nx: int, name: str) -> np.ndarray:
    """The configuration (nq,) of ``q``, given as a configuration (nq,) or a whole state (nx,); a clear
    error for any other size or a non-finite entry."""
    arr = np.asarray(q, dtype=float).reshape(-1)
    if arr.size not in (nq, nx):
        raise ValueError(f"{name}: expected a configuration of size nq = {nq} or a state of size nx = {nx}, got size {arr.size}")
    if not np.all(np.isfinite(arr[:nq])):
        raise ValueError(f"{name}: expected finite values, got {np.array2string(arr[:nq], precision=4, threshold=12)}")
    return arr[:nq]


@runtime_checkable
class PlanarChain(Protocol):
    """What :class:`PendulumViewer` draws: ``n`` links of ``lengths`` in a vertical plane, whose joint and tip
    positions ``tip_positions(q) -> (n+1, 2)`` it asks for (e.g. :class:`crocas.models.NLinkPendulumDynamics`)."""

    n: int
    lengths: Sequence[float]

    def tip_positions(self, q: np.ndarray) -> np.ndarray: ...


class PendulumViewer(MeshcatScene):
    """A planar chain (:class:`PlanarChain`: the n-link pendulum of :class:`~crocas.models.NLinkPendulumDynamics`)
    in meshcat: one cylinder per link in the x–z plane, spheres at the joints; ``display(x)`` takes the state
    ``(q, q̇)``."""

    def __init__(self, dynamics: PlanarChain, timeout: float = 20.0, radius: float = 0.04):
        import meshcat.geometry as g

        if not isinstance(dynamics, PlanarChain):
            raise ValueError(f"dynamics: expected a planar chain (n, lengths, tip_positions(q)), e.g. a "
                             f"crocas.models.NLinkPendulumDynamics, got {type(dynamics).__name__}")
        self.dynamics = dynamics
        self._start(timeout)
        colours = [0x3060C0, 0xC04030, 0x30A050, 0xD0A020, 0x8040B0, 0x40A0A0]
        for i, length in enumerate(dynamics.lengths):
            self.meshcat[f"pendulum/link{i}"].set_object(
                g.Cylinder(float(length), radius), g.MeshLambertMaterial(color=colours[i % len(colours)]))
            self.meshcat[f"pendulum/joint{i}"].set_object(g.Sphere(1.6 * radius), g.MeshLambertMaterial(color=0x333333))
        self.display(np.zeros(2 * dynamics.n))

    def display(self, x: np.ndarray) -> None:
        """Show the configuration ``q = x[:n]``."""
        import meshcat.transformations as tf

        self._check_open()
        n = self.dynamics.n
        q = _configuration(x, n, 2 * n, "x")
        pts = self.dynamics.tip_positions(q)  # (n+1, 2) in the plane: (horizontal, vertical)
        phi = np.cumsum(q)
        for i in range(n):
            mid = 0.5 * (pts[i] + pts[i + 1])
            # meshcat's cylinder axis is y; rotate it about x into the link direction in the x–z plane
            T = tf.translation_matrix([mid[0], 0.0, mid[1]]) @ tf.rotation_matrix(-phi[i], [0, 1, 0]) @ \
                tf.rotation_matrix(np.pi / 2, [1, 0, 0])
            self.meshcat[f"pendulum/link{i}"].set_transform(T)
            self.meshcat[f"pendulum/joint{i}"].set_transform(tf.translation_matrix([pts[i][0], 0.0, pts[i][1]]))
