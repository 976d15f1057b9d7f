"""What a single run of the docked arm reports: the arrays of ``trajectory.npz`` and the
figures of ``summary.json`` (README.md, "Result files"); the printed table.

The result folder as a whole (staged, then swapped into place; its manifest; the reader) is
:mod:`reconfsim.output.store`; what every kind's summary shares is :mod:`reconfsim.output.report`.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..arm.description import to_json
from ..arm.obstacles import to_dicts
from ..output.report import clearance_rows, motor_saturation, package_versions, saturation_text

if TYPE_CHECKING:  # annotations only: experiment.py does not import this module either
    from ..chain.stepping import Trajectory
    from .experiment import Experiment

# Settling band: 1 % of a coordinate's step, or this much [m or rad] for one that does not move.
SETTLE_FRACTION = 0.01
SETTLE_STILL = 0.01
# "at the target at rest" of a path's run: |psi - psi_T| and |psi'| within this [m, rad; m/s,
# rad/s] (a timed path's: the reconfiguration is done, lock the cylinders)
REACHED_TOL = 1e-3


def trajectory_arrays(exp: Experiment, traj: Trajectory, diag: dict) -> dict[str, np.ndarray]:
    """The arrays of ``trajectory.npz`` (see README.md for their meaning and units)."""
    system, arm = exp.system, exp.arm
    arrays = {
        "t": traj.t, "q": traj.x[:, :system.nq], "v": traj.x[:, system.nq:system.nq + system.nv],
        "tau": diag["tau"], "joint_names": np.array(arm.joint_names),
        "passive_names": np.array(arm.passive_names), "psi": diag["psi"],
        "ee_frame": np.array(arm.description.ee), "dock_pose": exp.constraint.oM_dock.homogeneous,
        "gravity": np.array(exp.scenario.gravity, dtype=float), "model_urdf": np.array(arm.urdf),
        "phi": diag["phi"], "dock_wrench": diag["wrench"],
        "sigma_min_A_theta": diag["sigma_min_A_theta"],
        "sigma_min_A_psi": diag["sigma_min_A_psi"], "kinetic_energy": diag["kinetic_energy"],
        "constrained_directions": np.array(exp.constraint.rows),
        "locked_joints": np.array(list(arm.locked_q)),
        "locked_values": np.array(list(arm.locked_q.values()), dtype=float),
        "arm_description": np.array(to_json(arm.description)),
        "active_joints": np.array(arm.description.active),
        "passive_units": np.array([arm.description.unit(n) for n in arm.passive_names]),
        "obstacles": np.array(json.dumps(to_dicts(exp.scenario.obstacles))),
    }
    if "closure_residual" in diag:  # closures besides the dock: their stacked rows after its
        c = exp.constraint
        arrays.update({"closure_rows": np.array(c.labels()[len(c.rows):]),
                       "closure_residual": diag["closure_residual"][:, len(c.rows):],
                       "closure_wrench": diag["closure_wrench"]})
    if "clearance" in diag:
        from ..arm.collision import clearance_arrays

        arrays.update(clearance_arrays(diag["clearance"], exp.clearance))
    if "psi_hat" in diag:
        arrays["psi_hat"] = diag["psi_hat"]
        arrays["psi_target"] = exp.psi_target
    if "psi_setpoint" in diag:
        arrays["psi_setpoint"] = diag["psi_setpoint"]  # psi_d(t) of the setpoint path
    sensed = traj.extra.get("per_sample", {}).get("theta_sensed")
    if sensed is not None and system.digital.sensors is not None:
        arrays["theta_sensed"] = sensed  # what the digital controller read [rad or m]
    if system.friction is not None:  # the joints' friction force f(q') [N, N m]
        arrays["friction_force"] = system.friction.forces(arrays["v"])
    return arrays


def hermite_peak(t: np.ndarray, y: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """max |y| per column over [t[0], t[-1]] of the piecewise cubic Hermite interpolant of the
    samples y (n, k) with their slopes dy (n, k): a peak between samples is found to O(h^4),
    where the samples alone miss it by O(h^2) (the speeds: v with q'' from Eq. 9)."""
    y, dy = np.asarray(y, float), np.asarray(dy, float)
    peak = np.abs(y).max(axis=0)
    if len(t) < 2:
        return peak
    h = np.diff(t)[:, None]
    y0, y1, m0, m1 = y[:-1], y[1:], h * dy[:-1], h * dy[1:]
    # p(s) = y0 + m0 s + c2 s^2 + c3 s^3 on s in [0, 1]; p'(s) = m0 + 2 c2 s + 3 c3 s^2
    c2, c3 = 3.0 * (y1 - y0) - 2.0 * m0 - m1, 2.0 * (y0 - y1) + m0 + m1
    a, b = 3.0 * c3, 2.0 * c2
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(b * b - 4.0 * a * m0, 0.0))
        linear = np.abs(a) <= 1e-14 * (np.abs(b) + np.abs(m0) + 1e-300)
        for s in (np.where(linear, -m0 / b, (-b + root) / (2.0 * a)),
                  np.where(linear, np.nan, (-b - root) / (2.0 * a))):
            inside = (s > 0.0) & (s < 1.0) & (b * b - 4.0 * a * m0 >= 0.0)
            value = np.abs(y0 + s * (m0 + s * (c2 + s * c3)))
            peak = np.maximum(peak, np.where(inside, value, -np.inf).max(axis=0))
    return peak


def reached_at_rest(t: np.ndarray, psi: np.ndarray, psi_rate: np.ndarray,
                    psi_d: np.ndarray, tol: float | None = None) -> float | None:
    """The first sample time [s] from which every coordinate stays within ``tol`` of its target
    and its rate within ``tol`` [m, rad; m/s, rad/s] (default :data:`REACHED_TOL`) to the end;
    None if not at the last sample."""
    tol = REACHED_TOL if tol is None else tol
    outside = (np.abs(psi - psi_d) > tol).any(axis=1) | (np.abs(psi_rate) > tol).any(axis=1)
    if not outside.any():
        return float(t[0])
    last = int(np.nonzero(outside)[0][-1])
    return None if last == len(t) - 1 else float(t[last + 1])


def settling_time(t: np.ndarray, psi: np.ndarray, psi0: np.ndarray,
                  psi_d: np.ndarray) -> float | None:
    """The first time [s] after which every coordinate stays inside its band (1 % of its step,
    or 0.01 for still coordinates); 0 if always inside, None if outside at the last sample."""
    step = np.abs(psi_d - psi0)
    band = np.where(step > 0, SETTLE_FRACTION * step, SETTLE_STILL)
    outside = np.any(np.abs(psi - psi_d) > band, axis=1)
    if not outside.any():
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    return None if last == len(t) - 1 else float(t[last + 1])


def _tolerances(settings) -> dict[str, float | None]:
    """rtol, atol, max_step [s] in effect; null where there is none (RK4) or no limit (inf), so
    that summary.json stays strict JSON."""
    out = {}
    for key in ("rtol", "atol", "max_step"):
        value = settings.resolved(key)
        out[key if key != "max_step" else "max_step_s"] = value if math.isfinite(value) else None
    return out


def as_flown(exp: Experiment) -> dict:
    """What of the controller as flown the run has (empty: the paper's continuous controller,
    ideal sensors and motors, frictionless joints): the rate [Hz], the delay, the sensors, the
    torque noise [N m] and the nonzero friction coefficients by joint [N s/m, N m s/rad; N, N m]."""
    system, sc = exp.system, exp.scenario
    out: dict[str, Any] = {}
    if system.digital is not None:
        d = system.digital
        out.update({"control_rate_hz": d.rate, "delay": d.delay, "seed": d.seed})
        if sc.sensors is not None:
            out["sensors"] = {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
                              for k, v in sc.sensors.items()}
        if sc.torque_noise:
            out["torque_noise_Nm"] = dict(sc.torque_noise)
    if system.friction is not None:
        f, names = system.friction, exp.arm.joint_names
        out["friction"] = {
            "viscous": {names[i]: float(b) for i, b in enumerate(f.viscous) if b},
            "coulomb": {names[i]: float(c) for i, c in enumerate(f.coulomb) if c},
            "velocity_scale": f.velocity_scale}
    return out


def summarize(exp: Experiment, traj: Trajectory, diag: dict) -> dict[str, Any]:
    """The figures a run reports (SI units), for summary.json and the printed table."""
    sc, arm = exp.scenario, exp.arm
    t, v = traj.t, traj.x[:, exp.system.nq:exp.system.nq + exp.system.nv]
    qdd = diag["qdd"]
    out: dict[str, Any] = {
        "scenario": sc.name, "description": sc.description, "mode": sc.mode,
        "source": sc.source, "partial": traj.partial, "message": traj.message,
        "duration_s": float(t[-1]), "samples": len(t),
        # a digital controller's plant is stepped by RK4 between its instants, whatever [sim]
        "integrator": sc.integrator if exp.system.digital is None else "rk4",
        "dt_s": sc.dt,
        **(_tolerances(exp.settings) if exp.system.digital is None  # fixed-step RK4: none
           else {"rtol": None, "atol": None, "max_step_s": None}),
        "steps": traj.steps, "rejected_steps": traj.rejected,
        "rhs_evaluations": traj.evaluations, "wall_s": traj.wall_s,
        "realtime_factor": float(t[-1] / traj.wall_s) if traj.wall_s > 0 else None,
        "unlocked": list(sc.unlock), "constrained_directions": list(sc.directions),
        "max_phi": float(diag["phi_norm"].max()),
        **({"closures": [c["name"] for c in sc.closures],
            "peak_closure_force": float(np.abs(diag["closure_wrench"]).max())}
           if "closure_wrench" in diag else {}),
        "min_sigma_A_theta": float(diag["sigma_min_A_theta"].min()),
        "min_sigma_A_psi": float(diag["sigma_min_A_psi"].min()),
        "limit_excursions": limit_excursions(exp, traj),
        "end_stop": traj.extra.get("end_stop"),
        "step_size_limit": traj.extra.get("step_size"),
        **({"control_rate_limit": traj.extra["control_rate"]}
           if "control_rate" in traj.extra else {}),
        **({"as_flown": flown} if (flown := as_flown(exp)) else {}),
    }
    if "clearance" in diag:
        from ..arm.collision import clearance_summary

        out["clearance"] = clearance_summary(t, diag["clearance"], exp.clearance)
    K = diag["kinetic_energy"]
    if sc.mode == "free":
        out.update({"K0_J": float(K[0]), "std_K_J": float(K.std()),
                    "std_K_over_K0": float(K.std() / K[0]),
                    "max_abs_K_minus_K0_J": float(np.abs(K - K[0]).max())})
    else:
        names = arm.passive_names
        psi, psi_hat, psi_d = diag["psi"], diag["psi_hat"], exp.psi_target
        err = psi[-1] - psi_d
        est = np.linalg.norm(psi_hat - psi, axis=1)
        below = np.nonzero(est < 1e-6)[0]
        tau_act = held_peaks(traj, np.abs(diag["tau"][:, arm.active]))
        out.update({
            "targets": dict(zip(names, psi_d.tolist())),
            "final_psi": dict(zip(names, psi[-1].tolist())),
            "final_error": dict(zip(names, err.tolist())),
            "max_abs_final_error": float(np.abs(err).max()),
            "settling_time_s": settling_time(t, psi, psi[0], psi_d),
            "path": None if "psi_setpoint" not in diag else {
                "duration_s": exp.system.law.path.duration,
                "max_abs_tracking_error": float(np.abs(psi - diag["psi_setpoint"]).max()),
                "reached_at_rest_s": reached_at_rest(t, psi, v[:, arm.passive], psi_d),
                **({"timed": True} if exp.system.feedforward is not None else {})},
            "peak_torque_Nm": float(tau_act.max()),
            "peak_torque_joint": arm.joint_names[arm.active[int(tau_act.max(axis=0).argmax())]],
            "max_abs_passive_torque": float(np.abs(diag["tau"][:, arm.passive]).max()),
            # between samples too: a 20 ms grid cuts a 0.1 s transient's peak by 0.4 %
            "peak_active_speed_rad_s": float(hermite_peak(t, v[:, arm.active],
                                                          qdd[:, arm.active]).max()),
            "peak_passive_speed": dict(zip(names, hermite_peak(t, v[:, arm.passive],
                                                               qdd[:, arm.passive]).tolist())),
            "peak_dock_force_N": float(np.linalg.norm(diag["wrench"][:, :3], axis=1).max()),
            "peak_dock_moment_Nm": float(np.linalg.norm(diag["wrench"][:, 3:], axis=1).max()),
            "saturation": saturation(exp, t, tau_act),
            "estimator": {
                "initial_error": float(est[0]), "final_error": float(est[-1]),
                "time_below_1e-6_s": float(t[below[0]]) if len(below) else None,
                "decay_rate_1_s": _decay_rate(t, est),
            },
        })
    out["versions"] = package_versions()
    return out


def held_peaks(traj: Trajectory, sampled: np.ndarray) -> np.ndarray:
    """Each motor's |torque| (N, n_a) [N m] per sample for the peak and the saturation: a
    digital controller's largest hold since the previous sample (``tau_peak`` of its run,
    :func:`reconfsim.chain.stepping._digital_samples`), else the ``sampled`` torques."""
    peak = traj.extra.get("per_sample", {}).get("tau_peak")
    return sampled if peak is None else peak[:len(traj.t)]


def saturation(exp: Experiment, t: np.ndarray, tau_active: np.ndarray) -> dict[str, Any]:
    """Whether the motor torque limits (URDF ``effort``, scenario ``control.saturate``) were
    reached: when first and last [s], on which joints, and the limits [N m]; ``tau_active``
    (N, n_a): the motors' |torque| per sample (:func:`held_peaks`)."""
    law, arm = exp.system.law, exp.arm
    if law is None or law.effort is None:
        return {"enabled": False, "active": False}
    tau = np.zeros((len(t), arm.model.nv))
    tau[:, arm.active] = tau_active
    return motor_saturation(arm, t, tau, np.asarray(law.effort, dtype=float))[0]


