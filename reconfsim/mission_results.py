"""A mission's one result: ``trajectory.npz`` arrays and ``summary.json`` figures, gathered from
the runner's samples (full 10-joint order) and events (see README.md "Mission"); the ``run``
command and the bench entry for missions."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from . import checkpoints
from .collision import clearance_arrays, clearance_summary
from .errors import ReconfsimError
from .mission import PSI_NAMES, MissionResult, Runner
from .model import CYLINDERS, EE_FRAME
from .phases import Mission
from .results import clearance_rows, motor_saturation, package_versions, saturation_text


def gather(runner, partial: bool, message: str, setup_s: float) -> MissionResult:
    """Arrays and summary of a finished (or stopped) run."""
    m, log, full = runner.mission, runner.log, runner.full
    q, v = np.array(log.q), np.array(log.v)
    t = np.array(log.t)
    phase = np.array(log.phase, dtype=np.int64)
    docked = np.array(log.docked, dtype=bool)
    model, data = full.model, full.model.createData()
    ee = np.zeros((len(t), 3))
    phi = np.full((len(t), 6), np.nan)
    dockM_o = runner.oM_dock.inverse() if runner.oM_dock is not None else None
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        oM_ee = data.oMf[full.ee_frame]
        ee[i] = oM_ee.translation
        if dockM_o is not None:
            phi[i] = pin.log6(dockM_o * oM_ee).vector
    goals = np.array(runner.goals).reshape(-1, 4, 4)
    goal_distance = np.full(len(t), np.nan)
    for k, mv in enumerate(runner.moves):
        mask = phase == mv["phase"]
        goal_distance[mask] = np.linalg.norm(ee[mask] - goals[k, :3, 3], axis=1)
    kinds = [p.kind for p in m.phases]
    clearance = runner.clearance.along(q)
    arrays = {
        "t": t, "q": q, "v": v, "tau": np.array(log.tau), "joint_names": np.array(runner.names),
        "passive_names": np.array(PSI_NAMES), "psi": q[:, runner.psi_idx],
        "psi_hat": np.array(log.psi_hat), "phase": phase,
        "phase_names": np.array([p.name for p in m.phases]), "phase_kinds": np.array(kinds),
        "docked": docked, "locked": np.array(log.locked, dtype=bool).reshape(-1, len(CYLINDERS)),
        "cylinders": np.array(list(CYLINDERS)), "move_goals": goals,
        "ee_position": ee, "phi": phi, "goal_distance": goal_distance,
        "dock_pose": (runner.oM_dock.homogeneous if runner.oM_dock is not None
                      else np.full((4, 4), np.nan)),
        "ee_frame": np.array(EE_FRAME), "gravity": np.array(m.gravity, dtype=float),
        "model_urdf": np.array(full.urdf),
        # q is in the full order: no joint is removed for the whole run (for viz.load_run)
        "locked_joints": np.zeros(0, dtype="<U16"), "locked_values": np.zeros(0),
        **clearance_arrays(clearance, runner.clearance),
    }
    summary = summarize(runner, arrays, partial, message, setup_s)
    summary["clearance"] = clearance_summary(t, clearance, runner.clearance)
    return MissionResult(arrays, summary, partial, message)


def saturation(runner, t: np.ndarray, tau: np.ndarray) -> dict:
    """When the motors were at their URDF effort [N m] (every phase clips there, so a saturated
    torque equals its limit): first and last time [s], joints, samples and the phases."""
    arm = runner.full
    out, hit = motor_saturation(arm, t, tau, arm.model.effortLimit[arm.active])
    phase = np.asarray(runner.log.phase)
    out["phases"] = sorted({int(phase[i]) for i in hit})
    return out


def run_mission(mission: Mission, interrupts=None, on_start=None) -> MissionResult:
    """Run every phase and gather the arrays and the summary; writes nothing.

    A Ctrl-C (SIGINT, under ``interrupts``, a :class:`reconfsim.pipeline.Interrupts`) ends the
    run with the samples recorded so far, partial; while the models are built it is held, and
    the run keeps the initial state alone.

    Args:
        on_start: called once the model is built and the initial state checked, before the
            first phase (the CLI prints its header line there).

    Raises:
        ReconfsimError: bad input found while running (an unreachable goal, a missed
            capture): nothing is returned, nothing written.
    """
    from .pipeline import NUMERIC_ERRORS, Interrupts

    if interrupts is None:
        with Interrupts() as irq:
            return run_mission(mission, irq, on_start)
    irq, partial, message = interrupts, False, ""
    setup = time.perf_counter()
    irq.hold()
    checkpoints.enter("preparing")
    runner = Runner(mission, warm_up=False)
    if on_start is not None:
        on_start()
    try:
        irq.arm()
        checkpoints.enter("compiling")
        runner._warm_up()
        irq.hold()
    except KeyboardInterrupt:
        irq.hold()
        partial, message = True, "interrupted while compiling, at t = 0 s"
    except NUMERIC_ERRORS:  # a warm-up only (e.g. a singular start): kernels compile on first use
        irq.hold()
    setup = time.perf_counter() - setup
    if not partial:
        try:
            irq.arm()
            checkpoints.enter("integrating")
            partial, message = runner.run()
            irq.hold()
        except KeyboardInterrupt:  # between two checks of run's own handler
            irq.hold()
            partial, message = True, f"interrupted at t = {runner.t:g} s"
    runner.keep_initial()
    checkpoints.enter("diagnosing")
    return gather(runner, partial, message, setup)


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
        "final_psi": dict(zip(PSI_NAMES, psi[-1].tolist())),
        "final_psi_hat_error": dict(zip(PSI_NAMES, (arrays["psi_hat"][-1] - psi[-1]).tolist())),
        "peak_torque_Nm": float(np.abs(arrays["tau"]).max()),
        "saturation": saturation(runner, t, arrays["tau"]),
        "limit_excursions": {n: float(d) for n, d in zip(runner.names, over) if d > 0},
        "versions": package_versions(),
    }
    return out


def _rows(m):
    from .constraint import direction_rows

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


def run_command(mission: Mission, args) -> int:
    """``python -m reconfsim run`` for a mission: run, write the result folder, print a table.

    Exit codes as for a single phase: 0 done, 2 bad input (raised, nothing written), 3 the run
    stopped early (written, ``partial`` in summary.json).
    """
    import sys
    from pathlib import Path

    if args.viz:
        raise ReconfsimError.at(mission.source, "--viz", "no live view of a mission; write a "
                                "replay with --html FILE or run: python -m reconfsim replay DIR")
    from .outpaths import check_file, check_out, folder_name

    # the output paths are checked before anything is simulated
    out = check_out(args.out if args.out is not None
                    else Path("runs") / folder_name(mission.name))
    html = check_file(args.html, "--html") if args.html is not None else None
    from .mission_plots import timeline
    from .pipeline import Interrupts, stopped_line, write_arrays

    with Interrupts() as irq:
        result = run_mission(mission, irq, lambda: print(
            f"reconfsim: {mission.name} ({mission.source}): {len(mission.phases)} phases, "
            f"dt = {mission.dt:g} s", flush=True))
        # a Ctrl-C held while the samples were gathered (clearances, summary): the result is
        # whole; it is written, without figures, and says where the Ctrl-C came
        held = "diagnosing" if irq.pending else None
        irq.pending = 0
        summary = (result.summary if held is None
                   else dict(result.summary, interrupted=held, figures=[]))
        interrupted = write_arrays(out, result.arrays, summary, None if args.no_plots or held
                                   else lambda folder: timeline(result.arrays, result.summary,
                                                                folder), irq) or held
        stopped = stopped_line(mission.source, out, result.partial, result.message,
                               interrupted)
        if html is not None:
            from .viz import write_replay_html

            try:
                irq.arm()
                checkpoints.enter("html")
                write_replay_html(out, html)
                irq.hold()
                print(f"replay: {html}")
            except KeyboardInterrupt:
                stopped = stopped or (f"{mission.source}: interrupted while writing {html}: "
                                      f"the result is complete in {out}/, the HTML replay was "
                                      "not written")
    print(format_summary(result.summary))
    print(f"results: {out}/")
    if stopped:
        print("error: " + " ".join(stopped.split()), file=sys.stderr)
        return 3
    return 0


def bench_mission(name: str = "mission", repeats: int = 3) -> dict:
    """The built-in mission's simulation wall time: the median over ``repeats`` runs of the
    phases (IK, integration, events, per-sample controls), the models built and the numba
    kernels loaded before the clock, as ``simulate`` does."""
    from .scenarios import load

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
