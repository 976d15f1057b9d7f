"""The arm's single run (``mode = "reconfigure"`` or ``"free"``) as a kind of the one pipeline
(:mod:`reconfsim.runs.pipeline`): the docked closed loop integrated by
:func:`reconfsim.chain.stepping.simulate`,
diagnosed per sample (:func:`reconfsim.docked.experiment.diagnose`), summarized by
:mod:`reconfsim.docked.summary`, drawn by :mod:`reconfsim.output.figures`."""

from __future__ import annotations

from pathlib import Path


from ..chain.stepping import Trajectory
from ..runs.kind import SimulatedRun
from .experiment import Experiment, diagnose, prepare
from .summary import format_summary, summarize, trajectory_arrays


class ArmRun(SimulatedRun):
    """A single reconfiguration or energy test of the docked arm."""

    live_view = True

    def prepare(self, sc) -> Experiment:
        return prepare(sc)

    def diagnose(self, exp: Experiment, traj: Trajectory) -> dict:
        return diagnose(exp, traj)

    def pad(self, exp: Experiment, traj: Trajectory, head: dict) -> dict:
        out = super().pad(exp, traj, head)
        # what the states alone give is whole
        nq, nv = exp.system.nq, exp.system.nv
        out["psi"] = traj.x[:, :nq][:, exp.arm.passive]
        if "psi_hat" in out:
            out["psi_hat"] = traj.x[:, nq + nv:]
        return out

    def summarize(self, exp: Experiment, traj: Trajectory, diag: dict) -> dict:
        return summarize(exp, traj, diag)

    def arrays(self, exp: Experiment, traj: Trajectory, diag: dict) -> dict:
        return trajectory_arrays(exp, traj, diag)

    def figures(self, arrays: dict, summary: dict, folder: Path) -> None:
        from . import figures as arm_figures

        if summary["mode"] == "free":
            arm_figures.energy_figures(arrays, folder)
        else:
            arm_figures.reconfiguration_figures(arrays, folder)

    def format_summary(self, summary: dict) -> str:
        return format_summary(summary)
