"""The public API (reconfsim/__init__.py): every name it exports resolves, and every command's
function does what its command does, on real inputs: run (each kind, written and not), plan,
sweep, write_replay_html, read_result, load_scenario and format_summary."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import reconfsim as rs


def test_importing_the_package_only_defines_names():
    """A fresh interpreter: `import reconfsim` loads no submodule, numpy, Pinocchio or numba,
    and sets no environment variable (numba's kernel folder is chosen when reconfsim.core
    loads)."""
    code = ("import os, sys; before = dict(os.environ); import reconfsim; "
            "mods = sorted(m for m in sys.modules if m.startswith('reconfsim.') "
            "or m in ('numpy', 'pinocchio', 'numba')); "
            "print(mods, dict(os.environ) == before, len(reconfsim.__all__))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[:2] == ["[]", "True"], out


def test_every_exported_name_resolves():
    for name in rs.__all__:
        assert getattr(rs, name) is not None, name


@pytest.mark.parametrize("scenario, samples, mode", [("unfold", 4001, "reconfigure"),
                                                     ("andrews", 301, "mechanism"),
                                                     ("mission", None, "mission")])
def test_run_returns_a_result_for_every_kind(scenario, samples, mode):
    """The built-ins of each kind, whole: a result with its arrays and summary, complete."""
    r = rs.run(scenario)
    assert isinstance(r, rs.RunResult) and not r.partial and r.summary["mode"] == mode
    n = len(r.arrays["t"])
    assert n == r.summary["samples"] and (samples is None or n == samples)
    assert np.isfinite(r.arrays["q"]).all()
    assert rs.format_summary(r.summary) == r.format()
    assert r.format().splitlines()[0].split()[-1] == scenario


def test_run_takes_overrides_as_strings_mappings_and_keywords(tmp_path):
    a = rs.run("unfold", ["sim.duration=0.1"])
    b = rs.run("unfold", {"sim.duration": 0.1})
    c = rs.run("unfold", sim__duration=0.1)
    assert len(a.arrays["t"]) == len(b.arrays["t"]) == len(c.arrays["t"]) == 6
    assert np.array_equal(a.arrays["q"], c.arrays["q"])
    with pytest.raises(rs.ReconfsimError, match="sim.duration"):
        rs.run("unfold", sim__duration=-1.0)
    with pytest.raises(rs.ReconfsimError, match="cannot write"):
        rs.run("unfold", control__kp=object())


def test_run_writes_the_folder_and_the_replay_as_the_cli(tmp_path):
    out, html = tmp_path / "out", tmp_path / "replay.html"
    r = rs.run("unfold", sim__duration=0.2, out=out, html=html)
    assert r.out == out and (out / "figures" / "fig4_lengths.png").is_file()
    back = rs.read_result(out)
    assert np.array_equal(back.arrays["tau"], r.arrays["tau"])
    assert json.loads((out / "summary.json").read_text())["samples"] == 11
    assert html.read_text(encoding="utf-8").lstrip().startswith("<!DOCTYPE html>")
    again = tmp_path / "again.html"
    rs.write_replay_html(out, again)
    assert again.stat().st_size > 10_000
    with pytest.raises(rs.ReconfsimError, match="--html"):
        rs.run("andrews", out=tmp_path / "a", html=tmp_path / "a.html")  # the arm only


def test_a_run_leaves_the_callers_pyplot_as_it_was(tmp_path):
    """A notebook's backend and open figures are its own: a run's figures neither switch the
    backend (matplotlib.use) nor stay open in pyplot (a notebook's runs would pile them up)."""
    code = ("import matplotlib; matplotlib.use('svg'); import matplotlib.pyplot as plt; "
            "import reconfsim as rs; "
            f"rs.run('unfold', sim__duration=0.2, out={str(tmp_path / 'out')!r}); "
            "print(matplotlib.get_backend(), len(plt.get_fignums()))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.split()[-2:] == ["svg", "0"]
    assert (tmp_path / "out" / "figures" / "fig7_torques.png").is_file()


def test_load_scenario_gives_every_kind():
    assert rs.load_scenario("unfold", ["control.kp=8"]).kp["L1"] == 8.0
    assert rs.load_scenario("mission").mode == "mission"
    assert rs.load_scenario("andrews").mode == "mechanism"
    assert set(rs.builtin_names()) >= {"unfold", "mission", "andrews"}


def test_plan_returns_its_findings_and_writes_a_runnable_scenario(tmp_path):
    written = tmp_path / "planned.toml"
    p = rs.plan("unfold-safe", search_docks=False, write=written)
    assert p.feasible and p.written == written
    assert p.chosen.best.complete and p.chosen.best.slack(p.margins) >= 0
    assert rs.load_scenario(str(written)).speed_limit  # a path to follow
    refused = rs.plan("unfold", margins={"satellite": 0.05}, search_docks=False)
    assert not refused.feasible and refused.chosen is None  # the paper's dock hits the satellite


def test_sweep_returns_its_summary(tmp_path):
    spec = tmp_path / "tiny.toml"
    spec.write_text('scenario = "unfold"\nset = ["sim.duration=0.05", "sim.dt=0.01"]\n'
                    '[grid]\n"control.kp" = [2.0, 5.0]\n')
    s = rs.sweep(str(spec), out=tmp_path / "sweep", workers=1, progress=False)
    assert s["points"] == 2 and s["computed"] == 2 and s.get("error", 0) == 0
    assert (tmp_path / "sweep" / "results.parquet").is_file()
