"""One run, whatever its kind: prepare -> compile -> integrate -> diagnose -> summarize, then the
result folder (arrays, figures, summary, manifest).

A kind of run (a single reconfiguration or energy test, a mission, a mechanism) is a
:class:`RunKind`: what it adds is its preparation, its integration, its per-sample diagnostics,
its summary, its arrays and figures. Everything else is here, once, and the same for every kind.
A run interrupted (Ctrl-C) or whose state stops being finite ends early in whichever phase it is
(see :mod:`reconfsim.core.checkpoints`), and keeps what it computed, marked ``partial``:

- preparing: the Ctrl-C is held until the model is built; the run keeps its initial state;
- compiling (the kernels' first calls): the initial state only; a numeric failure there too;
- integrating: the samples up to the last finite one (the kind's integrator stops itself);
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
from typing import Any

import numpy as np

from ..core import checkpoints
from ..core.blas import single_thread_blas
from ..core.cache import announce_compile, mark_compiled
from ..core.errors import SingularConfigurationError
from .kind import RunKind
from ..chain.stepping import Trajectory
from ..output.store import FIGURES, Staging

# What the numerics raise when a state stops being finite or a factorization fails: the run
# stops there (exit 3), it is not an internal error.
NUMERIC_ERRORS = (SingularConfigurationError, np.linalg.LinAlgError, ArithmeticError, ValueError)


@dataclass
class RunResult:
    """Everything one run produced.

    Attributes:
        kind: the :class:`RunKind`; experiment: what it prepared; trajectory: its samples;
        diagnostics: per-sample arrays; summary: the figures (as in summary.json).
        out: the result folder, if it was written; figures: the figure files written (relative
        to ``out``); interrupted: the phase a Ctrl-C stopped while writing (``"writing"`` or
        ``"figures"``), or None.
    """

    kind: RunKind
    experiment: Any
    trajectory: Trajectory
    diagnostics: dict
    summary: dict
    out: Path | None = None
    figures: list[str] = field(default_factory=list)
    interrupted: str | None = None
    _arrays: dict | None = None

    @property
    def scenario(self):
        """The scenario that ran."""
        return self.experiment.scenario

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``trajectory.npz`` (computed once)."""
        if self._arrays is None:
            self._arrays = self.kind.arrays(self.experiment, self.trajectory, self.diagnostics)
        return self._arrays

    @property
    def partial(self) -> bool:
        return bool(self.trajectory.partial)

    def format(self) -> str:
        """The summary as the plain-text table ``run`` prints."""
        return self.kind.format_summary(self.summary)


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


def _stopped(traj: Trajectory, message: str) -> Trajectory:
    """``traj`` (the initial state) marked partial."""
    return replace(traj, partial=True, message=message)


def prepare(kind: RunKind, sc, interrupts: Interrupts):
    """The kind's preparation with Ctrl-C held (the run then keeps its initial state)."""
    interrupts.hold()
    checkpoints.enter("preparing")
    single_thread_blas()  # a run's numbers must not depend on the core count (core/blas.py)
    return kind.prepare(sc)


def execute(kind: RunKind, exp, progress=None, interrupts: Interrupts | None = None) -> RunResult:
    """Compile, integrate, diagnose and summarize a prepared run (module docstring: early ends).

    Args:
        progress: called with (simulated time [s], state x) about every 0.5 % of the run.
        interrupts: the caller's :class:`Interrupts` (the CLI spans execute and save with one).
    """
    if interrupts is None:
        with Interrupts() as irq:
            return execute(kind, exp, progress, irq)
    irq = interrupts
    traj, stamp = None, None
    if irq.pending:  # held while preparing
        irq.pending = 0
        traj = _stopped(kind.initial(exp), "interrupted while preparing, at t = 0 s")
    else:
        try:
            irq.arm()
            checkpoints.enter("compiling")
            stamp = announce_compile(type(kind).__name__)
            kind.warm_up(exp)  # numba compiles (or loads) every kernel here, once
            irq.hold()
        except KeyboardInterrupt:
            traj = _stopped(kind.initial(exp), "interrupted while compiling, at t = 0 s")
        except NUMERIC_ERRORS as exc:
            irq.hold()
            traj = _stopped(kind.initial(exp), f"the initial state cannot be integrated: {exc}")
    if traj is None:
        def report(t: float, x: np.ndarray) -> None:
            checkpoints.reached("progress")
            if progress is not None:
                progress(t, x)

        try:
            irq.arm()
            checkpoints.enter("integrating")
            traj = kind.integrate(exp, report)
            irq.hold()
        except KeyboardInterrupt:  # before the integrator's own handler was in place
            traj = _stopped(kind.initial(exp), "interrupted at t = 0 s")
        except NUMERIC_ERRORS as exc:  # the integrators keep their samples for what they know
            irq.hold()
            traj = _stopped(kind.initial(exp), f"the integration failed ({type(exc).__name__}: "
                            f"{exc}); only the initial state is kept")
    try:
        irq.arm()
        checkpoints.enter("diagnosing")
        diag = kind.diagnose(exp, traj)  # catches Ctrl-C itself, at the sample it reached
    except KeyboardInterrupt:
        diag = {"diagnosed": 0, "stop": ("interrupted", "interrupted while diagnosing, before "
                                         "the first sample")}
    irq.hold()
    if "stop" not in diag:  # every kernel of the kind has run: the next run only loads them
        mark_compiled(stamp)
    return _summarized(kind, exp, traj, diag)


