"""The one validation layer of the input files (scenarios of every kind, sweep specs): typed
keys, each declaring its structure, its bounds and its one-line error ``FILE: KEY: what is
allowed`` (:meth:`ReconfsimError.at`), whatever the value's type, size or depth.

A schema is a :class:`Table` of typed keys: :class:`Number` (finite, within bounds, optionally
> 0), :class:`Integer`, :class:`Text`, :class:`Choice` (a string from a set), :class:`Flag`,
:class:`Numbers` and :class:`Strings` (arrays, of a given length, from a set: :class:`Subset`),
:class:`NumberTable` (a table of numbers by name: per coordinate, per joint, per model
argument), :class:`Either`, nested :class:`Table` and arrays of tables (:class:`Tables`). Every
key answers three questions, each with its own message: its TOML type (:meth:`Key.check_type`,
what a sweep checks of a varied key), its structure (:meth:`Key.check`, what a loader checks of
the whole file before reading it) and its value (:meth:`Key.read`: the structure, then
finiteness, bounds, lengths and choices). :class:`Fields` reads one table of a file key by key.
:func:`parse_toml` and :func:`read_toml` turn tomllib's failures (nesting deeper than Python's
recursion limit, integers of more than 4300 digits) into the same one-line error;
:func:`parse_override` reads ``--set``.
"""

from __future__ import annotations

import math
import reprlib
import tomllib
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from .errors import ReconfsimError


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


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


def article(label: str) -> str:
    """``label`` with its indefinite article: "a number", "an array of strings"."""
    return ("an " if label[:1] in "aeiou" else "a ") + label


# the TOML types a key takes, as Python types, by their names in messages
TYPE_NAMES = {float: "number", int: "integer", str: "string", bool: "boolean", list: "array",
              dict: "table"}


