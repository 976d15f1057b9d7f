"""Reliability of the mechanism scenarios (``mode = "mechanism"``)
and missions (a ``[[phase]]`` list) keep the contract of a single run (tests/helpers.py,
:func:`check_contract`).

Malformed files and ``--set`` overrides are refused in one line naming file, key and what is
allowed (exit 2, nothing written, no traceback); a Ctrl-C anywhere in a run ends it with exit 3
and the samples computed so far written (partial, marked in summary.json); ``replay`` refuses a
mechanism's result in one line. Interrupts are placed with the checkpoint hook of
:mod:`reconfsim.core.checkpoints` (the process signals itself at a named point; the pipeline's
handler turns it into KeyboardInterrupt where the run can keep its samples), so no test waits.

``RECONFSIM_FUZZ_CASES`` (default 40) and ``RECONFSIM_FUZZ_SEED`` (11) set the fuzz.
"""

from __future__ import annotations

import math
import os
import random
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import builtin, check_contract, listing, mutate, run_main, toml

import reconfsim as rs

FUZZ_CASES = int(os.environ.get("RECONFSIM_FUZZ_CASES", "40"))
FUZZ_SEED = int(os.environ.get("RECONFSIM_FUZZ_SEED", "11"))
BUILTINS = ("andrews", "mission", "mission-refold")


RUNTIME_REFUSAL = re.compile(r"^error: [^:]+: phase\[\d+\] "
                             r"\((dock\): capture missed|move\)\.goal: )")


def run_file(work: Path, capsys, scenario: dict | str, overrides=(), name="case.toml"):
    """Write ``scenario`` next to the working folder, run it, check the contract; returns
    (exit code, stderr, the result or None). The andrews model file is found by name."""
    path = work.parent / name
    path.write_text(scenario if isinstance(scenario, str) else toml(scenario), encoding="utf-8")
    out = work.parent / "out"
    before = listing(work.parent)
    rc, stdout, err = run_main(["run", "--scenario", str(path), "--out", str(out), "--no-plots",
                                *[a for o in overrides for a in ("--set", o)]], capsys)
    if rc == 2 and stdout.startswith("reconfsim: ") and stdout.count("\n") == 1:
        # a mission's own design: what only the run can find (a capture outside the envelope,
        # an IK goal out of reach after the phases before it) is bad input too, found while
        # running: one line naming the phase, exit 2, nothing written
        assert RUNTIME_REFUSAL.search(err), err
        stdout = ""
    res = check_contract(rc, stdout, err, out, work.parent, before)
    if rc == 2:  # file: key: what is allowed, naming the culprit (the file or --set)
        assert err.count(": ") >= 2, err
        assert path.name in err or err.startswith("error: --set"), err
    if out.exists():
        shutil.rmtree(out)
    return rc, err, res


# --- the hostile values of issue 11, in these kinds -----------------------------------------
def _mission(**changes) -> dict:
    sc = builtin("mission")
    for path, value in changes.items():
        node = sc
        *head, last = path.split("__")
        for k in head:
            node = node[int(k)] if isinstance(node, list) else node[k]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value
    return sc


_DELETE = object()
MISSION_REFUSED = [
    ("unhashable_cylinders", {"phase__2__cylinders": [["cyl1"]]}, [], "phase[2] (unlock).cyl"),
    ("huge_integer_duration", {"phase__3__duration": 10**400}, [], "phase[3] (reconfigure)"),
    ("dt_1e-320", {"sim__dt": 1e-320}, [], "sim.dt"),
    ("duration_1e-320", {"phase__0__duration": 1e-320}, [], "phase[0] (move).duration"),
    ("negative_duration", {"phase__3__duration": -30.0}, [], "phase[3] (reconfigure).duration"),
    ("nan_gain", {"phase__3__kp": math.nan}, [], "phase[3] (reconfigure).kp"),
    ("kp_beyond_rk4", {"phase__0__kp": 1e6}, [], "phase[0] (move)"),
    ("gravity_1e308", {"sim__gravity": [0.0, 0.0, 1e308]}, [], "sim.gravity"),
    ("tiny_mass", {"model": {"joint_mass": 1e-300}}, [], "model.joint_mass"),
    ("empty_phase_list", {"phase": []}, [], "phase"),
    ("capture_inf", {"dock__capture__speed": math.inf}, [], "dock.capture.speed"),
    ("name_with_nul", {"name": "a\0b"}, [], "name"),
    ("unknown_key", {"sim__speed": 1.0}, [], "sim.speed"),
    ("set_unknown_key", {}, ["phase[3].speed=1"], "phase[3].speed"),
    ("set_phase_without_index", {}, ["phase.duration=1"], "phase.duration"),
    ("set_phase_out_of_range", {}, ["phase[7].duration=1"], "phase[7]"),
    ("set_dock_phase_duration", {}, ["phase[1].duration=1"], "phase[1].duration"),
    ("set_5000_digits", {}, ["phase[3].duration=" + "1" * 5000], "phase[3].duration"),
]


