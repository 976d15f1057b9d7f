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
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..chain.stepping import Trajectory
from ..core import checkpoints
from ..output.report import package_versions
from ..runs.kind import SimulatedRun
from ..scenarios.mechanism import MechanismExperiment, MechanismScenario, prepare

# How often (in samples) the diagnostics pass their checkpoint (reconfsim.core.checkpoints).
CHECKPOINT_EVERY = 256
# What a state no longer physical makes the diagnostics raise: the run is cut there.
NUMERIC_ERRORS = (np.linalg.LinAlgError, ArithmeticError, ValueError)

# The exact solution on a [branch] is integrated to this (relative and absolute, in its own
# coordinate s [rad or m]): ~1e-10 of the point's position after the twenty top passages of
# the N-four-bar's 20 s, far below the benchmark's 1e-3 m bar and the integrators' own errors.
BRANCH_TOL = 1e-12


def diagnose(exp: MechanismExperiment, traj: Trajectory) -> dict[str, np.ndarray]:
    """Per sample: q'', multipliers, rank and singular values of A, residual g, tau of the
    force elements, K, U, W, D and the energy balance E - E(0).

    Stops, never raising, on Ctrl-C or at the first sample whose diagnostics fail (a state no
    longer physical): the arrays are NaN from there (``diagnosed`` says how many samples are
    done; ``stop`` why), as :func:`reconfsim.docked.experiment.diagnose` does.
    """
    system = exp.system
    nv, m, n = system.nv, system.m, len(traj.t)
    out = {k: np.full((n, nv), np.nan) for k in ("qdd", "tau")}
    out.update({"multipliers": np.full((n, m), np.nan), "residual": np.full((n, m), np.nan),
                "sigma": np.full((n, min(m, nv)), np.nan),
                "rank": np.full(n, -1, dtype=np.intp)})  # -1: not diagnosed
    for k in ("kinetic_energy", "potential_energy", "torque_power", "damper_power",
              "constant_work"):
        out[k] = np.full(n, np.nan)
    q0 = traj.x[0, :nv]
    forces = system.forces
    done, stop = 0, None
    try:
        for i, (t, x) in enumerate(zip(traj.t, traj.x)):
            if i % CHECKPOINT_EVERY == 0:  # at samples 0, 256, ...: as every kind
                checkpoints.reached("diagnose")
            q, v = x[:nv], x[nv:2 * nv]
            qdd, lam, rank, tau = system.evaluate(t, q, v)  # data at (q, v), frames placed
            out["qdd"][i], out["multipliers"][i], out["rank"][i], out["tau"][i] = (qdd, lam,
                                                                                  rank, tau)
            out["residual"][i] = system.closures.residual_at(system.data)
            if m:
                out["sigma"][i] = np.linalg.svd(system.A, compute_uv=False)
            out["damper_power"][i] = forces.damper_power(system.data, v)
            out["torque_power"][i] = forces.torque_power(t, v)
            out["constant_work"][i] = forces.constant_torque_work(q, q0)
            out["kinetic_energy"][i] = system.kinetic_energy(q, v)
            out["potential_energy"][i] = system.potential_energy(q)
            if not all(np.isfinite(out[k][i]).all() for k in ("qdd", "multipliers",
                                                               "kinetic_energy")):
                raise FloatingPointError("non-finite accelerations, multipliers or energy")
            done = i + 1
    except KeyboardInterrupt:
        stop = ("interrupted", f"interrupted while diagnosing, at t = "
                f"{traj.t[max(done, 1) - 1]:g} s")
    except NUMERIC_ERRORS as exc:
        stop = ("failed", f"diagnostics failed at t = {traj.t[min(done, n - 1)]:g} s ({exc})")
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
    out["diagnosed"] = done
    if stop is not None:
        out["stop"] = stop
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


# Below this much energy flowing [J], or below round-off of the energies' own level, the balance
# is reported absolute: a ratio to it would be a ratio of round-off (a resting mechanism printed
# 9.2e-03 of 1.3e-34 J).
FLOW_FLOOR_J = 1e-12
ROUNDOFF_LEVELS = 1e6  # x eps x the largest |energy| of the run


def energy_flows(diag: dict, scale: float) -> bool:
    """Whether the energy that flows (``scale``) is above :data:`FLOW_FLOOR_J` and the round-off
    of the energies' levels (U's absolute value included)."""
    level = max(float(np.abs(diag[k]).max()) for k in ("kinetic_energy", "potential_energy",
                                                         "work", "dissipated"))
    return scale > max(FLOW_FLOOR_J, ROUNDOFF_LEVELS * np.finfo(float).eps * level)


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
        "energy_balance_J": float(np.abs(diag["energy_balance"]).max()),
        # None: nothing flows (energy_flows), so only the absolute figure means something
        "energy_balance_rel": float(np.abs(diag["energy_balance"]).max() / scale)
        if energy_flows(diag, scale) else None,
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
             f"{s['energy_balance_rel']:.2e}" if s["energy_balance_rel"] is not None else
             f"max |E - E0| = {s['energy_balance_J']:.2e} J (no energy flows: "
             f"{s['energy_scale_J']:.2g} J)")]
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


class MechanismRun(SimulatedRun):
    """A closed-chain mechanism: any model, its closures and force elements
    (:mod:`reconfsim.scenarios.mechanism`), integrated by
    :func:`reconfsim.chain.stepping.simulate`."""

    html_replay = False  # the replay shows the arm only

    def prepare(self, sc: MechanismScenario) -> MechanismExperiment:
        return prepare(sc)

    def diagnose(self, exp: MechanismExperiment, traj: Trajectory) -> dict:
        return diagnose(exp, traj)

    def summarize(self, exp: MechanismExperiment, traj: Trajectory, diag: dict) -> dict:
        return summarize(exp, traj, diag)

    def arrays(self, exp: MechanismExperiment, traj: Trajectory, diag: dict) -> dict:
        return trajectory_arrays(exp, traj, diag)

    def figures(self, arrays: dict, summary: dict, folder: Path) -> None:
        from .figures import mechanism_figures

        mechanism_figures(arrays, folder)

    def format_summary(self, summary: dict) -> str:
        return format_summary(summary)
