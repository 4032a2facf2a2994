"""Meshcat views in a browser: a robot (its meshes) and planar pendulum chains, with markers and replay."""

from .meshcat import MeshcatScene, PendulumViewer, Viewer

__all__ = ["MeshcatScene", "PendulumViewer", "Viewer"]
