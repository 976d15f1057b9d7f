"""Bad input in every kind, refused as in a single run: missions, mechanisms, sweep specs and
``plan`` keep the contract of a single run (tests/helpers.py; one line ``error: FILE: KEY: what is
allowed``, exit 2, before any work: no cluster started, nothing planned, nothing written, no
traceback, no warning on stderr).

Every case here exits at load. What comes after the input checks (a mission's phases, a
mechanism's integration, a sweep's cluster, the planner) is replaced by :class:`Accepted`, a
``BaseException`` that passes every handler of the CLI: a case that reaches it was accepted,
and one that was refused must not have reached it.

``RECONFSIM_KINDS_FUZZ_CASES`` (default 90) and ``RECONFSIM_FUZZ_SEED`` (11) set the fuzz.
"""

from __future__ import annotations

import copy
import json
import os
import random
import tomllib
import warnings
from importlib import resources
from pathlib import Path

import pytest
from helpers import builtin, check_contract, listing, mutate, run_main, toml, toml_value

from reconfsim.planning import report as plan_report
from reconfsim.runs import pipeline
from reconfsim.studies import figures as sweep_figures
from reconfsim.studies import study as studies
from reconfsim.studies import sweep

FUZZ_CASES = int(os.environ.get("RECONFSIM_KINDS_FUZZ_CASES", "90"))
FUZZ_SEED = int(os.environ.get("RECONFSIM_FUZZ_SEED", "11"))
SPEC = 'scenario = "unfold"\nset = ["sim.duration=0.02", "sim.dt=0.01"]\n'
GRID = '[grid]\n"control.kp" = [1.0, 2.0]\n'


class Accepted(BaseException):
    """Raised where the work would start: the input was accepted."""


@pytest.fixture
def stubbed(monkeypatch):
    """Every kind's work replaced by :class:`Accepted`, after its input checks (those of its
    preparation included: a mission's runner checks its phases' targets there)."""
    def work_after(label):
        def stub(*args, **kwargs):
            raise Accepted(label)
        return stub

    monkeypatch.setattr(pipeline, "execute", work_after("run"))
    monkeypatch.setattr(sweep, "connect", work_after("cluster"))
    monkeypatch.setattr(plan_report, "plan", work_after("plan"))


