"""The one validation layer (reconfsim/core/validation.py): each typed key's verdict and its
one-line message, and the keys every kind of scenario shares read alike in each."""

from __future__ import annotations

import math

import pytest

from reconfsim.core.errors import ReconfsimError
from reconfsim.core.validation import (Choice, Either, Flag, Integer, Number, Numbers,
                                       NumberTable, Strings, Subset, Table, Tables, Text)
from reconfsim.scenarios.load import load

INNER = Table({"x": Number((0.0, 1.0))})
SCHEMA = Table({"n": Number((0.0, 10.0), positive=True), "tol": Number((1e-3, 1.0),
                                                                       open_above=True),
                "limit": Number((1e-3, math.inf), unlimited=True), "count": Integer(1),
                "name": Text(10), "kind": Choice(("a", "b"), note=" (c is elsewhere)"),
                "flag": Flag(), "names": Strings(("p", "q")), "pick": Subset(("p", "q"), "letter"),
                "v": Numbers(Number((-1.0, 1.0)), 3, "numbers [m]"),
                "by": NumberTable(Number((0.0, 5.0))),
                "gain": Either(Number(), NumberTable()), "inner": INNER,
                "rows": Tables(Table({"y": Flag()}))})


def refusal(key: str, value, *context) -> str:
    """The message of reading ``value`` as ``key`` of :data:`SCHEMA` in f.toml ("" if read)."""
    table = SCHEMA.open("f.toml", "", {key: value})
    try:
        table.read(key, None, *context)
    except ReconfsimError as exc:
        return str(exc)
    return ""


@pytest.mark.parametrize("key, value, message", [
    ("n", -1, "f.toml: n: must be > 0, got -1"),            # said before the bounds
    ("n", 0.0, "f.toml: n: must be > 0, got 0.0"),
    ("n", 11, "f.toml: n: must be in [0, 10], got 11"),
    ("n", math.nan, "f.toml: n: must be finite, got nan"),
    ("n", 10**400, "f.toml: n: must be a number in the float range, got an integer of about "
     "400 digits"),
    ("n", True, "f.toml: n: must be a number, got true"),
    ("tol", 1.0, "f.toml: tol: must be in [0.001, 1), got 1"),
    ("limit", math.inf, ""), ("limit", -math.inf, "f.toml: limit: must be finite, got -inf"),
    ("count", 0, "f.toml: count: must be an integer >= 1, got 0"),
    ("count", True, "f.toml: count: must be an integer >= 1, got true"),
    ("name", "a\0b", "f.toml: name: must be printable text (no NUL or control characters)"),
    ("name", " ", "f.toml: name: must hold 1 to 10 characters, got 1"),
    ("kind", "c", "f.toml: kind: must be one of a, b, got 'c' (c is elsewhere)"),
    ("kind", 1, "f.toml: kind: must be one of a, b, got 1 (c is elsewhere)"),
    ("flag", 1, "f.toml: flag: must be a boolean (true or false), got 1"),
    ("names", ["p", 1], "f.toml: names: must be an array of strings from p, q, got ['p', 1]"),
    ("pick", [], "f.toml: pick: must name at least one letter; allowed: p, q"),
    ("pick", ["r"], "f.toml: pick: unknown letter 'r'; allowed: p, q"),
    ("pick", ["p", "p"], "f.toml: pick: letters must be distinct, got ['p', 'p']"),
    ("v", 1.0, "f.toml: v: must be an array of 3 numbers [m], got 1.0"),
    ("v", [0.0], "f.toml: v: must hold 3 numbers [m], got 1"),
    ("v", [0.0, 2.0, 0.0], "f.toml: v[1]: must be in [-1, 1], got 2"),   # the entry named
    ("by", {"a": 6.0}, "f.toml: by.a: must be in [0, 5], got 6"),
    ("gain", [1.0], "f.toml: gain: must be a number, got [1.0]"),
    ("gain", {"a": "x"}, "f.toml: gain.a: must be a number, got 'x'"),
])
def test_each_key_says_what_is_allowed(key, value, message):
    assert refusal(key, value) == message


def test_the_names_of_a_table_are_the_readers():
    assert refusal("by", {"b": 1.0}, ("a",)) == "f.toml: by.b: unknown key; allowed: a"
    assert refusal("by", {"b": 1.0}, (), "none (no joints)") == \
        "f.toml: by.b: unknown key; allowed: none (no joints)"
    assert SCHEMA.open("f.toml", "", {"pick": ["q", "p"]}).read("pick") == ("p", "q")