@pytest.mark.parametrize("label, changes, overrides, key", MISSION_REFUSED,
                         ids=[c[0] for c in MISSION_REFUSED])
def test_malformed_missions_are_refused_in_one_line(work, capsys, label, changes, overrides,
                                                    key):
    rc, err, _ = run_file(work, capsys, _mission(**changes), overrides)
    assert rc == 2 and key in err, err


def test_phases_out_of_order_are_refused(work, capsys):
    sc = builtin("mission")
    sc["phase"][2], sc["phase"][3] = sc["phase"][3], sc["phase"][2]  # reconfigure before unlock
    rc, err, _ = run_file(work, capsys, sc)
    assert rc == 2 and "phase[2] (reconfigure): a reconfigure needs a prior dock and unlock" \
        in err, err


def test_a_mission_nested_3000_deep_is_refused(work, capsys):
    text = toml(builtin("mission")) + "[model]\njoint_mass = " + "[" * 3000 + "]" * 3000 + "\n"
    rc, err, _ = run_file(work, capsys, text)
    assert rc == 2 and "toml" in err, err


MECHANISM_REFUSED = [
    ("spring_400_digits", ("spring", 0, "stiffness"), 10**400, "spring[0].stiffness"),
    ("spring_nan", ("spring", 0, "stiffness"), math.nan, "spring[0].stiffness"),
    ("spring_negative", ("spring", 0, "rest_length"), -1.0, "spring[0].rest_length"),
    ("torque_1e308", ("torque", 0, "value"), 1e308, "torque[0].value"),
    ("closure_unhashable_directions", ("closure", 0, "directions"), [["x"]],
     "closure[0].directions"),
    ("closure_frame_number", ("closure", 0, "frame"), 3, "closure[0].frame"),
    ("closure_table", ("closure",), {"frame": "rod_E"}, "closure"),
    ("testset_q_short", ("initial", "testset_q"), [0.0], "initial.testset_q"),
    ("initial_q_nested", ("initial", "q"), {"beta": [1.0]}, "initial.q"),
    ("model_args_not_numbers", ("model", "args"), {"a": {"b": 1}}, "model.args"),
    ("dt_1e-320", ("sim", "dt"), 1e-320, "sim.dt"),
    ("name_300_chars", ("name",), "n" * 300, "name"),
]


@pytest.mark.parametrize("label, path, value, key", MECHANISM_REFUSED,
                         ids=[c[0] for c in MECHANISM_REFUSED])
def test_malformed_mechanisms_are_refused_in_one_line(work, capsys, label, path, value, key):
    sc = builtin("andrews")
    node = sc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    sc["model"]["file"] = "andrews.urdf.xacro"  # shipped: found by name from anywhere
    rc, err, _ = run_file(work, capsys, sc)
    assert rc == 2 and key in err, err


def test_mechanism_overrides(work, capsys):
    """--set reaches a mechanism's tables (sim, initial, testset, model); its arrays of tables
    are refused naming --set and what is allowed."""
    rc, err, res = run_file(work, capsys, builtin("andrews"), ["sim.dt=0.0002"])
    assert rc == 0 and len(res.arrays["t"]) == 151, err  # 0.03 s at dt = 0.2 ms
    rc, err, _ = run_file(work, capsys, builtin("andrews"), ["closure[0].frame=k3_E"])
    assert rc == 2 and err.startswith("error: --set: closure[0]: unknown key; allowed: "), err