def attempt(argv: list[str], capsys, folder: Path) -> tuple[int | str, str, str, list[str]]:
    """(exit code or "accepted", stdout, stderr, warnings) of ``argv``, run in ``folder``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            rc, out, err = run_main(argv, capsys)
        except Accepted:
            captured = capsys.readouterr()
            rc, out, err = "accepted", captured.out, captured.err
    seen = [f"{w.category.__name__}: {w.message}" for w in caught
            if issubclass(w.category, (RuntimeWarning, UserWarning))]
    return rc, out, err, seen


def refused(argv: list[str], capsys, work: Path, key: str, culprit: str | None = None) -> str:
    """Run ``argv`` in ``work``; assert the one-line refusal naming ``key`` (and ``culprit``,
    the file or option at fault), before any work, with nothing written; returns the line."""
    before = listing(work)
    rc, out, err, seen = attempt(argv, capsys, work)
    assert rc == 2, (rc, err)
    check_contract(rc, out, err, work / "out", work, before)
    assert not seen, seen
    line = err.strip()
    assert key in line and (culprit is None or culprit in line), line
    what = line.split(": ", 3)[-1]  # FILE: KEY: what is allowed, with a reason
    assert what.strip() and not what.rstrip().endswith((":", "allowed", "one of")), line
    return line


def write(folder: Path, name: str, content: str | bytes) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def mechanism_with(folder: Path, urdf: str, extra: str = "") -> Path:
    """A one-pendulum mechanism on ``urdf`` (a file next to it)."""
    write(folder / "m", "model.urdf", urdf)
    return write(folder / "m", "pendulum.toml", 'mode = "mechanism"\n[model]\nfile = '
                 '"model.urdf"\n' + extra + "[sim]\nduration = 0.01\ndt = 0.001\n")


def pendulum_urdf(mass: str = "1.0", joint: str = "revolute", tail: str = "") -> str:
    return ('<robot name="p"><link name="base"/><link name="rod"><inertial><origin xyz="0.5 0 0"/>'
            f'<mass value="{mass}"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" '
            f'iyz="0"/></inertial></link><joint name="j" type="{joint}"><parent link="base"/>'
            '<child link="rod"/><axis xyz="0 0 1"/><limit lower="-10" upper="10" effort="1" '
            f'velocity="1"/></joint>{tail}</robot>')


# --- the bad inputs, one each -----------------------------------------------------------
def test_a_phase_index_in_superscript_digits_is_refused(work, capsys, stubbed):
    """``str.isdigit`` accepts "²" and ``int`` then failed (exit 1); "٣" was read as 3."""
    for index in ("²", "٣"):
        refused(["run", "--scenario", "mission", "--out", str(work / "out"), "--set",
                 f"phase[{index}].duration=1"], capsys, work, f"phase[{index}].duration",
                "--set")


@pytest.mark.parametrize("table", ["random", "mark", "grid"])
def test_a_spec_table_that_is_not_a_table_is_refused(work, capsys, stubbed, table):
    """``random = 5`` and ``mark = 5`` were iterated before being checked (TypeError, exit 1)."""
    spec = write(work, "spec.toml", f"{table} = 5\n" + SPEC + ("" if table == "grid" else GRID))
    line = refused(["sweep", str(spec), "--out", str(work / "out")], capsys, work,
                   f"{table}: must be a table", "spec.toml")
    assert line.endswith("got 5"), line


@pytest.mark.parametrize("address", ["tcp://::::", "http://127.0.0.1:1", "localhost:notaport",
                                     "tcp://h:99999", "tcp://a b:1", "inproc://x", ""])
def test_a_scheduler_address_that_is_not_one_is_refused_before_connecting(work, capsys,
                                                                         stubbed, address):
    """Dask's own address errors escaped as exit 1; now the address is checked first."""
    spec = write(work, "spec.toml", SPEC + GRID)
    line = refused(["sweep", str(spec), "--out", str(work / "out"), "--scheduler", address],
                   capsys, work, "--scheduler", "spec.toml")
    assert "is not a scheduler address; allowed: " in line and "HOST:PORT" in line, line


def test_a_wellformed_scheduler_address_is_accepted(work, capsys, stubbed):
    spec = write(work, "spec.toml", SPEC + GRID)
    for address in ("tcp://127.0.0.1:8786", "127.0.0.1:8786", "tcp://[::1]:8786",
                    "tls://scheduler.example:8786"):
        assert sweep.scheduler_address(address, "s").endswith(":8786")
        rc, _, err, _ = attempt(["sweep", str(spec), "--out", str(work / "out"), "--scheduler",
                                 address], capsys, work)
        assert rc == "accepted", err


def test_a_sweep_out_inside_a_file_is_refused_before_the_cluster(work, capsys, stubbed):
    """``sweep --out AFILE/sub`` failed with NotADirectoryError after the cluster had run."""
    write(work, "AFILE", "x")
    spec = write(work, "spec.toml", SPEC + GRID)
    for out in ("AFILE/sub", "AFILE", "/proc/sweep", "a\0b", "x" * 300):
        rc, stdout, err, _ = attempt(["sweep", str(spec), "--out", out], capsys, work)
        assert rc == 2 and "--out" in err and err.count("\n") == 1, (out, err)
    assert listing(work) == ["AFILE", "spec.toml"]


def test_a_plan_write_inside_a_file_is_refused_before_planning(work, capsys, stubbed):
    """``plan --write AFILE/sub/plan.toml``: NotADirectoryError after 13 s of planning."""
    write(work, "AFILE", "x")
    for path in ("AFILE/sub/plan.toml", "/proc/plan.toml", "a\0b.toml"):
        refused(["plan", "--scenario", "unfold", "--write", path], capsys, work, "--write")


@pytest.mark.parametrize("scenario", ["mission", "mission-refold", "andrews"])
def test_a_sweep_over_a_mission_or_a_mechanism_reaches_its_points(work, capsys, stubbed,
                                                                 scenario):
    """Its points were once rebuilt with the arm's loader (every row an error), then refused:
    now any kind is swept, its keys checked by its own loader, and a bad value is refused in
    one line naming the spec's key."""
    spec = write(work, "spec.toml", f'scenario = "{scenario}"\n[grid]\n"sim.dt" = [0.01]\n')
    rc, _, err, _ = attempt(["sweep", str(spec), "--out", str(work / "out")], capsys, work)
    assert rc == "accepted", err
    spec = write(work, "spec.toml", f'scenario = "{scenario}"\n[grid]\n"sim.dt" = [-0.01]\n')
    line = refused(["sweep", str(spec), "--out", str(work / "out")], capsys, work,
                   "grid.sim.dt[0]", "spec.toml")
    assert "does not load" in line and "sim.dt" in line.split("does not load")[1], line