def limit_excursions(exp: Experiment, traj: Trajectory) -> dict[str, float]:
    """How far [m or rad] each joint went beyond its URDF range, for those that did. The active
    joints have no end stops (the paper models none), so a run can pass their +-2 pi: say so; a
    passive joint stops the run at its range (the sample past it is the last one kept)."""
    model = exp.arm.model
    q = traj.x[:, :model.nq]
    over = np.maximum(q - model.upperPositionLimit, model.lowerPositionLimit - q).max(axis=0)
    return {name: float(d) for name, d in zip(exp.arm.joint_names, over) if d > 0}


def _decay_rate(t: np.ndarray, e: np.ndarray) -> float | None:
    """Exponential decay rate [1/s] of |psi_hat - psi|, fitted from when it first falls below
    1e-2 until it first falls below 1e-6 (or the run ends): later it sits on the integrator's
    error floor (about 1e-8 for Radau at rtol 1e-5, 1e-12 for RK4 at 5 ms), not the estimator's."""
    if e[0] == 0:
        return None
    start = np.flatnonzero(e < 1e-2)
    stop = np.flatnonzero(e < 1e-6)
    end = stop[0] if len(stop) else len(e) - 1
    if not len(start) or end - start[0] < 3:
        return None
    window = slice(start[0], end + 1)
    return float(-np.polyfit(t[window], np.log(e[window]), 1)[0])


