"""Reliability: every malformed input refused in one line, every interruption survived, no result
folder ever half old and half new, and every damaged one refused by the one reader.

The contract (README.md, "Commands"): exit 2 with one line naming file, key and what is allowed,
before anything is simulated and with nothing written; exit 3 with the computed part saved when a
run stops early; exit 1 only for a bug (never found here); no traceback without ``--debug``.
Interruptions and kills are placed with the test hook of :mod:`reconfsim.core.checkpoints`
(the process
signals itself at a named point), so no test waits a fixed time.

``RECONFSIM_FUZZ_CASES`` (default 40) and ``RECONFSIM_FUZZ_SEED`` (11) set the fuzz; the acceptance
probe runs it with more cases and seeds.
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

import reconfsim as rs
from reconfsim import cli
from reconfsim.output import paths as outpaths
from reconfsim.output import store

FUZZ_CASES = int(os.environ.get("RECONFSIM_FUZZ_CASES", "40"))
FUZZ_SEED = int(os.environ.get("RECONFSIM_FUZZ_SEED", "11"))
SHORT = {"duration": 0.1, "dt": 0.005}  # 21 samples: a run costs ~0.1 s once compiled
TARGET = {"psi": {"L1": 1.9, "alpha1": math.pi, "L2": 1.9, "alpha2": 0.0}}


# --- helpers ----------------------------------------------------------------------------------
def toml(d: dict, prefix: str = "") -> str:
    """A minimal TOML writer (top-level keys, tables, one level of sub-tables, inline values)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict) and not prefix:
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_value(v)}")
    for k, v in tables:
        lines.append(f"[{k}]")
        lines.append(toml(v, k))
    return "\n".join(lines) + "\n"


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if not isinstance(v, float) or math.isfinite(v) else \
            {"nan": "nan", "inf": "inf", "-inf": "-inf"}[repr(v)]
    if isinstance(v, str):
        return json.dumps(v)  # JSON's escapes are TOML's basic-string escapes
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def strict_json(path: Path):
    def refuse(name):
        raise AssertionError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def run_main(args: list[str], capsys) -> tuple[int, str, str]:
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


@pytest.fixture
def work(tmp_path, monkeypatch):
    """An empty working folder (runs/ defaults land here)."""
    folder = tmp_path / "work"
    folder.mkdir()
    monkeypatch.chdir(folder)
    return folder


def unfold(**sim) -> dict:
    return {"name": "u", "target": {"psi": dict(TARGET["psi"])}, "sim": {**SHORT, **sim}}


def energy(**free) -> dict:
    return {"name": "e", "mode": "free", "free": free, "sim": dict(SHORT)}


# --- every example of the "Why" -------------------------------------------------------
DEEP = "[model]\ntube_density = " + "[" * 3000 + "]" * 3000 + "\n"
REFUSED = [
    ("unhashable_unlock", {**unfold(), "unlock": [["cyl1"]]}, [], "unlock"),
    ("huge_integer", unfold(duration=10**400), [], "sim.duration"),
    ("nested_3000_deep", DEEP, [], "toml"),
    ("atol_1e-320", unfold(atol=1e-320), [], "sim.atol"),
    ("duration_dt_1e-320", unfold(duration=1e-320, dt=1e-320), [], "sim.d"),
    ("unlock_empty", {**unfold(), "unlock": [], "target": {"psi": {}}}, [], "unlock"),
    ("kp_1e308", unfold(), ["control.kp=1e308"], "control.kp"),
    ("estimator_gain_1e308", unfold(), ["estimator.gain=1e308"], "estimator.gain"),
    ("gravity_1e308", unfold(gravity=[0.0, 0.0, 1e308]), [], "sim.gravity"),
    ("kinetic_energy_1e308", energy(kinetic_energy=1e308), [], "free.kinetic_energy"),
    ("tiny_mass", unfold(), ["model.joint_mass=1e-300"], "model.joint_mass"),
    ("name_with_nul", {**unfold(), "name": "a\0b"}, [], "name"),
    ("name_300_chars", {**unfold(), "name": "n" * 300}, [], "name"),
    ("set_nested_3000_deep", unfold(), ["model.tube_density=" + "[" * 3000 + "]" * 3000],
     "model.tube_density"),
    ("set_5000_digits", unfold(), ["sim.dt=" + "1" * 5000], "sim.dt"),
]


@pytest.mark.parametrize("label, scenario, overrides, key", REFUSED, ids=[c[0] for c in REFUSED])
def test_malformed_values_are_refused_in_one_line(work, capsys, label, scenario, overrides, key):
    path = work.parent / f"{label}.toml"
    path.write_text(scenario if isinstance(scenario, str) else toml(scenario), encoding="utf-8")
    out = work.parent / "out"
    args = ["run", "--scenario", str(path), "--out", str(out), "--no-plots"]
    rc, stdout, err = run_main(args + [a for o in overrides for a in ("--set", o)], capsys)
    check_contract(rc, stdout, err, out, work, [])
    assert rc == 2 and key in err and not out.exists(), err
    assert (path.name in err) != err.startswith("error: --set"), err  # the culprit is named


