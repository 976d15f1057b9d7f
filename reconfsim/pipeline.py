"""One run, in one place: prepare -> simulate -> diagnose -> summarize, then the result folder.

The CLI's ``run``, :func:`run_scenario` (notebooks, tests) and future sweeps all go through
:func:`execute` and :func:`save`. A run that is interrupted (Ctrl-C) or whose state stops being
finite ends early in whichever phase it is (see :mod:`reconfsim.checkpoints`), and keeps what it
computed, marked ``partial``:

- compiling (the kernels' first calls): the initial state only;
- integrating: the samples up to the last finite one (``simulate`` stops itself);
- diagnosing: on Ctrl-C every integrated sample, with the per-sample diagnostics NaN after the
  last one diagnosed and the summary's figures over the diagnosed part; on a non-physical state
  (non-finite diagnostics) the samples before it;
- writing: the first Ctrl-C lets the write finish (it is short) and the run then stops; a second
  one abandons it, leaving the previous result as it was;
- figures: the figures written so far; the result folder is complete without the others.
"""

from __future__ import annotations

import signal
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import checkpoints
from .errors import SingularConfigurationError
from .experiment import Experiment, diagnose, prepare
from .results import summarize, trajectory_arrays
from .scenarios import Scenario
from .simulate import Trajectory, simulate
from .store import FIGURES, Staging


@dataclass
class RunResult:
    """Everything one simulation produced: the experiment, its samples, diagnostics and summary."""

    experiment: Experiment
    trajectory: Trajectory
    diagnostics: dict
    summary: dict


@dataclass
class Saved:
    """What :func:`save` wrote.

    Attributes:
        out: the result folder.
        figures: the figure files written, relative to ``out``.
        interrupted: the phase a Ctrl-C stopped (``"writing"`` or ``"figures"``), or None.
    """

    out: Path
    figures: list[str] = field(default_factory=list)
    interrupted: str | None = None


def run_scenario(scenario: "Scenario | str", overrides: list[str] | None = None,
                 progress=None) -> RunResult:
    """Load (if a name or path), prepare, simulate, diagnose and summarize; writes nothing.

    Args:
        scenario: a :class:`Scenario`, a built-in name or a ``.toml`` path.
        overrides: ``"table.key=value"`` strings, as the CLI's ``--set``.
        progress: called with (simulated time [s], state x) about every 0.5 % of the run.
    """
    from . import scenarios

    sc = scenario if isinstance(scenario, Scenario) else scenarios.load(scenario, overrides)
    return execute(prepare(sc), progress)


def _stopped(exp: Experiment, message: str) -> Trajectory:
    """A trajectory of the initial state alone, marked partial."""
    return Trajectory(t=np.zeros(1), x=exp.x0[None, :].copy(), partial=True, message=message)


# What the numerics raise when a state stops being finite or a factorization fails: the run
# stops there (exit 3), it is not an internal error.
NUMERIC_ERRORS = (SingularConfigurationError, np.linalg.LinAlgError, ArithmeticError, ValueError)


class Interrupts:
    """Ctrl-C (SIGINT) as KeyboardInterrupt inside a phase (:meth:`arm`), held between phases
    and while writing (:meth:`hold`), so that none is lost in the gap between two phases and a
    write is not torn. A second Ctrl-C while one is held raises at once. A context manager: it
    installs its handler in the main thread and restores the previous one (elsewhere it does
    nothing: signals reach the main thread only).
    """

    def __init__(self):
        self.armed, self.pending, self._previous = False, 0, None

    def __enter__(self) -> "Interrupts":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc) -> bool:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False

    def _handle(self, signum, frame) -> None:
        self.pending += 1
        if self.armed or self.pending > 1:
            self.armed, self.pending = False, 0
            raise KeyboardInterrupt

    def arm(self) -> None:
        """Let Ctrl-C raise from here on; one held since :meth:`hold` raises now."""
        if self.pending:
            self.pending = 0
            raise KeyboardInterrupt
        self.armed = True

    def hold(self) -> None:
        """Hold Ctrl-C (the next one sets :attr:`pending`) until :meth:`arm`."""
        self.armed = False


