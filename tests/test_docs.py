"""README's and docs/' generated figures and tables are what the code produces today
(``python -m reconfsim docs``): the numbers each one shows are recomputed and compared with the
committed docs/docs.json, and README's generated parts with the rendering of docs.json. A stale
copy is caught."""

import json
import shutil

import pytest

from reconfsim import docs


@pytest.fixture(scope="module")
def numbers():
    """Every item's numbers, recomputed (no file written): ~35 s, the gains study's 36 runs."""
    return {name: make(False, docs.ROOT / "docs") for name, (make, _) in docs.ITEMS.items()}


def test_the_committed_figures_and_tables_are_current(numbers):
    assert docs.stale(numbers=numbers) == []


def test_a_stale_figure_or_table_is_caught(numbers, tmp_path):
    """A copy of the repository's README and docs.json, then one number changed in each way a
    change of the code shows: a figure's numbers (docs.json) and a README table."""
    (tmp_path / "docs").mkdir()
    shutil.copy(docs.ROOT / "README.md", tmp_path / "README.md")
    shutil.copy(docs.ROOT / "docs" / "docs.json", tmp_path / "docs" / "docs.json")
    assert docs.stale(tmp_path, numbers) == []
    committed = json.loads((tmp_path / "docs" / "docs.json").read_text())
    committed["gains"]["settling_time_s"][2][2] *= 1.01  # the paper's cell moved by 1 %, in
    committed["gains"]["paper"]["settling_time_s"] *= 1.01  # the heatmap and in the text
    (tmp_path / "docs" / "docs.json").write_text(json.dumps(committed))
    readme = (tmp_path / "README.md").read_text()
    row = "| std K | 2.4e-5 J (7.5e-4 K0) | "
    assert readme.count(row) == 1
    (tmp_path / "README.md").write_text(readme.replace(row, row + "1"))  # a table edited by hand
    problems = docs.stale(tmp_path, numbers)
    assert any(p.startswith("docs/docs.json: gains:") for p in problems), problems
    assert any(p.startswith("README.md: docs:energy:") for p in problems), problems
    assert any(p.startswith("README.md: docs:gains:") for p in problems), problems


def test_the_numbers_are_the_physics_they_claim(numbers):
    """What the README then says, checked against the model rather than against itself: the
    peak torque is linear in Kp below the motors' limit (the step at t = 0 is all error), and
    the paper's cell settles at ~4.6 Kd/Kp (the slow pole Kp/Kd, 1 % band: 27.6 s)."""
    g = numbers["gains"]
    kps = g["values"][0]
    peaks = [row[0] for row in g["peak_torque_Nm"]]
    for kp, peak in zip(kps, peaks):
        if peak is not None and peak < 50.0:
            assert peak == pytest.approx(kp * g["peak_per_unit_kp_Nm"], rel=1e-12)
    assert g["paper"]["settling_time_s"] == pytest.approx(4.6 * 30 / 5, rel=0.03)
    e = numbers["energy"]["energy"]
    assert e["std_K_over_K0"] < 1e-12 and e["max_phi"] < 1e-12


def test_round_off_figures_are_checked_by_their_order_of_magnitude():
    """std K = 4.4e-17 J is round-off: another CPU gives other digits, not another order."""
    assert docs._close(4.4e-17, 5.0e-17) and not docs._close(4.4e-17, 4.4e-15)
    assert docs._close(27.1, 27.1) and not docs._close(27.1, 27.1 * (1 + 1e-5))
    assert not docs._close(1e-13, -1e-13) and docs._close(0.0, 0.0)
