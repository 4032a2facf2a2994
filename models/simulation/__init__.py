"""Simulators for closed-loop tests of controllers: :class:`~crocas.models.simulation.mujoco.MujocoPlant`, a MuJoCo
model written from a crocas robot's Pinocchio model (the optional extra ``crocas[simulation]``)."""

from .mujoco import MujocoPlant

__all__ = ["MujocoPlant"]
