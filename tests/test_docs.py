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
    """Every item's numbers, recomputed (no file written): ~90 s, the gains study's 36 runs,
    Andrews at three tolerances, A02, the N-four-bar and the mission."""
    return {name: make(False, docs.ROOT / "docs") for name, (make, _) in docs.ITEMS.items()}


def test_the_committed_figures_and_tables_are_current(numbers):
    assert docs.stale(numbers=numbers) == []


def test_a_stale_figure_or_table_is_caught(numbers, tmp_path):
    """A copy of the repository's README and docs.json, then one number changed in each way a
    change of the code shows: a figure's numbers (docs.json) and a README table."""
    (tmp_path / "docs").mkdir()
    shutil.copy(docs.ROOT / "README.md", tmp_path / "README.md")
    for name in ("docs.json", "bench.json", "peers.json"):
        shutil.copy(docs.ROOT / "docs" / name, tmp_path / "docs" / name)
    assert docs.stale(tmp_path, numbers) == []
    committed = json.loads((tmp_path / "docs" / "docs.json").read_text())
    committed["gains"]["settling_time_s"][2][2] *= 1.01  # the paper's cell moved by 1 %, in
    committed["gains"]["paper"]["settling_time_s"] *= 1.01  # the heatmap and in the text
    committed["four_bar"]["rows"][0]["steps"] += 1  # an integrator's cost moved by one step
    committed["mission"]["wall_s"] *= 2  # a timing is not checked
    (tmp_path / "docs" / "docs.json").write_text(json.dumps(committed))
    readme = (tmp_path / "README.md").read_text()
    row = "| std K | 2.4e-5 J (7.5e-4 K0) | "
    assert readme.count(row) == 1
    (tmp_path / "README.md").write_text(readme.replace(row, row + "1"))  # a table edited by hand
    peers = json.loads((tmp_path / "docs" / "peers.json").read_text())
    peers["free"]["rows"][0]["std_K_over_K0"] *= 2  # a new bench --peers, README not rendered
    (tmp_path / "docs" / "peers.json").write_text(json.dumps(peers))
    (tmp_path / "docs" / "bench.json").unlink()  # a bench file lost
    problems = docs.stale(tmp_path, numbers)
    assert any(p.startswith("docs/docs.json: gains:") for p in problems), problems
    assert any(p.startswith("README.md: docs:energy:") for p in problems), problems
    assert any(p.startswith("README.md: docs:gains:") for p in problems), problems
    assert any(p.startswith("docs/docs.json: four_bar:") for p in problems), problems
    assert not any(p.startswith("docs/docs.json: mission:") for p in problems), problems
    assert "README.md: docs:peers: not what docs/peers.json renders (run: python -m reconfsim " \
        "docs)" in problems, problems
    assert any(p.startswith("docs/bench.json: missing") for p in problems), problems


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


def test_the_mechanism_and_mission_tables_show_what_they_claim(numbers):
    """The new tables' claims against their references, not against themselves: Andrews' digits
    grow with the tolerance until the reference's own ~10 digits (Test Set, q(0.03 s)) and its
    energy balance falls with rtol (Radau order 5: at least 100x from 1e-5 to 1e-9); the
    N-four-bar's crank follows the exact 1-DOF solution (module four_bar) to 1e-6 rad on the
    parallelogram branch without stalling at its passages; A02 inside the benchmark's 1e-3 m
    bar; the mission keeps its closure to Gauss-Newton's 1e-12 (x10) and 5 cm from the
    satellite."""
    rows = numbers["andrews"]["rows"]
    assert 7.0 < rows[0]["digits"] < rows[1]["digits"] and 9.5 < rows[2]["digits"] < 11.0
    assert rows[1]["energy_balance_rel"] < rows[0]["energy_balance_rel"] / 100
    for r in numbers["four_bar"]["rows"]:
        assert r["passages"] >= 20 and r["crank_error_rad"] < 1e-6 and r["spread_rad"] < 1e-8
        assert r["rate_near"] <= 3 * r["rate_away"]
    assert numbers["a02"]["max_error_m"] < 1e-3 and numbers["a02"]["rank_min"] == 80
    m = numbers["mission"]
    assert m["max_phi_docked"] < 1e-11 and m["max_psi_change_locked"] == 0.0
    assert min(m["clearance_by_phase_m"].values()) >= 0.05 and m["contacts"] == 0


def test_round_off_figures_are_checked_by_their_order_of_magnitude():
    """std K = 4.4e-17 J is round-off: another CPU gives other digits, not another order."""
    assert docs._close(4.4e-17, 5.0e-17) and not docs._close(4.4e-17, 4.4e-15)
    assert docs._close(27.1, 27.1) and not docs._close(27.1, 27.1 * (1 + 1e-5))
    assert not docs._close(1e-13, -1e-13) and docs._close(0.0, 0.0)


def test_measure_with_check_is_refused_in_one_line(capsys):
    from reconfsim import cli

    assert cli.main(["docs", "--check", "--measure"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: docs: --measure writes the benches' files; --check only reads them"]
