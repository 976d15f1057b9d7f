"""The reconfigurable arm: its model and joint roles, the dock, the corrected controller (12),
the passive-joint estimator (13), the closed loop, the setpoint path, clearance, motion control
and the impacts of docking and locking."""

from .. import core  # noqa: F401  (numba's kernel folder is set before any kernel loads)
