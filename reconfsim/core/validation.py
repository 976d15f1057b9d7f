"""The structural checks of configuration values: each malformed value one line naming the file,
the key and what is allowed (:class:`ReconfsimError`), whatever its type, size or depth.

A :class:`Kind` is the structure a value must have (a number, an array of strings, a table of
numbers, ...); :func:`check_keys` walks a table against a schema of kinds (plain ``float``,
``str``, ``bool``, ``list``, ``dict`` mean the obvious kind); :func:`number` turns a value into a
finite float within bounds (a TOML integer beyond the float range included); :func:`parse_toml`
turns tomllib's other failures (nesting deeper than Python's recursion limit, integers of more
than 4300 digits) into the same one-line error.
"""

from __future__ import annotations

import math
import reprlib
import tomllib
from pathlib import Path
from typing import Any, Callable, NamedTuple

from .errors import ReconfsimError


class Kind(NamedTuple):
    """The structure a scenario value must have: a label for messages and its test."""

    label: str
    test: Callable[[Any], bool]


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# on_collision: a contact is reported; or it also stops the run there (partial, exit 3)
ON_COLLISION = ("warn", "stop")
NUMBER = Kind("number", is_number)
STRING = Kind("string", lambda v: isinstance(v, str))
BOOLEAN = Kind("boolean (true or false)", lambda v: isinstance(v, bool))
STRINGS = Kind("array of strings", lambda v: isinstance(v, list)
               and all(isinstance(x, str) for x in v))
NUMBERS = Kind("array of numbers", lambda v: isinstance(v, list) and all(map(is_number, v)))
NUMBER_TABLE = Kind("table of numbers", lambda v: isinstance(v, dict)
                    and all(map(is_number, v.values())))
NUMBER_OR_TABLE = Kind("number or table of numbers",
                       lambda v: is_number(v) or NUMBER_TABLE.test(v))
TABLES_OF_NUMBERS = Kind("array of tables of numbers", lambda v: isinstance(v, list)
                         and all(NUMBER_TABLE.test(x) for x in v))
TABLES = Kind("array of tables ([[...]])", lambda v: isinstance(v, list)
              and all(isinstance(x, dict) for x in v))
# plain types in SCHEMA mean the obvious kind
PLAIN = {float: NUMBER, str: STRING, bool: BOOLEAN, list: Kind("array", lambda v: isinstance(
    v, list)), dict: Kind("table", lambda v: isinstance(v, dict))}


# The [sim] table of every kind of scenario (the arm's, a mechanism's)
SIM_SCHEMA: dict[str, Any] = {
    "duration": NUMBER, "integrator": STRING, "dt": NUMBER, "rtol": NUMBER, "atol": NUMBER,
    "max_step": NUMBER, "gravity": NUMBERS, "drift_compensation": BOOLEAN}

# Physical bounds (lo, hi) of numeric values, SI units; a per-coordinate table entry takes its
# table's bounds. They keep every run's arithmetic finite and its meaning physical: gains and
# rates 1e5 times the paper's (Kp = 5, Kd = 30, K_omega = 10 1/s) are still allowed; a step below
# 1 us resolves nothing the closed loop has (its fastest pole is about -214 1/s); an absolute
# tolerance below 1e-15 is below the round-off of the O(1) m, rad, m/s states.
BOUNDS: dict[str, tuple[float, float]] = {
    "control.kp": (0.0, 1e6), "control.kd": (0.0, 1e6),   # [N/m, N m/rad], [N s/m, N m s/rad]
    "control.self_motion_damping": (0.0, 1e6),            # [N m s/rad]
    "estimator.gain": (0.0, 1e6),                         # [1/s]
    "estimator.initial_error": (-10.0, 10.0),             # [m, rad]; prepare checks ranges
    "initial.theta": (-100.0, 100.0),                     # [rad]; prepare checks joint ranges
    "initial.psi": (-100.0, 100.0), "target.psi": (-100.0, 100.0),  # [m, rad]; likewise
    "target.waypoints": (-100.0, 100.0),                  # [m, rad]; prepare checks ranges
    "target.speed_limit": (0.0, 1e3),                     # [m/s, rad/s]; and > 0
    "free.kinetic_energy": (1e-12, 1e3),                  # [J]; the paper's K0 = 3.2e-2 J
    "free.psi_rate": (-1e6, 1e6),                         # a direction: only ratios matter
    "sim.duration": (1e-6, 1e7),                          # [s]
    "sim.dt": (1e-6, 1e3),                                # [s]; and dt <= duration
    "sim.atol": (1e-15, 1.0),
    "sim.max_step": (1e-9, math.inf),                     # [s]; and >= dt / 1000
    "sim.gravity": (-1e3, 1e3),                           # [m/s^2] per component (~100 g)
}
# relative tolerances: below 100 eps the error control only sees round-off; at 1 or above it
# controls nothing
RTOL_RANGE = (100 * 2.220446049250313e-16, 1.0)
# Bounds of the xacro arguments ([m], [kg/m], [kg], [kg m^2], [rad]): below them the inertia
# matrix loses its digits (a 1e-300 kg joint makes K = NaN), above them nothing is an arm.
# ``model.check_model_args`` then checks the construction (length_max reachable, ...).
MODEL_BOUNDS: dict[str, tuple[float, float]] = {
    **{k: (0.0, 100.0) for k in ("d1", "d4", "d5", "d6")},
    **{k: (1e-3, 100.0) for k in ("outer_length", "inner_length", "housing_length",
                                  "length_min", "length_max", "satellite_size")},
    "tube_radius": (1e-4, 10.0), "tube_density": (1e-3, 1e5), "joint_mass": (1e-3, 1e5),
    "joint_inertia": (1e-9, 1e5), "angle_limit": (1e-3, 100.0), "extra_modules": (0, 64),
}

