"""The one exception type users see: a message that names the file, the key and what is allowed."""

from __future__ import annotations


class ReconfsimError(Exception):
    """Bad input or a run that cannot go on.

    The CLI prints ``str(error)`` as a single line and exits with code 2. Build the message with
    :meth:`at` so it always says where the problem is.
    """

    @classmethod
    def at(cls, source: str, key: str, problem: str) -> "ReconfsimError":
        """Make ``"<source>: <key>: <problem>"``, e.g. ``"unfold.toml: sim.dt: must be > 0, got -1"``."""
        return cls(f"{source}: {key}: {problem}")


class SingularConfigurationError(ReconfsimError):
    """The closed chain met a singularity: A, A_theta or A_psi lost rank."""
