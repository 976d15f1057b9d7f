"""What a kind of run adds to the one pipeline (:mod:`reconfsim.runs.pipeline`): the protocol its
variants implement (:mod:`reconfsim.docked.run`, :mod:`reconfsim.mission.run`,
:mod:`reconfsim.mechanism.run`)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..chain.stepping import Trajectory, simulate


class RunKind:
    """What one kind of run adds to the pipeline. Subclasses: :class:`reconfsim.docked.run.ArmRun`,
    :class:`reconfsim.mission.run.MissionRun`, :class:`reconfsim.mechanism.run.MechanismRun`.

    Attributes:
        live_view: ``run --viz`` is possible; html_replay: ``run --html`` is.
    """

    live_view = False
    html_replay = True

    def header(self, sc) -> str:
        """The first line ``run`` prints."""
        raise NotImplementedError

    def prepare(self, sc):
        """The model and the initial state, every check that needs the model done
        (ReconfsimError on bad input)."""
        raise NotImplementedError

    def warm_up(self, exp) -> None:
        """Compile (or load) the kernels the integration calls."""

    def initial(self, exp) -> Trajectory:
        """The initial state as a trajectory of one sample."""
        raise NotImplementedError

    def integrate(self, exp, report: Callable[[float, np.ndarray], None]) -> Trajectory:
        """The samples; the kind's integrator stops itself (partial) on what it knows."""
        raise NotImplementedError

    def diagnose(self, exp, traj: Trajectory) -> dict:
        """Per-sample arrays (leading dimension: the samples), ``"diagnosed"`` (how many), and
        ``"stop"``: ``("interrupted" | "failed", message)`` when it stopped early (arrays NaN
        from the first sample not diagnosed)."""
        raise NotImplementedError

    def pad(self, exp, traj: Trajectory, head: dict) -> dict:
        """The per-sample diagnostics of the first sample (``head``) over all of ``traj``: NaN
        after it (integer arrays -1); what is not per sample (e.g. the clearances) is left out."""
        n, out = len(traj.t), {}
        for key, value in head.items():
            if isinstance(value, np.ndarray) and value.shape[:1] == (1,):
                fill = np.nan if value.dtype.kind in "fc" else -1
                out[key] = np.full((n,) + value.shape[1:], fill, dtype=value.dtype)
                out[key][:1] = value
        return out

    def summarize(self, exp, traj: Trajectory, diag: dict) -> dict:
        """The summary's figures (SI units)."""
        raise NotImplementedError

    def arrays(self, exp, traj: Trajectory, diag: dict) -> dict[str, np.ndarray]:
        """The arrays of ``trajectory.npz``."""
        raise NotImplementedError

    def figures(self, arrays: dict, summary: dict, folder: Path) -> None:
        """Draw the figures into ``folder``."""

    def format_summary(self, summary: dict) -> str:
        """A short plain-text table of a summary."""
        raise NotImplementedError


class SimulatedRun(RunKind):
    """A kind whose prepared experiment holds a system integrated by
    :func:`reconfsim.chain.stepping.simulate` (``exp.system``, ``exp.x0``, ``exp.settings``,
    ``exp.scenario.duration``): the docked arm's single run and a mechanism's."""

    def header(self, sc) -> str:
        rate = getattr(sc, "control_rate", None)  # a digital controller: RK4 between instants
        method = sc.integrator if rate is None else f"digital control at {rate:g} Hz, rk4"
        return f"reconfsim: {sc.name} ({sc.source}): {sc.duration:g} s, {method}, dt = {sc.dt:g} s"

    def warm_up(self, exp) -> None:
        exp.system.warm_up(exp.x0)

    def initial(self, exp) -> Trajectory:
        return Trajectory(t=np.zeros(1), x=exp.x0[None, :].copy())

    def integrate(self, exp, report) -> Trajectory:
        return simulate(exp.system, exp.x0, exp.scenario.duration, exp.settings, report)