def test_the_structure_of_a_whole_file_is_checked_before_it_is_read():
    """The file's order, nested tables included; an array of tables' entries when read."""
    with pytest.raises(ReconfsimError, match=r"^f\.toml: inner\.z: unknown key; allowed: x$"):
        SCHEMA.check("f.toml", "", {"n": -1, "inner": {"z": 1}})  # n's value is not structure
    with pytest.raises(ReconfsimError, match=r"^f\.toml: inner: must be a table, got 3$"):
        SCHEMA.check("f.toml", "", {"inner": 3})
    SCHEMA.check("f.toml", "", {"rows": [{"y": 1}]})
    rows = SCHEMA.fields["rows"].entries("f.toml", "rows", [{"y": True}, {"y": 1}])
    assert next(rows).read("y") is True
    with pytest.raises(ReconfsimError, match=r"^f\.toml: rows\[1\]\.y: must be a boolean"):
        next(rows)


@pytest.mark.parametrize("key, message", [
    ("v[0]", "unknown key; allowed: n, tol, limit, count, name, kind, flag, names, pick, by, "
     "gain, inner, rows, or v as a whole (v = [...]; an array of 3 numbers [m])"),
    ("rows[0]", "unknown key; allowed: n, tol, limit, count, name, kind, flag, names, pick, v, "
     "by, gain, inner, or rows as a whole (rows = [{...}, ...]; an array of tables [[rows]], "
     "its entries edited in the file)"),
    ("inner[0]", "unknown key; allowed: n, tol, limit, count, name, kind, flag, names, pick, v, "
     "by, gain, inner, rows"),
])
def test_an_entry_of_an_array_is_no_key(key, message):
    """``--set closure[0].frame=...`` listed closure among the allowed keys."""
    assert SCHEMA.unknown(key) == message


def test_a_varied_key_is_checked_for_its_toml_type_only():
    """A sweep checks its values' types; each point is loaded as a scenario, whole."""
    SCHEMA.fields["v"].check_type("s.toml", "grid.v[0]", [5.0])
    SCHEMA.fields["gain"].check_type("s.toml", "grid.gain[0]", {"a": 1.0})
    with pytest.raises(ReconfsimError, match=r"must be a number or table, got 'x'$"):
        SCHEMA.fields["gain"].check_type("s.toml", "grid.gain[0]", "x")
    with pytest.raises(ReconfsimError, match=r"must be a number in the float range"):
        SCHEMA.fields["n"].check_type("s.toml", "grid.n[0]", 10**400)


def verdict(scenario: str, overrides: list[str]) -> str | None:
    """None if ``scenario`` loads with ``overrides``, else its refusal after the file's name."""
    try:
        load(scenario, overrides)
    except ReconfsimError as exc:
        return str(exc).split(": ", 1)[1]
    return None


@pytest.mark.parametrize("item, refused", [
    ("sim.rtol=1.0", "sim.rtol: must be in [2.22045e-14, 1), got 1"),  # it controls nothing
    ("sim.max_step=inf", None),                                          # no limit
    ("sim.dt=-0.005", "sim.dt: must be > 0, got -0.005"),
    ("sim.atol=1e-16", "sim.atol: must be in [1e-15, 1], got 1e-16"),
    ("sim.integrator=RK4", "sim.integrator: must be one of rk4, adaptive, radau, got 'RK4'"),
    ("sim.gravity=[0.0, 0.0]", "sim.gravity: must hold 3 numbers [m/s^2], got 2"),
])
def test_the_sim_table_is_read_alike_in_every_kind(item, refused):
    """[sim] is declared once: a mission accepted rtol = 1 and refused max_step = inf, which a
    single run refuses and accepts."""
    assert {name: verdict(name, [item]) for name in ("unfold", "mission", "andrews")} == \
        dict.fromkeys(("unfold", "mission", "andrews"), refused)


def test_the_mode_of_a_file_decides_its_kind():
    """A mode of no kind is refused at mode, with the modes a file may have."""
    with pytest.raises(ReconfsimError, match=r"^unfold\.toml: mode: must be one of reconfigure, "
                       r"free, got 'mechanism' \(an arm scenario's modes; a mechanism is a file "
                       r"of its own, with mode = \"mechanism\"\)$"):
        load("unfold", ["mode=mechanism"])
