"""The one run pipeline (reconfsim/runs/pipeline.py), the same for every kind of run: a single
reconfiguration, the energy test, a mission and a mechanism. A Ctrl-C in each phase, a numeric
failure while compiling or integrating, non-physical diagnostics: each kind ends the same way
(exit 3, one line, the result folder whole with its manifest, what was computed kept and marked
partial). Interrupts come from the checkpoint hook (reconfsim.core.checkpoints): no test waits.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import check_contract, run_main

import reconfsim as rs
from reconfsim.core.errors import SingularConfigurationError
from reconfsim.docked import run as arm_run
from reconfsim.mechanism import run as mechanism_run
from reconfsim.mission import run as mission_run

# A short docked mission: unlock, then 2 s of the unfold (401 samples at 5 ms).
MISSION = """
name = "short-mission"
[initial]
theta = [0.0, -0.7227342478134157, 1.4454684956268313, -0.7227342478134157, 0.0, 0.0]
docked = true
[[phase]]
kind = "unlock"
[[phase]]
kind = "reconfigure"
target = { L1 = 1.9, alpha1 = 3.141592653589793, L2 = 1.9, alpha2 = 0.0 }
duration = 2.0
"""
# (kind, scenario, --set, samples of the complete run, a per-sample diagnostic, its class)
KINDS = {
    "reconfigure": ("unfold", ["sim.duration=2", "sim.dt=0.005"], 401, "tau", arm_run.ArmRun),
    "free": ("energy", ["sim.duration=2"], 401, "kinetic_energy", arm_run.ArmRun),
    "mission": (MISSION, [], 401, "ee_position", mission_run.MissionRun),
    "mechanism": ("andrews", [], 301, "qdd", mechanism_run.MechanismRun),
}


def _scenario(work, kind: str) -> str:
    spec = KINDS[kind][0]
    if "\n" not in spec:
        return spec
    path = work.parent / "short-mission.toml"
    path.write_text(spec, encoding="utf-8")
    return str(path)


def _run(work, capsys, kind: str, *extra, monkeypatch=None, point=None):
    if point is not None:
        monkeypatch.setenv("RECONFSIM_SIGNAL_AT", f"{point}:INT")
    out = work.parent / "out"
    overrides = [a for o in KINDS[kind][1] for a in ("--set", o)]
    rc, stdout, err = run_main(["run", "--scenario", _scenario(work, kind), "--out", str(out),
                                *overrides, *extra], capsys)
    if point is not None:
        monkeypatch.delenv("RECONFSIM_SIGNAL_AT")
    return rc, err, check_contract(rc, stdout, err, out, work.parent, [])


# (checkpoint, what the result keeps): "x0" the initial state, "some" the samples integrated
# before it, "head" every sample with the diagnostics NaN after the 256 diagnosed, "all" the
# whole run (a Ctrl-C while writing is held; one while drawing stops the figures)
POINTS = [("preparing", "x0"), ("compiling", "x0"), ("progress#40", "some"),
          ("diagnose#2", "head"), ("writing", "all"), ("figures", "all")]


@pytest.mark.parametrize("point, kept", POINTS, ids=[p for p, _ in POINTS])
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_ctrl_c_in_every_phase_ends_every_kind_the_same_way(work, capsys, monkeypatch, kind,
                                                            point, kept):
    extra = () if point == "figures" else ("--no-plots",)
    rc, err, res = _run(work, capsys, kind, *extra, monkeypatch=monkeypatch, point=point)
    _, _, full, key, _ = KINDS[kind]
    n = len(res.arrays["t"])
    assert rc == 3 and err.startswith("error: "), (kind, point, err)
    assert np.isfinite(res.arrays["q"]).all()
    if kept == "x0":
        assert n == 1 and res.partial and f"interrupted while {point}" in res.summary["message"]
    elif kept == "some":
        assert 1 < n < full and res.partial, (kind, n)
    elif kept == "head":
        assert n == full and res.partial and res.summary["diagnosed_samples"] == 256
        values = res.arrays[key]
        assert np.isfinite(values[:256]).all() and np.isnan(values[256:]).all(), kind
        assert "interrupted while diagnosing" in res.summary["message"]
    else:
        assert n == full and not res.partial and res.summary["interrupted"] == point
        assert res.summary["figures"] == [] if point == "figures" else True


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_numeric_failure_while_compiling_keeps_the_initial_state(work, capsys, monkeypatch,
                                                                   kind):
    def fail(self, exp):
        raise SingularConfigurationError("injected: sigma_min(A) = 0")

    monkeypatch.setattr(KINDS[kind][4], "warm_up", fail)
    rc, err, res = _run(work, capsys, kind, "--no-plots")
    assert rc == 3 and len(res.arrays["t"]) == 1 and res.partial
    assert "the initial state cannot be integrated: injected" in res.summary["message"]


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_an_integrator_exception_keeps_the_initial_state(work, capsys, monkeypatch, kind):
    def fail(self, exp, report):
        raise ValueError("array must not contain infs or NaNs")

    monkeypatch.setattr(KINDS[kind][4], "integrate", fail)
    rc, err, res = _run(work, capsys, kind, "--no-plots")
    assert rc == 3 and len(res.arrays["t"]) == 1 and res.partial
    assert "the integration failed (ValueError" in err


@pytest.mark.parametrize("kind", ["reconfigure", "free", "mechanism"])
def test_non_physical_samples_are_dropped_in_every_kind(work, capsys, monkeypatch, kind):
    """A state finite but no longer physical from sample 12 on (rates of 1e200): the kind's
    diagnostics find it and the run keeps the 12 samples before it, partial."""
    cls = KINDS[kind][4]
    real = cls.integrate

    def bad(self, exp, report):
        traj = real(self, exp, report)
        x = traj.x.copy()
        nq = exp.system.nq
        x[12:, nq:2 * nq] = 1e200
        return rs.Trajectory(t=traj.t, x=x)

    monkeypatch.setattr(cls, "integrate", bad)
    rc, err, res = _run(work, capsys, kind)
    assert rc == 3 and "stopped early" in err
    assert len(res.arrays["t"]) == 12 and res.summary["samples"] == 12 and res.partial
    assert np.isfinite(res.arrays[KINDS[kind][3]]).all()


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_library_runs_every_kind_and_writes_the_same_folder(work, kind):
    """reconfsim.run: the result object (arrays, summary) and, with out, the folder the CLI
    writes (its manifest read back by read_result)."""
    out = work.parent / "lib"
    result = rs.run(_scenario(work, kind), KINDS[kind][1], out=out, plots=False)
    assert not result.partial and len(result.arrays["t"]) == KINDS[kind][2]
    back = rs.read_result(out)
    assert back.summary["samples"] == result.summary["samples"]
    assert np.array_equal(back.arrays["q"], result.arrays["q"])
    assert result.format().splitlines()[0].split()[-1] == result.summary["scenario"]
