"""Sweep specs: TOML -> a validated :class:`Study`, and the study's points as scenarios.

A spec names a base scenario and the varied keys in the ``TABLE.KEY`` form of ``run --set``
(any scenario key, ``model.*`` xacro arguments included); unknown keys are errors::

    name = "gains"                   # default: the file's stem
    description = "..."
    scenario = "unfold"              # a built-in name or a path, as for run --scenario
    set = ["sim.duration=60.0"]      # optional fixed overrides, as --set
    [grid]                           # a list of values per key; the product is swept
    "control.kp" = [2.0, 5.0, 10.0]
    [random]                         # optional: count points drawn with a seed
    count = 20
    seed = 1
    "model.tube_density" = { low = 0.5, high = 2.0, scale = "log" }   # or "linear"
    [mark]                           # optional: a point marked on the figures
    "control.kp" = 5.0
    label = "paper"

With both [grid] and [random], every grid point is combined with every random draw. The draws
are ``numpy.random.default_rng(seed)`` uniforms in the order the keys are written, mapped to
[low, high] linearly or in log space. A point is a list of ``--set`` strings; its scenario is
loaded exactly as ``run --scenario SCENARIO --set <set> --set <point>`` would load it.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import ReconfsimError
from ..core.validation import Kind, number, one_of, read_toml, show, text

SPEC_KEYS = ("name", "description", "scenario", "set", "grid", "random", "mark")
RANDOM_KEYS = ("low", "high", "scale")
SCALES = ("linear", "log")
# A bound that keeps a study's table in memory (a row is ~1 kB) and its resolution quick.
MAX_POINTS = 1_000_000
MAX_NAME = 100          # characters of a study's name (it names the default result folder)


@dataclass(frozen=True)
class Study:
    """A validated sweep spec.

    Attributes:
        source: the spec's file name (named in every error message).
        scenario: the base scenario, a built-in name or a path.
        fixed: ``--set`` strings applied to every point.
        grid: key -> values; the product is swept.
        random: key -> (low, high, scale); ``count`` draws with ``seed``.
        mark: key -> value of a point to mark on the figures; ``mark_label`` its name.
        raw: the parsed spec, as written (for summary.json).
    """

    name: str
    source: str
    description: str
    scenario: str
    fixed: tuple[str, ...] = ()
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    count: int = 0
    seed: int = 0
    mark: dict = field(default_factory=dict)
    mark_label: str = ""
    raw: dict = field(default_factory=dict)

    @property
    def keys(self) -> list[str]:
        """The varied keys: grid keys, then random keys, as written."""
        return list(self.grid) + list(self.random)


STUDY_FILES = "reconfsim.study_files"


def builtin_names() -> list[str]:
    """Names of the studies shipped with the package (``reconfsim/study_files``)."""
    from ..scenarios.load import builtin_names as packaged

    return packaged(STUDY_FILES)


def resolve(name_or_path: str) -> Path:
    """A built-in study's file, or the given path."""
    from ..scenarios.load import resolve as packaged

    return packaged(name_or_path, STUDY_FILES, "spec")


