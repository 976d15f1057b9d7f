"""Output paths (reconfsim/output/paths.py): an ``--out`` or ``--html`` that cannot be written
is refused before anything is simulated or built; a scenario's name is made safe as a folder
name."""

from __future__ import annotations

from pathlib import Path

from helpers import listing, run_main, toml, unfold

from reconfsim.output import paths as outpaths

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
