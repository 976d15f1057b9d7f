"""What the tests of every kind share: writing scenarios as TOML, running the command line
in-process or as a user does, and the contract every run keeps whatever its input (README.md,
"Commands"): exit 2 with one line naming file, key and what is allowed, before anything is
simulated and with nothing written; exit 3 with the computed part saved when a run stops early;
exit 1 only for a bug (never found by these tests); no traceback without ``--debug``. Also the
seeded mutations of the built-in files the fuzzes of missions, mechanisms and sweep specs
share."""

from __future__ import annotations

import copy
import json
import math
import os
import random
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path

import reconfsim as rs
from reconfsim import cli

SHORT = {"duration": 0.1, "dt": 0.005}  # 21 samples: a run costs ~0.1 s once compiled
TARGET = {"psi": {"L1": 1.9, "alpha1": math.pi, "L2": 1.9, "alpha2": 0.0}}


def toml(d: dict, prefix: str = "") -> str:
    """A minimal TOML writer (top-level keys, tables, one level of sub-tables, inline values)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict) and not prefix:
            tables.append((k, v))
        else:
            lines.append(f"{k} = {toml_value(v)}")
    for k, v in tables:
        lines.append(f"[{k}]")
        lines.append(toml(v, k))
    return "\n".join(lines) + "\n"


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if not isinstance(v, float) or math.isfinite(v) else \
            {"nan": "nan", "inf": "inf", "-inf": "-inf"}[repr(v)]
    if isinstance(v, str):
        return json.dumps(v)  # JSON's escapes are TOML's basic-string escapes
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def strict_json(path: Path):
    """The JSON file at ``path``, refusing NaN and infinities (which JSON has not)."""
    def refuse(name):
        raise AssertionError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def listing(folder: Path) -> list[str]:
    """Every path below ``folder``, relative to it, sorted."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def run_main(args: list[str], capsys) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of the command line ``args``, run in this process."""
    rc = cli.main(args)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def check_contract(rc: int, out: str, err: str, result: Path, work: Path, before: list[str]):
    """What every run must satisfy, whatever its input."""
    assert rc in (0, 2, 3), (rc, err)
    assert "Traceback" not in err and "internal error" not in err, err
    lines = err.strip().splitlines()
    if rc == 2:
        assert len(lines) == 1 and lines[0].startswith("error: "), err
        assert out == "", out  # refused before anything was printed or simulated
        assert listing(work) == before, "a refused run wrote something"
        return None
    assert len(lines) == (1 if rc == 3 else 0), err
    res = rs.read_result(result)
    for path in result.rglob("*.json"):
        strict_json(path)
    assert not [p for p in result.parent.iterdir() if ".staging-" in p.name]
    return res


def run_cli(*args, env=None, timeout=300):
    """``python -m reconfsim ARGS`` in a fresh process, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def unfold(**sim) -> dict:
    """A short unfold (21 samples), ``sim`` changed."""
    return {"name": "u", "target": {"psi": dict(TARGET["psi"])}, "sim": {**SHORT, **sim}}


def energy(**free) -> dict:
    """A short energy test (free motion), ``free`` changed."""
    return {"name": "e", "mode": "free", "free": free, "sim": dict(SHORT)}


def builtin(name: str) -> dict:
    """The parsed built-in scenario file ``name``."""
    path = resources.files("reconfsim.scenario_files") / f"{name}.toml"
    return tomllib.loads(path.read_text(encoding="utf-8"))



HOSTILE = [1e-320, -1e-320, 1e308, -1e308, 10**400, -(10**30), 0, -1, 0.5, 3, math.nan,
           math.inf, -math.inf, True, "", "x", "\u0000", [], [["cyl1"]], [1.0] * 7, ["x", "y"],
           {}, {"L1": 1.0}, {"L9": 1.0}, {"L1": [1.0]}, {"a": {"b": 1}}, [{}], [[[[1.0]]]]]
SCALES = (1e-320, 1e-30, 1e-6, 0.1, 1.0, 3.0, 1e6, 1e30, 1e300, -1.0)


def _leaves(node, path=()):
    """Every (path, value) below ``node``: table keys and list indices."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in items:
        yield path + (k,), v
        if isinstance(v, (dict, list)):
            yield from _leaves(v, path + (k,))


