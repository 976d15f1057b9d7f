"""A mission (a ``[[phase]]`` list: the whole cycle of Fig. 1) as a kind of the one pipeline
(:mod:`reconfsim.runs.pipeline`): its phases run by :class:`reconfsim.mission.runner.Runner`,
its per-sample
diagnostics (the EE's pose and Phi, the distance to each move's goal, the clearances), its one
result's ``trajectory.npz`` arrays and ``summary.json`` figures (see README.md "Mission"), and
the bench entry for missions."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..arm.collision import along_or_stop, clearance_arrays, clearance_summary
from ..arm.description import to_json
from ..arm.obstacles import to_dicts
from ..chain.stepping import Trajectory
from ..core import checkpoints
from ..core.errors import ReconfsimError
from ..output.report import clearance_rows, motor_saturation, package_versions, saturation_text
from ..runs.kind import RunKind
from ..scenarios.mission import Mission
from .runner import Runner

# How often (in samples) the diagnostics pass their checkpoint (reconfsim.core.checkpoints).
CHECKPOINT_EVERY = 256


@dataclass
class MissionExperiment:
    """A mission made concrete: its runner (models, state, log) and the setup time [s]."""

    scenario: Mission
    runner: Runner
    setup_s: float = 0.0


class MissionRun(RunKind):
    """Every phase of a mission in order, with the mode switches between them, into one
    result; its samples are the runner's log (full 10-joint order)."""

    def header(self, mission: Mission) -> str:
        return (f"reconfsim: {mission.name} ({mission.source}): {len(mission.phases)} phases, "
                f"dt = {mission.dt:g} s")

    def prepare(self, mission: Mission) -> MissionExperiment:
        start = time.perf_counter()
        runner = Runner(mission, warm_up=False)
        return MissionExperiment(mission, runner, time.perf_counter() - start)

    def warm_up(self, exp: MissionExperiment) -> None:
        start = time.perf_counter()
        exp.runner._warm_up()
        exp.setup_s += time.perf_counter() - start

    def initial(self, exp: MissionExperiment) -> Trajectory:
        exp.runner.keep_initial()
        return _trajectory(exp.runner, False, "")

    def integrate(self, exp: MissionExperiment, report) -> Trajectory:
        runner = exp.runner
        runner.progress = report
        partial, message = runner.run()
        runner.keep_initial()
        return _trajectory(runner, partial, message)

    def diagnose(self, exp: MissionExperiment, traj: Trajectory) -> dict:
        """Per sample: the EE position and the dock residual log6 (all six), the distance to
        the goal of the move it belongs to; then the clearances (:mod:`reconfsim.arm.collision`).
        Stops, never raising, on Ctrl-C (arrays NaN after the last sample done; the clearances
        left out when the Ctrl-C comes in their pass)."""
        runner = exp.runner
        full = runner.full
        model, data = full.model, full.model.createData()
        n, nq = len(traj.t), full.model.nq
        q = traj.x[:, :nq]
        ee = np.full((n, 3), np.nan)
        phi = np.full((n, 6), np.nan)
        dockM_o = runner.oM_dock.inverse() if runner.oM_dock is not None else None
        done, stop = 0, None
        try:
            for i in range(n):
                if i % CHECKPOINT_EVERY == 0:
                    checkpoints.reached("diagnose")
                pin.framesForwardKinematics(model, data, q[i])
                oM_ee = data.oMf[full.ee_frame]
                ee[i] = oM_ee.translation
                if dockM_o is not None:
                    phi[i] = pin.log6(dockM_o * oM_ee).vector
                done = i + 1
        except KeyboardInterrupt:
            stop = ("interrupted", "interrupted while diagnosing, at t = "
                    f"{traj.t[max(done, 1) - 1]:g} s")
        phase = np.array(runner.log.phase[:n], dtype=np.int64)
        goals = np.array(runner.goals).reshape(-1, 4, 4)
        goal_distance = np.full(n, np.nan)
        for k, mv in enumerate(runner.moves):
            mask = phase == mv["phase"]
            goal_distance[mask] = np.linalg.norm(ee[mask] - goals[k, :3, 3], axis=1)
        out = {"ee_position": ee, "phi": phi, "goal_distance": goal_distance,
               "diagnosed": done}
        if stop is None:
            found, stop = along_or_stop(runner.clearance, q)
            if found is not None:
                out["clearance"] = found
        if stop is not None:
            out["stop"] = stop
        return out

    def summarize(self, exp: MissionExperiment, traj: Trajectory, diag: dict) -> dict:
        arrays = self.arrays(exp, traj, diag)
        summary = summarize(exp.runner, arrays, traj.partial, traj.message, exp.setup_s)
        if "clearance" in diag:
            summary["clearance"] = clearance_summary(traj.t, diag["clearance"],
                                                     exp.runner.clearance)
        return summary

    def arrays(self, exp: MissionExperiment, traj: Trajectory, diag: dict) -> dict:
        runner, m = exp.runner, exp.scenario
        log, full, n = runner.log, runner.full, len(traj.t)
        q, v = traj.x[:, :full.model.nq], traj.x[:, full.model.nq:]
        arrays = {
            "t": traj.t, "q": q, "v": v, "tau": np.array(log.tau[:n]),
            "joint_names": np.array(runner.names),
            "passive_names": np.array(runner.desc.labels),
            "psi": q[:, runner.psi_idx], "psi_hat": np.array(log.psi_hat[:n]),
            "phase": np.array(log.phase[:n], dtype=np.int64),
            "phase_names": np.array([p.name for p in m.phases]),
            "phase_kinds": np.array([p.kind for p in m.phases]),
            "docked": np.array(log.docked[:n], dtype=bool),
            "locked": np.array(log.locked[:n], dtype=bool).reshape(-1, len(runner.desc.groups)),
            "lock_groups": np.array(list(runner.desc.groups)),
            "move_goals": np.array(runner.goals).reshape(-1, 4, 4),
            "ee_position": diag["ee_position"][:n], "phi": diag["phi"][:n],
            "goal_distance": diag["goal_distance"][:n],
            "dock_pose": (runner.oM_dock.homogeneous if runner.oM_dock is not None
                          else np.full((4, 4), np.nan)),
            "ee_frame": np.array(runner.desc.ee), "gravity": np.array(m.gravity, dtype=float),
            "active_joints": np.array(runner.desc.active),
            "arm_description": np.array(to_json(runner.desc)),
            "obstacles": np.array(json.dumps(to_dicts(m.obstacles))),
            "model_urdf": np.array(full.urdf),
            # q is in the full order: no joint is removed for the whole run (viz.load_run)
            "locked_joints": np.zeros(0, dtype="<U16"), "locked_values": np.zeros(0),
        }
        if "clearance" in diag:
            arrays.update(clearance_arrays(diag["clearance"], runner.clearance))
        return arrays

    def figures(self, arrays: dict, summary: dict, folder: Path) -> None:
        from .figures import timeline

        timeline(arrays, summary, folder)

    def format_summary(self, summary: dict) -> str:
        return format_summary(summary)


