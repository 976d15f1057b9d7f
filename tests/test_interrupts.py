"""Interruptions: SIGKILL at any instant leaves a result folder complete or absent, SIGINT in
every phase saves the computed samples, Ctrl-C while compiling, from outside and while starting
is one line with exit 3, and a reader that goes away ends the command quietly. Interruptions and
kills are placed with the test hook of :mod:`reconfsim.core.checkpoints` (the process signals
itself at a named point), so no test waits a fixed time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli, strict_json

import reconfsim as rs
from reconfsim import cli
from reconfsim.output import store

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
    new = f"complete:{round(KILL_DURATION / 0.02) + 1}"  # the unfold samples every 20 ms
    # before there is any result: OUT stays absent, the staging folder is hidden beside it
    r = run_cli("run", "--scenario", "unfold", "--set", "sim.duration=0.2", "--out", str(out),
             env={"RECONFSIM_SIGNAL_AT": "wrote-manifest:KILL"})
    assert r.returncode == -signal.SIGKILL and _folder_state(out) == "absent"
    assert [p.name.startswith(".out.staging-") for p in tmp_path.iterdir()] == [True]
    r = run_cli("run", "--scenario", "unfold", "--set", "sim.duration=0.2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    states = []
    for point in KILL_POINTS:
        r = run_cli("run", "--scenario", "unfold", "--set", f"sim.duration={KILL_DURATION:g}",
                 "--out", str(out), env={"RECONFSIM_SIGNAL_AT": f"{point}:KILL"})
        assert r.returncode == -signal.SIGKILL, (point, r.stderr)
        states.append((point, _folder_state(out)))
        assert states[-1][1] in ("complete:11", new), point
        for sibling in tmp_path.iterdir():
            if sibling != out:
                assert sibling.name.startswith(".out.staging-"), sibling
                assert _folder_state(sibling) != "complete:11", (point, sibling)
    print("state of OUT after each kill:", states)
    r = run_cli("run", "--scenario", "unfold", "--set", f"sim.duration={KILL_DURATION:g}",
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
    # 5 ms: 801 samples, so that diagnose and the clearances pass their 2nd checkpoint
    r = run_cli("run", "--scenario", "unfold", "--set", "sim.duration=4", "--set", "sim.dt=0.005",
             "--out", str(out), env={"RECONFSIM_SIGNAL_AT": f"{point}:INT"})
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
    r = run_cli("run", "--scenario", "unfold", "--set", "sim.duration=1", "--out",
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
                                                  "sim.duration=0.06", "--no-plots"]])
def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path, argv):
    """`python -m reconfsim scenarios | head -1`: the pipe closes before the command writes;
    the status is SIGPIPE's (141, as the shell's tools), nothing on stderr, no traceback."""
    extra = ["--out", str(tmp_path / "out")] if argv[0] == "run" else []
    p = subprocess.Popen([sys.executable, "-m", "reconfsim", *argv, *extra], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # before the interpreter has started: the first print meets a closed pipe
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == cli.EXIT_BROKEN_PIPE and err == ""


def test_a_ctrl_c_inside_an_extension_init_is_an_interrupt(monkeypatch, capsys):
    """A SIGINT that lands while a pybind11 module initializes (CI caught one in matplotlib's
    or scipy's first import) reaches the CLI as ``ImportError: initialization failed`` raised
    from the KeyboardInterrupt: it is an interrupt (exit 3, one line), not an internal error."""
    def init():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:  # what pybind11's module init does with it
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(cli, "_scenarios", init)
    assert cli.main(["scenarios"]) == cli.EXIT_PARTIAL
    err = capsys.readouterr().err
    assert err.startswith("error: interrupted while ") and err.count("\n") == 1, err

    def bug():
        raise ImportError("initialization failed")  # no interrupt in its chain: a bug

    monkeypatch.setattr(cli, "_scenarios", bug)
    assert cli.main(["scenarios"]) == cli.EXIT_INTERNAL
    assert "internal error" in capsys.readouterr().err