def execute(exp: Experiment, progress=None, interrupts: Interrupts | None = None) -> RunResult:
    """Simulate a prepared experiment, diagnose and summarize it (module docstring: early ends).

    Args:
        progress: called with (simulated time [s], state x) about every 0.5 % of the run.
        interrupts: the caller's :class:`Interrupts` (the CLI spans execute and save with one).
    """
    if interrupts is None:
        with Interrupts() as irq:
            return execute(exp, progress, irq)
    irq, sc = interrupts, exp.scenario
    traj = None
    try:
        irq.arm()
        checkpoints.enter("compiling")
        exp.system.warm_up(exp.x0)  # numba compiles (or loads) every kernel here, once
        irq.hold()
    except KeyboardInterrupt:
        traj = _stopped(exp, "interrupted while compiling, at t = 0 s")
    except NUMERIC_ERRORS as exc:
        traj = _stopped(exp, f"the initial state cannot be integrated: {exc}")
    if traj is None:
        def report(t: float, x: np.ndarray) -> None:
            checkpoints.reached("progress")
            if progress is not None:
                progress(t, x)

        try:
            irq.arm()
            checkpoints.enter("integrating")
            traj = simulate(exp.system, exp.x0, sc.duration, exp.settings, report)
            irq.hold()
        except KeyboardInterrupt:  # before simulate's own handler was in place
            traj = _stopped(exp, "interrupted at t = 0 s")
        except NUMERIC_ERRORS as exc:  # simulate keeps its samples for the errors it knows
            traj = _stopped(exp, f"the integration failed ({type(exc).__name__}: {exc}); "
                            "only the initial state is kept")
    try:
        irq.arm()
        checkpoints.enter("diagnosing")
        diag = diagnose(exp, traj)  # catches Ctrl-C itself, at the sample it reached
    except KeyboardInterrupt:
        diag = {"diagnosed": 0, "stop": ("interrupted", "interrupted while diagnosing, before "
                                         "the first sample")}
    irq.hold()
    done = diag.pop("diagnosed")
    kind, message = diag.pop("stop", (None, None))
    if kind == "interrupted" and done == 0:  # x0 is always diagnosable: keep it diagnosed
        head = diagnose(exp, replace(traj, t=traj.t[:1], x=traj.x[:1]))
        diag = _padded(exp, traj, head)
        done = 1
    if kind == "failed":  # the samples from `done` on are not physical: drop them
        done = max(done, 1)
        traj = replace(traj, t=traj.t[:done], x=traj.x[:done], partial=True,
                       message=message + (f"; then: {traj.message}" if traj.partial else ""))
        diag = {k: v[:done] for k, v in diag.items()}
    if kind == "interrupted" and done == len(traj.t):  # in the clearances: all else is whole
        traj = replace(traj, partial=True, message=message + (
            f"; before: {traj.message}" if traj.partial else ""))
        summary = summarize(exp, traj, diag)
    elif kind == "interrupted":
        t_done = traj.t[done - 1]
        traj = replace(traj, partial=True, message=(
            f"interrupted while diagnosing, at t = {t_done:g} s: all {len(traj.t)} samples to "
            f"t = {traj.t[-1]:g} s are kept; tau, phi, dock_wrench, sigma_min and K are NaN "
            f"after t = {t_done:g} s and the summary's figures cover t <= {t_done:g} s"
            + (f"; before: {traj.message}" if traj.partial else "")))
        head = replace(traj, t=traj.t[:done], x=traj.x[:done])
        summary = summarize(exp, head, {k: v[:done] for k, v in diag.items()})
        summary.update(samples=len(traj.t), duration_s=float(traj.t[-1]))
    else:
        summary = summarize(exp, traj, diag)
    summary["diagnosed_samples"] = done
    return RunResult(exp, traj, diag, summary)


def _padded(exp: Experiment, traj: Trajectory, head: dict) -> dict:
    """Diagnostics of the first sample (``head``) over all of ``traj``: NaN after it."""
    n, out = len(traj.t), {}
    for key, value in head.items():
        if isinstance(value, np.ndarray):
            out[key] = np.full((n,) + value.shape[1:], np.nan)
            out[key][:1] = value[:1]
    nq, nv = exp.system.nq, exp.system.nv
    out["psi"] = traj.x[:, :nq][:, exp.arm.passive]
    if "psi_hat" in out:
        out["psi_hat"] = traj.x[:, nq + nv:]
    return out