def test_mission_overrides_reach_the_phases(work, capsys):
    """--set phase[N].KEY changes phase N: a 10 s unfold instead of 30 s moves the lock's
    start from t = 39 s to 19 s (move 8 s + settle 1 s, then the reconfigure)."""
    rc, err, res = run_file(work, capsys, builtin("mission"),
                            ["phase[3].duration=10", "phase[3].name=short", "sim.dt=0.01"])
    assert rc in (0, 3), err
    spans = {p["name"]: p for p in res.summary["phases"]}
    assert spans["short"]["t_start_s"] == pytest.approx(9.0, abs=1e-9)
    assert spans["short"]["t_end_s"] == pytest.approx(19.0, abs=1e-9)
    assert res.summary["dt_s"] == 0.01


# --- the fuzz -----------------------------------------------------------------------------------
def test_fuzz_in_process(work, capsys):
    """FUZZ_CASES seeded mutations of the built-in mechanism and mission files (values, types,
    [[table]] lists reordered, dropped, duplicated, emptied; unknown and deleted keys; in the
    file or as --set) through cli.main: no traceback, no exit 1, one line on refusal naming the
    file or --set, nothing written then, strict JSON and a readable folder otherwise."""
    rng, outcomes = random.Random(FUZZ_SEED), {}
    for i in range(FUZZ_CASES):
        name = BUILTINS[i % len(BUILTINS)]
        sc = builtin(name)
        if name == "andrews":
            sc["sim"]["dt"] = 0.001  # 31 samples to t = 0.03 s (the reference time)
        labels, overrides = mutate(rng, sc)
        try:
            rc, err, _ = run_file(work, capsys, sc, overrides)
        except AssertionError as exc:
            raise AssertionError(f"case {i} {name}: {labels} --set {overrides}: {exc}") from None
        outcomes[rc] = outcomes.get(rc, 0) + 1
    assert outcomes.get(2) and (outcomes.get(0) or outcomes.get(3)), outcomes
    print("fuzz outcomes (exit code: count):", outcomes)


# --- Ctrl-C in every phase of a mission and a mechanism run ------------------------------------
def _interrupted(work, capsys, monkeypatch, scenario: str, point: str, *extra):
    monkeypatch.setenv("RECONFSIM_SIGNAL_AT", f"{point}:INT")
    out = work.parent / "out"
    rc, stdout, err = run_main(["run", "--scenario", scenario, "--out", str(out), *extra],
                               capsys)
    monkeypatch.delenv("RECONFSIM_SIGNAL_AT")
    res = check_contract(rc, stdout, err, out, work.parent, [])
    assert rc == 3 and "nothing was written" not in err, (point, err)
    return res, err


# (point, samples kept): the mission's move takes 8 s + 1 s settle at dt = 5 ms: 1801 samples
# before the reconfigure (phase 3) starts; 13580 in all
MISSION_POINTS = [("preparing", 1), ("compiling", 1), ("phase#1", 1), ("phase#4", 1801),
                  ("progress#60", "some"), ("diagnosing", 13580), ("figures", 13580),
                  ("writing", 13580)]