def _scaled(value, factor):
    if isinstance(value, bool) or not isinstance(value, (int, float, list)):
        return None
    if isinstance(value, list):
        return [x * factor for x in value] if all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value) else None
    return value * factor


def _set_text(path: tuple) -> str | None:
    """The --set key of a path: phase[N].key... for a mission's phases, else dotted."""
    parts = []
    for k in path:
        if isinstance(k, int):
            if not parts:
                return None
            parts[-1] += f"[{k}]"
        else:
            parts.append(k)
    return ".".join(parts)


def mutate(rng: random.Random, sc: dict) -> tuple[list[str], list[str]]:
    """One to three mutations of ``sc`` in place (or as --set); returns (labels, overrides)."""
    labels, overrides = [], []
    for _ in range(rng.choice((1, 1, 2, 3))):
        leaves = list(_leaves(sc))
        op = rng.random()
        lists = [(p, v) for p, v in leaves if isinstance(v, list) and v
                 and all(isinstance(x, dict) for x in v)] + \
            ([(("phase",), sc["phase"])] if isinstance(sc.get("phase"), list) and sc["phase"]
             else [])
        if op < 0.15 and lists:  # reorder, drop, duplicate or empty a [[table]] list
            path, items = rng.choice(lists)
            how = rng.choice(("shuffle", "drop", "duplicate", "empty", "reverse"))
            if how == "shuffle":
                rng.shuffle(items)
            elif how == "drop":
                items.pop(rng.randrange(len(items)))
            elif how == "duplicate":
                items.insert(rng.randrange(len(items) + 1), copy.deepcopy(rng.choice(items)))
            elif how == "empty":
                items.clear()
            else:
                items.reverse()
            labels.append(f"{how} {_set_text(path)}")
            continue
        path, old = rng.choice(leaves)
        parent = sc
        for k in path[:-1]:
            parent = parent[k]
        if op < 0.22 and isinstance(parent, dict):  # an unknown key beside it
            parent["bogus_" + str(path[-1])] = 1.0
            labels.append(f"unknown {_set_text(path)}")
            continue
        if op < 0.28 and isinstance(parent, dict):
            del parent[path[-1]]
            labels.append(f"delete {_set_text(path)}")
            continue
        value = _scaled(old, rng.choice(SCALES)) if rng.random() < 0.5 else None
        if value is None:
            value = copy.deepcopy(rng.choice(HOSTILE))
        key = _set_text(path)
        labels.append(f"{key}={value!r}"[:50])
        if rng.random() < 0.3 and key and not isinstance(value, dict):
            overrides.append(f"{key}={toml_value(value)}")
        else:
            parent[path[-1]] = value
    return labels, overrides


# --- planar test mechanisms written as URDF: links along x, revolute joints about z -------
def planar_link(name: str, length: float, mass: float = 1.0) -> str:
    """A slender link along x from its frame: its centre of mass at length/2, izz of a rod."""
    i = mass * length**2 / 12
    return (f'<link name="{name}"><inertial><origin xyz="{length / 2} 0 0"/><mass '
            f'value="{mass}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" '
            f'iyz="0"/></inertial></link>')


def planar_joint(name: str, parent: str, child: str, x: float) -> str:
    """A revolute joint about z at x along the parent link (limits far out of the way)."""
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child '
            f'link="{child}"/><origin xyz="{x} 0 0"/><axis xyz="0 0 1"/><limit '
            f'lower="-100" upper="100" effort="1" velocity="1"/></joint>')


def point_frame(name: str, parent: str, x: float) -> str:
    """A massless link fixed at x along the parent: a frame a closure can hold."""
    return (f'<link name="{name}"/><joint name="{name}_fixed" type="fixed"><parent '
            f'link="{parent}"/><child link="{name}"/><origin xyz="{x} 0 0"/></joint>')


def refused_edit(tmp_path, capsys, text: str, edit: tuple[str, str]) -> str:
    """Run the scenario ``text`` with ``edit`` (old, new) applied once: it must be refused
    (exit 2) with nothing written; returns the one stripped error line."""
    assert edit[0] in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    out = tmp_path / "out"
    assert cli.main(["run", "--scenario", str(path), "--out", str(out)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and not out.exists(), err
    return err
