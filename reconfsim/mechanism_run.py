"""Running a mechanism scenario: simulate, diagnose per sample, compare with a published
reference, write ``trajectory.npz``, ``summary.json`` and the figures.

Energy balance: E = K + U + D - W must stay at E(0), with K = 1/2 q'^T M q' (20), U the
springs' and gravity's potential, W the torques' work (exact for their constant parts,
value (q_j - q_j(0)); the trapezoidal rule on the samples for the sinusoidal parts) and D the
dampers' dissipated energy (trapezoidal rule). Its error is reported relative to the largest
of max K, max |U - U(0)| and max |W| over the run.
The Test Set's "mixed error significant digits" at the reference time:
scd = -log10 max_i |q_i - q_ref,i| / (1 + |q_ref,i|).
A [branch] (the IFToMM benchmark's A02, the N-four-bar) is compared with its exact 1-DOF
solution: the largest distance [m] between the point's simulated position and its position on that
solution, over the samples (the benchmark's high-precision bar is 1e-3 m).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import checkpoints
from .errors import ReconfsimError
from .mechanism_scenarios import MechanismExperiment, MechanismScenario, prepare
from .results import package_versions
from .simulate import Trajectory, simulate

# The exact solution on a [branch] is integrated to this (relative and absolute, in its own
# coordinate s [rad or m]): ~1e-10 of the point's position after the twenty top passages of
# the N-four-bar's 20 s, far below the benchmark's 1e-3 m bar and the integrators' own errors.
BRANCH_TOL = 1e-12


def diagnose(exp: MechanismExperiment, traj: Trajectory,
             done: list[int] | None = None) -> dict[str, np.ndarray]:
    """Per sample: q'', multipliers, rank and singular values of A, residual g, tau of the
    force elements, K, U, W, D and the energy balance E - E(0).

    Args:
        done: if given, ``done[0]`` counts the samples diagnosed (for a Ctrl-C midway).
    """
    system = exp.system
    nv, m, n = system.nv, system.m, len(traj.t)
    out = {k: np.zeros((n, nv)) for k in ("qdd", "tau")}
    out.update({"multipliers": np.zeros((n, m)), "residual": np.zeros((n, m)),
                "sigma": np.zeros((n, min(m, nv))), "rank": np.zeros(n, dtype=np.intp)})
    for k in ("kinetic_energy", "potential_energy", "torque_power", "damper_power",
              "constant_work"):
        out[k] = np.zeros(n)
    q0 = traj.x[0, :nv]
    forces = system.forces
    for i, (t, x) in enumerate(zip(traj.t, traj.x)):
        q, v = x[:nv], x[nv:2 * nv]
        qdd, lam, rank, tau = system.evaluate(t, q, v)  # data now at (q, v), frames placed
        out["qdd"][i], out["multipliers"][i], out["rank"][i], out["tau"][i] = qdd, lam, rank, tau
        out["residual"][i] = system.closures.residual_at(system.data)
        if m:
            out["sigma"][i] = np.linalg.svd(system.A, compute_uv=False)
        out["damper_power"][i] = forces.damper_power(system.data, v)
        out["torque_power"][i] = forces.torque_power(t, v)
        out["constant_work"][i] = forces.constant_torque_work(q, q0)
        out["kinetic_energy"][i] = system.kinetic_energy(q, v)
        out["potential_energy"][i] = system.potential_energy(q)
        if done is not None:
            done[0] = i + 1
            if i % 256 == 255:
                checkpoints.reached("diagnose")
    t = traj.t
    # the sinusoidal torques' power and the dampers' loss, by the trapezoidal rule
    varying = out["torque_power"] - np.array([sum(tq.value * v[j] for j, tq in zip(
        forces.torque_index, forces.torques)) for v in traj.x[:, nv:2 * nv]])
    out["work"] = out["constant_work"] + _cumulative(t, varying)
    out["dissipated"] = _cumulative(t, out["damper_power"])
    E = out["kinetic_energy"] + out["potential_energy"] + out["dissipated"] - out["work"]
    out["energy_balance"] = E - E[0]
    out["residual_norm"] = np.linalg.norm(out["residual"], axis=1)
    if exp.testset_index is not None:
        out["testset_q"] = exp.to_testset(traj.x[:, :nv])
    if exp.branch_direction is not None:
        point = exp.system.model.getFrameId(exp.scenario.branch.point)
        out["branch_point"] = frame_positions(system.model, point, traj.x[:, :nv])
        out["branch_point_reference"] = frame_positions(system.model, point,
                                                        branch_solution(exp, traj.t))
    return out


def branch_solution(exp: MechanismExperiment, t: np.ndarray) -> np.ndarray:
    """q (len(t), nv) of the exact solution on the [branch] at the times t [s].

    On the line q(s) = q(0) + s u the closures hold, so their forces do no work along u, and
    u^T (M q'' + C q' + G - tau) = 0 with q' = s' u, q'' = s'' u: s'' = u^T (tau - nle) /
    (u^T M u), on the open chain (Pinocchio's RNEA and kinetic energy, no closure in it),
    integrated by DOP853 at :data:`BRANCH_TOL`.
    """
    from scipy.integrate import solve_ivp

    system, u = exp.system, exp.branch_direction
    model, data, nv = system.model, system.model.createData(), system.nv
    q0, forces, tau = exp.x0[:nv], system.forces, np.zeros(nv)

    def rhs(time: float, y: np.ndarray) -> list[float]:
        q, v = q0 + y[0] * u, y[1] * u
        nle = pin.nonLinearEffects(model, data, q, v)
        if forces.springs:
            pin.computeJointJacobians(model, data, q)
        f = forces.generalized(data, time, v, tau) - nle
        inertia = 2.0 * pin.computeKineticEnergy(model, data, q, u)  # u^T M u
        return [y[1], float(u @ f) / inertia]

    if t[-1] <= 0.0:
        return q0[None, :].repeat(len(t), axis=0)
    sol = solve_ivp(rhs, (0.0, float(t[-1])), [0.0, float(u @ exp.x0[nv:2 * nv])],
                    method="DOP853", rtol=BRANCH_TOL, atol=BRANCH_TOL, t_eval=t)
    return q0[None, :] + sol.y[0][:, None] * u[None, :]


def frame_positions(model: pin.Model, frame: int, qs: np.ndarray) -> np.ndarray:
    """The world position (n, 3) [m] of a frame at each configuration of qs (n, nv)."""
    data = model.createData()
    out = np.empty((len(qs), 3))
    for i, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        out[i] = pin.updateFramePlacement(model, data, frame).translation
    return out


def _cumulative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def energy_scale(diag: dict) -> float:
    """The energy the balance error is measured against [J] (see the module docstring)."""
    U = diag["potential_energy"]
    return float(max(diag["kinetic_energy"].max(), np.abs(U - U[0]).max(),
                     np.abs(diag["work"]).max(), np.abs(diag["dissipated"]).max()))


def testset_figures(exp: MechanismExperiment, traj: Trajectory, diag: dict) -> dict[str, Any]:
    """Agreement with the published reference: digits at its time, q''(0) and lambda(0)."""
    ts = exp.scenario.testset
    out: dict[str, Any] = {"source": ts.source}
    if ts.q is not None:
        i = int(np.argmin(np.abs(traj.t - ts.t)))
        if abs(traj.t[i] - ts.t) <= 1e-9 * ts.t:
            q, ref = diag["testset_q"][i], np.asarray(ts.q)
            err = np.abs(q - ref) / (1.0 + np.abs(ref))
            out.update({"t_s": float(traj.t[i]), "q": dict(zip(ts.names, q.tolist())),
                        "mixed_error": dict(zip(ts.names, err.tolist())),
                        "digits": float(-math.log10(max(err.max(), 1e-300)))})
        else:
            out["digits"] = None  # the run stopped before the reference time
    if ts.qdd0 is not None:
        qdd = diag["qdd"][0][exp.testset_index]
        ref = np.asarray(ts.qdd0)
        out["qdd0_rel_error"] = float(np.abs(qdd - ref).max() / np.abs(ref).max())
    if ts.lambda0 is not None:
        lam = ts.lambda_sign * diag["multipliers"][0]
        ref = np.asarray(ts.lambda0)
        if len(lam) == len(ref):
            out["lambda0_rel_error"] = float(np.abs(lam - ref).max() / np.abs(ref).max())
    return out


def summarize(exp: MechanismExperiment, traj: Trajectory, diag: dict) -> dict[str, Any]:
    """The figures a mechanism run reports (SI units), for summary.json and the printed table."""
    sc, system = exp.scenario, exp.system
    rank = diag["rank"]
    scale = energy_scale(diag)
    tol = {}
    for key in ("rtol", "atol", "max_step"):
        value = exp.settings.resolved(key)
        tol[key if key != "max_step" else "max_step_s"] = value if math.isfinite(value) else None
    out: dict[str, Any] = {
        "scenario": sc.name, "description": sc.description, "mode": sc.mode,
        "source": sc.source, "model": sc.model_file, "partial": traj.partial,
        "message": traj.message, "duration_s": float(traj.t[-1]), "samples": len(traj.t),
        "integrator": sc.integrator, "dt_s": sc.dt, **tol, "steps": traj.steps,
        "rejected_steps": traj.rejected, "rhs_evaluations": traj.evaluations,
        "wall_s": traj.wall_s,
        "realtime_factor": float(traj.t[-1] / traj.wall_s) if traj.wall_s > 0 else None,
        "nv": system.nv, "closure_rows": system.m,
        "rank_min": int(rank.min()), "rank_max": int(rank.max()),
        "dof_min": int(system.nv - rank.max()), "dof_max": int(system.nv - rank.min()),
        "max_residual": float(diag["residual_norm"].max()),
        "energy_scale_J": scale,
        "energy_balance_rel": float(np.abs(diag["energy_balance"]).max() / scale)
        if scale > 0 else 0.0,
    }
    if sc.testset is not None:
        out["testset"] = testset_figures(exp, traj, diag)
    if sc.branch is not None:
        error = np.linalg.norm(diag["branch_point"] - diag["branch_point_reference"], axis=1)
        out["branch"] = {"source": sc.branch.source, "point": sc.branch.point,
                         "max_error_m": float(error.max()), "final_error_m": float(error[-1]),
                         "t_s": float(traj.t[-1]), "samples": len(traj.t)}
    out["versions"] = package_versions()
    return out


def trajectory_arrays(exp: MechanismExperiment, traj: Trajectory,
                      diag: dict) -> dict[str, np.ndarray]:
    """The arrays of a mechanism's ``trajectory.npz`` (README.md, Result files)."""
    system = exp.system
    nv = system.nv
    arrays = {"t": traj.t, "q": traj.x[:, :nv], "v": traj.x[:, nv:2 * nv],
              "joint_names": np.array(list(system.model.names)[1:]),
              "closure_rows": np.array(system.closures.labels()),
              "gravity": np.array(exp.scenario.sim.gravity, dtype=float),
              "model_urdf": np.array(exp.scenario.urdf)}
    for key in ("qdd", "tau", "multipliers", "residual", "sigma", "rank", "kinetic_energy",
                "potential_energy", "work", "dissipated", "energy_balance"):
        arrays[key] = diag[key]
    for key in ("branch_point", "branch_point_reference"):
        if key in diag:
            arrays[key] = diag[key]
    if "testset_q" in diag:
        arrays["testset_q"] = diag["testset_q"]
        ts = exp.scenario.testset
        arrays["testset_names"] = np.array(ts.names)
        if ts.q is not None:
            arrays["testset_reference_t"] = np.array(ts.t)
            arrays["testset_reference_q"] = np.array(ts.q)
    return arrays


def format_summary(s: dict[str, Any]) -> str:
    """A short plain-text table of a mechanism summary."""
    rows = [("scenario", s["scenario"]),
            ("simulated", f"{s['duration_s']:g} s, {s['samples']} samples, {s['integrator']}"
             + (f" (rtol {s['rtol']:g}, atol {s['atol']:g})" if s["rtol"] is not None else "")),
            ("wall time", f"{s['wall_s']:.2f} s, {s['steps']} steps, "
             f"{s['rhs_evaluations']} evaluations"),
            ("closures", f"{s['closure_rows']} rows, rank {s['rank_min']}"
             + (f"-{s['rank_max']}" if s["rank_max"] != s["rank_min"] else "")
             + f", {s['dof_min']} DOF" + (f"-{s['dof_max']}" if s["dof_max"] != s["dof_min"]
                                          else "")),
            ("max |g|", f"{s['max_residual']:.2e}"),
            ("energy balance", f"max |E - E0| / {s['energy_scale_J']:.3g} J = "
             f"{s['energy_balance_rel']:.2e}")]
    ts = s.get("testset")
    if ts:
        if "digits" in ts:
            rows.append(("reference digits", "not reached" if ts["digits"] is None else
                         f"{ts['digits']:.2f} (mixed error at t = {ts['t_s']:g} s)"))
        for key, label in (("qdd0_rel_error", "q''(0) vs ref"),
                           ("lambda0_rel_error", "lambda(0) vs ref")):
            if key in ts:
                rows.append((label, f"{ts[key]:.1e} relative"))
    br = s.get("branch")
    if br:
        rows.append((f"{br['point']} vs exact", f"max |dp| = {br['max_error_m']:.2e} m over "
                     f"{br['t_s']:g} s ({br['samples']} samples), {br['final_error_m']:.2e} m "
                     "at the end"))
    if s["partial"]:
        rows.append(("PARTIAL", s["message"]))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def _interruptible(exp: MechanismExperiment, progress_factory, irq) -> tuple[Trajectory, dict]:
    """Integrate and diagnose under Ctrl-C (:class:`reconfsim.pipeline.Interrupts`): the
    samples integrated before it (``simulate`` stops itself) or, in the diagnostics, the samples
    diagnosed before it (at least the first), marked partial."""
    sc = exp.scenario
    try:
        irq.arm()
        checkpoints.enter("integrating")

        with progress_factory(sc.duration) as progress:
            def report(t: float, x: np.ndarray) -> None:
                checkpoints.reached("progress")
                if progress is not None:
                    progress(t, x)

            traj = simulate(exp.system, exp.x0, sc.duration, exp.settings, report)
        irq.hold()
    except KeyboardInterrupt:  # before simulate's own handler was in place
        irq.hold()
        traj = Trajectory(t=np.zeros(1), x=exp.x0[None, :].copy(), partial=True,
                          message="interrupted at t = 0 s")
    done = [0]
    try:
        irq.arm()
        checkpoints.enter("diagnosing")
        diag = diagnose(exp, traj, done)
        irq.hold()
        return traj, diag
    except KeyboardInterrupt:
        irq.hold()
    k = max(done[0], 1)
    message = (f"interrupted while diagnosing, at t = {traj.t[k - 1]:g} s: the {k} samples "
               f"diagnosed are kept of {len(traj.t)} integrated"
               + (f"; before: {traj.message}" if traj.partial else ""))
    head = replace(traj, t=traj.t[:k], x=traj.x[:k], partial=True, message=message)
    return head, diagnose(exp, head)


def run_command(sc: MechanismScenario, args, progress_factory) -> int:
    """``run`` for a mechanism scenario (called by :mod:`reconfsim.cli`); returns the exit code:
    0 done, 3 stopped early (Ctrl-C, a singularity, a non-finite state: the computed samples are
    written, ``partial`` in summary.json; or a Ctrl-C while writing: the result is complete)."""
    import sys

    from .pipeline import Interrupts, stopped_line, write_arrays

    if args.viz or args.html is not None:
        raise ReconfsimError.at(sc.source, "--viz/--html", "not available for mechanism "
                                "scenarios (the meshcat replay knows the arm only)")
    from .outpaths import check_out, folder_name

    # every input check, the output path included, before anything is simulated
    out = check_out(args.out if args.out is not None else Path("runs") / folder_name(sc.name))
    with Interrupts() as irq:
        checkpoints.enter("preparing")
        exp = prepare(sc)  # a Ctrl-C here is held: the run then keeps the initial state
        print(f"reconfsim: {sc.name} ({sc.source}): {sc.duration:g} s, {sc.integrator}, "
              f"dt = {sc.dt:g} s", flush=True)
        traj, diag = _interruptible(exp, progress_factory, irq)
        summary = summarize(exp, traj, diag)
        arrays = trajectory_arrays(exp, traj, diag)
        from .mechanism_plots import mechanism_figures

        interrupted = write_arrays(out, arrays, summary, None if args.no_plots else
                                   lambda folder: mechanism_figures(arrays, folder), irq)
    print(format_summary(summary))
    print(f"results: {out}/")
    line = stopped_line(sc.source, out, traj.partial, traj.message, interrupted)
    if line:
        print("error: " + " ".join(line.split()), file=sys.stderr)
        return 3
    return 0
