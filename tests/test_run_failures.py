"""Runs that stop early or hit a bug: a state that diverges, non-finite diagnostics and an
integrator that raises end in exit 3 with the samples before them saved and strict JSON; a bug
is one line naming the phase (exit 1), the result committed first when the figures fail."""

from __future__ import annotations

import numpy as np
from helpers import check_contract, run_main

import reconfsim as rs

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
    assert rc == 3 and "stopped early" in err and "t = 0.24 s" in err  # sample 12, dt 20 ms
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
    assert len(res.arrays["t"]) == 6 and res.summary["figures"] == []
