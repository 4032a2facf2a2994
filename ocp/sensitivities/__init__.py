"""Differentiable OCPs: the derivatives of a solution with respect to its run-time parameters and ``x0``
(forward: :meth:`Sensitivities.jacobian`), and the adjoint gradient of a loss of the solution
(:meth:`Sensitivities.gradient`). See :mod:`.solution` for the maths and when they do not exist."""

from .solution import SensitivityError, Sensitivities, SolutionJacobian

__all__ = ["SensitivityError", "Sensitivities", "SolutionJacobian"]
