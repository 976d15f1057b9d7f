"""Reading a scenario file of any kind: a built-in name or a path, its overrides
(``--set TABLE.KEY=VALUE``), and the loader of its kind (a single run of the arm, a mission's
``[[phase]]`` list, a mechanism)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from ..core.errors import ReconfsimError
from ..core.validation import check_keys, parse_override, read_toml
from .arm import SCHEMA, Scenario, from_dict

SCENARIO_FILES = "reconfsim.scenario_files"


def builtin_names(package: str = SCENARIO_FILES) -> list[str]:
    """Names of the ``.toml`` files shipped in ``package`` (default: the built-in scenarios)."""
    folder = resources.files(package)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str, package: str = SCENARIO_FILES, key: str = "scenario") -> Path:
    """A built-in file of ``package`` by name, or the given path; ``key`` names the kind in the
    error ("scenario", or "spec" for a study)."""
    names = builtin_names(package)
    if name_or_path in names:
        return Path(str(resources.files(package) / f"{name_or_path}.toml"))
    path = Path(name_or_path)
    if not path.is_file():
        kind = "study" if key == "spec" else key
        raise ReconfsimError.at(name_or_path, key, f"no such file or built-in {kind}; "
                                "built-ins: " + ", ".join(names))
    return path


def load(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Read and validate a scenario; ``overrides`` are ``"table.key=TOML value"`` strings.
    A ``mode = "mechanism"`` file gives a
    :class:`reconfsim.scenarios.mechanism.MechanismScenario`."""
    path = resolve(name_or_path)
    src = path.name
    raw = read_toml(path, "scenario file")
    if raw.get("mode") == "mechanism":  # a closed-chain mechanism: its own schema and loader
        from . import mechanism as mech

        for item in overrides or []:
            apply_override(raw, item, src, mech.SCHEMA)
        check_keys(raw, mech.SCHEMA, src, "")
        sim = dict(raw.get("sim", {}))
        sim.setdefault("integrator", "radau")  # closed chains are stiff in general
        settings = from_dict({"mode": "free", "sim": sim}, src)  # the arm's checks of [sim]
        return mech.from_dict(raw, src, path.parent, path.stem, settings)
    if "phase" in raw:  # a whole cycle: the phase list has its own loader
        from . import mission as phases
        from .mission_overrides import apply_override as apply_phase_override

        for item in overrides or []:
            apply_phase_override(raw, item, src)
        return phases.from_dict(raw, src, default_name=path.stem)
    for item in overrides or []:
        apply_override(raw, item, src)
    return from_dict(raw, src, default_name=path.stem)


def apply_override(raw: dict, item: str, src: str, schema: dict | None = None) -> None:
    parts, parsed = parse_override(item, src)
    key = ".".join(parts)
    tables, last = parts[:-1], parts[-1]
    schema: Any = SCHEMA if schema is None else schema
    for i, part in enumerate(tables + [last]):
        # a typo on the command line is named there, not blamed on the file
        if isinstance(schema, dict):
            if part not in schema:
                where = ".".join(tables[:i] + [part])
                raise ReconfsimError.at("--set", where, "unknown key; allowed: "
                                        + ", ".join(schema))
            schema = schema[part]
    node = raw
    for t in tables:
        node = node.setdefault(t, {})
        if not isinstance(node, dict):
            raise ReconfsimError.at(src, key, "is not a table")
    node[last] = parsed