def _trajectory(runner: Runner, partial: bool, message: str) -> Trajectory:
    """The runner's log as a trajectory: x = [q, v] in the full arm's joint order."""
    x = np.hstack((np.array(runner.log.q), np.array(runner.log.v)))
    return Trajectory(t=np.array(runner.log.t), x=x, partial=partial, message=message,
                      wall_s=runner.sim_wall)


def saturation(runner, t: np.ndarray, tau: np.ndarray) -> dict:
    """When the motors were at their URDF effort [N m] (every phase clips there, so a saturated
    torque equals its limit): first and last time [s], joints, samples and the phases."""
    arm = runner.full
    out, hit = motor_saturation(arm, t, tau, arm.model.effortLimit[arm.active])
    phase = np.asarray(runner.log.phase)
    out["phases"] = sorted({int(phase[i]) for i in hit})
    return out


def summarize(runner, arrays: dict, partial: bool, message: str, setup_s: float) -> dict:
    """The figures a mission reports (SI units)."""
    m = runner.mission
    t, docked, psi = arrays["t"], arrays["docked"], arrays["psi"]
    phi_docked = np.linalg.norm(arrays["phi"][docked][:, list(_rows(m))], axis=1)
    all_locked = arrays["locked"].all(axis=1)
    # psi in locked stretches: the largest change within each run of consecutive locked samples
    drift = 0.0
    start = None
    for i, lk in enumerate(all_locked):
        if lk and start is None:
            start = i
        if lk:
            drift = max(drift, float(np.abs(psi[i] - psi[start]).max()))
        else:
            start = None
    model = runner.full.model
    over = np.maximum(arrays["q"] - model.upperPositionLimit,
                      model.lowerPositionLimit - arrays["q"]).max(axis=0)
    out = {
        "scenario": m.name, "description": m.description, "mode": "mission",
        "source": m.source, "partial": partial, "message": message,
        "duration_s": float(t[-1]) if len(t) else 0.0, "samples": len(t), "dt_s": m.dt,
        "integrator": m.integrator, "wall_s": runner.sim_wall, "setup_s": setup_s,
        "realtime_factor": float(t[-1] / runner.sim_wall) if runner.sim_wall > 0 else None,
        "phases": runner.log.spans, "events": [e.as_dict() for e in runner.log.events],
        "moves": runner.moves,
        "final_ee_error_m": runner.moves[-1]["final_ee_error_m"] if runner.moves else None,
        "max_phi_docked": float(phi_docked.max()) if len(phi_docked) else None,
        "max_psi_change_locked": drift,
        "final_psi": dict(zip(runner.desc.labels, psi[-1].tolist())),
        "final_psi_hat_error": dict(zip(runner.desc.labels,
                                        (arrays["psi_hat"][-1] - psi[-1]).tolist())),
        "peak_torque_Nm": float(np.abs(arrays["tau"]).max()),
        "saturation": saturation(runner, t, arrays["tau"]),
        "limit_excursions": {n: float(d) for n, d in zip(runner.names, over) if d > 0},
        "versions": package_versions(),
    }
    return out


