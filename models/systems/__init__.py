"""Robot-free systems, declared through the public ``ocp`` API: unicycle, LQR, pendulum, cart-pole, the planar
n-link pendulum (their swing-up problems too). Nothing here imports Pinocchio."""

from .cartpole import CartPoleDynamics, cartpole_problem
from .lqr import LQRData, lqr, lqr_data, random_lqr
from .nlink_pendulum import NLinkPendulumDynamics, nlink_swingup_problem
from .pendulum import PendulumDynamics, pendulum_problem
from .unicycle import unicycle

__all__ = ["CartPoleDynamics", "LQRData", "NLinkPendulumDynamics", "PendulumDynamics", "cartpole_problem", "lqr", "lqr_data",
           "nlink_swingup_problem", "pendulum_problem", "random_lqr", "unicycle"]
