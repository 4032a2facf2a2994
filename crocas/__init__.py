"""crocas: Crocoddyl-style optimal control on CasADi.

The sub-packages live in their own top-level folders of the repository and are installed under this
namespace (see setup.cfg ``package_dir``):

- :mod:`crocas.ocp` -- states, action models, residuals, activations, costs, problem, DDP/FDDP.
- :mod:`crocas.models` -- ready-made models (unicycle, LQR, pendulums, cart-pole).
"""

__version__ = "0.1.0"
