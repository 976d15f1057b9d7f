"""The stops a run can meet, as the CLI reports them: RK4 past its stability limit and a passive
joint at its end stop both exit 3 with a one-line message and a partial result."""

import json
import subprocess
import sys

import numpy as np


def reconfsim(*args):
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, timeout=600)


def _partial_result(out, r):
    assert r.returncode == 3, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True
    npz = np.load(out / "trajectory.npz")
    assert len(npz["t"]) > 1 and np.all(np.isfinite(npz["q"]))
    return lines[0], summary, npz


def test_rk4_at_20_ms_stops_with_the_step_size_message(tmp_path):
    out = tmp_path / "dt20"
    r = reconfsim("run", "--scenario", "unfold", "--set", "sim.dt=0.02", "--set",
                  'sim.integrator="rk4"', "--no-plots", "--out", str(out))
    line, summary, npz = _partial_result(out, r)
    assert "step size:" in line and "sim.dt = 0.02 s" in line and "singular" not in line
    bound = summary["step_size_limit"]["stable_bound_s"]
    assert 0.013 < bound < 0.02 and f"{bound:.4g} s" in line
    assert npz["t"][-1] < 80.0


def test_rk4_at_5_ms_runs_as_before(tmp_path):
    out = tmp_path / "dt5"
    r = reconfsim("run", "--scenario", "unfold", "--set", 'sim.integrator="rk4"', "--set",
                  "sim.dt=0.005", "--no-plots", "--out", str(out))
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is False and summary["max_abs_final_error"] < 1e-5


def test_a_length_at_its_stop_exits_3(tmp_path):
    out = tmp_path / "stop"
    r = reconfsim("run", "--scenario", "energy-high", "--set", "sim.duration=10", "--no-plots",
                  "--out", str(out))
    line, summary, npz = _partial_result(out, r)
    assert "end stop: cyl2_length reached its upper limit 2 m at t = " in line
    assert summary["end_stop"]["joint"] == "cyl2_length"
    assert npz["q"][-1, 6] > 2.0 and np.all(npz["q"][:-1, 6] <= 2.0)  # q[6] = cyl2_length


def test_a_step_unstable_from_the_start_is_bad_input(tmp_path):
    """dt = 40 ms is past the bound already at the canonical start (2.785 / 88.6 1/s = 31 ms):
    refused at load, exit 2, nothing written."""
    out = tmp_path / "dt40"
    r = reconfsim("run", "--scenario", "unfold", "--set", "sim.dt=0.04", "--set",
                  'sim.integrator="rk4"', "--out", str(out))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.strip() == ("error: unfold.toml: sim.dt: 0.04 s is outside RK4's stability "
                                "region at the start (fastest closed-loop pole -88.6 1/s); "
                                "allowed: dt <= 0.03144 s, or sim.integrator = \"radau\"")
    assert not out.exists()