def test_a_sweep_over_a_mission_file_by_path_reaches_its_points(work, capsys, stubbed):
    text = (resources.files("reconfsim.scenario_files") / "mission.toml").read_text()
    write(work, "m.toml", text)
    spec = write(work, "spec.toml", 'scenario = "m.toml"\n[grid]\n"sim.dt" = [0.01]\n')
    rc, _, err, _ = attempt(["sweep", str(spec), "--out", str(work / "out")], capsys, work)
    assert rc == "accepted", err


def test_workers_beyond_the_machine_are_refused(work, capsys, stubbed, monkeypatch):
    """``--workers 1000`` started 1000 worker processes on 2 cores."""
    spec = write(work, "spec.toml", SPEC + GRID)
    most, _ = sweep.max_workers()
    for n in (0, -1, most + 1, 1000):
        line = refused(["sweep", str(spec), "--out", str(work / "out"), "--workers", str(n)],
                       capsys, work, "--workers", "spec.toml")
        assert f"must be in [1, {most}]" in line, line
    rc, _, err, _ = attempt(["sweep", str(spec), "--out", str(work / "out"), "--workers",
                             str(most)], capsys, work)
    assert rc == "accepted", err
    refused(["sweep", str(spec), "--out", str(work / "out"), "--workers", "1", "--scheduler",
             "tcp://127.0.0.1:8786"], capsys, work, "--workers: sets the size of the "
            "LocalCluster")


def test_the_worker_bound_follows_the_available_memory(monkeypatch):
    import psutil

    class Memory:
        available = 3 * sweep.WORKER_MEMORY + 1

    monkeypatch.setattr(psutil, "virtual_memory", lambda: Memory())
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(64)), raising=False)
    most, why = sweep.max_workers()
    assert most == 3 and "64 cores" in why and "GB available" in why


def test_an_invalid_urdf_says_why(work, capsys, stubbed):
    """"invalid URDF:" was followed by nothing when yourdfpy logged no problem."""
    path = mechanism_with(work, pendulum_urdf(joint="hinge"))
    line = refused(["run", "--scenario", str(path), "--out", str(work / "out")], capsys, work,
                   "model.file: invalid URDF: ", "pendulum.toml")
    assert "allowed values" in line, line


@pytest.mark.parametrize("content", ["hello world", "", "<robot name='r'><link name='a'/>"])
def test_a_urdf_that_is_not_xml_is_refused_with_the_parsers_words(work, capsys, stubbed,
                                                                  content):
    """It was refused with lxml's "reading file objects must return bytes objects"."""
    path = mechanism_with(work, content)
    line = refused(["run", "--scenario", str(path), "--out", str(work / "out")], capsys, work,
                   "model.file: malformed URDF: not well-formed XML (", "pendulum.toml")
    assert "line 1, column" in line and "bytes" not in line, line


@pytest.mark.parametrize("overrides, key, reason", [
    (["model.args.x=1"], "model.args.x", "allowed: none (andrews.urdf.xacro declares no "
     "<xacro:arg>)"),
])
def test_no_refusal_ends_in_an_empty_allowed(work, capsys, stubbed, overrides, key, reason):
    line = refused(["run", "--scenario", "andrews", "--out", str(work / "out"),
                    *[a for o in overrides for a in ("--set", o)]], capsys, work, key)
    assert reason in line, line


def test_a_model_without_joints_says_so(work, capsys, stubbed):
    path = mechanism_with(work, '<robot name="r"><link name="a"/></robot>',
                          '[[torque]]\njoint = "j"\n')
    line = refused(["run", "--scenario", str(path), "--out", str(work / "out")], capsys, work,
                   "torque[0].joint")
    assert line.endswith("none (the model has no joints)"), line