def _schema_kind(src: str, where: str, key: str) -> Any:
    """The scenario schema's type of ``key`` ("table.key"): float for model arguments and for
    the entries of psi tables (``target.psi.L1``)."""
    from ..arm.model import default_model_path, xacro_defaults
    from ..scenarios.arm import PSI_NAMES, SCHEMA

    parts = key.split(".")
    if parts[0] == "model" and len(parts) >= 2:
        allowed = xacro_defaults(default_model_path())
        if parts[1] not in allowed or len(parts) > 2:  # an argument is a number, no table
            what = "unknown model argument" if parts[1] not in allowed else \
                "a model argument is a number, not a table"
            raise ReconfsimError.at(src, where, f"{what}; allowed: model."
                                    + ", model.".join(sorted(allowed)))
        return float
    kind: Any = SCHEMA
    for i, part in enumerate(parts):
        prefix = ".".join(parts[:i])
        if kind is dict or kind == (float, dict):  # a table of numbers by psi name
            if i != len(parts) - 1 or part not in PSI_NAMES:
                raise ReconfsimError.at(src, where, f"unknown key; allowed: {prefix}."
                                        + f", {prefix}.".join(PSI_NAMES))
            return float
        if not isinstance(kind, dict):
            raise ReconfsimError.at(src, where, f"{prefix} is not a table")
        if part not in kind:
            names = [f"{prefix}.{k}" if prefix else k for k in kind]
            raise ReconfsimError.at(src, where, "unknown scenario key; allowed: "
                                    + ", ".join(names))
        kind = _plain(kind[part])
    if isinstance(kind, dict):
        raise ReconfsimError.at(src, where, f"is a table; name one of its keys, e.g. "
                                f"{key}.{next(iter(kind))}")
    if isinstance(kind, Kind):  # the one kind with no plain type: an array of tables
        raise ReconfsimError.at(src, where, f"{key} is an array of tables ([[{key}]]): its "
                                "entries cannot be varied; allowed: the scenario's other keys")
    return kind


def _plain(kind: Any) -> Any:
    """The scenario schema's structural kinds (:mod:`reconfsim.core.validation`) as the plain types
    a study checks its values against."""
    from ..core import validation as v

    plain = {v.NUMBER: float, v.NUMBER_TABLE: dict, v.NUMBER_OR_TABLE: (float, dict),
             v.STRING: str, v.BOOLEAN: bool, v.STRINGS: list, v.NUMBERS: list,
             v.TABLES_OF_NUMBERS: list}
    return plain.get(kind, kind) if isinstance(kind, v.Kind) else kind


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


_KIND_NAMES = {float: "number", dict: "table", list: "array", str: "string", bool: "boolean"}


def _check_value(src: str, where: str, kind: Any, value: Any) -> None:
    """Raise unless ``value`` is of the schema's ``kind`` (numbers finite, booleans not numbers)."""
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and _is_number(value):
        number(src, where, value)  # finite and in the float range (a 400-digit integer is not)
        return
    if any(k is not float and isinstance(value, k) for k in kinds):
        return
    names = " or ".join(_KIND_NAMES[k] for k in kinds)
    article = "an" if names[0] in "aeiou" else "a"
    raise ReconfsimError.at(src, where, f"must be {article} {names}, got {show(value)}")


def _table(raw: dict, src: str, key: str, what: str) -> dict:
    """The spec's table ``key`` (empty if absent), checked to be a table before it is read."""
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise ReconfsimError.at(src, key, f"must be a table of {what}, got {show(value)}")
    return dict(value)


def load(name_or_path: str) -> Study:
    """Read and validate a sweep spec (see the module docstring)."""
    path = resolve(name_or_path)
    return from_dict(read_toml(path, "sweep spec"), path.name, default_name=path.stem)