@pytest.mark.parametrize("point, kept", MISSION_POINTS, ids=[p for p, _ in MISSION_POINTS])
def test_ctrl_c_in_a_mission_keeps_its_samples(work, capsys, monkeypatch, point, kept):
    res, err = _interrupted(work, capsys, monkeypatch, "mission", point,
                            *(() if point in ("figures", "diagnosing") else ("--no-plots",)))
    n = len(res.arrays["t"])
    if kept == "some":  # inside the reconfigure's integration: its samples are kept too
        assert 1801 < n < 1801 + 6000 and res.partial and res.arrays["phase"][-1] == 3, n
        assert "phase[3] (reconfigure): interrupted at t = " in err
    else:
        assert n == kept and res.summary["samples"] == n, (point, n)
    if point == "diagnosing":  # every sample kept, diagnosed up to the first, as every kind
        assert res.partial and res.summary["diagnosed_samples"] == 1
        assert "interrupted while diagnosing" in res.summary["message"]
        assert np.isfinite(res.arrays["ee_position"][0]).all()
        assert np.isnan(res.arrays["ee_position"][1:]).all()
        assert np.isfinite(res.arrays["q"]).all() and "clearance_self" not in res.arrays
    elif n < 13580:
        assert res.partial and "interrupted" in res.summary["message"], res.summary
        assert np.isfinite(res.arrays["q"]).all()
        if kept == 1801:  # the samples end where phase 3 starts: t = 9 s, after the dock and
            # the unlock (events without samples of their own)
            assert res.arrays["t"][-1] == pytest.approx(9.0, abs=1e-9)
            assert res.arrays["phase"].max() == 0
            assert [e["kind"] for e in res.summary["events"]] == ["dock", "unlock"]
    else:  # the run was complete: so is the result, and the summary says what stopped
        assert not res.partial and res.summary["interrupted"] == point, res.summary
    if point == "figures":
        assert res.summary["figures"] == []
    if point == "diagnosing":  # the figures of a partly diagnosed run are drawn
        assert res.summary["figures"] == ["figures/mission_timeline.png"]


# andrews: 0.03 s at dt = 0.1 ms, 301 samples; a progress report after every sample
# (n // 200 = 1), so progress#50 comes at sample 50, t = 5 ms, and keeps samples 0..50; the
# diagnostics pass a checkpoint at samples 0, 256, ...
MECHANISM_POINTS = [("preparing", 1), ("progress#50", 51), ("diagnose#2", 301),
                    ("figures", 301), ("writing", 301)]


@pytest.mark.parametrize("point, kept", MECHANISM_POINTS, ids=[p for p, _ in MECHANISM_POINTS])
def test_ctrl_c_in_a_mechanism_run_keeps_its_samples(work, capsys, monkeypatch, point, kept):
    res, err = _interrupted(work, capsys, monkeypatch, "andrews", point,
                            *(() if point == "figures" else ("--no-plots",)))
    n = len(res.arrays["t"])
    assert n == kept == res.summary["samples"], (point, n)
    if point == "diagnose#2":  # every sample kept, the diagnostics NaN after the 256 done
        assert res.partial and res.summary["diagnosed_samples"] == 256
        qdd = res.arrays["qdd"]
        assert np.isfinite(qdd[:256]).all() and np.isnan(qdd[256:]).all()
        assert (res.arrays["rank"][256:] == -1).all()
        assert res.summary["testset"]["digits"] is None  # t = 0.03 s is sample 300
    elif n < 301:
        assert res.partial and "interrupted" in res.summary["message"]
        assert res.summary["testset"]["digits"] is None  # t = 0.03 s was not reached
    else:
        assert not res.partial and res.summary["interrupted"] == point
        assert res.summary["testset"]["digits"] > 6  # the complete run's agreement stands
    # the energy balance of the kept samples still closes (Radau at rtol 1e-5: ~5e-7 of it)
    assert np.isfinite(res.arrays["q"]).all()
    assert n == 1 or res.summary["energy_balance_rel"] < 1e-5


# --- replay of a mechanism's result -------------------------------------------------------------
def test_replay_refuses_a_mechanism_result_in_one_line(work, capsys):
    out = work.parent / "andrews"
    rc, _, err = run_main(["run", "--scenario", "andrews", "--out", str(out), "--no-plots",
                           "--set", "sim.dt=0.001"], capsys)
    assert rc == 0, err
    assert len(rs.read_result(out).arrays["t"]) == 31  # the one reader accepts the folder
    for extra in ([], ["--html", str(work.parent / "r.html")]):
        rc, stdout, err = run_main(["replay", str(out), *extra], capsys)
        assert rc == 2 and stdout == "" and err.strip().splitlines() == [
            f"error: {out}: replay: replay shows the arm only (its runs and missions); this is "
            "the result of a mechanism scenario (andrews.toml): see its figures/ or read its "
            "trajectory.npz"], err
    assert not (work.parent / "r.html").exists()
