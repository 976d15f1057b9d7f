"""From a validated scenario to a ready system, and from a trajectory to its diagnostics.

``prepare`` does every check that needs the model (joint ranges, the initial singularity test)
before anything is written; ``diagnose`` recomputes per-sample quantities (tau, Phi, the docking
wrench, sigma_min, K) from the saved state, outside the integration loop. The run itself (simulate,
diagnose, summarize, write) is orchestrated in :mod:`reconfsim.pipeline`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import checkpoints
from .constraint import DockConstraint, singular_values, singular_values_batch
from .errors import ReconfsimError
from .estimator import estimator_gain
from .model import Arm, load_arm
from .scenarios import Scenario
from .simulate import SINGULAR_SIGMA, ClosedLoop, ControlLaw, IntegratorSettings, Trajectory


@dataclass
class Experiment:
    """A scenario made concrete: the arm, the dock, the closed loop and x0."""

    scenario: Scenario
    arm: Arm
    constraint: DockConstraint
    system: ClosedLoop
    x0: np.ndarray
    settings: IntegratorSettings

    @property
    def psi_target(self) -> np.ndarray:
        """psi_d in psi order [m, rad] (empty in free mode)."""
        if self.system.law is None:
            return np.zeros(0)
        return self.system.law.psi_d


def _in_range(src: str, key: str, value: float, lo: float, hi: float, unit: str) -> None:
    if not lo <= value <= hi:
        raise ReconfsimError.at(src, key, f"{value:g} {unit} is outside the joint range "
                                f"[{lo:g}, {hi:g}] {unit}")


def prepare(sc: Scenario) -> Experiment:
    """Build the model and the closed loop; check ranges and the initial configuration."""
    src = sc.source
    locked = {n: v for n, v in sc.psi0.items() if n not in sc.unlocked_names}
    arm = load_arm(sc.model_args, sc.unlock, locked_psi=locked, gravity=sc.gravity)
    model = arm.model
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for i, (j, th) in enumerate(zip(arm.active, sc.theta0)):
        _in_range(src, f"initial.theta[{i}]", th, lo[j], hi[j], "rad")
    full_limits = _passive_limits(arm)
    for name, value in sc.psi0.items():
        unit = "m" if name.startswith("L") else "rad"
        _in_range(src, f"initial.psi.{name}", value, *full_limits[name], unit)
    for name, value in sc.target.items():
        unit = "m" if name.startswith("L") else "rad"
        _in_range(src, f"target.psi.{name}", value, *full_limits[name], unit)
        est = sc.psi0[name] + sc.initial_error.get(name, 0.0)
        _in_range(src, f"estimator.initial_error.{name}", est, *full_limits[name], unit)

    q0 = arm.q_from(sc.theta0, [sc.psi0[n] for n in arm.passive_names])
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    # The dock pose is the EE pose at the initial configuration: Phi(q0) = 0 by construction.
    constraint = DockConstraint(arm, data.oMf[arm.ee_frame], sc.directions)
    A0 = constraint.velocity_jacobian(q0)
    s_theta, s_psi = singular_values(A0, arm)
    if min(s_theta, s_psi) < 10 * SINGULAR_SIGMA or np.linalg.matrix_rank(A0) < constraint.r:
        raise ReconfsimError.at(src, "initial", f"at or near a singular configuration: "
                                f"sigma_min(A_theta) = {s_theta:.2e}, sigma_min(A_psi) = "
                                f"{s_psi:.2e}; both must be >= {10 * SINGULAR_SIGMA:g}")

    if sc.mode == "free":
        system = ClosedLoop(arm, constraint)
        v0 = _free_initial_velocity(sc, arm, constraint, system, q0)
        x0 = np.concatenate((q0, v0))
    else:
        names = arm.passive_names
        law = ControlLaw(
            psi_d=np.array([sc.target[n] for n in names]),
            kp=np.array([sc.kp[n] for n in names]), kd=np.array([sc.kd[n] for n in names]),
            K_omega=estimator_gain(sc.estimator_gain, constraint.r),
            printed_sign=sc.printed_sign)
        system = ClosedLoop(arm, constraint, law)
        psi_hat0 = np.array([sc.psi0[n] + sc.initial_error[n] for n in names])
        x0 = np.concatenate((q0, np.zeros(model.nv), psi_hat0))
    settings = IntegratorSettings(method=sc.integrator, dt=sc.dt, rtol=sc.rtol, atol=sc.atol,
                                  max_step=sc.max_step,
                                  drift_compensation=sc.drift_compensation)
    return Experiment(sc, arm, constraint, system, x0, settings)


def _passive_limits(arm: Arm) -> dict[str, tuple[float, float]]:
    """Joint ranges of all four passive coordinates, read from the full (unlocked) model."""
    from .model import CYLINDERS

    full = pin.buildModelFromXML(arm.urdf)
    out = {}
    for pairs in CYLINDERS.values():
        for name, joint in pairs:
            idx = full.joints[full.getJointId(joint)].idx_q
            out[name] = (float(full.lowerPositionLimit[idx]), float(full.upperPositionLimit[idx]))
    return out


def _free_initial_velocity(sc: Scenario, arm: Arm, constraint: DockConstraint,
                           system: ClosedLoop, q0: np.ndarray) -> np.ndarray:
    """q'(0) in null(A) with psi'(0) along ``psi_rate``, scaled so K(0) = ``kinetic_energy``."""
    A = constraint.velocity_jacobian(q0)
    direction = np.array([sc.psi_rate[n] for n in arm.passive_names])
    v = np.zeros(arm.model.nv)
    v[arm.passive] = direction
    # theta' closes the chain: A_theta theta' = -A_psi psi' (minimum norm when r < 6)
    v[arm.active] = -np.linalg.lstsq(A[:, arm.active], A[:, arm.passive] @ direction,
                                     rcond=None)[0]
    v -= A.T @ np.linalg.solve(A @ A.T, A @ v)  # exactly in null(A)
    K = system.dynamics.kinetic_energy(q0, v)
    if not (math.isfinite(K) and K > 0):
        raise ReconfsimError.at(sc.source, "free.psi_rate", f"gives no motion of the closed "
                                f"chain (K = {K:g} J for this direction); choose another")
    return v * math.sqrt(sc.kinetic_energy / K)


# Samples per batched SVD in diagnose: large enough to amortize the call, small in memory.
SVD_CHUNK = 4096
# How often (in samples) diagnose passes its checkpoint (the test hook of reconfsim.checkpoints).
CHECKPOINT_EVERY = 256


def diagnose(exp: Experiment, traj: Trajectory) -> dict[str, np.ndarray]:
    """Per-sample tau, Phi (all 6 directions), docking wrench, sigma_min, K and psi, psi_hat.

    One closed-chain evaluation per sample (``computeAllTerms``) supplies the wrench, the EE
    Jacobian, the EE pose and M for K = 1/2 q'^T M q' (20); the singular values of the stacked
    Jacobian blocks are taken in one batched call.

    Stops early, never raising, on Ctrl-C or at the first sample whose diagnostics fail or are
    not finite (a state that is finite but no longer physical, e.g. after a gain of 1e308): the
    per-sample arrays are then NaN from that sample on, ``out["diagnosed"]`` is the number of
    samples diagnosed and ``out["stop"]`` is ``("interrupted" | "failed", message)``.
    """
    system, arm, c = exp.system, exp.arm, exp.constraint
    model, dyn = arm.model, system.dynamics
    n = len(traj.t)
    nq, nv, rows = system.nq, system.nv, c.rows
    tau = np.full((n, nv), np.nan)
    phi = np.full((n, 6), np.nan)
    wrench = np.full((n, 6), np.nan)
    A = np.zeros((min(n, SVD_CHUNK), c.r, nv))  # Jacobians of one chunk of samples
    sigma = np.full((n, 2), np.nan)
    energy = np.full(n, np.nan)
    done, stop = 0, None
    try:
        for i, x in enumerate(traj.x):
            if i % CHECKPOINT_EVERY == 0:
                checkpoints.reached("diagnose")
            q, v = x[:nq], x[nq:nq + nv]
            tau[i] = system.control(x)[0] if system.law is not None else 0.0
            _, lam = dyn.evaluate(q, v, tau[i])  # leaves M, the joint Jacobians, oMi at (q, v)
            wrench[i] = 0.0
            wrench[i, rows] = lam
            A[i % SVD_CHUNK] = pin.getFrameJacobian(model, dyn.data, c.frame, pin.LOCAL)[rows]
            oM_ee = pin.updateFramePlacement(model, dyn.data, c.frame)
            phi[i] = pin.log6(c.dockM_o * oM_ee).vector
            energy[i] = 0.5 * v @ dyn.data.M @ v
            done = i + 1
            if i % SVD_CHUNK == SVD_CHUNK - 1 or i == n - 1:
                first = i - i % SVD_CHUNK
                sigma[first:i + 1] = singular_values_batch(A[:i + 1 - first], arm)
    except KeyboardInterrupt:
        stop = ("interrupted", f"interrupted while diagnosing, at t = {traj.t[done - 1]:g} s"
                if done else "interrupted while diagnosing, before the first sample")
    except (np.linalg.LinAlgError, ReconfsimError, ArithmeticError, ValueError) as exc:
        stop = ("failed", f"diagnostics failed at t = {traj.t[min(done, n - 1)]:g} s ({exc})")
    if stop is not None and done % SVD_CHUNK and np.isnan(sigma[done - 1, 0]):
        first = (done - 1) - (done - 1) % SVD_CHUNK  # the chunk the loop left unfinished
        try:
            sigma[first:done] = singular_values_batch(A[:done - first], arm)
        except np.linalg.LinAlgError:
            pass  # left NaN: the finiteness scan below ends the run there
    # a finite state can still give non-finite diagnostics (K = inf at q' = 1e200): stop there
    bad = ~(np.isfinite(tau[:done]).all(1) & np.isfinite(phi[:done]).all(1)
            & np.isfinite(wrench[:done]).all(1) & np.isfinite(sigma[:done]).all(1)
            & np.isfinite(energy[:done]))
    if bad.any():
        done = int(bad.argmax())
        stop = ("failed", f"the state is no longer physical at t = {traj.t[done]:g} s "
                "(non-finite torque, wrench, residual or energy)")
        for arr in (tau, phi, wrench, sigma, energy):
            arr[done:] = np.nan
    q = traj.x[:, :nq]
    out = {"tau": tau, "phi": phi, "wrench": wrench, "sigma_min_A_theta": sigma[:, 0],
           "sigma_min_A_psi": sigma[:, 1], "kinetic_energy": energy, "psi": q[:, arm.passive]}
    if system.law is not None:
        out["psi_hat"] = traj.x[:, nq + nv:]
    out["phi_norm"] = np.linalg.norm(phi[:, rows], axis=1)
    out["diagnosed"] = done
    if stop is not None:
        out["stop"] = stop
    return out