def _rows(m):
    from ..arm.dock import direction_rows

    return direction_rows(m.directions)


def format_summary(s: dict) -> str:
    """A short plain-text table of a mission summary."""
    rows = [("scenario", s["scenario"]),
            ("simulated", f"{s['duration_s']:g} s, {s['samples']} samples"),
            ("wall time", f"{s['wall_s']:.2f} s for the phases (+ {s['setup_s']:.2f} s model "
             "setup)")]
    for p in s["phases"]:
        rows.append((f"phase {p['index']}", f"{p['kind']:<11} {p['name']:<14} "
                     f"{p['t_start_s']:8.2f} -> {p['t_end_s']:8.2f} s"))
    for e in s["events"]:
        imp = [abs(x) for part in e["impulse"].values() for x in part.values()]
        rows.append((f"  {e['kind']}", f"t = {e['time_s']:.2f} s, max |impulse| "
                     f"{max(imp) if imp else 0:.2e}, energy lost {e['energy_lost_J']:.2e} J"
                     + (f", misalignment {e['misalignment']['position_m']:.2e} m"
                        if "misalignment" in e else "")))
    for mv in s["moves"]:
        rows.append((f"  move {mv['name']}", f"goal {mv['goal_distance_from_shoulder_m']:.3f} m "
                     f"from the shoulder; EE error {mv['final_ee_error_m']:.2e} m"))
    if s["max_phi_docked"] is not None:
        rows.append(("max |Phi| docked", f"{s['max_phi_docked']:.2e}"))
    rows.append(("psi change locked", f"{s['max_psi_change_locked']:.1e}"))
    rows.append(("saturation", saturation_text(s["saturation"])))
    rows += clearance_rows(s.get("clearance"))
    if s["limit_excursions"]:
        rows.append(("JOINT LIMITS", ", ".join(f"{k} by {v:.3g}"
                                               for k, v in s["limit_excursions"].items())))
    if s["partial"]:
        rows.append(("PARTIAL", s["message"]))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def bench_mission(name: str = "mission", repeats: int = 3) -> dict:
    """The built-in mission's simulation wall time: the median over ``repeats`` runs of the
    phases (IK, integration, events, per-sample controls), the models built and the numba
    kernels loaded before the clock, as ``simulate`` does."""
    from ..scenarios.load import load

    walls, runner = [], None
    for _ in range(repeats):
        runner = Runner(load(name))
        partial, message = runner.run()
        if partial:
            raise ReconfsimError.at(name, "bench", f"the mission stopped early: {message}")
        walls.append(runner.sim_wall)
    return {"scenario": name, "wall_s": float(np.median(walls)), "simulated_s": runner.t,
            "samples": len(runner.log.t), "realtime_factor": runner.t / float(np.median(walls)),
            "final_ee_error_m": runner.moves[-1]["final_ee_error_m"]}