def test_a_phase_override_on_a_file_without_phases_says_so(work, capsys, stubbed):
    sc = builtin("mission")
    sc["phase"] = []
    path = write(work, "m.toml", toml(sc))
    line = refused(["run", "--scenario", str(path), "--out", str(work / "out"), "--set",
                    "phase[0].duration=1"], capsys, work, "--set: phase[0]")
    assert "none (the file has no [[phase]] tables)" in line and "phase[-1]" not in line, line


@pytest.mark.parametrize("key, value", [("qdd0", [0.0] * 7), ("qdd0", [1e-320] + [0.0] * 6),
                                        ("lambda0", [0.0] * 6)])
def test_a_zero_reference_is_refused_instead_of_a_runtime_warning(work, capsys, stubbed, key,
                                                                  value):
    """A relative error divided by max |reference| = 0: RuntimeWarning on stderr and NaN."""
    sc = builtin("andrews")
    sc["testset"][key] = value
    path = write(work, "z.toml", toml(sc))  # its model is shipped: found by name
    line = refused(["run", "--scenario", str(path), "--out", str(work / "out")], capsys, work,
                   f"testset.{key}", "z.toml")
    assert "is zero" in line and "allowed: a reference with an entry" in line, line


# --- what the attack on the kinds found -------------------------------------------------------
MECHANISM_URDFS = [
    ("missing_parent", pendulum_urdf().replace('<parent link="base"/>', '<parent link="x"/>'),
     "joint 'j': its parent link 'x' is not declared"),
    ("two_roots", pendulum_urdf(tail='<link name="island"/>'), "2 root links"),
    ("duplicate_joint", pendulum_urdf(tail='<link name="b"/><joint name="j" type="fixed">'
                                      '<parent link="rod"/><child link="b"/></joint>'),
     "two <joint> elements are named 'j'"),
    ("child_twice", pendulum_urdf(tail='<joint name="k" type="fixed"><parent link="base"/>'
                                  '<child link="rod"/></joint>'), "child of two joints"),
    ("negative_mass", pendulum_urdf(mass="-1"), "mass = -1 kg is negative"),
    ("nan_mass", pendulum_urdf(mass="nan"), "mass = 'nan' is not finite"),
    ("no_links", '<robot name="r"/>', "<robot> has no <link>"),
    ("html", "<html><body/></html>", "the root element is <html>"),
    ("unnamed_robot", "<robot><link name='a'/></robot>", "<robot> has no name"),
    ("massless", pendulum_urdf(mass="0").replace('ixx="0.1" iyy="0.1" izz="0.1"',
                                                 'ixx="0" iyy="0" izz="0"'),
     "the mass matrix at q = 0 is singular"),
]


@pytest.mark.parametrize("label, urdf, reason", MECHANISM_URDFS,
                         ids=[c[0] for c in MECHANISM_URDFS])
def test_a_urdf_pinocchio_cannot_build_or_move_is_refused(work, capsys, stubbed, label, urdf,
                                                         reason):
    """Pinocchio's "does not contain a valid URDF model" was an internal error (exit 1); a
    negative or NaN mass was accepted."""
    path = mechanism_with(work, urdf)
    line = refused(["run", "--scenario", str(path), "--out", str(work / "out")], capsys, work,
                   "model.file", "pendulum.toml")
    assert reason in line and "allowed: " in line, line


def test_the_pendulum_itself_is_accepted(work, capsys, stubbed):
    rc, _, err, _ = attempt(["run", "--scenario", str(mechanism_with(work, pendulum_urdf())),
                             "--out", str(work / "out")], capsys, work)
    assert rc == "accepted", err


def _andrews(**changes) -> dict:
    sc = builtin("andrews")
    for path, value in changes.items():
        node = sc
        *head, last = path.split("__")
        for k in head:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[int(last) if isinstance(node, list) else last] = value
    return sc


MECHANISM_REFUSED = [
    ("closure_name_twice", {"closure__1__name": "E_k3"}, [], "closure[1].name: 'E_k3' is also"),
    ("closure_name_newline", {"closure__0__name": "a\nb"}, [], "closure[0].name: must be "
     "printable"),
    ("testset_joint_twice", {"testset__joints__1": "beta"}, [], "testset.joints[1]: 'beta' is "
     "also testset.joints[0]"),
    ("testset_no_names", {"testset__names": [], "testset__joints": []}, [], "testset.names"),
    ("testset_source_nul", {"testset__source": "a\0b"}, [], "testset.source"),
    ("lambda0_short", {"testset__lambda0": [1.0] * 5}, [], "testset.lambda0: must hold one "
     "multiplier per closure row (6), got 5"),
    ("set_mode_free", {}, ["mode=free"], "mode: must be \"mechanism\""),
    ("spring_frame_newline", {"spring__0__a": "k3\nD"}, [], "spring[0].a"),
]


