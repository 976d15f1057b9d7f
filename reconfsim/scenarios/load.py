"""Reading a scenario file of any kind: a built-in name or a path, its overrides
(``--set TABLE.KEY=VALUE``), and the loader of its kind (a single run of the arm, a mission's
``[[phase]]`` list, a mechanism)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..core.errors import ReconfsimError
from ..core.validation import Choice, Table, parse_override, read_toml
from .arm import MODES, SCHEMA, Scenario, from_dict

SCENARIO_FILES = "reconfsim.scenario_files"
# The modes a file may say it has: the arm's, or a mechanism's (a mission has none: its
# [[phase]] list says what it is)
FILE_MODE = Choice(MODES + ("mechanism",))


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
        mech.SCHEMA.check(src, "", raw)
        sim = dict(raw.get("sim", {}))
        sim.setdefault("integrator", "radau")  # closed chains are stiff in general
        settings = from_dict({"mode": "free", "sim": sim}, src)  # the arm's checks of [sim]
        return mech.from_dict(raw, src, path.parent, path.stem, settings)
    if "phase" in raw:  # a whole cycle: the phase list has its own loader
        from . import mission as phases
        from .mission_overrides import apply_override as apply_phase_override

        for item in overrides or []:
            apply_phase_override(raw, item, src)
        return phases.from_dict(raw, src, default_name=path.stem, folder=path.parent)
    # a mode of no kind ("Mechanism") is said here, before the arm's keys are checked
    FILE_MODE.check(src, "mode", raw.get("mode", "reconfigure"))
    for item in overrides or []:
        apply_override(raw, item, src)
    return from_dict(raw, src, default_name=path.stem, folder=path.parent)


def apply_override(raw: dict, item: str, src: str, schema: Table = SCHEMA) -> None:
    """Apply one ``--set TABLE.KEY=VALUE`` to the parsed file of a single run or a mechanism
    (``schema``); a key the schema does not have is named with ``--set``, not blamed on the
    file, and the value is checked with the file's."""
    parts, parsed = parse_override(item, src)
    kind = schema
    for i, part in enumerate(parts):
        if isinstance(kind, Table) and kind.fields is not None:
            if part not in kind.fields:
                raise ReconfsimError.at("--set", ".".join(parts[:i + 1]), kind.unknown(part))
            kind = kind.fields[part]
    node = raw
    for table in parts[:-1]:
        node = node.setdefault(table, {})
        if not isinstance(node, dict):
            raise ReconfsimError.at(src, ".".join(parts), "is not a table")
    node[parts[-1]] = parsed