def test_tiny_psi_rate_is_a_direction(work, capsys):
    """psi_rate = {L1 = 1e-320} crashed with ZeroDivisionError: it is a direction, so it is
    scaled; the run starts with K(0) = K0 exactly (Eq. 20) and conserves it."""
    path = work.parent / "tiny.toml"
    path.write_text(toml({**energy(kinetic_energy=0.032, psi_rate={"L1": 1e-320})}))
    out = work.parent / "out"
    rc, stdout, err = run_main(["run", "--scenario", str(path), "--out", str(out),
                                "--no-plots"], capsys)
    res = check_contract(rc, stdout, err, out, work, [])
    assert rc == 0
    K = res.arrays["kinetic_energy"]
    assert abs(K[0] - 0.032) < 1e-15  # scaled to K0 (round-off of one sqrt)
    assert np.abs(K - K[0]).max() < 1e-9 * K[0]  # RK4 at 5 ms over 0.1 s: far below this


def test_light_arms_at_the_mass_bounds_give_strict_json(work, capsys):
    """1e-300 kg joints wrote NaN into summary.json; at the bounds (1e-3 kg, 1e-3 kg/m,
    1e-9 kg m^2) the run is finite and every figure in the summary a number."""
    out = work.parent / "out"
    rc, stdout, err = run_main(
        ["run", "--scenario", "unfold", "--out", str(out), "--no-plots", "--set",
         "sim.duration=0.1", "--set", "model.joint_mass=1e-3", "--set",
         "model.tube_density=1e-3", "--set", "model.joint_inertia=1e-9"], capsys)
    res = check_contract(rc, stdout, err, out, work, [])
    assert rc == 0 and "non_finite" not in res.summary
    assert np.isfinite(res.arrays["kinetic_energy"]).all()


def test_states_that_diverge_end_in_exit_3_with_strict_json(work, capsys):
    """An RK4 step that becomes unstable as the arm unfolds (20 ms: stable at the start, past
    the bound from ~2 s; a step unstable from the start is refused at load, exit 2): exit 3, the
    samples before are saved, every JSON file strict (no NaN), and the message says why."""
    out = work.parent / "out"
    rc, stdout, err = run_main(
        ["run", "--scenario", "unfold", "--out", str(out), "--no-plots", "--set",
         "sim.duration=4", "--set", "sim.dt=0.02", "--set", 'sim.integrator="rk4"'], capsys)
    res = check_contract(rc, stdout, err, out, work, [])
    assert rc == 3 and "stopped early" in err and "step size" in err and res.partial
    assert np.isfinite(res.arrays["q"]).all()


def _bad_trajectory(system, x0, settings, n_good: int, n: int = 30):
    """A trajectory whose states are finite but, from sample n_good on, unphysical (q' = 1e200
    makes K = inf): what a diverging run hands to the diagnostics."""
    x = np.repeat(x0[None, :], n, axis=0)
    x[n_good:, system.nq:system.nq + system.nv] = 1e200
    return rs.Trajectory(t=settings.dt * np.arange(n), x=x)


def test_non_finite_diagnostics_truncate_the_run(work, capsys, monkeypatch):
    """A state that is finite but not physical ended in LinAlgError in the diagnostics (exit 1,
    nothing written): now the run keeps the samples before it, partial, exit 3, strict JSON."""
    from reconfsim.runs import kind

    monkeypatch.setattr(kind, "simulate", lambda system, x0, duration, settings, progress:
                        _bad_trajectory(system, x0, settings, 12))
    out = work.parent / "out"
    rc, stdout, err = run_main(["run", "--scenario", "unfold", "--out", str(out)], capsys)
    res = check_contract(rc, stdout, err, out, work, [])
    assert rc == 3 and "stopped early" in err and "t = 0.06 s" in err  # sample 12, dt 5 ms
    assert len(res.arrays["t"]) == 12 and res.summary["samples"] == 12
    assert np.isfinite(res.arrays["kinetic_energy"]).all()
    assert res.summary["figures"]  # figures of the kept part were drawn


def test_integrator_exceptions_are_a_stopped_run(work, capsys, monkeypatch):
    from reconfsim.runs import kind

    def fail(*args, **kwargs):
        raise ValueError("array must not contain infs or NaNs")

    monkeypatch.setattr(kind, "simulate", fail)
    out = work.parent / "out"
    rc, stdout, err = run_main(["run", "--scenario", "unfold", "--out", str(out),
                                "--no-plots"], capsys)
    res = check_contract(rc, stdout, err, out, work, [])
    assert rc == 3 and "integration failed" in err and len(res.arrays["t"]) == 1