@pytest.mark.parametrize("label, changes, overrides, key", MECHANISM_REFUSED,
                         ids=[c[0] for c in MECHANISM_REFUSED])
def test_mechanism_inputs_the_attack_found(work, capsys, stubbed, label, changes, overrides,
                                           key):
    path = write(work, "a.toml", toml(_andrews(**changes)))
    refused(["run", "--scenario", str(path), "--out", str(work / "out"),
             *[a for o in overrides for a in ("--set", o)]], capsys, work, key)


def test_a_phase_name_is_a_name(work, capsys, stubbed):
    """A phase named "" or with a newline was accepted (and printed in the summary table)."""
    for name in ("", " ", "a\nb"):
        sc = builtin("mission")
        sc["phase"][3]["name"] = name
        path = write(work, "m.toml", toml(sc))
        refused(["run", "--scenario", str(path), "--out", str(work / "out")], capsys, work,
                "phase[3] (reconfigure).name", "m.toml")


SPEC_REFUSED = [
    ("array_of_tables_key", SPEC + '[grid]\n"closure" = [1.0]\n', "grid.closure: closure is an "
     "array of tables"),
    ("integer_of_400_digits", SPEC + '[grid]\n"control.kp" = [' + "9" * 400 + "]\n",
     "grid.control.kp[0]: must be a number in the float range"),
    ("low_of_400_digits", SPEC + '[random]\ncount = 2\n"control.kp" = { low = ' + "9" * 400
     + ", high = 1.0 }\n", "random.control.kp.low"),
    ("nested_3000_deep", SPEC + GRID + "x = " + "[" * 3000 + "]" * 3000 + "\n",
     "toml: nested too deeply"),
    ("integer_of_5000_digits", SPEC + GRID + '[mark]\n"control.kp" = ' + "1" * 5000 + "\n",
     "toml: not a usable TOML value"),
    ("name_escapes", 'name = "../../escape"\n' + SPEC + GRID, None),
    ("name_with_nul", 'name = "a\\u0000b"\n' + SPEC + GRID, "name: must be printable"),
    ("name_300_chars", 'name = "' + "n" * 300 + '"\n' + SPEC + GRID, "name: must hold 1 to 100"),
    ("mark_off_the_grid", SPEC + GRID + '[mark]\n"control.kp" = 99.0\n',
     "mark.control.kp: 99.0 is not one of the grid's values; allowed: 1.0, 2.0"),
    ("mark_outside_the_range", SPEC + '[random]\ncount = 2\n"control.kp" = { low = 1.0, high = '
     '2.0 }\n[mark]\n"control.kp" = 3.0\n', "allowed: [1, 2]"),
    ("mark_an_array", "mark = []\n" + SPEC + GRID, "mark: must be a table"),
    # a drawn key's mark was compared with the range as given: a table raised TypeError
    ("mark_a_table_for_a_drawn_key", SPEC + '[random]\ncount = 2\n"control.kp" = { low = 1.0, '
     'high = 2.0 }\n[mark]\n"control.kp" = { L1 = 1.5 }\n', "mark.control.kp: must be a number"),
    ("every_point_refused", SPEC + '[grid]\n"control.kd" = [-1.0, -2.0]\n',
     "grid: no point loads (all 2 are refused); the first: unfold.toml: control.kd"),
    ("every_draw_refused", SPEC + '[random]\ncount = 3\n"control.kp" = { low = -5.0, high = '
     '-1.0 }\n', "random: no point loads (all 3 are refused)"),
    ("random_without_count", SPEC + '[random]\n"control.kp" = { low = 1.0, high = 2.0 }\n',
     "random.count: required"),
    ("model_argument_as_table", SPEC + '[grid]\n"model.tube_density.x" = [1.0]\n',
     "a model argument is a number, not a table"),
    ("spec_over_1_MiB", SPEC + GRID + "# " + "x" * 2**20 + "\n", "file: larger than"),
]


