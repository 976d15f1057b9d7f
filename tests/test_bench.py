"""``bench`` writes the table's JSON in the documented shape. Times are not asserted (they belong
to the bench, not to a test); a shortened bench runs here so the command cannot rot."""

import importlib
import json

import pytest

from reconfsim.chain.stepping import INTEGRATORS

bench = importlib.import_module("reconfsim.bench")


def test_bench_json_has_the_documented_shape(tmp_path, monkeypatch, capsys):
    for name, value in (("N_STATES", 3), ("REPEATS", 2), ("UNFOLD_S", 2.0),
                        ("UNFOLD_REPEATS", 1), ("SCALING_MODULES", (0, 1)),
                        ("MISSION_REPEATS", 1),
                        ("SWEEP_GRID", {"control.kp": [2.0, 5.0]}), ("RUN_REPEATS", 1),
                        ("SWEEP_SET", ["sim.duration=1.0"]), ("LARGE_POINTS", 3)):
        monkeypatch.setattr(bench, name, value)
    assert bench.bench_command(tmp_path / "bench.json") == 0
    out = json.loads((tmp_path / "bench.json").read_text())
    assert set(out["per_call_us"]) == {"closed_chain", "closed_loop", "kkt_forward_dynamics",
                                       "constraint_dynamics", "aba"}
    assert all(v > 0 for v in out["per_call_us"].values())
    assert set(out["unfold"]) == set(INTEGRATORS)
    for run in out["unfold"].values():
        assert {"wall_s", "rhs_evals", "steps", "realtime_factor", "final_state_diff"} <= set(run)
        assert run["complete"] and run["max_phi"] <= 1e-10
        assert run["final_state_diff"] <= 1e-5  # 2 s in (measured 2.3e-7): the same motion
    assert out["unfold"]["rk4"]["final_state_diff"] == 0.0
    assert out["unfold"]["rk4"]["realtime_factor"] == pytest.approx(
        2.0 / out["unfold"]["rk4"]["wall_s"])
    assert [row["nv"] for row in out["scaling"]] == [10, 13]
    # each shipped arm's cost: the canonical one (6 motors, 4 passive) and boom7 (7, 4)
    assert [(r["scenario"], r["n_a"], r["m"], r["nv"]) for r in out["arms"]] == [
        ("unfold", 6, 4, 10), ("boom7-extend", 7, 4, 11)]
    assert all(r["closed_chain"] > 0 and r["closed_loop"] > 0 for r in out["arms"])
    assert {"cpu", "cpus", "python", "pin"} <= set(out["machine"])
    assert set(out["ratios"]) == {"a/c", "a/d", "b/c"}
    assert out["mission"]["final_ee_error_m"] <= 1e-3 and out["mission"]["wall_s"] > 0
    assert "mission_wall_s" in out["targets"]
    sweep = out["sweep"]
    assert sweep["points"] == 2 and sweep["failed"] == 0 and sweep["workers"] == 2
    assert sweep["speedup"] == pytest.approx(sweep["serial_s"] / sweep["sweep_s"])
    assert sweep["run_unfold_s"] > 0 and sweep["run_unfold_no_plots_s"] > 0
    assert out["clearance"]["diagnose_us_per_sample"] > 0
    clear = out["clearance"]
    assert clear["post_processing_us_per_sample"] == pytest.approx(
        clear["diagnose_us_per_sample"] + clear["clearance_us_per_sample"]
        + clear["projection_us_per_sample"])
    assert all(clear[k] > 0 for k in ("floor_diagnose_us", "floor_projection_us",
                                      "floor_clearance_us"))
    assert clear["distances_per_sample"] >= 2  # each kind's closest pair, at every sample
    large = sweep["large"]
    assert large["points"] == large["rows"] == 3 and large["client_rss_mb"] > 0
    assert sweep["start_imports_s"] > 0 and sweep["start_numba_s"] > 0
    printed = capsys.readouterr().out
    for label in ("(a) closed-chain", "(c) KKT", "radau", "model size", "per arm", "targets",
                  "speed-up", "with --no-plots", "per-sample post-processing",
                  "sweep_overhead_s", "libraries alone", "random sweep", "first dispatch"):
        assert label in printed
