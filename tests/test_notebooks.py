"""The notebooks in notebooks/ run top to bottom (in short mode) and are committed without outputs.

Short mode (``RECONFSIM_NOTEBOOK_SHORT=1``, set here for the kernel) shortens the simulated
durations so the whole set runs in about a minute; the notebooks read it themselves.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

import reconfsim as rs

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
CELL_TIMEOUT = 300  # [s] per cell


def test_notebooks_exist():
    assert len(NOTEBOOKS) >= 4, f"expected the four tutorial notebooks, found {NOTEBOOKS}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    """Executed with its working folder in tmp_path: what a notebook writes (e.g. 01's runs/)
    lands there, never in the source tree."""
    nb = nbformat.read(path, as_version=4)
    before = sorted(p.name for p in path.parent.iterdir())
    # the kernel inherits this process's environment
    monkeypatch.setenv("RECONFSIM_NOTEBOOK_SHORT", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError, naming the cell, if any cell raises
    assert sorted(p.name for p in path.parent.iterdir()) == before


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_outputs_stripped(path: Path):
    nb = nbformat.read(path, as_version=4)
    dirty = [i for i, cell in enumerate(nb.cells) if cell.cell_type == "code"
             and (cell.get("outputs") or cell.get("execution_count") is not None)]
    assert not dirty, (f"{path.name}: code cells {dirty} have outputs or execution counts; "
                       "strip them before committing")


def test_public_api_has_what_the_notebooks_use():
    used = set()
    for nb in (Path(rs.__file__).parents[1] / "notebooks").glob("*.ipynb"):
        cells = json.loads(nb.read_text(encoding="utf-8"))["cells"]
        code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        used |= set(re.findall(r"\brs\.(\w+)", code))
        # the public API only: no module of the package imported by name
        assert not re.findall(r"(from|import) reconfsim\.|from reconfsim import", code), nb
    assert used and used <= set(rs.__all__), used - set(rs.__all__)
    for name in ("read_result", "run", "plan", "write_replay_html", "format_summary",
                 "ProximalWeld", "kkt_acceleration"):
        assert name in rs.__all__ and getattr(rs, name)


def test_the_law_the_notebooks_state_is_the_one_the_code_runs():
    """The damping acts on the passive rate the measured theta' implies, Q(theta, psi_hat)
    theta' (reconfsim.arm.control's docstring); a notebook stated K_d psi_hat' instead."""
    import inspect

    from reconfsim.arm import control

    assert "- K_d (Q(theta, psi_hat) theta' - psi_d'(t))" in inspect.getsource(control)
    stated = 0
    for path in NOTEBOOKS:
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        text = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
        for law in re.findall(r"u = −K_p \(ψ̂ − ψ_d\)[^\n]*", text):
            stated += 1
            assert "− K_d Q(θ, ψ̂) θ̇" in law, (path.name, law)
    assert stated >= 2