def from_dict(raw: dict, src: str, default_name: str = "study") -> Study:
    """Validate a parsed spec; the base scenario with the fixed overrides must load."""
    from .. import scenarios

    for key in raw:
        if key not in SPEC_KEYS:
            raise ReconfsimError.at(src, key, "unknown key; allowed: " + ", ".join(SPEC_KEYS))
    for key in ("name", "description", "scenario"):
        if key in raw and not isinstance(raw[key], str):
            raise ReconfsimError.at(src, key, f"must be a string, got {show(raw[key])}")
    text(src, "name", raw.get("name", default_name), MAX_NAME)
    text(src, "description", raw.get("description", ""), 2000)
    if "scenario" not in raw:
        raise ReconfsimError.at(src, "scenario", "required: a built-in scenario name or a path")
    scenario = raw["scenario"]
    if scenario not in scenarios.builtin_names() and not Path(scenario).is_file():
        raise ReconfsimError.at(src, "scenario", f"{scenario!r}: no such file or built-in "
                                "scenario; built-ins: " + ", ".join(scenarios.builtin_names()))
    _check_arm(src, scenario)
    fixed = raw.get("set", [])
    if not isinstance(fixed, list) or not all(isinstance(s, str) for s in fixed):
        raise ReconfsimError.at(src, "set", "must be an array of \"TABLE.KEY=VALUE\" strings")
    for i, item in enumerate(fixed):
        key, sep, _ = item.partition("=")
        if not sep:
            raise ReconfsimError.at(src, f"set[{i}]", f"expected TABLE.KEY=VALUE, got {item!r}")
        _schema_kind(src, f"set[{i}]", key.strip())
    try:
        scenarios.load(scenario, fixed)
    except ReconfsimError as exc:
        raise ReconfsimError.at(src, "scenario", f"the base scenario with set does not load: "
                                f"{exc}") from None

    grid = _table(raw, src, "grid", "key = [values]")
    for key, values in grid.items():
        where = f"grid.{key}"
        kind = _schema_kind(src, where, key)
        if not isinstance(values, list):
            raise ReconfsimError.at(src, where, f"must be an array of values, got "
                                    f"{show(values)}")
        if not values:
            raise ReconfsimError.at(src, where, "is empty; give at least one value")
        for i, value in enumerate(values):
            _check_value(src, f"{where}[{i}]", kind, value)

    rnd = _table(raw, src, "random", "count, seed and key = { low, high, scale }")
    count, seed = rnd.pop("count", None), rnd.pop("seed", 0)
    ranges = {}
    for key, table in rnd.items():
        where = f"random.{key}"
        kind = _schema_kind(src, where, key)
        if not isinstance(table, dict):
            raise ReconfsimError.at(src, where, "must be a table { low = ..., high = ..., "
                                    "scale = \"linear\" | \"log\" }")
        for k in table:
            if k not in RANDOM_KEYS:
                raise ReconfsimError.at(src, f"{where}.{k}", "unknown key; allowed: "
                                        + ", ".join(RANDOM_KEYS))
        if float not in (kind if isinstance(kind, tuple) else (kind,)):
            raise ReconfsimError.at(src, where, "draws numbers: the key must be numeric")
        for k in ("low", "high"):
            if k not in table:
                raise ReconfsimError.at(src, f"{where}.{k}", "required")
            _check_value(src, f"{where}.{k}", float, table[k])
        lo, hi, scale = float(table["low"]), float(table["high"]), table.get("scale", "linear")
        if scale not in SCALES:
            raise ReconfsimError.at(src, f"{where}.scale", f"must be one of "
                                    f"{', '.join(SCALES)}, got {scale!r}")
        if lo > hi:
            raise ReconfsimError.at(src, where, f"low must be <= high, got low = {lo:g}, "
                                    f"high = {hi:g}")
        if scale == "log" and not lo > 0:
            raise ReconfsimError.at(src, f"{where}.low", f"must be > 0 for scale = \"log\", "
                                    f"got {lo:g}")
        if key in grid:
            raise ReconfsimError.at(src, where, "is also in [grid]; vary a key in one only")
        ranges[key] = (lo, hi, scale)
    if ranges and count is None:
        raise ReconfsimError.at(src, "random.count", "required with random keys: the number "
                                "of draws, an integer >= 1")
    if ranges or count is not None:
        if not (isinstance(count, int) and not isinstance(count, bool) and count >= 1):
            raise ReconfsimError.at(src, "random.count", f"must be an integer >= 1, got "
                                    f"{show(count)}")
        if not ranges:
            raise ReconfsimError.at(src, "random", "count given but no key to draw")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise ReconfsimError.at(src, "random.seed", f"must be an integer >= 0, got "
                                f"{show(seed)}")
    if not grid and not ranges:
        raise ReconfsimError.at(src, "grid", "nothing to sweep: give [grid] values or "
                                "[random] ranges")
    fixed_keys = {item.partition("=")[0].strip() for item in fixed}
    for key in list(grid) + list(ranges):
        if key in fixed_keys:
            raise ReconfsimError.at(src, key, "is both fixed (set) and varied")
    n = math.prod(len(v) for v in grid.values()) * (count or 1)
    if n > MAX_POINTS:
        raise ReconfsimError.at(src, "grid", f"gives {show(n)} points; allowed: at most "
                                f"{MAX_POINTS}")

    mark = _table(raw, src, "mark", "varied key = value and a label")
    label = mark.pop("label", "")
    if not isinstance(label, str):
        raise ReconfsimError.at(src, "mark.label", f"must be a string, got {show(label)}")
    text(src, "mark.label", label, MAX_NAME)
    for key, value in mark.items():
        if key not in grid and key not in ranges:
            raise ReconfsimError.at(src, f"mark.{key}", "not a varied key; allowed: "
                                    + ", ".join(list(grid) + list(ranges)))
        _check_value(src, f"mark.{key}", _schema_kind(src, f"mark.{key}", key), value)
        _check_marked(src, key, value, grid, ranges)
    return Study(name=raw.get("name", default_name), source=src,
                 description=raw.get("description", ""), scenario=scenario,
                 fixed=tuple(fixed), grid=grid, random=ranges, count=count or 0, seed=seed,
                 mark=mark, mark_label=label, raw=copy.deepcopy(raw))