def save(result: RunResult, staging: Staging, plots: bool = True,
         interrupts: Interrupts | None = None) -> Saved:
    """Write ``result`` into ``staging`` (trajectory, figures, summary, manifest) and commit it.

    Raises:
        KeyboardInterrupt: a second Ctrl-C while writing; the staging folder is left for the
            caller to discard, and the previous result is untouched.
        Exception: what a figure raised (a bug), after the result was committed without it.
    """
    if interrupts is None:
        with Interrupts() as irq:
            return save(result, staging, plots, irq)
    irq, exp = interrupts, result.experiment
    saved, failure = Saved(staging.out), None
    irq.hold()  # the first Ctrl-C while writing is held: the write finishes
    checkpoints.enter("writing")
    arrays = trajectory_arrays(exp, result.trajectory, result.diagnostics)
    staging.write_trajectory(arrays)
    if irq.pending:
        saved.interrupted = "writing"
    elif plots:
        from . import plots as figures

        draw = (figures.energy_figures if exp.scenario.mode == "free"
                else figures.reconfiguration_figures)
        try:
            irq.arm()
            checkpoints.enter("figures")
            draw(arrays, staging.path / FIGURES)
            irq.hold()
        except KeyboardInterrupt:
            saved.interrupted = "figures"
        except Exception as exc:  # a plotting bug must not lose the result: commit, then raise
            failure = exc
        irq.hold()
        folder = staging.path / FIGURES
        saved.figures = sorted(f"{FIGURES}/{p.name}" for p in folder.glob("*.png")) \
            if folder.is_dir() else []
    summary = dict(result.summary, figures=saved.figures)
    if saved.interrupted:
        summary["interrupted"] = saved.interrupted
    if failure is not None:
        summary["figures_error"] = f"{type(failure).__name__}: {failure}"
    checkpoints.enter("writing")
    staging.write_summary(summary)
    staging.commit()
    if irq.pending and saved.interrupted is None:
        saved.interrupted = "writing"
    irq.pending = 0
    if failure is not None:
        checkpoints.enter("figures", checkpoint=False)  # the error names where it happened
        raise failure
    return saved


def stopped_message(result: RunResult, saved: Saved | None) -> str | None:
    """The one line the CLI prints (exit 3) when a run stopped early, else None."""
    sc, traj = result.experiment.scenario, result.trajectory
    where = f"{saved.out}/" if saved is not None else "memory"
    if traj.partial:
        return (f"{sc.source}: run stopped early: {traj.message}; the computed part is in "
                f"{where} (partial)")
    if saved is not None and saved.interrupted == "figures":
        return (f"{sc.source}: interrupted while writing figures: the result is complete in "
                f"{where} with {len(saved.figures)} figure(s)")
    if saved is not None and saved.interrupted == "writing":
        return f"{sc.source}: interrupted while writing: the result was completed in {where}"
    return None


def write_arrays(out: Path, arrays: dict, summary: dict, figures, irq: Interrupts) -> str | None:
    """Write a mechanism's or a mission's result folder (:func:`reconfsim.results.write_run`'s
    protocol) under Ctrl-C as :func:`save` does: the first Ctrl-C while writing lets the write
    finish; one while the figures are drawn stops them and the result is committed without the
    rest. A second Ctrl-C while writing abandons it (the previous result stays).

    Args:
        figures: None, or ``figures(folder)`` drawing into the staged result's figures folder.

    Returns:
        The phase a Ctrl-C interrupted (``"writing"`` or ``"figures"``), or None.
    """
    from .outpaths import check_out

    staging = Staging(check_out(Path(out), "out")).create()
    interrupted = None
    try:
        irq.hold()
        checkpoints.enter("writing")
        staging.write_trajectory(arrays)
        if irq.pending:
            interrupted = "writing"
        elif figures is not None:
            try:
                irq.arm()
                checkpoints.enter("figures")
                figures(staging.path / FIGURES)
                irq.hold()
            except KeyboardInterrupt:
                interrupted = "figures"
            irq.hold()
        folder = staging.path / FIGURES
        if figures is not None:
            summary = dict(summary, figures=sorted(f"{FIGURES}/{p.name}" for p in
                                                   folder.glob("*.png")) if folder.is_dir()
                           else [])
        if interrupted:
            summary = dict(summary, interrupted=interrupted)
        checkpoints.enter("writing")
        staging.write_summary(summary)
        staging.commit()
    except BaseException:
        staging.discard()
        raise
    if irq.pending and interrupted is None:
        interrupted = "writing"
    irq.pending = 0
    return interrupted


# what a Ctrl-C interrupted, for the one-line message
WHILE = {"writing": "writing", "figures": "drawing the figures",
         "diagnosing": "computing the clearances and the summary"}


def stopped_line(source: str, out: Path, partial: bool, message: str,
                 interrupted: str | None) -> str | None:
    """The one line a mechanism or mission run prints (exit 3) when it stopped early or a
    Ctrl-C interrupted its writing (:func:`write_arrays`), else None."""
    if partial:
        return f"{source}: run stopped early: {message}; the computed part is in {out}/ (partial)"
    if interrupted:
        return (f"{source}: interrupted while {WHILE[interrupted]}: the result is complete in "
                f"{out}/" + (" without all its figures" if interrupted in ("figures", "diagnosing")
                             else ""))
    return None