def test_summary_non_finite_figures_are_null_with_a_reason(tmp_path):
    text = store.strict_json({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": 2.0}})
    parsed = json.loads(text, parse_constant=lambda name: pytest.fail(name))
    assert parsed["a"] is None and parsed["b"] == [1.0, None] and parsed["c"] == {"d": 2.0}
    assert parsed["non_finite"] == {"a": "nan", "b[1]": "inf"}


def test_last_resort_handler_names_the_phase(work, capsys, monkeypatch):
    """A bug (here: an injected TypeError in the diagnostics) is one line naming the phase,
    exit 1; --debug adds the traceback."""
    from reconfsim.docked import run as arm_run

    def broken(exp, traj):
        raise TypeError("injected bug")

    monkeypatch.setattr(arm_run, "diagnose", broken)
    out = work.parent / "out"
    args = ["run", "--scenario", "unfold", "--set", "sim.duration=0.1", "--no-plots",
            "--out", str(out)]
    rc, stdout, err = run_main(args, capsys)
    assert rc == 1 and err.strip().splitlines() == [
        "error: internal error while diagnosing: TypeError: injected bug (run with --debug "
        "for the traceback)"]
    assert not out.exists() and not list(work.parent.glob(".out.staging-*"))
    rc, stdout, err = run_main(["--debug"] + args, capsys)
    assert rc == 1 and "Traceback" in err and "injected bug" in err


def test_a_plotting_bug_does_not_lose_the_result(work, capsys, monkeypatch):
    """A figure that raises is an internal error (exit 1, naming the phase), but the result is
    committed first, its summary saying which figure code failed."""
    from reconfsim.docked import figures as arm_figures

    def broken(run, folder):
        raise RuntimeError("injected plotting bug")

    monkeypatch.setattr(arm_figures, "reconfiguration_figures", broken)
    out = work.parent / "out"
    rc, stdout, err = run_main(["run", "--scenario", "unfold", "--set", "sim.duration=0.1",
                                "--out", str(out)], capsys)
    assert rc == 1 and err.strip().splitlines() == [
        "error: internal error while figures: RuntimeError: injected plotting bug (run with "
        "--debug for the traceback)"]
    res = rs.read_result(out)
    assert res.summary["figures_error"] == "RuntimeError: injected plotting bug"
    assert len(res.arrays["t"]) == 21 and res.summary["figures"] == []


# --- output paths -----------------------------------------------------------------------------
def _hostile_outs(base: Path) -> list[tuple[str, list[str], str]]:
    afile = base / "afile"
    afile.write_text("x")
    foreign = base / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    return [
        ("inside_a_file", ["--out", str(afile / "sub")], "is a file"),
        ("is_a_file", ["--out", str(afile)], "not a folder"),
        ("component_300_chars", ["--out", str(base / ("o" * 300))], "longer than"),
        ("path_too_long", ["--out", str(base / "/".join(["d" * 150] * 30))], "longer than"),
        ("not_writable", ["--out", "/proc/self/reconfsim-out"], "--out"),
        ("working_folder", ["--out", "."], "working folder"),
        ("parent_of_working_folder", ["--out", ".."], "working folder"),
        ("foreign_folder", ["--out", str(foreign)], "notes.txt"),
        ("html_is_a_folder", ["--out", str(base / "ok"), "--html", str(base)], "--html"),
        ("html_inside_a_file", ["--out", str(base / "ok"), "--html", str(afile / "r.html")],
         "is a file"),
        # root passes every permission check there; the file system takes no new files
        ("out_in_proc", ["--out", "/proc/reconfsim-out"], "cannot create files in /proc"),
        ("html_in_proc", ["--out", str(base / "ok"), "--html", "/proc/r.html"],
         "cannot create files in /proc"),
    ]


def test_hostile_out_paths_are_refused_before_simulating(work, capsys):
    base = work.parent
    for label, args, words in _hostile_outs(base):
        before = listing(base)
        rc, stdout, err = run_main(["run", "--scenario", "unfold", *args], capsys)
        assert rc == 2, (label, err)
        assert stdout == "" and len(err.strip().splitlines()) == 1 and words in err, (label, err)
        assert listing(base) == before, label
    assert (base / "mine" / "notes.txt").read_text() == "keep me"


def test_replay_refuses_an_html_path_it_cannot_write_before_building(work, capsys):
    rc, stdout, err = run_main(["replay", str(work / "no-such-run"), "--html", "/proc/r.html"],
                               capsys)
    assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1
    assert "--html" in err and "cannot create files in /proc" in err


def test_scenario_names_are_sanitised_as_folder_names(work, capsys):
    """name = "../../escape" wrote outside the working folder: now it names runs/_.._escape."""
    path = work.parent / "n.toml"
    path.write_text(toml({**unfold(), "name": "../../escape"}))
    rc, stdout, err = run_main(["run", "--scenario", str(path), "--no-plots"], capsys)
    assert rc == 0, err
    assert listing(work.parent) == sorted(["n.toml", "work", *(
        f"work/{p}" for p in ["runs", "runs/_.._escape", "runs/_.._escape/manifest.json",
                              "runs/_.._escape/summary.json",
                              "runs/_.._escape/trajectory.npz"])])
    for name in ("..", ".", "a/b", "a\\b", "", "x" * 500, "a\0b"):
        safe = outpaths.folder_name(name)
        assert safe and "/" not in safe and "\\" not in safe and "\0" not in safe
        assert not safe.startswith(".") and len(safe) <= 100


# --- result folders: replaced whole, complete or absent, damaged ones refused -----------------
@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """One complete unfold result (0.2 s, with figures), copied by the tests that damage it."""
    out = tmp_path_factory.mktemp("finished") / "u"
    r = _cli("run", "--scenario", "unfold", "--set", "sim.duration=0.2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def _cli(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def test_a_new_run_replaces_the_folder_whole(work, capsys):
    out = work.parent / "out"
    rc, _, err = run_main(["run", "--scenario", "unfold", "--set", "sim.duration=0.2",
                           "--out", str(out)], capsys)
    assert rc == 0 and (out / "figures" / "fig4_lengths.png").is_file()
    (out / ".trajectory.npz.tmp12345").write_bytes(b"left by an older version")
    rc, _, err = run_main(["run", "--scenario", "unfold", "--set", "sim.duration=0.1",
                           "--no-plots", "--out", str(out)], capsys)
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "summary.json",
                                                     "trajectory.npz"]
    res = rs.read_result(out)
    assert len(res.arrays["t"]) == res.summary["samples"] == 21
    assert sorted(p.name for p in out.parent.iterdir()) == ["out", "work"]


def test_the_two_rename_fallback_replaces_whole_too(work, monkeypatch):
    """Where renameat2(RENAME_EXCHANGE) is missing, OUT is moved aside, the staging folder
    renamed into place and the old one removed: the same end state."""
    monkeypatch.setattr(store, "_exchange", lambda a, b: False)
    out = work.parent / "out"
    arrays = {"t": np.zeros(1), "q": np.zeros((1, 1)), "v": np.zeros((1, 1)),
              "joint_names": np.array(["j"]), "passive_names": np.array([]),
              "psi": np.zeros((1, 0)), "dock_pose": np.eye(4), "model_urdf": np.array(""),
              "locked_joints": np.array([]), "locked_values": np.array([])}
    for run in (1, 2):
        staging = store.Staging(out).create()
        staging.write_trajectory(arrays)
        staging.write_summary({"partial": False, "samples": 1, "run": run})
        staging.commit()
    assert rs.read_result(out).summary["run"] == 2
    assert sorted(p.name for p in out.parent.iterdir()) == ["out", "work"]


DAMAGE = {
    "zero_byte_npz": (store.TRAJECTORY, lambda p: p.write_bytes(b"")),
    "truncated_npz": (store.TRAJECTORY, lambda p: p.write_bytes(p.read_bytes()[:1000])),
    "flipped_byte_npz": (store.TRAJECTORY, lambda p: _flip(p, 500)),
    "flipped_byte_figure": ("figures/fig4_lengths.png", lambda p: _flip(p, 100)),
    "summary_not_json": (store.SUMMARY, lambda p: p.write_text("{not json")),
    "missing_manifest": ("", lambda p: (p / store.MANIFEST).unlink()),
    "manifest_not_json": (store.MANIFEST, lambda p: p.write_text("[1, 2")),
    "missing_summary": (store.SUMMARY, lambda p: p.unlink()),
}


def _flip(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("label", sorted(DAMAGE))
def test_damaged_result_folders_are_refused_naming_the_file(finished, tmp_path, capsys, label):
    folder = tmp_path / "copy"
    shutil.copytree(finished, folder)
    name, damage = DAMAGE[label]
    damage(folder / name)
    with pytest.raises(rs.ReconfsimError) as info:
        rs.read_result(folder, "replay")
    expected = str(folder / name) if name else str(folder)
    assert str(info.value).startswith(expected + ": "), str(info.value)
    rc, stdout, err = run_main(["replay", str(folder), "--html", str(tmp_path / "r.html")],
                               capsys)
    assert rc == 2 and err.strip().splitlines() == [f"error: {info.value}"]
    assert not (tmp_path / "r.html").exists()


def test_the_reader_accepts_the_complete_folder(finished):
    res = rs.read_result(finished)
    assert res.summary["samples"] == len(res.arrays["t"]) == 41 and not res.partial
    assert set(res.manifest["files"]) == {"trajectory.npz", "summary.json", *(
        res.summary["figures"])}


# --- the fuzz ---------------------------------------------------------------------------------
HOSTILE = [1e-320, -1e-320, 1e308, -1e308, 10**400, -(10**30), 0, -1, 0.5, 3, float("nan"),
           float("inf"), float("-inf"), True, "", "x", "\u0000", [], [["cyl1"]], [1.0] * 7,
           ["x", "y"], {}, {"L1": 1.0}, {"L9": 1.0}, {"L1": [1.0]}, {"a": {"b": 1}}]
KEYS = [("name",), ("mode",), ("unlock",), ("description",), ("model", "tube_density"),
        ("model", "joint_mass"), ("model", "length_max"), ("model", "bogus"),
        ("initial", "theta"), ("initial", "psi"), ("target", "psi"), ("control", "kp"),
        ("control", "kd"), ("control", "printed_sign"), ("estimator", "gain"),
        ("estimator", "initial_error"), ("free", "kinetic_energy"), ("free", "psi_rate"),
        ("sim", "duration"), ("sim", "dt"), ("sim", "rtol"), ("sim", "atol"),
        ("sim", "max_step"), ("sim", "integrator"), ("sim", "gravity"),
        ("sim", "drift_compensation"), ("dock", "directions"), ("target",), ("sim",)]


# plausible values of the numeric keys, scaled by the fuzz across the float range
PLAUSIBLE = {("model", "tube_density"): 1.0, ("model", "joint_mass"): 2.0,
             ("model", "length_max"): 2.0, ("initial", "theta"): [0.0, -0.72, 1.45, -0.72, 0.0,
                                                                    0.0],
             ("target", "psi"): {"L1": 1.5}, ("control", "kp"): 5.0, ("control", "kd"): 30.0,
             ("estimator", "gain"): 10.0, ("estimator", "initial_error"): {"L1": 0.05},
             ("free", "kinetic_energy"): 0.032, ("free", "psi_rate"): {"L1": 1.0},
             ("sim", "duration"): 0.1, ("sim", "dt"): 0.005, ("sim", "rtol"): 1e-5,
             ("sim", "atol"): 1e-7, ("sim", "max_step"): 0.1,
             ("sim", "gravity"): [0.0, 0.0, -9.81]}
SCALES = (1e-320, 1e-30, 1e-6, 0.1, 1.0, 3.0, 1e6, 1e30, 1e300, -1.0)


def _scaled(value, factor):
    if isinstance(value, list):
        return [x * factor for x in value]
    if isinstance(value, dict):
        return {k: x * factor for k, x in value.items()}
    return value * factor


def mutations(seed: int, n: int):
    """n seeded mutations: (label, scenario dict, --set overrides). Each changes one to three
    values of a short unfold or energy scenario, in the file or as --set: to a hostile value
    (wrong type, NaN, 1e-320, a 400-digit integer, nested or unhashable arrays, ...) or to a
    plausible value scaled by 1e-320 ... 1e300."""
    rng = random.Random(seed)
    for i in range(n):
        sc = unfold() if rng.random() < 0.7 else energy(kinetic_energy=0.032)
        overrides, parts = [], []
        for _ in range(rng.choice((1, 1, 2, 3))):
            key = rng.choice(KEYS)
            if key in PLAUSIBLE and rng.random() < 0.5:
                value = _scaled(PLAUSIBLE[key], rng.choice(SCALES))
            else:
                value = rng.choice(HOSTILE)
            parts.append(f"{'.'.join(key)}={value!r}"[:40])
            if rng.random() < 0.3 and not isinstance(value, dict) and len(key) == 2:
                text = _value(value) if not (isinstance(value, str) and value == "x") else "x"
                overrides.append(f"{'.'.join(key)}={text}")
                continue
            node = sc
            for k in key[:-1]:
                node = node.setdefault(k, {})
                if not isinstance(node, dict):
                    break
            else:
                node[key[-1]] = value
        yield f"{i}:" + ",".join(parts), sc, overrides


def test_fuzz_in_process(work, capsys):
    """FUZZ_CASES seeded mutations through cli.main: no traceback, no exit 1, no output on
    refusal, only strict JSON, every written folder readable."""
    base, outcomes = work.parent, {}
    for label, sc, overrides in mutations(seed=FUZZ_SEED, n=FUZZ_CASES):
        path = base / "fuzz.toml"
        path.write_text(toml(sc), encoding="utf-8")
        out = base / "fuzz-out"
        before = listing(base)
        rc, stdout, err = run_main(["run", "--scenario", str(path), "--out", str(out),
                                    "--no-plots", *[a for o in overrides for a in ("--set", o)]],
                                   capsys)
        try:
            check_contract(rc, stdout, err, out, base, before)
        except AssertionError as exc:
            raise AssertionError(f"case {label} --set {overrides}: {exc}") from None
        outcomes[rc] = outcomes.get(rc, 0) + 1
        if out.exists():
            shutil.rmtree(out)
    assert outcomes.get(2) and outcomes.get(0), outcomes  # both refusals and runs were met
    print("fuzz outcomes (exit code: count):", outcomes)


SET_CASES = ["sim", "sim.", ".dt=1", "sim..dt=1", "=1", "sim.dt", "sim.dt=", "sim.dt=[",
             "model.x.y.z=1", "sim.dt.x=1", "control.kp.L1.x=1", "unlock.0=1", 'name="\\u0000"',
             "sim.gravity=[1,2]", "dock=1", "target.psi.L1={a=1}", "target=1", "target.psi=1",
             "initial.theta.x=1", "sim.duration=1e7", "name=" + "x" * 200, "sim.rtol=nan",
             "sim.max_step=-inf", "sim.max_step=inf", "control.kp={}", "model={}",
             "model.extra_modules=1.5", "model.angle_limit=0.01", 'description="a\\nb"',
             "unlock=[]", 'unlock=["cyl1", "cyl1"]', 'dock.directions=[1]', "free={}",
             'mode="free"', "sim.dt=0.1", "sim.integrator=rk4", "estimator={gain=1e6}"]


def test_hostile_overrides(work, capsys):
    """--set strings that are not TABLE.KEY=VALUE, reach into values, or carry hostile values:
    each refused in one line (exit 2, nothing written) or run to a readable result."""
    base = work.parent
    for item in SET_CASES:
        out = base / "o"
        before = listing(base)
        rc, stdout, err = run_main(["run", "--scenario", "unfold", "--set", "sim.duration=0.05",
                                    "--no-plots", "--out", str(out), "--set", item], capsys)
        try:
            check_contract(rc, stdout, err, out, base, before)
        except AssertionError as exc:
            raise AssertionError(f"--set {item!r}: {exc}") from None
        if out.exists():
            shutil.rmtree(out)


@pytest.mark.parametrize("index", [0, 1, 2])
def test_fuzz_through_subprocesses(tmp_path, index):
    """A few mutations as a user runs them (a fresh process each): the same contract."""
    label, sc, overrides = list(mutations(seed=23, n=3))[index]
    path = tmp_path / "fuzz.toml"
    path.write_text(toml(sc), encoding="utf-8")
    out = tmp_path / "o"
    r = _cli("run", "--scenario", str(path), "--out", str(out), "--no-plots",
             *[a for o in overrides for a in ("--set", o)])
    check_contract(r.returncode, r.stdout, r.stderr, out, tmp_path,
                   listing(tmp_path) if r.returncode == 2 else [])


# --- kills and interrupts ---------------------------------------------------------------------
# the suite's kill instants, and the run they hit; the acceptance probe sets more, on the
# full 80 s unfold (RECONFSIM_KILL_POINTS="a,b,...", RECONFSIM_KILL_DURATION=80)
KILL_POINTS = ["staged", "progress#40", "diagnosing", "wrote-trajectory", "figures",
               "wrote-manifest"]
if os.environ.get("RECONFSIM_KILL_POINTS"):
    KILL_POINTS = os.environ["RECONFSIM_KILL_POINTS"].split(",")
KILL_DURATION = float(os.environ.get("RECONFSIM_KILL_DURATION", "1"))


def _folder_state(folder: Path) -> str:
    if not folder.exists():
        return "absent"
    try:
        res = rs.read_result(folder)
    except rs.ReconfsimError:
        return "incomplete"
    return f"complete:{len(res.arrays['t'])}"


def test_sigkill_at_any_instant_leaves_complete_or_absent_folders(tmp_path):
    """SIGKILL at each point of a 1 s unfold over an older 0.2 s result: OUT stays the old
    complete result, or becomes the new complete one; anything else is a hidden sibling that
    no reader accepts as OUT and that the next run removes."""
    out = tmp_path / "out"
    new = f"complete:{round(KILL_DURATION / 0.005) + 1}"
    # before there is any result: OUT stays absent, the staging folder is hidden beside it
    r = _cli("run", "--scenario", "unfold", "--set", "sim.duration=0.2", "--out", str(out),
             env={"RECONFSIM_SIGNAL_AT": "wrote-manifest:KILL"})
    assert r.returncode == -signal.SIGKILL and _folder_state(out) == "absent"
    assert [p.name.startswith(".out.staging-") for p in tmp_path.iterdir()] == [True]
    r = _cli("run", "--scenario", "unfold", "--set", "sim.duration=0.2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    states = []
    for point in KILL_POINTS:
        r = _cli("run", "--scenario", "unfold", "--set", f"sim.duration={KILL_DURATION:g}",
                 "--out", str(out), env={"RECONFSIM_SIGNAL_AT": f"{point}:KILL"})
        assert r.returncode == -signal.SIGKILL, (point, r.stderr)
        states.append((point, _folder_state(out)))
        assert states[-1][1] in ("complete:41", new), point
        for sibling in tmp_path.iterdir():
            if sibling != out:
                assert sibling.name.startswith(".out.staging-"), sibling
                assert _folder_state(sibling) != "complete:41", (point, sibling)
    print("state of OUT after each kill:", states)
    r = _cli("run", "--scenario", "unfold", "--set", f"sim.duration={KILL_DURATION:g}",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert _folder_state(out) == new
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no stale staging left
    assert not [p for p in out.rglob(".*")]


# (point, what the result holds): the samples kept after a SIGINT there
INTERRUPTS = [
    ("compiling", "x0"),            # warm cache: the phase start
    ("progress#40", "some"),        # inside the integration loop, 20 % of the run
    ("diagnose#2", "all"),          # inside the diagnostics (sample 256): every sample kept
    ("clearance#2", "all"),         # inside the clearances: all diagnostics, no clearances
    ("writing", "all"),             # held: the write completes, then exit 3
    ("figures", "all"),             # the figures stop; the result is complete without them
]


@pytest.mark.parametrize("point, kept", INTERRUPTS, ids=[p for p, _ in INTERRUPTS])
def test_sigint_in_every_phase_saves_the_computed_samples(tmp_path, point, kept):
    out = tmp_path / "out"
    r = _cli("run", "--scenario", "unfold", "--set", "sim.duration=4", "--out", str(out),
             env={"RECONFSIM_SIGNAL_AT": f"{point}:INT"})
    assert r.returncode == 3, (point, r.stderr)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    res = rs.read_result(out)
    n, full = len(res.arrays["t"]), 801
    assert {"x0": n == 1, "some": 1 < n < full, "all": n == full}[kept], (point, n)
    for path in out.rglob("*.json"):
        strict_json(path)
    if point == "diagnose#2":  # 256 samples diagnosed before the interrupt, 2 checkpoints in
        assert res.summary["diagnosed_samples"] == 256 and res.partial
        tau = res.arrays["tau"]
        assert np.isnan(tau[256:]).all() and np.isfinite(tau[:256]).all()
        assert np.isfinite(res.arrays["q"]).all()
    if point == "clearance#2":  # every other diagnostic whole, and said so
        assert res.partial and res.summary["diagnosed_samples"] == full
        assert np.isfinite(res.arrays["tau"]).all() and "clearance_self" not in res.arrays
        assert "interrupted while computing the clearances" in r.stderr
        assert "NaN" not in res.summary["message"] and "clearance" not in res.summary
    if point == "figures":
        assert res.summary["interrupted"] == "figures" and not res.partial
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_sigint_inside_a_numba_compile(tmp_path):
    """Ctrl-C during the first (cold-cache) compile gave a traceback: now one line, exit 3.
    The model is being prepared then: the Ctrl-C is held until it is, and the run keeps its
    initial state, partial (as every kind does)."""
    out = tmp_path / "out"
    r = _cli("run", "--scenario", "unfold", "--set", "sim.duration=1", "--out",
             str(out), env={"RECONFSIM_SIGNAL_AT": "numba-compile#2:INT",
                            "NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert r.returncode == 3, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: unfold.toml: run stopped early: interrupted while preparing, at t = 0 s; the "
        f"computed part is in {out}/ (partial)"], r.stderr
    res = rs.read_result(out)
    assert res.partial and len(res.arrays["t"]) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "out"]


def test_a_real_ctrl_c_from_outside(tmp_path):
    """The user's Ctrl-C, sent from another process: the run stops itself (SIGSTOP) at 20 % of
    the loop, the test waits for that event, sends SIGINT and lets it continue."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "reconfsim", "run", "--scenario", "unfold",
                             "--set", "sim.duration=4", "--no-plots", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "RECONFSIM_SIGNAL_AT": "progress#40:STOP"})
    os.waitid(os.P_PID, proc.pid, os.WSTOPPED | os.WNOWAIT)  # blocks until it has stopped
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGCONT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 3, stderr
    assert "interrupted at t = " in stderr and len(stderr.strip().splitlines()) == 1
    res = rs.read_result(out)
    assert res.partial and 1 < len(res.arrays["t"]) < 801


# --- structure --------------------------------------------------------------------------------
def test_public_api_has_what_the_notebooks_use():
    import re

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


def test_ctrl_c_while_starting_is_one_line_and_exit_3(tmp_path):
    """Ctrl-C in the first second, while numpy, Pinocchio, scipy and numba are imported (the
    package imports them on first use, inside the CLI's handlers): one line, exit 3, no
    traceback, nothing written, at every instant tried. Before, a SIGINT there printed a
    traceback, and one landing in Pinocchio's own init made the process die by SIGINT (-2)."""
    for k, delay in enumerate((0.25, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6)):
        # a folder per try: one a completed or partial earlier try left must not be read as
        # this try's result (a fast machine finished one try, and the next, interrupted while
        # starting, then found that folder)
        out = tmp_path / f"out{k}"
        proc = subprocess.Popen([sys.executable, "-m", "reconfsim", "run", "--scenario",
                                 "unfold", "--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        if proc.returncode == 0:  # the machine was fast enough to finish: a whole result
            assert not store.read_result(out).summary["partial"]
            continue
        assert proc.returncode == cli.EXIT_PARTIAL, (delay, proc.returncode, err)
        assert err.startswith("error: ") and err.count("\n") == 1, err
        if out.exists():  # a fast machine was already integrating: a partial result, whole
            summary = store.read_result(out).summary
            assert summary["partial"] or "interrupted" in summary, (delay, err)
        else:
            assert err.startswith("error: interrupted while "), err


@pytest.mark.parametrize("argv", [["scenarios"], ["run", "--scenario", "unfold", "--set",
                                                  "sim.duration=0.05", "--no-plots"]])
def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path, argv):
    """`python -m reconfsim scenarios | head -1`: the pipe closes before the command writes;
    the status is SIGPIPE's (141, as the shell's tools), nothing on stderr, no traceback."""
    extra = ["--out", str(tmp_path / "out")] if argv[0] == "run" else []
    p = subprocess.Popen([sys.executable, "-m", "reconfsim", *argv, *extra], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # before the interpreter has started: the first print meets a closed pipe
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == cli.EXIT_BROKEN_PIPE and err == ""


def test_compiled_kernels_are_cached_by_the_package_sources(tmp_path):
    """numba checks only a cached function's own file: a kernel of rates.py calling an edited
    control.py would load the old law. The cache folder is named by a hash of the modules that
    compile kernels, so an edit of one is a new folder (an edit elsewhere is not; sweep keys
    hash every module); NUMBA_CACHE_DIR, when set, is kept."""
    from reconfsim.core import cache

    copy = tmp_path / "pkg"
    shutil.copytree(cache.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    key, whole = cache.source_key(copy, kernels_only=True), cache.source_key(copy)
    assert key == cache.source_key(cache.PACKAGE, kernels_only=True)
    cli_py = copy / "cli.py"  # no kernel in it
    cli_py.write_text(cli_py.read_text() + "\n# an edit\n")
    assert cache.source_key(copy, kernels_only=True) == key != whole
    assert cache.source_key(copy) != whole
    control = copy / "arm" / "control.py"  # its kernel is called by arm/rates.py's
    control.write_text(control.read_text().replace("SELF_MOTION_DAMPING = 3.0",
                                                   "SELF_MOTION_DAMPING = 3.5"))
    assert cache.source_key(copy, kernels_only=True) != key
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", cache.KEY_VARIABLE, "RECONFSIM_CACHE")}
    # the folder is chosen when reconfsim.core loads: before any module with kernels
    probe = [sys.executable, "-c", "import os, reconfsim.core, numba; "
             "print(os.environ['NUMBA_CACHE_DIR'], numba.config.CACHE_DIR)"]

    def folder(**extra):
        return subprocess.run(probe, env={**env, **extra}, capture_output=True, text=True,
                              check=True).stdout.split()
    ours = str(tmp_path / "c" / f"numba-{key}")
    assert folder(RECONFSIM_CACHE=str(tmp_path / "c")) == [ours] * 2
    # the user's own folder is kept; one a reconfsim parent set for older sources is not
    assert folder(NUMBA_CACHE_DIR=str(tmp_path / "mine")) == [str(tmp_path / "mine")] * 2
    assert folder(RECONFSIM_CACHE=str(tmp_path / "c"), NUMBA_CACHE_DIR=str(tmp_path / "old"),
                  **{cache.KEY_VARIABLE: "0123456789abcdef"}) == [ours] * 2
    # a cache root that takes no files: the temporary folder, never numba's per-file default
    tmp = str(Path(tempfile.gettempdir()) / f"reconfsim-numba-{key}")
    assert folder(RECONFSIM_CACHE="/proc/no-cache") == [tmp] * 2
    # a folder of other kernels unused for two weeks is removed; a recent one, or one that is
    # not a kernel folder, stays
    stale, recent, other = (tmp_path / "c" / n for n in ("numba-0123456789abcdef",
                                                         "numba-fedcba9876543210", "urdf"))
    for f in (stale, recent, other):
        f.mkdir()
    os.utime(stale, (time.time() - 15 * 86400,) * 2)
    folder(RECONFSIM_CACHE=str(tmp_path / "c"))
    assert not stale.exists() and recent.exists() and other.exists()