def _check_arm(src: str, scenario: str) -> None:
    """A sweep's points are arm scenarios (:func:`reconfsim.studies.sweep.resolve_points` loads
    them as
    ones, and the worker runs them with the arm's pipeline): refuse a mission or a mechanism
    in one line, before any point is built."""
    from .. import scenarios

    try:
        base = scenarios.load(scenario)
    except ReconfsimError:
        return  # reported by the caller, with the fixed overrides applied
    if base.mode in scenarios.MODES:
        return
    kinds = {"mission": "a mission (a [[phase]] list)",
             "mechanism": "a mechanism scenario (mode = \"mechanism\")"}
    arms = [n for n in scenarios.builtin_names() if _is_arm(n)]
    raise ReconfsimError.at(src, "scenario", f"{scenario!r} is {kinds.get(base.mode, base.mode)}; "
                            "a sweep varies an arm scenario (mode = \"reconfigure\" or "
                            "\"free\"); allowed: a path to one, or one of " + ", ".join(arms))


def _is_arm(name: str) -> bool:
    from .. import scenarios

    try:
        return scenarios.load(name).mode in scenarios.MODES
    except ReconfsimError:
        return False


def _check_marked(src: str, key: str, value: Any, grid: dict, ranges: dict) -> None:
    """A marked value is one of the grid's values or within the random range: the figures box
    a grid cell and draw a line within the drawn range, and would silently show nothing."""
    if key in grid and value not in grid[key]:
        raise ReconfsimError.at(src, f"mark.{key}", f"{show(value)} is not one of the grid's "
                                f"values; allowed: {one_of(show(v) for v in grid[key])}")
    if key in ranges and not ranges[key][0] <= value <= ranges[key][1]:
        lo, hi, _ = ranges[key]
        raise ReconfsimError.at(src, f"mark.{key}", f"{show(value)} is outside the drawn range; "
                                f"allowed: [{lo:g}, {hi:g}]")


def points(study: Study) -> list[dict[str, Any]]:
    """The study's points, each a {key: value} map: grid product (last key fastest) x draws."""
    import numpy as np

    grid_points = [dict(zip(study.grid, values))
                   for values in itertools.product(*study.grid.values())]
    if not study.random:
        return grid_points
    u = np.random.default_rng(study.seed).random((study.count, len(study.random)))
    draws = []
    for row in u:
        draw = {}
        for (key, (lo, hi, scale)), x in zip(study.random.items(), row):
            if scale == "log":
                draw[key] = float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))))
            else:
                draw[key] = float(lo + x * (hi - lo))
        draws.append(draw)
    return [{**g, **d} for g in grid_points for d in draws]


def toml_value(value: Any) -> str:
    """A TOML literal for a spec value, read back exactly (floats by repr)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)  # repr: inf, -inf, exact digits
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(v)}"
                                for k, v in value.items()) + " }"
    raise TypeError(f"no TOML literal for {value!r}")


def overrides(point: dict[str, Any]) -> list[str]:
    """The ``--set`` strings of a point."""
    return [f"{key}={toml_value(value)}" for key, value in point.items()]