def as_flown_text(f: dict) -> str:
    """One line of what the run has of the controller as flown."""
    parts = []
    if "control_rate_hz" in f:
        parts.append(f"digital {f['control_rate_hz']:g} Hz" + (" + 1 period delay"
                                                            if f["delay"] else ""))
    if "sensors" in f:
        s = f["sensors"]
        counts = sorted(set(s["resolution"].values()))
        noise = max(s["noise"].values())
        parts.append("encoders " + ("exact" if counts == [0.0] else
                                    "/".join(f"{c:g}" for c in counts) + " counts")
                     + (f", noise {noise:g}" if noise else "") + f", rate by {s['rate']}")
    if "torque_noise_Nm" in f:
        parts.append(f"torque noise {max(f['torque_noise_Nm'].values()):g} N m")
    if "friction" in f:
        fr = f["friction"]
        parts.append("friction " + ", ".join(
            [f"{j} {b:g} visc" for j, b in fr["viscous"].items()]
            + [f"{j} {c:g} Coulomb" for j, c in fr["coulomb"].items()]))
    if "seed" in f and ("sensors" in f or "torque_noise_Nm" in f):
        parts.append(f"seed {f['seed']}")
    return "; ".join(parts)


def format_summary(s: dict[str, Any]) -> str:
    """A short plain-text table of a summary."""
    rows = [("scenario", s["scenario"]), ("simulated", f"{s['duration_s']:g} s, "
            f"{s['samples']} samples, {s['integrator']}"),
            ("wall time", f"{s['wall_s']:.2f} s ({s['realtime_factor'] or 0:.3g}x real time), "
             f"{s['steps']} steps, {s['rhs_evaluations']} evaluations"),
            ("max |Phi|", f"{s['max_phi']:.2e}")]
    if s["mode"] == "free":
        rows += [("K0", f"{s['K0_J']:.4g} J"), ("std K", f"{s['std_K_J']:.3e} J "
                 f"(std K / K0 = {s['std_K_over_K0']:.2e})"),
                 ("max |K - K0|", f"{s['max_abs_K_minus_K0_J']:.3e} J")]
    else:
        errs = ", ".join(f"{k} {v:+.1e}" for k, v in s["final_error"].items())
        est = s["estimator"]
        settle = s["settling_time_s"]
        rows += [("final error", errs),
                 ("settling (1 %)", "not settled" if settle is None else f"{settle:.2f} s"),
                 ("peak torque", f"{s['peak_torque_Nm']:.2f} N m ({s['peak_torque_joint']}); "
                  f"passive {s['max_abs_passive_torque']:g}"),
                 ("saturation", saturation_text(s["saturation"])),
                 ("peak speed", f"{s['peak_active_speed_rad_s']:.3f} rad/s (active)"),
                 *([("path", f"{s['path']['duration_s']:.3f} s"
                    + (" (timed, with feedforward)" if s["path"].get("timed") else "")
                    + f", max |psi - psi_d(t)| {s['path']['max_abs_tracking_error']:.2e}; "
                    + ("target not reached at rest" if s["path"]["reached_at_rest_s"] is None
                       else f"at the target at rest from {s['path']['reached_at_rest_s']:.3f} s")
                    + f" (|psi - psi_T| <= {REACHED_TOL:g}, |psi'| <= {REACHED_TOL:g})")]
                   if s.get("path") else []),
                 ("estimator |e|", f"{est['initial_error']:.2e} -> {est['final_error']:.2e}"),
                 ("min sigma", f"A_theta {s['min_sigma_A_theta']:.3f}, "
                  f"A_psi {s['min_sigma_A_psi']:.3f}")]
    if s.get("as_flown"):
        rows.append(("as flown", as_flown_text(s["as_flown"])))
    if s.get("limit_excursions"):
        rows.append(("JOINT LIMITS", "passed (active joints have no end stops): " + ", ".join(
            f"{k} by {v:.3g}" for k, v in s["limit_excursions"].items())))
    rows += clearance_rows(s.get("clearance"))
    if s["partial"]:
        rows.append(("PARTIAL", s["message"]))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)
