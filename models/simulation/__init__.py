"""Simulators for closed-loop tests of controllers: :class:`~crocas.models.simulation.mujoco.MujocoPlant`, a MuJoCo
model written from a crocas robot's Pinocchio model (the optional extra ``crocas[simulation]``), and
:class:`~crocas.models.simulation.closed_loop.ClosedLoop`, MPC on a plant at its own rate (policies between solves,
real-time latency and deadlines, falls and failures reported in the log)."""

from .closed_loop import ClosedLoop, ClosedLoopLog, Controller, fall_detector
from .mujoco import MujocoPlant

__all__ = ["ClosedLoop", "ClosedLoopLog", "Controller", "MujocoPlant", "fall_detector"]
