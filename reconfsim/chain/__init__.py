"""Closed chains of any model: loop closures stacked by rows, the projection method's algebra
(Eqs. 7, 9-10, 18-19), force elements, the stepping loop with drift compensation, the step-size
monitor, Pinocchio's solvers as oracles, and a mechanism as a system."""

from .. import core  # noqa: F401  (numba's kernel folder is set before any kernel loads)