@pytest.mark.parametrize("label, text, key", SPEC_REFUSED, ids=[c[0] for c in SPEC_REFUSED])
def test_spec_inputs_the_attack_found(work, capsys, stubbed, monkeypatch, label, text,
                                      key):
    spec = write(work, "spec.toml", text)
    argv = ["sweep", str(spec)] + (["--out", str(work / "out")] if key else [])
    if key is None:  # the default folder is the name made safe, inside runs/
        from reconfsim.output import paths as outpaths

        checked = []
        monkeypatch.setattr(outpaths, "check_folder", lambda path, flag: checked.append(path))
        rc, _, err, _ = attempt(argv, capsys, work)
        assert rc == "accepted" and listing(work) == ["spec.toml"], err
        assert checked == [Path("runs") / "sweep-_.._escape"], checked
        return
    refused(argv, capsys, work, key, "spec.toml")


def test_a_sweep_whose_every_point_failed_is_not_silent(work, capsys, monkeypatch):
    """Points that load but all fail on the workers (a joint range, a singularity): the table
    is written, and the sweep says so on stderr with exit 3."""
    def all_failed(*args, **kwargs):
        return {"study": "s", "spec_source": "s.toml", "points": 2, "ok": 0, "partial": 0,
                "error": 2, "first_error": "unfold.toml: initial: singular", "computed": 2,
                "reused": 0, "workers": 1, "scheduler": "LocalCluster", "wall_s": 1.0,
                "startup_s": 0.5, "compute_wall_s": 0.5, "out": "o"}

    monkeypatch.setattr(sweep, "sweep", all_failed)
    rc, out, err = run_main(["sweep", "s.toml"], capsys)
    assert rc == 3 and "0 ok, 0 partial, 2 failed" in out, (rc, out)
    assert err.strip().splitlines() == ["error: s.toml: every point failed; the first: "
                                        "unfold.toml: initial: singular"]


def test_a_heatmap_over_a_string_key_is_drawn(tmp_path):
    """A 2-D grid over sim.integrator x control.kp crashed in the figures (":g" of "rk4")
    after every point had run."""
    raw = tomllib.loads('scenario = "unfold"\n[grid]\n"sim.integrator" = ["rk4", "radau"]\n'
                        '"control.kp" = [1.0, 2.0]\n')
    study = studies.from_dict(raw, "s.toml")
    cols = {"point": [0, 1, 2, 3], "sim.integrator": ["rk4", "rk4", "radau", "radau"],
            "control.kp": [1.0, 2.0, 1.0, 2.0], "peak_torque_Nm": [1.0, 2.0, 3.0, 4.0],
            "status": ["ok"] * 4}
    paths = sweep_figures.sweep_figures(study, cols, tmp_path / "figures")
    assert [p.name for p in paths] == ["heatmap_peak_torque_Nm.png"] and paths[0].stat().st_size


PLAN_REFUSED = [
    (["--dock-region", "x=-5:5,y=-5:5,z=-5:5", "--dock-step", "0.01"],
     "--dock-region: step: 1003003001 dock positions; allowed: at most 2000"),
    (["--dock-region", "x=1:2,x=1.2:1.4"], "--dock-region: x: given twice"),
    (["--dock-region", "x=1.2:1.8,"], "--dock-region: '': expected AXIS=LO:HI"),
    (["--dock-region", ""], "--dock-region: '': expected AXIS=LO:HI"),
]


@pytest.mark.parametrize("args, key", PLAN_REFUSED, ids=[a[1].split(": ")[1] + str(i) for i, a
                                                         in enumerate(PLAN_REFUSED)])
def test_plan_inputs_the_attack_found(work, capsys, stubbed, args, key):
    """A 1 cm step over the whole box built 1e9 dock positions before counting them (the
    process was killed for its memory)."""
    refused(["plan", "--scenario", "unfold", *args], capsys, work, key)


@pytest.mark.parametrize("scenario, kind", [("mission", "a mission"),
                                            ("andrews", "a mechanism scenario"),
                                            ("energy", "a free-motion scenario")])
def test_plan_names_the_kind_it_cannot_plan(work, capsys, stubbed, scenario, kind):
    line = refused(["plan", "--scenario", scenario], capsys, work, "mode: plan needs a "
                   "reconfiguration scenario")
    assert f"got {kind}" in line and 'allowed: mode = "reconfigure"' in line, line


