"""Result folders (reconfsim/output/store.py): a new run replaces the folder whole (also by the
two-rename fallback), every damaged folder is refused by the one reader naming the file, the
complete one accepted; non-finite figures of a summary are null with a reason."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli, run_main

import reconfsim as rs
from reconfsim.output import store

@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """One complete unfold result (0.2 s, with figures), copied by the tests that damage it."""
    out = tmp_path_factory.mktemp("finished") / "u"
    r = run_cli("run", "--scenario", "unfold", "--set", "sim.duration=0.2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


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
    assert len(res.arrays["t"]) == res.summary["samples"] == 6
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
    assert res.summary["samples"] == len(res.arrays["t"]) == 11 and not res.partial
    assert set(res.manifest["files"]) == {"trajectory.npz", "summary.json", *(
        res.summary["figures"])}


def test_summary_non_finite_figures_are_null_with_a_reason(tmp_path):
    text = store.strict_json({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": 2.0}})
    parsed = json.loads(text, parse_constant=lambda name: pytest.fail(name))
    assert parsed["a"] is None and parsed["b"] == [1.0, None] and parsed["c"] == {"d": 2.0}
    assert parsed["non_finite"] == {"a": "nan", "b[1]": "inf"}