def parse_override(item: str, src: str) -> tuple[list[str], Any]:
    """A ``--set KEY.PATH=VALUE`` string as (the key's parts, the TOML value); a bare word is a
    string. A malformed item or a hostile value (nesting, 5000 digits) is the one-line error."""
    key, sep, value = item.partition("=")
    parts = key.strip().split(".")
    if not sep or not all(p.strip() for p in parts):
        # named by --set, as the other --set errors are (the scenario file is not at fault)
        raise ReconfsimError.at("--set", item, "expected TABLE.KEY=VALUE, e.g. sim.duration=120")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()  # a bare word: take it as a string
    except (RecursionError, ValueError):
        parse_toml(f"v = {value.strip()}", "--set", key.strip())  # raises the one-line error
    return [p.strip() for p in parts], parsed


# An input file (a scenario, a sweep spec) is a few hundred bytes: refuse what cannot be one.
MAX_FILE_BYTES = 2**20


def read_toml(path: Path, what: str) -> dict:
    """The table of the TOML file at ``path``, named by its file name in errors; ``what`` says
    what it should be ("scenario file", "sweep spec") when it is too large to be one."""
    src = path.name
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ReconfsimError.at(src, "file", f"larger than {MAX_FILE_BYTES} bytes: not a "
                                    f"{what}")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReconfsimError.at(src, "file", f"cannot read: {exc}") from None
    # malformed, nested too deeply or a 5000-digit integer: the one-line error
    return parse_toml(text, src, "toml")


def parse_toml(text: str, src: str, key: str) -> dict:
    """tomllib.loads with its other failures (nesting deeper than Python's recursion limit, an
    integer of more than 4300 digits) turned into the one-line error too."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ReconfsimError.at(src, key, f"malformed TOML: {exc}") from None
    except RecursionError:
        raise ReconfsimError.at(src, key, "nested too deeply (a scenario nests tables at most "
                                "2 deep)") from None
    except ValueError as exc:  # int("1" * 5000): Python's integer-string conversion limit
        raise ReconfsimError.at(src, key, f"not a usable TOML value: {exc}") from None


def check_keys(table: dict, schema: dict, src: str, prefix: str) -> None:
    for key, value in table.items():
        where = f"{prefix}{key}"
        if key not in schema:
            raise ReconfsimError.at(src, where, "unknown key; allowed: " + one_of(schema))
        kind = schema[key]
        if isinstance(kind, dict):
            if not isinstance(value, dict):
                raise ReconfsimError.at(src, where, "must be a table")
            check_keys(value, kind, src, where + ".")
            continue
        alternatives = kind if isinstance(kind, tuple) and not isinstance(kind, Kind) \
            else (kind,)
        kinds = [PLAIN.get(k, k) for k in alternatives]
        if not any(k.test(value) for k in kinds):
            names = " or ".join(k.label for k in kinds)
            article = "an" if names[:1] in "aeiou" else "a"
            raise ReconfsimError.at(src, where, f"must be {article} {names}, got {show(value)}")


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 3, 40, 40, 40


def show(value: Any) -> str:
    """A short repr for a message: deep or long values are elided, never raise."""
    if isinstance(value, bool):  # as the file spells it
        return "true" if value else "false"
    if isinstance(value, int) and value.bit_length() > 130:
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    try:
        return _REPR.repr(value)
    except (ValueError, RecursionError):
        return f"a {type(value).__name__}"


def number(src: str, key: str, value: Any, bounds: tuple[float, float] | None = None) -> float:
    """A finite float, within ``bounds`` [lo, hi] if given; else the one-line error."""
    if not is_number(value):
        raise ReconfsimError.at(src, key, f"must be a number, got {show(value)}")
    try:
        x = float(value)
    except OverflowError:  # a TOML integer beyond the float range
        raise ReconfsimError.at(src, key, f"must be a number in the float range, got "
                                f"{show(value)}") from None
    if not math.isfinite(x):
        raise ReconfsimError.at(src, key, f"must be finite, got {value!r}")
    if bounds is not None and not bounds[0] <= x <= bounds[1]:
        raise ReconfsimError.at(src, key, f"must be in [{bounds[0]:g}, {bounds[1]:g}], "
                                f"got {x:g}")
    return x


def text(src: str, key: str, value: str, longest: int) -> None:
    """Names and descriptions are printed, and a name names a folder: printable text (a
    description may hold tabs and newlines) of a sane length. A key whose last part is
    ``name`` (``name``, ``closure[0].name``, ``phase[2] (unlock).name``) is a name: one line,
    not blank."""
    is_name = key.rsplit(".", 1)[-1] == "name"
    printable = value.isprintable() if is_name else \
        value.replace("\n", " ").replace("\t", " ").isprintable()
    if not printable:
        raise ReconfsimError.at(src, key, "must be printable text (no NUL or control "
                                "characters)")
    if len(value) > longest or (is_name and not value.strip()):
        raise ReconfsimError.at(src, key, f"must hold 1 to {longest} characters, got "
                                f"{len(value)}")


def one_of(names, none: str = "none") -> str:
    """``names`` joined for an "allowed: ..." message; ``none`` says why there are none, so
    that a refusal never ends in an empty list."""
    names = [str(n) for n in names]
    return ", ".join(names) if names else none