# --- the fuzz -----------------------------------------------------------------------------------
def spec_toml(spec: dict) -> str:
    """A sweep spec as TOML: its keys quoted ("control.kp" is one key, not a dotted path)."""
    top = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in spec.items() if not isinstance(v, dict)]
    for name, table in spec.items():
        if isinstance(table, dict):
            top += [f"[{json.dumps(name)}]"] + [f"{json.dumps(k)} = {toml_value(v)}"
                                                for k, v in table.items()]
    return "\n".join(top) + "\n"


def _spec_bases() -> list[dict]:
    gains = tomllib.loads((resources.files("reconfsim.study_files") / "gains.toml").read_text())
    drawn = tomllib.loads(SPEC + '[random]\ncount = 3\nseed = 2\n"control.kp" = { low = 1.0, '
                          'high = 9.0, scale = "log" }\n"model.tube_density" = { low = 0.5, '
                          'high = 2.0 }\n[mark]\n"control.kp" = 5.0\nlabel = "paper"\n')
    return [gains, drawn]


BASES = ("mission", "mission-refold", "andrews", "spec")
BASE_NAMES = ("unfold", "energy", "mission", "andrews", "refold", "nope")


def _case(rng: random.Random, i: int, work: Path) -> tuple[list[str], list[str], str]:
    """(argv, labels, kind) of fuzz case ``i``: a mutated built-in file or sweep spec."""
    kind = BASES[i % len(BASES)]
    if kind == "spec":
        spec = copy.deepcopy(rng.choice(_spec_bases()))
        labels, overrides = mutate(rng, spec)
        if overrides and isinstance(spec.get("set", []), list):  # as the spec's set = [...]
            spec["set"] = spec.get("set", []) + overrides
        if rng.random() < 0.15:
            spec["scenario"] = rng.choice(BASE_NAMES)
            labels.append(f"scenario={spec['scenario']}")
        path = write(work.parent, "spec.toml", spec_toml(spec))
        return ["sweep", str(path), "--out", str(work.parent / "out")], labels, kind
    sc = builtin(kind)
    labels, overrides = mutate(rng, sc)
    path = write(work.parent, "case.toml", toml(sc))
    return (["run", "--scenario", str(path), "--out", str(work.parent / "out"), "--no-plots",
             *[a for o in overrides for a in ("--set", o)]], labels + overrides, kind)


def test_fuzz_kinds_at_load(work, capsys, stubbed):
    """FUZZ_CASES seeded mutations of the built-in missions, mechanism and sweep specs (values,
    types, [[table]] lists, unknown and deleted keys; in the file, as --set, in a spec's set;
    another base scenario) through cli.main: each is refused in one line naming the file or
    --set (exit 2, nothing written, no cluster, no warning) or reaches its work (accepted);
    never a traceback, an exit 1 or a sweep that ends in a table of failures."""
    rng, outcomes = random.Random(FUZZ_SEED), {}
    for i in range(FUZZ_CASES):
        argv, labels, kind = _case(rng, i, work)
        before = listing(work.parent)
        rc, out, err, seen = attempt(argv, capsys, work)
        where = f"case {i} {kind}: {labels}"
        assert rc in ("accepted", 2), f"{where}: exit {rc}: {err}"
        assert not seen, f"{where}: {seen}"
        if rc == 2:
            try:
                check_contract(rc, out, err, work.parent / "out", work.parent, before)
            except AssertionError as exc:
                raise AssertionError(f"{where}: {exc}") from None
            culprit = Path(argv[1 if kind == "spec" else 2]).name
            assert culprit in err or err.startswith("error: --set"), f"{where}: {err}"
            assert err.count(": ") >= 2, f"{where}: {err}"
        else:
            assert err == "" and listing(work.parent) == before, f"{where}: {err}"
        outcomes[(kind, rc)] = outcomes.get((kind, rc), 0) + 1
    for kind in BASES:  # the fuzz reaches both sides of every kind's checks
        assert outcomes.get((kind, 2)), outcomes
    assert sum(n for (k, rc), n in outcomes.items() if rc == "accepted"), outcomes
    print("fuzz outcomes ((kind, exit): count):", outcomes)
