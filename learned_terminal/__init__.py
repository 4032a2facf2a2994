"""∂PVP (Parag & Mansard 2022): Sobolev-trained value and trajectory networks as DDP's terminal cost
and warm start. The only crocas package that imports torch.

- :class:`ResidualValueNet` ``V(x) = ‖R(x)‖²`` and :class:`TrajectoryNet` ``x0 ↦ X or U``;
- :func:`sobolev_fit`, :func:`fit_trajectory` with :class:`TrainOptions`;
- :class:`GaussNewtonTerminal` (CasADi export) and :class:`TorchTerminal` (numeric protocol);
- :class:`OCPLayer`: an OCP's solution as a differentiable torch layer of its run-time parameters and ``x0``
  (backward by the solver's sensitivities, :mod:`crocas.ocp.sensitivities`);
- :class:`DPVP`, the loop, its executors (:class:`LocalPool`, :class:`RayExecutor`) and ready-made
  tasks (:mod:`~crocas.learned_terminal.tasks`).
"""

from .checkpoint import FORMAT, VERSION, CheckpointMismatch, DamagedCheckpoint
from .executors import Executor, LocalPool, RayExecutor
from .export import residual_expression, to_function
from .loop import DPVP
from .networks import ResidualValueNet, TrajectoryNet, mlp
from .ocp_layer import OCPLayer
from .tasks import TASKS, DPVPTask, cartpole_task, panda_task, pendulum_task, unicycle_task
from .terminal import GaussNewtonTerminal, TorchTerminal, zero_terminal
from .training import TrainOptions, TrainReport, fit_trajectory, sobolev_fit

__all__ = [
    "CheckpointMismatch", "DPVP", "DamagedCheckpoint", "Executor", "LocalPool", "RayExecutor", "FORMAT", "TASKS", "VERSION", "DPVPTask", "GaussNewtonTerminal", "OCPLayer", "ResidualValueNet", "TorchTerminal",
    "TrainOptions", "TrainReport", "TrajectoryNet", "cartpole_task", "fit_trajectory", "mlp", "panda_task",
    "pendulum_task", "residual_expression", "sobolev_fit", "to_function", "unicycle_task", "zero_terminal",
]
