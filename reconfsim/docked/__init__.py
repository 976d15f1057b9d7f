"""A single run of the docked arm (``mode = "reconfigure"`` or ``"free"``): its preparation,
its per-sample diagnostics, its summary, its figures and its run kind."""

from .. import core  # noqa: F401  (numba's kernel folder is set before any kernel loads)
