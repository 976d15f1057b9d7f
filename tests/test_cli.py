"""The CLI as a user runs it: subprocesses, result files, and every class of bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from reconfsim.output.store import with_psi

UNFOLD_HEAD = """
[target]
psi = { L1 = 1.9, alpha1 = 3.141592653589793, L2 = 1.9, alpha2 = 0.0 }
"""


def reconfsim(*args, cwd=None, **kw):
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600, **kw)


def test_energy_run_writes_a_self_contained_result(tmp_path):
    out = tmp_path / "energy"
    r = reconfsim("run", "--scenario", "energy", "--out", str(out))
    assert r.returncode == 0, r.stderr
    for label in ("K0", "std K", "max |K - K0|", "max |Phi|"):
        assert label in r.stdout
    raw = np.load(out / "trajectory.npz")
    assert "psi" not in raw.files  # q's passive columns, not stored twice
    npz = with_psi({k: raw[k] for k in raw.files})
    assert npz["t"].shape == (2001,) and npz["q"].shape == (2001, 10)
    for key, shape in (("v", (2001, 10)), ("tau", (2001, 10)), ("joint_names", (10,)),
                       ("passive_names", (4,)), ("psi", (2001, 4)), ("dock_pose", (4, 4)),
                       ("gravity", (3,))):
        assert npz[key].shape == shape, key
    assert str(npz["ee_frame"]) == "ee" and "<robot" in str(npz["model_urdf"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "energy" and summary["partial"] is False
    assert summary["std_K_over_K0"] <= 1e-10 and summary["steps"] == 2000
    assert {"pin", "numpy", "reconfsim"} <= set(summary["versions"])
    assert (out / "figures" / "energy.png").stat().st_size > 10_000
    # the manifest lists every file with its size; nothing temporary is left behind
    manifest = json.loads((out / "manifest.json").read_text())
    # energy.png and, as every run that checks clearances, clearance.png (README, Clearance)
    assert manifest["complete"] is True and summary["figures"] == ["figures/clearance.png",
                                                                   "figures/energy.png"]
    assert {name: f["bytes"] for name, f in manifest["files"].items()} == {
        p.relative_to(out).as_posix(): p.stat().st_size for p in out.rglob("*")
        if p.is_file() and p.name != "manifest.json"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["energy"]


def test_unfold_run_writes_figures_and_reconfiguration_outputs(tmp_path):
    out = tmp_path / "u"
    r = reconfsim("run", "--scenario", "unfold", "--out", str(out), "--set", "sim.duration=3")
    assert r.returncode == 0, r.stderr
    npz = np.load(out / "trajectory.npz")
    n = len(npz["t"])
    for key, shape in (("psi_hat", (n, 4)), ("psi_target", (4,)), ("phi", (n, 6)),
                       ("dock_wrench", (n, 6)), ("sigma_min_A_theta", (n,)),
                       ("sigma_min_A_psi", (n,))):
        assert npz[key].shape == shape, key
    figures = {p.name for p in (out / "figures").iterdir()}
    assert {"fig4_lengths.png", "fig5_twists.png", "fig6_active_angles.png", "fig7_torques.png",
            "fig8_velocities.png", "estimator_error.png", "constraint_residual.png",
            "dock_wrench.png"} <= figures
    summary = json.loads((out / "summary.json").read_text())
    for key in ("settling_time_s", "final_error", "peak_torque_Nm", "peak_active_speed_rad_s",
                "max_phi", "estimator", "wall_s", "rhs_evaluations"):
        assert key in summary
    assert "settling" in r.stdout


def test_scenarios_lists_the_builtins():
    r = reconfsim("scenarios")
    assert r.returncode == 0
    for name in ("unfold", "refold", "unfold-cyl1", "energy", "energy-high"):
        assert name in r.stdout


BAD = [
    ("malformed", "name = \n[sim", "toml"),
    ("unknown_key", UNFOLD_HEAD + "[sim]\nspeed = 2\n", "sim.speed"),
    ("unknown_table", UNFOLD_HEAD + "[plant]\nx = 1\n", "plant"),
    ("wrong_type", UNFOLD_HEAD + "[sim]\ndt = \"fast\"\n", "sim.dt"),
    ("wrong_length", UNFOLD_HEAD + "[initial]\ntheta = [0.0, 0.1]\n", "initial.theta"),
    ("nan", UNFOLD_HEAD + "[sim]\nduration = nan\n", "sim.duration"),
    ("inf", UNFOLD_HEAD + "[control]\nkp = inf\n", "control.kp"),
    ("zero_duration", UNFOLD_HEAD + "[sim]\nduration = 0.0\n", "sim.duration"),
    ("negative_dt", UNFOLD_HEAD + "[sim]\ndt = -0.005\n", "sim.dt"),
    ("negative_gain", UNFOLD_HEAD + "[control]\nkd = -1.0\n", "control.kd"),
    ("negative_estimator_gain", UNFOLD_HEAD + "[estimator]\ngain = -2.0\n", "estimator.gain"),
    ("target_out_of_range", "[target]\npsi = { L1 = 2.5 }\n", "target.psi.L1"),
    ("twist_out_of_range", "[target]\npsi = { alpha1 = 7.0 }\n", "target.psi.alpha1"),
    ("initial_out_of_range", UNFOLD_HEAD + "[initial]\npsi = { L2 = 0.5 }\n", "initial.psi.L2"),
    ("unknown_cylinder", "unlock = [\"cyl3\"]\n" + UNFOLD_HEAD, "unlock"),
    ("locked_target", "unlock = [\"cyl1\"]\n[target]\npsi = { L1 = 1.5, L2 = 1.5 }\n",
     "target.psi.L2"),
    ("eq3", UNFOLD_HEAD + "[dock]\ndirections = [\"x\", \"y\", \"z\"]\n", "dock.directions"),
    ("unknown_direction", UNFOLD_HEAD + "[dock]\ndirections = [\"x\", \"yaw\"]\n",
     "dock.directions"),
    ("unknown_integrator", UNFOLD_HEAD + "[sim]\nintegrator = \"euler\"\n", "sim.integrator"),
    ("rtol_too_large", UNFOLD_HEAD + "[sim]\nrtol = 10.0\n", "sim.rtol"),
    ("rtol_below_round_off", UNFOLD_HEAD + "[sim]\nrtol = 1e-20\n", "sim.rtol"),
    ("max_step_tiny", UNFOLD_HEAD + "[sim]\nmax_step = 1e-300\n", "sim.max_step"),
    ("too_many_samples", UNFOLD_HEAD + "[sim]\ndt = 1e-9\n", "sim.dt"),
    ("singular_start", UNFOLD_HEAD + "[initial]\ntheta = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
     "initial"),
    ("bad_model_arg", UNFOLD_HEAD + "[model]\ntube_density = -1.0\n", "tube_density"),
    ("unknown_model_arg", UNFOLD_HEAD + "[model]\nwheels = 4\n", "model.wheels"),
    ("extra_modules", UNFOLD_HEAD + "[model]\nextra_modules = 2\n", "extra_modules"),
    ("missing_target", "[control]\nkp = 1.0\n", "target.psi"),
]


@pytest.mark.parametrize("label, text, key", BAD, ids=[b[0] for b in BAD])
def test_bad_input_gives_one_line_error_exit_2_and_writes_nothing(tmp_path, label, text, key):
    path = tmp_path / f"{label}.toml"
    path.write_text(text)
    out = tmp_path / "out"
    r = reconfsim("run", "--scenario", str(path), "--out", str(out), cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert key in lines[0]
    if label not in ("bad_model_arg", "extra_modules"):  # model errors name the xacro file instead
        assert path.name in lines[0]
    assert not out.exists()
    assert not (tmp_path / "runs").exists()


def test_bad_override_and_unknown_scenario(tmp_path):
    r = reconfsim("run", "--scenario", "unfold", "--set", "sim.dt=0", "--out",
                  str(tmp_path / "o"))
    assert r.returncode == 2 and "sim.dt" in r.stderr and not (tmp_path / "o").exists()
    r = reconfsim("run", "--scenario", "unfold", "--set", "sim.duraton=5", "--out",
                  str(tmp_path / "o"))
    assert r.returncode == 2 and r.stderr.startswith("error: --set: sim.duraton: unknown key")
    r = reconfsim("run", "--scenario", "no-such-thing", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "built-ins" in r.stderr and len(r.stderr.splitlines()) == 1
