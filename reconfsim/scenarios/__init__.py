"""The scenario files of every kind, validated once at load: a single run of the arm
(:mod:`.arm`), a mission (:mod:`.mission`), a mechanism (:mod:`.mechanism`); :func:`load` reads
any of them by built-in name or path, with its overrides."""

from .arm import MODES, PSI_NAMES, SCHEMA, Scenario, from_dict
from .load import SCENARIO_FILES, apply_override, builtin_names, load, resolve

__all__ = ["MODES", "PSI_NAMES", "SCENARIO_FILES", "SCHEMA", "Scenario", "apply_override",
           "builtin_names", "from_dict", "load", "resolve"]