class Key:
    """A typed key: what its value must be.

    Attributes:
        label: a noun phrase for messages ("number", "array of strings"): "must be a LABEL".
        types: the TOML types of its values, as Python types (``float`` for a number).
    """

    label = "value"
    types: tuple[type, ...] = ()

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` has this key's structure (the types of its entries included)."""
        return isinstance(value, self.types)

    def check_type(self, src: str, where: str, value: Any) -> None:
        """Raise unless ``value`` is of one of this key's TOML types, a number finite: what a
        sweep checks of a varied key (each point is then loaded as a scenario, checked whole)."""
        if float in self.types and is_number(value):
            number(src, where, value)  # finite and in the float range (a 400-digit integer is not)
            return
        if any(t is not float and isinstance(value, t) for t in self.types):
            return
        names = " or ".join(TYPE_NAMES[t] for t in self.types)
        raise ReconfsimError.at(src, where, f"must be {article(names)}, got {show(value)}")

    def check(self, src: str, where: str, value: Any) -> None:
        """Raise unless ``value`` has this key's structure: what a loader checks of every key of
        a file before it reads any."""
        if not self.accepts(value):
            raise ReconfsimError.at(src, where, f"must be {article(self.label)}, got "
                                    f"{show(value)}")

    def read(self, src: str, where: str, value: Any) -> Any:
        """The value as the program uses it, every condition of this key checked."""
        self.check(src, where, value)
        return value


class Number(Key):
    """A finite number [SI], within ``bounds`` (lo, hi) if given.

    Args:
        bounds: the physical range [lo, hi], or [lo, hi) with ``open_above``.
        positive: > 0 as well, said before the bounds (the usual mistake, said plainly).
        unlimited: +inf allowed too, meaning no limit (an upper bound of inf).
    """

    label = "number"
    types = (float,)

    def __init__(self, bounds: tuple[float, float] | None = None, positive: bool = False,
                 open_above: bool = False, unlimited: bool = False):
        self.bounds, self.positive = bounds, positive
        self.open_above, self.unlimited = open_above, unlimited

    def accepts(self, value: Any) -> bool:
        return is_number(value)

    def read(self, src: str, where: str, value: Any) -> float:
        if self.unlimited and isinstance(value, float) and value == math.inf:
            return value
        # NaN falls through to "must be finite"
        if self.positive and is_number(value) and value == value and not value > 0:
            raise ReconfsimError.at(src, where, f"must be > 0, got {show(value)}")
        if not self.open_above:
            return number(src, where, value, self.bounds)
        x = number(src, where, value)
        lo, hi = self.bounds
        if not lo <= x < hi:
            raise ReconfsimError.at(src, where, f"must be in [{lo:g}, {hi:g}), got {x:g}")
        return x


class Integer(Key):
    """An integer >= ``lo`` (a count, a seed)."""

    types = (int,)

    def __init__(self, lo: int):
        self.lo, self.label = lo, f"integer >= {lo}"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= self.lo


class Flag(Key):
    """true or false."""

    label = "boolean (true or false)"
    types = (bool,)


class Text(Key):
    """A string; with ``longest``, printable text of at most that many characters (a key named
    ``name`` is a name: one line, not blank; see :func:`text`)."""

    label = "string"
    types = (str,)

    def __init__(self, longest: int | None = None):
        self.longest = longest

    def read(self, src: str, where: str, value: Any) -> str:
        self.check(src, where, value)
        if self.longest is not None:
            text(src, where, value, self.longest)
        return value


class Choice(Key):
    """A string from ``options``; ``note`` ends the refusal (where else the value belongs)."""

    label = "string"
    types = (str,)

    def __init__(self, options: Sequence[str], note: str = ""):
        self.options, self.note = tuple(options), note

    def accepts(self, value: Any) -> bool:
        return isinstance(value, str) and value in self.options

    def check(self, src: str, where: str, value: Any) -> None:
        if not self.accepts(value):
            raise ReconfsimError.at(src, where, f"must be one of {', '.join(self.options)}, "
                                    f"got {show(value)}{self.note}")


class Strings(Key):
    """An array of strings, from ``options`` if given (the label says so; :class:`Subset` also
    checks it)."""

    types = (list,)

    def __init__(self, options: Sequence[str] | None = None, label: str | None = None):
        self.options = None if options is None else tuple(options)
        self.label = label or ("array of strings" if options is None else
                               f"array of strings from {', '.join(options)}")

    def accepts(self, value: Any) -> bool:
        return isinstance(value, list) and all(isinstance(x, str) for x in value)


class Subset(Strings):
    """Distinct names from ``options``, at least one (``what`` names one: "cylinder"; ``empty``
    says why one is needed); read in the order of ``options``."""

    def __init__(self, options: Sequence[str], what: str, empty: str = ""):
        super().__init__(options)
        self.what, self.empty = what, empty

    def read(self, src: str, where: str, value: Any) -> tuple[str, ...]:
        self.check(src, where, value)
        allowed = ", ".join(self.options)
        if not value:
            why = f" ({self.empty})" if self.empty else ""
            raise ReconfsimError.at(src, where, f"must name at least one {self.what}{why}; "
                                    f"allowed: {allowed}")
        for name in value:
            if name not in self.options:
                raise ReconfsimError.at(src, where, f"unknown {self.what} {name!r}; allowed: "
                                        f"{allowed}")
        if len(set(value)) != len(value):
            raise ReconfsimError.at(src, where, f"{self.what}s must be distinct, got {value}")
        return tuple(x for x in self.options if x in value)


class Numbers(Key):
    """An array of numbers, each an ``item``; of ``n`` of them (``what``: "angles [rad]") if
    given. Read as a tuple, an entry at fault named by its index (``sim.gravity[2]``)."""

    types = (list,)

    def __init__(self, item: Number | None = None, n: int | None = None,
                 what: str = "numbers"):
        self.item, self.n, self.what = item or Number(), n, what
        self.label = f"array of {what}" if n is None else f"array of {n} {what}"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, list) and all(map(is_number, value))

    def read(self, src: str, where: str, value: Any, n: int | None = None
             ) -> tuple[float, ...]:
        """The numbers, ``n`` of them if given (a length known from the file: one per reference
        coordinate), else the key's own ``n``."""
        n = self.n if n is None else n
        if not isinstance(value, list):
            raise ReconfsimError.at(src, where, f"must be {article(self.label)}, got "
                                    f"{show(value)}")
        if n is not None and len(value) != n:
            raise ReconfsimError.at(src, where, f"must hold {n} {self.what}, got {len(value)}")
        return tuple(self.item.read(src, f"{where}[{i}]", x) for i, x in enumerate(value))


class NumberTable(Key):
    """A table of numbers by name: per coordinate, per joint, per model argument. The names
    allowed depend on the file (the unlocked cylinders, the model's joints), so the reader
    gives them; ``unknown`` says what a name not among them is ("unknown joint").

    Args:
        item: the :class:`Number` of every entry, or a mapping name -> Number (a name not in
            it: any finite number).
    """

    label = "table of numbers"
    types = (dict,)

    def __init__(self, item: Number | Mapping[str, Number] | None = None,
                 unknown: str = "unknown key"):
        self.item, self.unknown = item or Number(), unknown

    def accepts(self, value: Any) -> bool:
        return isinstance(value, dict) and all(map(is_number, value.values()))

    def refusal(self, name: str, names: Sequence[str], none: str) -> str:
        """What is said of an entry ``name`` not among ``names``."""
        return f"{self.unknown}; allowed: {one_of(names, none)}"

    def entry(self, name: str) -> Number:
        return self.item.get(name, Number()) if isinstance(self.item, Mapping) else self.item

    def read(self, src: str, where: str, value: Any, names: Sequence[str] | None = None,
             none: str = "none") -> dict[str, float]:
        """Each entry checked in turn, named ``WHERE.NAME``; ``names``: those allowed (None:
        any)."""
        if not isinstance(value, dict):
            raise ReconfsimError.at(src, where, f"must be {article(self.label)}, got "
                                    f"{show(value)}")
        out = {}
        for name, x in value.items():
            if names is not None and name not in names:
                raise ReconfsimError.at(src, f"{where}.{name}", self.refusal(name, names, none))
            out[name] = self.entry(name).read(src, f"{where}.{name}", x)
        return out


class ArrayTable(Key):
    """A table of arrays of numbers by name (a timed path's values per coordinate or motor),
    each entry an array of ``item`` numbers; the reader gives the names allowed and the length."""

    label = "table of arrays of numbers"
    types = (dict,)

    def __init__(self, item: Number | None = None, unknown: str = "unknown key"):
        self.item, self.unknown = Numbers(item or Number()), unknown

    def accepts(self, value: Any) -> bool:
        return isinstance(value, dict) and all(map(self.item.accepts, value.values()))

    def read(self, src: str, where: str, value: Any, names: Sequence[str],
             n: int) -> dict[str, tuple[float, ...]]:
        """Exactly the entries ``names``, each of ``n`` numbers, named ``WHERE.NAME[i]``."""
        if not isinstance(value, dict):
            raise ReconfsimError.at(src, where, f"must be {article(self.label)}, got "
                                    f"{show(value)}")
        for name in value:
            if name not in names:
                raise ReconfsimError.at(src, f"{where}.{name}", f"{self.unknown}; allowed: "
                                        + one_of(names))
        missing = [x for x in names if x not in value]
        if missing:
            raise ReconfsimError.at(src, where, "needs every one of " + ", ".join(names)
                                    + "; missing " + ", ".join(missing))
        return {name: self.item.read(src, f"{where}.{name}", value[name], n) for name in names}


class Groups(Key):
    """A table of arrays of strings by name (an arm's lock groups: a name -> its joints)."""

    label = "table of arrays of strings"
    types = (dict,)

    def accepts(self, value: Any) -> bool:
        return isinstance(value, dict) and all(
            isinstance(v, list) and all(isinstance(x, str) for x in v) for v in value.values())

    def read(self, src: str, where: str, value: Any) -> dict[str, tuple[str, ...]]:
        """Each entry an array of strings, named ``WHERE.NAME``; at least one entry."""
        if not isinstance(value, dict) or not value:
            raise ReconfsimError.at(src, where, f"must be a non-empty {self.label}, got "
                                    f"{show(value)}")
        out = {}
        for name, items in value.items():
            if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
                raise ReconfsimError.at(src, f"{where}.{name}", "must be an array of strings, "
                                        f"got {show(items)}")
            out[name] = tuple(items)
        return out


class Either(Key):
    """One of ``alternatives`` (a number or a table of numbers per coordinate), read as the
    first whose TOML type the value has (else as the first)."""

    def __init__(self, *alternatives: Key):
        self.alternatives = alternatives
        self.label = " or ".join(k.label for k in alternatives)
        self.types = tuple(t for k in alternatives for t in k.types)

    def accepts(self, value: Any) -> bool:
        return any(k.accepts(value) for k in self.alternatives)

    def read(self, src: str, where: str, value: Any, *context: Any) -> Any:
        """Read by the alternative of the value's type; ``context`` goes to it (the names of a
        table)."""
        kind = next((k for k in self.alternatives if isinstance(value, k.types)),
                    self.alternatives[0])
        return kind.read(src, where, value, *context)


def key_at(where: str, key: str) -> str:
    """The full name of ``key`` in the table at ``where`` ("" at the top)."""
    return f"{where}.{key}" if where else key


class Table(Key):
    """A table of typed keys, unknown keys refused; ``fields`` None: any keys (the reader
    checks them)."""

    types = (dict,)

    def __init__(self, fields: Mapping[str, Key] | None = None, label: str = "table"):
        self.fields, self.label = fields, label

    def open(self, src: str, where: str, value: Any) -> Fields:
        """The table's reader, once ``value`` is a table and each of its keys known."""
        if not isinstance(value, dict):
            raise ReconfsimError.at(src, where or "toml", f"must be {article(self.label)}, "
                                    f"got {show(value)}")
        for key in value if self.fields is not None else ():
            if key not in self.fields:
                raise ReconfsimError.at(src, key_at(where, key), self.unknown(key))
        return Fields(self, src, where, value)

    def unknown(self, key: str) -> str:
        """What is said of a ``key`` the table does not have: the keys it has. ``theta[0]`` or
        ``closure[0]``, an entry of an array, is no key of its own: the array is allowed as a
        whole."""
        array = key.split("[", 1)[0]
        kind = self.fields.get(array) if "[" in key else None
        if kind is None or list not in kind.types:
            return "unknown key; allowed: " + one_of(self.fields)
        others = [k for k in self.fields if k != array]
        if isinstance(kind, Tables) and isinstance(kind.entry, Table):
            whole = (f"{array} = [{{...}}, ...]; an array of tables [[{array}]], its entries "
                     "edited in the file")
        else:
            whole = f"{array} = [...]; {article(kind.label)}"
        return (f"unknown key; allowed: {', '.join(others)}{', or ' if others else ''}{array} "
                f"as a whole ({whole})")

    def check(self, src: str, where: str, value: Any) -> None:
        """Every key's structure, in the file's order, the nested tables' too."""
        self.open(src, where, value)
        for key, x in value.items() if self.fields is not None else ():
            self.fields[key].check(src, key_at(where, key), x)


class Tables(Key):
    """An array of tables (``[[...]]``), each an ``entry`` table. The entries' keys are checked
    as each entry is read (:meth:`entries`), not with the file's structure: what an entry may
    hold can depend on the entry (a mission's phase, on its kind)."""

    types = (list,)

    def __init__(self, entry: Table | None = None, label: str = "array of tables ([[...]])"):
        self.entry, self.label = entry or Table(), label

    def accepts(self, value: Any) -> bool:
        return isinstance(value, list) and all(self.entry.accepts(x) for x in value)

    def entries(self, src: str, where: str, value: Any) -> Iterator[Fields]:
        """A reader of each entry in turn, named ``WHERE[i]``, its keys checked as it is
        reached."""
        self.check(src, where, value)
        for i, x in enumerate(value):
            self.entry.check(src, f"{where}[{i}]", x)
            yield self.entry.open(src, f"{where}[{i}]", x)


class Fields:
    """One table of a file read key by key against its :class:`Table`: each value read by its
    key's type, named ``TABLE.KEY`` in errors."""

    def __init__(self, schema: Table, src: str, where: str, values: dict):
        self.schema, self.src, self.where, self.values = schema, src, where, values

    def at(self, key: str) -> str:
        """The full name of ``key`` in messages."""
        return key_at(self.where, key)

    def __contains__(self, key: str) -> bool:
        return key in self.values

    def get(self, key: str, default: Any = None) -> Any:
        """The value as written (``default`` if absent), unchecked."""
        return self.values.get(key, default)

    def read(self, key: str, default: Any = None, *context: Any) -> Any:
        """The value of ``key`` read by its type (``default`` if absent; absent with no
        default: required). ``context``: what the type's reader needs (the names of a
        :class:`NumberTable`)."""
        kind = self.schema.fields[key]
        value = self.values.get(key, default)
        if value is None:
            raise ReconfsimError.at(self.src, self.at(key), f"required: {article(kind.label)}")
        return kind.read(self.src, self.at(key), value, *context)

    def table(self, key: str) -> Fields:
        """The reader of the nested table ``key`` (an empty one if absent)."""
        return self.schema.fields[key].open(self.src, self.at(key), self.values.get(key, {}))
