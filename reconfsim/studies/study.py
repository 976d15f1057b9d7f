"""Sweep specs: TOML -> a validated :class:`Study`, and the study's points as scenarios.

A spec names a base scenario (any kind: an arm's run, a mission, a mechanism) and the varied
keys in the ``TABLE.KEY`` form of ``run --set`` (any scenario key: ``model.*`` xacro arguments,
a mission's ``phase[N].KEY``, a mechanism's ``sim.*``); unknown keys are errors::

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
    "control.seed" = { low = 0, high = 1000000, scale = "integer" }  # a noise seed
    [mark]                           # optional: a point marked on the figures
    "control.kp" = 5.0
    label = "paper"

With both [grid] and [random], every grid point is combined with every random draw. The draws
are ``numpy.random.default_rng(seed)`` uniforms in the order the keys are written, mapped to
[low, high] linearly or in log space, or to the integers low..high (each equally likely: a
Monte Carlo study's noise seeds). A point is a list of ``--set`` strings; its scenario is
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
from ..core.validation import (Choice, Fields, Integer, Key, Number, NumberTable, Strings, Table,
                               Tables, Text, one_of, read_toml, show)

SCALES = ("linear", "log", "integer")
# A bound that keeps a study's table in memory (a row is ~1 kB) and its resolution quick.
MAX_POINTS = 1_000_000
MAX_NAME = 100          # characters of a study's name (it names the default result folder)
LABEL = Text(MAX_NAME)  # a study's name, its mark's label
SPEC = Table({
    "name": LABEL, "description": Text(2000), "scenario": Text(),
    "set": Strings(label="array of \"TABLE.KEY=VALUE\" strings"),
    # their keys are the scenario's, checked by its schema
    "grid": Table(label="table of key = [values]"),
    "random": Table(label="table of count, seed and key = { low, high, scale }"),
    "mark": Table(label="table of varied key = value and a label"),
})
RANGE = Table({"low": Number(), "high": Number(), "scale": Choice(SCALES)},
              label="table { low = ..., high = ..., scale = \"linear\" | \"log\" }")
COUNT, SEED = Integer(1), Integer(0)  # draws, and numpy's seed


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


@dataclass(frozen=True)
class LoaderKey:
    """A key of a mission's or a mechanism's scenario, whose schema is its loader's: a value is
    checked by loading the base scenario with it (the loader's one-line error, at the spec's
    key)."""

    scenario: str
    fixed: tuple[str, ...]
    key: str
    types = (float, int, str, bool, list)

    def check_type(self, src: str, where: str, value: Any) -> None:
        from .. import scenarios

        try:
            scenarios.load(self.scenario, [*self.fixed, f"{self.key}={toml_value(value)}"])
        except ReconfsimError as exc:
            raise ReconfsimError.at(src, where, f"{show(value)} does not load: {exc}") from None


def _schema_kind(src: str, where: str, key: str, names) -> Key | LoaderKey:
    """The scenario schema's key at ``key`` ("table.key"): a number for a model argument and
    for an entry of a table by name (``target.psi.L1``, ``arm.args.ext_max``); ``names``: (the
    arm's psi labels, its xacro arguments) from :func:`_check_arm`, or (scenario, fixed) of a
    mission or a mechanism, whose keys are checked by their loader (:class:`LoaderKey`)."""
    from ..arm.model import default_model_path, xacro_defaults
    from ..scenarios.arm import MODEL, SCHEMA

    if len(names) == 2:
        return LoaderKey(names[0], tuple(names[1]), key)
    labels, arm_args, motors = names

    parts = key.split(".")
    if parts[0] == "model" and len(parts) >= 2:
        allowed = xacro_defaults(default_model_path())
        if parts[1] not in allowed or len(parts) > 2:  # an argument is a number, no table
            what = "unknown model argument" if parts[1] not in allowed else \
                "a model argument is a number, not a table"
            raise ReconfsimError.at(src, where, f"{what}; allowed: model."
                                    + ", model.".join(sorted(allowed)))
        return MODEL.entry(parts[1])
    kind: Key = SCHEMA
    for i, part in enumerate(parts):
        prefix = ".".join(parts[:i])
        by_name = [k for k in getattr(kind, "alternatives", (kind,)) if isinstance(k, NumberTable)]
        if by_name:  # a table of numbers by psi label (or by xacro argument: arm.args)
            allowed = {"arm.args": arm_args, "initial.theta": motors}.get(prefix, labels)
            if i != len(parts) - 1 or part not in allowed:
                raise ReconfsimError.at(src, where, f"unknown key; allowed: {prefix}."
                                        + f", {prefix}.".join(allowed))
            return by_name[0].entry(part)
        if not isinstance(kind, Table):
            raise ReconfsimError.at(src, where, f"{prefix} is not a table")
        if part not in kind.fields:
            names = [f"{prefix}.{k}" if prefix else k for k in kind.fields]
            raise ReconfsimError.at(src, where, "unknown scenario key; allowed: "
                                    + ", ".join(names))
        kind = kind.fields[part]
    if isinstance(kind, Table):
        raise ReconfsimError.at(src, where, f"is a table; name one of its keys, e.g. "
                                f"{key}.{next(iter(kind.fields))}")
    if isinstance(kind, Tables) and isinstance(kind.entry, Table):
        raise ReconfsimError.at(src, where, f"{key} is an array of tables ([[{key}]]): its "
                                "entries cannot be varied; allowed: the scenario's other keys")
    return kind


def load(name_or_path: str) -> Study:
    """Read and validate a sweep spec (see the module docstring)."""
    path = resolve(name_or_path)
    return from_dict(read_toml(path, "sweep spec"), path.name, default_name=path.stem)


def from_dict(raw: dict, src: str, default_name: str = "study") -> Study:
    """Validate a parsed spec; the base scenario with the fixed overrides must load."""
    spec = SPEC.open(src, "", raw)
    name, description = spec.read("name", default_name), spec.read("description", "")
    scenario, fixed, names = _base(spec)
    grid = _grid(spec.table("grid"), names)
    count, seed, ranges = _random(spec.table("random"), grid, names)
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
    mark, label = _mark(spec.table("mark"), grid, ranges, names)
    return Study(name=name, source=src, description=description, scenario=scenario,
                 fixed=tuple(fixed), grid=grid, random=ranges, count=count or 0, seed=seed,
                 mark=mark, mark_label=label, raw=copy.deepcopy(raw))


def _base(spec: Fields) -> tuple[str, list[str]]:
    """(the base scenario, the fixed overrides of ``set``): an arm scenario that loads with
    them."""
    from .. import scenarios

    src = spec.src
    if "scenario" not in spec:
        raise ReconfsimError.at(src, "scenario", "required: a built-in scenario name or a path")
    scenario = spec.read("scenario")
    if scenario not in scenarios.builtin_names() and not Path(scenario).is_file():
        raise ReconfsimError.at(src, "scenario", f"{scenario!r}: no such file or built-in "
                                "scenario; built-ins: " + ", ".join(scenarios.builtin_names()))
    fixed = spec.read("set", [])
    names = _check_arm(src, scenario) or (scenario, tuple(fixed))
    for i, item in enumerate(fixed):
        key, sep, _ = item.partition("=")
        if not sep:
            raise ReconfsimError.at(src, f"set[{i}]", f"expected TABLE.KEY=VALUE, got {item!r}")
        if len(names) == 3:  # an arm's, by its schema; the others' by their loader, below
            _schema_kind(src, f"set[{i}]", key.strip(), names)
    try:
        scenarios.load(scenario, fixed)
    except ReconfsimError as exc:
        raise ReconfsimError.at(src, "scenario", f"the base scenario with set does not load: "
                                f"{exc}") from None
    return scenario, fixed, names


def _grid(grid: Fields, names) -> dict:
    """``[grid]``: key -> its values, each of the scenario key's TOML type."""
    for key, values in grid.values.items():
        where = f"grid.{key}"
        kind = _schema_kind(grid.src, where, key, names)
        if not isinstance(values, list):
            raise ReconfsimError.at(grid.src, where, f"must be an array of values, got "
                                    f"{show(values)}")
        if not values:
            raise ReconfsimError.at(grid.src, where, "is empty; give at least one value")
        for i, value in enumerate(values):
            kind.check_type(grid.src, f"{where}[{i}]", value)
    return dict(grid.values)


def _random(rnd: Fields, grid: dict, names) -> tuple[int | None, int, dict]:
    """(count, seed, key -> (low, high, scale)) of ``[random]``."""
    src, ranges = rnd.src, {}
    for key, table in rnd.values.items():
        if key in ("count", "seed"):
            continue
        where = f"random.{key}"
        kind = _schema_kind(src, where, key, names)
        drawn = RANGE.open(src, where, table)
        scale = drawn.read("scale", "linear")
        drawn_type = int if scale == "integer" else float
        if drawn_type not in kind.types:
            raise ReconfsimError.at(src, where, "draws integers: the key must take an integer"
                                    if scale == "integer" else
                                    "draws numbers: the key must be numeric")
        lo, hi = (_required(drawn, k) for k in ("low", "high"))
        if scale == "integer":
            for name, bound in (("low", lo), ("high", hi)):
                if not float(bound).is_integer():
                    raise ReconfsimError.at(src, f"{where}.{name}", f"must be an integer for "
                                            f"scale = \"integer\", got {bound:g}")
            lo, hi = int(lo), int(hi)
        if isinstance(kind, LoaderKey):  # numeric: the loader takes a number there
            kind.check_type(src, f"{where}.low", drawn_type(lo))
        if lo > hi:
            raise ReconfsimError.at(src, where, f"low must be <= high, got low = {lo:g}, "
                                    f"high = {hi:g}")
        if scale == "log" and not lo > 0:
            raise ReconfsimError.at(src, f"{where}.low", f"must be > 0 for scale = \"log\", "
                                    f"got {lo:g}")
        if key in grid:
            raise ReconfsimError.at(src, where, "is also in [grid]; vary a key in one only")
        ranges[key] = (lo, hi, scale)
    count = rnd.get("count")
    if ranges and count is None:
        raise ReconfsimError.at(src, "random.count", "required with random keys: the number "
                                "of draws, an integer >= 1")
    if ranges or count is not None:
        COUNT.check(src, "random.count", count)
        if not ranges:
            raise ReconfsimError.at(src, "random", "count given but no key to draw")
    seed = rnd.get("seed", 0)
    SEED.check(src, "random.seed", seed)
    return count, seed, ranges


def _required(table: Fields, key: str) -> float:
    if key not in table:
        raise ReconfsimError.at(table.src, table.at(key), "required")
    return table.read(key)


def _mark(mark: Fields, grid: dict, ranges: dict, names) -> tuple[dict, str]:
    """(key -> value, label) of ``[mark]``: a point of the varied keys, in the swept ones."""
    src = mark.src
    label = LABEL.read(src, "mark.label", mark.get("label", ""))
    point = {k: v for k, v in mark.values.items() if k != "label"}
    for key, value in point.items():
        if key not in grid and key not in ranges:
            raise ReconfsimError.at(src, f"mark.{key}", "not a varied key; allowed: "
                                    + ", ".join(list(grid) + list(ranges)))
        kind = _schema_kind(src, f"mark.{key}", key, names)
        # a drawn key's mark is a number within the drawn range (a table per coordinate is not)
        (RANGE.fields["low"] if key in ranges else kind).check_type(src, f"mark.{key}", value)
        _check_marked(src, key, value, grid, ranges)
    return point, label


def _check_arm(src: str, scenario: str) -> tuple[tuple[str, ...], ...] | None:
    """For an arm scenario, the names its by-name keys take: (the arm's psi labels, the xacro
    arguments of ``arm.args``, its motors); None for a mission or a mechanism (their keys are
    checked by their loaders, :class:`LoaderKey`)."""
    from .. import scenarios
    from ..arm.model import xacro_defaults
    from ..arm.description import CANONICAL
    from ..scenarios.arm import PSI_NAMES

    try:
        base = scenarios.load(scenario)
    except ReconfsimError:
        return PSI_NAMES, (), CANONICAL.active  # reported by the caller, with the overrides
    if base.mode in scenarios.MODES:
        desc = base.arm
        args = () if desc.canonical or desc.model_path.suffix != ".xacro" else \
            tuple(sorted(xacro_defaults(desc.model_path)))
        return desc.labels, args, desc.active
    return None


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
            elif scale == "integer":  # x in [0, 1): each of the hi - lo + 1 integers alike
                draw[key] = min(hi, lo + int(math.floor(x * (hi - lo + 1))))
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