def _summarized(kind: RunKind, exp, traj: Trajectory, diag: dict) -> RunResult:
    """The run's result from its diagnostics, however they ended."""
    done = diag.pop("diagnosed")
    why, message = diag.pop("stop", (None, None))
    if why == "interrupted" and done == 0:  # x0 is always diagnosable: keep it diagnosed
        head = kind.diagnose(exp, replace(traj, t=traj.t[:1], x=traj.x[:1]))
        head.pop("diagnosed")
        head.pop("stop", None)
        diag = kind.pad(exp, traj, head)
        done = 1
    if why == "failed":  # the samples from `done` on are not physical: drop them
        done = max(done, 1)
        diag = _head(diag, done, len(traj.t))
        traj = replace(traj, t=traj.t[:done], x=traj.x[:done], partial=True,
                       message=message + (f"; then: {traj.message}" if traj.partial else ""))
    if why == "interrupted" and done == len(traj.t):  # in a last pass (clearances): all kept
        traj = replace(traj, partial=True, message=message + (
            f"; before: {traj.message}" if traj.partial else ""))
        summary = kind.summarize(exp, traj, diag)
    elif why == "interrupted":
        t_done = traj.t[done - 1]
        traj = replace(traj, partial=True, message=(
            f"interrupted while diagnosing, at t = {t_done:g} s: all {len(traj.t)} samples to "
            f"t = {traj.t[-1]:g} s are kept; the diagnostics are NaN after t = {t_done:g} s "
            f"and the summary's figures cover t <= {t_done:g} s"
            + (f"; before: {traj.message}" if traj.partial else "")))
        head = replace(traj, t=traj.t[:done], x=traj.x[:done])
        summary = kind.summarize(exp, head, _head(diag, done, len(traj.t)))
        summary.update(samples=len(traj.t), duration_s=float(traj.t[-1]))
    else:
        summary = kind.summarize(exp, traj, diag)
    summary["diagnosed_samples"] = done
    return RunResult(kind, exp, traj, diag, summary)


def _head(diag: dict, done: int, n: int) -> dict:
    """The per-sample arrays of ``diag`` (leading dimension n) cut to their first ``done``."""
    return {k: (v[:done] if isinstance(v, np.ndarray) and v.ndim and len(v) == n else v)
            for k, v in diag.items()}


def save(result: RunResult, staging: Staging, plots: bool = True,
         interrupts: Interrupts | None = None) -> RunResult:
    """Write ``result`` into ``staging`` (trajectory, figures, summary, manifest) and commit it;
    fills ``result.out``, ``figures`` and ``interrupted``.

    Raises:
        KeyboardInterrupt: a second Ctrl-C while writing; the staging folder is left for the
            caller to discard, and the previous result is untouched.
        Exception: what a figure raised (a bug), after the result was committed without it.
    """
    if interrupts is None:
        with Interrupts() as irq:
            return save(result, staging, plots, irq)
    irq, failure = interrupts, None
    irq.hold()  # the first Ctrl-C while writing is held: the write finishes
    checkpoints.enter("writing")
    arrays = result.arrays
    staging.write_trajectory(arrays)
    if irq.pending:
        result.interrupted = "writing"
    elif plots:
        try:
            irq.arm()
            checkpoints.enter("figures")
            result.kind.figures(arrays, result.summary, staging.path / FIGURES)
            irq.hold()
        except KeyboardInterrupt:
            result.interrupted = "figures"
        except Exception as exc:  # a plotting bug must not lose the result: commit, then raise
            failure = exc
        irq.hold()
        folder = staging.path / FIGURES
        result.figures = sorted(f"{FIGURES}/{p.name}" for p in folder.glob("*.png")) \
            if folder.is_dir() else []
    summary = dict(result.summary, figures=result.figures)
    if result.interrupted:
        summary["interrupted"] = result.interrupted
    if failure is not None:
        summary["figures_error"] = f"{type(failure).__name__}: {failure}"
    checkpoints.enter("writing")
    staging.write_summary(summary)
    result.out = staging.commit()
    result.summary = summary
    if irq.pending and result.interrupted is None:
        result.interrupted = "writing"
    irq.pending = 0
    if failure is not None:
        checkpoints.enter("figures", checkpoint=False)  # the error names where it happened
        raise failure
    return result


def stopped_message(result: RunResult) -> str | None:
    """The one line the CLI prints (exit 3) when a run stopped early, else None."""
    traj, src = result.trajectory, result.scenario.source
    where = f"{result.out}/" if result.out is not None else "memory"
    if traj.partial:
        return f"{src}: run stopped early: {traj.message}; the computed part is in {where} " \
            "(partial)"
    if result.interrupted == "figures":
        return (f"{src}: interrupted while writing figures: the result is complete in "
                f"{where} with {len(result.figures)} figure(s)")
    if result.interrupted == "writing":
        return f"{src}: interrupted while writing: the result was completed in {where}"
    return None
