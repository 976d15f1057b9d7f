"""Scenario files: a built-in name or a path -> a validated scenario of its kind.

``--scenario`` takes a built-in name (a ``.toml`` shipped in ``reconfsim/scenario_files``) or a
path. The file decides the kind: ``mode = "mechanism"`` (:mod:`reconfsim.mechanism_scenarios`),
a ``[[phase]]`` list (a mission, :mod:`reconfsim.phases`), else an arm scenario
(:mod:`reconfsim.arm_scenarios`, whose names are re-exported here). The loaders of each kind
import nothing from this module, so the dispatch makes no import cycle.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from .arm_scenarios import (BOUNDS, MAX_FILE_BYTES, MODEL_BOUNDS, MODES, PSI_NAMES, SCHEMA,
                            Scenario, _apply_override, from_dict)
from .errors import ReconfsimError
from .validation import parse_toml

__all__ = ["BOUNDS", "MODEL_BOUNDS", "MODES", "PSI_NAMES", "SCHEMA", "Scenario", "builtin_names",
           "from_dict", "load", "resolve"]


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    folder = resources.files("reconfsim.scenario_files")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str) -> Path:
    """A built-in scenario's file, or the given path."""
    if name_or_path in builtin_names():
        return Path(str(resources.files("reconfsim.scenario_files") / f"{name_or_path}.toml"))
    path = Path(name_or_path)
    if not path.is_file():
        raise ReconfsimError.at(name_or_path, "scenario", "no such file or built-in scenario; "
                                "built-ins: " + ", ".join(builtin_names()))
    return path


def load(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Read and validate a scenario; ``overrides`` are ``"table.key=TOML value"`` strings.
    A ``mode = "mechanism"`` file gives a :class:`reconfsim.mechanism_scenarios.MechanismScenario`."""
    path = resolve(name_or_path)
    src = path.name
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ReconfsimError.at(src, "file", f"larger than {MAX_FILE_BYTES} bytes: not a "
                                    "scenario file")
        raw = parse_toml(path.read_text(encoding="utf-8"), src, "toml")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReconfsimError.at(src, "file", f"cannot read: {exc}") from None
    if raw.get("mode") == "mechanism":  # a closed-chain mechanism: its own schema and loader
        from . import mechanism_scenarios

        return mechanism_scenarios.load_raw(raw, path, overrides)
    for item in overrides or []:
        _apply_override(raw, item, src)
    if "phase" in raw:  # a whole cycle (issue 13): the phase list has its own loader
        from .phases import from_dict as mission_from_dict

        return mission_from_dict(raw, src, default_name=path.stem)
    return from_dict(raw, src, default_name=path.stem)
