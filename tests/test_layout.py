"""The package's architecture as a rule on its import graph: subpackages in layers, each
importing only from the layers below it (every import counts: at module level, inside functions
and under ``if TYPE_CHECKING:``), modules of one subpackage among themselves, and no private name
(``_x``) imported from another module. reconfsim/__init__.py describes the layers."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import reconfsim

PACKAGE = Path(reconfsim.__file__).resolve().parent

# lowest first; a module's layer is that of its longest matching prefix
LAYERS = [
    ("core", "scenario_files", "study_files"),  # the last two: data (the built-in TOML files)
    ("chain",),
    ("arm",),
    ("output",),
    ("scenarios",),
    ("runs",),
    ("docked", "mission", "mechanism"),  # the kinds of run: independent of each other
    ("api",),
    ("planning", "studies"),
    ("bench", "peers"),  # the measuring commands
    ("docs",),  # renders what the code and the measuring commands give
    ("cli",),
    ("__main__", "__init__"),  # the package's names are imported on first use (strings)
]
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(p for p in parts)


def unit(module: str) -> str:
    """The subpackage (or top-level module) a dotted module belongs to."""
    return module.split(".")[0]


def imports(path: Path, mod: str) -> list[tuple[int, str, list[str]]]:
    """(line, absolute dotted module under reconfsim, names) of every import of reconfsim in
    the file of module ``mod`` (dotted, under reconfsim), wherever it stands."""
    parts = mod.split(".")
    package = parts[:-1] if parts[-1] == "__init__" else parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            names = [a.name for a in node.names]
            if node.level:
                base = package[:len(package) - (node.level - 1)] if node.level > 1 else package
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.split(".")[0] == "reconfsim":
                target = node.module[len("reconfsim") + 1:] if "." in node.module else ""
            else:
                continue
            out.append((node.lineno, target, names))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "reconfsim":
                    out.append((node.lineno, a.name[len("reconfsim") + 1:], []))
    return out


def resolved(target: str, names: list[str]) -> list[str]:
    """The modules an import reaches: ``from .pkg import mod`` imports the module pkg.mod."""
    if not target:
        return [n for n in names if (PACKAGE / n).is_dir() or (PACKAGE / f"{n}.py").exists()]
    folder = PACKAGE.joinpath(*target.split("."))
    if folder.is_dir():
        subs = [f"{target}.{n}" for n in names
                if (folder / f"{n}.py").exists() or (folder / n).is_dir()]
        return subs or [target]
    return [target]


def violations(files: list[tuple[Path, str]]) -> list[str]:
    """The imports that break the rule in the given (file, dotted module name) pairs."""
    bad = []
    for path, mod in files:
        mine = mod[:-len(".__init__")] if mod.endswith(".__init__") else mod
        for line, target, names in imports(path, mod):
            for other in resolved(target, names):
                a, b = unit(mine), unit(other)
                if a == b:
                    continue
                if RANK.get(b, 99) >= RANK.get(a, -1):
                    bad.append(f"{path.name}:{line}: {mine} ({a}) imports {other} ({b}), not a "
                               "layer below")
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private and target:
                bad.append(f"{path.name}:{line}: private {private} of {target}")
    return bad


def test_every_module_is_in_a_layer():
    units = {unit(module_name(p)) for p in PACKAGE.rglob("*.py")}
    assert units <= set(RANK), units - set(RANK)


def test_imports_go_only_down_the_layers():
    assert violations([(p, module_name(p)) for p in sorted(PACKAGE.rglob("*.py"))]) == []


@pytest.mark.parametrize("source, module, found", [
    # a closed-chain module importing the arm (a layer above), inside a function
    ("def f():\n    from ..arm.model import load_arm\n    return load_arm\n", "chain.probe",
     "chain.probe (chain) imports arm.model (arm)"),
    # the same under TYPE_CHECKING, and an absolute import
    ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from reconfsim.runs import "
     "pipeline\n", "arm.probe", "arm.probe (arm) imports runs.pipeline (runs)"),
    # one kind importing another (same layer, another subpackage)
    ("from ..mission.runner import Runner\n", "docked.probe",
     "docked.probe (docked) imports mission.runner (mission)"),
    ("from .dense import _private\n", "core.probe", "private ['_private'] of core.dense"),
])
def test_the_rule_fails_on_what_it_forbids(tmp_path, source, module, found):
    """The check itself, on probe files written outside the package under a module name."""
    probe = tmp_path / "probe.py"
    probe.write_text(source)
    bad = violations([(probe, module)])
    assert len(bad) == 1 and found in bad[0], bad


def test_no_module_is_long_without_a_reason():
    """Small modules with one job each: none over 600 lines."""
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 600}
    assert not long, long


# The canonical arm's names (its joints, cylinders and psi labels) are data of its description
# (arm/description.py), its model and its scenario files.
CANONICAL_NAME = __import__("re").compile(
    r"\b(th[1-6]|cyl[12](_twist|_length|_housing)?|L[12]|alpha[12])\b")
CANONICAL_ONLY = ("arm/description.py",)


def _code_names(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, text) of every string literal that is not a docstring, and every identifier."""
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                       ast.AsyncFunctionDef))
                  and node.body and isinstance(node.body[0], ast.Expr)
                  and isinstance(node.body[0].value, ast.Constant)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and id(node) not in docstrings:
            out.append((node.lineno, node.value))
        elif isinstance(node, ast.Name):
            out.append((node.lineno, node.id))
        elif isinstance(node, ast.Attribute):
            out.append((node.lineno, node.attr))
    return out


def test_no_code_path_names_the_canonical_arm():
    """Every code path takes the roles from the arm's description: no joint name, cylinder or
    psi label of the canonical arm in a string or an identifier (docstrings and comments may
    give them as examples)."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith(CANONICAL_ONLY):
            continue
        for line, text in _code_names(ast.parse(path.read_text(encoding="utf-8"))):
            if CANONICAL_NAME.search(text):
                found.append(f"{rel}:{line}: {text[:60]!r}")
    assert found == []
