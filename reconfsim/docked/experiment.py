"""From a validated scenario to a ready system, and from a trajectory to its diagnostics.

``prepare`` does every check that needs the model (joint ranges, the initial singularity test)
before anything is written; ``diagnose`` recomputes per-sample quantities (tau, Phi, the docking
wrench, sigma_min, K) from the saved state, outside the integration loop. The run itself (simulate,
diagnose, summarize, write) is orchestrated in :mod:`reconfsim.runs.pipeline`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
from numba import njit

from ..arm.closed_loop import ClosedLoop, ControlLaw
from ..arm.description import PRISMATIC
from ..arm.digital import DigitalControl, Sensors
from ..arm.friction import JointFriction
from ..arm.collision import Clearance, along_or_stop
from ..arm.dock import DockConstraint, sigma_min, singular_values
from ..arm.estimator import estimator_gain
from ..arm.model import Arm, load_arm
from ..arm.rates import compensated_force, control_rates, estimate_rows
from ..chain.rows import stack_motion, stack_residual
from ..chain.closures import Closure, check_closure
from ..chain.projection import closed_chain_acceleration
from ..chain.stability import check_initial_step
from ..chain.stepping import SINGULAR_SIGMA, IntegratorSettings, Trajectory
from ..core import checkpoints
from ..core.errors import ReconfsimError
from ..scenarios.arm import Scenario


@dataclass
class Experiment:
    """A scenario made concrete: the arm, the dock, the closed loop and x0."""

    scenario: Scenario
    arm: Arm
    constraint: DockConstraint
    system: ClosedLoop
    x0: np.ndarray
    settings: IntegratorSettings
    clearance: Clearance | None = None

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


def prepare(sc: Scenario, check_rate: bool = True) -> Experiment:
    """Build the model and the closed loop; check ranges and the initial configuration.

    Args:
        check_rate: check a digital controller's sampled loop (at the start, refused as input;
            along the run, a stop); False to watch an unstable rate diverge.
    """
    src = sc.source
    locked = {n: v for n, v in sc.psi0.items() if n not in sc.unlocked_names}
    arm = load_arm(sc.model_args, sc.unlock, locked_psi=locked, gravity=sc.gravity,
                   urdf=sc.arm_urdf, description=sc.arm, obstacles=sc.obstacles)
    unit = sc.arm.unit
    model = arm.model
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for i, (j, th) in enumerate(zip(arm.active, sc.theta0)):
        _in_range(src, f"initial.theta[{i}]", th, lo[j], hi[j], "rad")
    full_limits = _passive_limits(arm)
    for name, value in sc.psi0.items():
        _in_range(src, f"initial.psi.{name}", value, *full_limits[name], unit(name))
    for name, value in sc.target.items():
        _in_range(src, f"target.psi.{name}", value, *full_limits[name], unit(name))
        est = sc.psi0[name] + sc.initial_error.get(name, 0.0)
        _in_range(src, f"estimator.initial_error.{name}", est, *full_limits[name], unit(name))
    for i, point in enumerate(sc.waypoints):
        for name, value in point.items():
            _in_range(src, f"target.waypoints[{i}].{name}", value, *full_limits[name],
                      unit(name))

    q0 = arm.q_from(sc.theta0, [sc.psi0[n] for n in arm.passive_names])
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    # The dock pose is the EE pose at the initial configuration, and every further closure holds
    # its frame where it is there: Phi(q0) = 0 by construction.
    constraint = DockConstraint(arm, data.oMf[arm.ee_frame], sc.directions,
                                _closures_at(sc, model, data), src)
    A0 = constraint.velocity_jacobian(q0)
    rank = np.linalg.matrix_rank(A0)
    if len(constraint.closures) > 1 and rank < constraint.r:
        raise ReconfsimError.at(src, "closure", f"the dock's and the closures' {constraint.r} "
                                f"rows have rank {rank} at the initial configuration: a closure "
                                "repeats what the others hold; drop it or some of its directions")
    s_theta, s_psi = singular_values(A0, arm)
    if sc.mode == "free":  # no estimator, no controller: only the dock's rows must be regular
        s_theta = s_psi = float(np.linalg.svd(A0, compute_uv=False).min())
    if min(s_theta, s_psi) < 10 * SINGULAR_SIGMA or rank < constraint.r:
        raise ReconfsimError.at(src, "initial", f"at or near a singular configuration: "
                                f"sigma_min(A_theta) = {s_theta:.2e}, sigma_min(A_psi) = "
                                f"{s_psi:.2e}; both must be >= {10 * SINGULAR_SIGMA:g}")

    friction = joint_friction(sc, arm)
    if sc.mode == "free":
        system = ClosedLoop(arm, constraint, friction=friction)
        v0 = _free_initial_velocity(sc, arm, constraint, system, q0)
        x0 = np.concatenate((q0, v0))
    else:
        names = arm.passive_names
        path = None
        if sc.speed_limit:  # a quintic setpoint from psi0 through the waypoints to the target
            from ..arm.setpoint import QuinticPath

            points = [sc.psi0] + list(sc.waypoints) + [sc.target]
            path = QuinticPath.through(np.array([[p[n] for n in names] for p in points]),
                                       np.array([sc.speed_limit[n] for n in names]))
        feedforward = None
        if sc.timed_path is not None:  # psi_d(t) and the motors' feedforward along it
            if constraint.r != len(arm.active):
                raise ReconfsimError.at(src, "timed_path", f"needs a dock and closures "
                                        f"holding {len(arm.active)} directions (A_theta "
                                        f"square: the feedforward's force), got r = "
                                        f"{constraint.r}")
            path = timed_path(sc, arm)
            feedforward = path.feedforward
        law = ControlLaw(
            psi_d=np.array([sc.target[n] for n in names]),
            kp=np.array([sc.kp[n] for n in names]), kd=np.array([sc.kd[n] for n in names]),
            K_omega=estimator_gain(sc.estimator_gain, constraint.r),
            printed_sign=sc.printed_sign, path=path, self_motion_damping=sc.self_motion_damping,
            effort=model.effortLimit[arm.active].copy() if sc.saturate else None,
            feedforward=feedforward)
        system = ClosedLoop(arm, constraint, law, friction, digital_control(sc, arm))
        psi_hat0 = np.array([sc.psi0[n] + sc.initial_error[n] for n in names])
        x0 = np.concatenate((q0, np.zeros(model.nv), psi_hat0))
    settings = IntegratorSettings(method=sc.integrator, dt=sc.dt, rtol=sc.rtol, atol=sc.atol,
                                  max_step=sc.max_step,
                                  drift_compensation=sc.drift_compensation)
    if sc.integrator == "rk4" and sc.control_rate is None:
        # a step unstable from the start is bad input, not a run
        check_initial_step(src, system, x0, sc.dt)
    system.check_control_rate = check_rate
    if system.digital is not None and check_rate:
        from ..arm.sampled_loop import check_initial_rate

        check_initial_rate(src, system, x0)
    clearance = Clearance(arm)
    if sc.on_collision == "stop":
        system.monitor = clearance.monitor
    return Experiment(sc, arm, constraint, system, x0, settings, clearance)


def timed_path(sc: Scenario, arm: Arm):
    """The scenario's ``[timed_path]`` as a :class:`reconfsim.arm.setpoint.TimedPath`, its
    feedforward checked against the motors' effort (URDF; refused beyond it: the law would clip
    it and leave the path)."""
    from ..arm.setpoint import TimedPath

    tp, names, motors = sc.timed_path, arm.passive_names, arm.description.active
    effort = arm.model.effortLimit[arm.active]
    for key in ("torque_start", "torque_end"):
        for j, motor in enumerate(motors):
            values = np.abs(np.array(tp[key][motor]))
            i = int(values.argmax())
            if values[i] > effort[j] * (1.0 + 1e-9):
                raise ReconfsimError.at(sc.source, f"timed_path.{key}.{motor}[{i}]",
                                        f"{values[i]:g} N m exceeds the motor's effort "
                                        f"{effort[j]:g} N m; allowed: |torque| <= {effort[j]:g}")
    column = lambda key, keys: np.array([tp[key][k] for k in keys], float).T  # noqa: E731
    return TimedPath(np.array(tp["t"], float), column("psi", names), column("rate", names),
                     column("torque_start", motors), column("torque_end", motors),
                     column("force_start", names), column("force_end", names))


def joint_friction(sc: Scenario, arm: Arm) -> JointFriction:
    """The plant's friction: the URDF's ``<dynamics damping friction>`` of each joint, the
    scenario's ``[friction]`` (passive labels) and ``[actuators]`` (motors) over it."""
    out = JointFriction.of_model(arm.model, sc.friction["velocity_scale"])
    index = {**dict(zip(arm.passive_names, arm.passive)),
             **dict(zip(arm.description.active, arm.active))}
    for key, values in (("viscous", out.viscous), ("coulomb", out.coulomb)):
        for name, value in sc.friction[key].items():
            values[index[name]] = value
    return out


def digital_control(sc: Scenario, arm: Arm) -> DigitalControl | None:
    """The scenario's digital controller, sensors and torque noise; None: continuous."""
    if sc.control_rate is None:
        return None
    motors = arm.description.active
    sensors = None
    if sc.sensors is not None:
        prismatic = [arm.model.joints[arm.model.getJointId(j)].shortname() in PRISMATIC
                     for j in motors]
        counts = np.array([sc.sensors["resolution"][j] for j in motors])
        per_count = np.where(prismatic, 1.0, 2.0 * math.pi)  # a metre or a revolution
        quantum = np.divide(per_count, counts, out=np.zeros(len(motors)), where=counts > 0)
        sensors = Sensors(quantum=quantum, noise=np.array([sc.sensors["noise"][j]
                                                           for j in motors]),
                          rate=sc.sensors["rate"], bandwidth=sc.sensors["bandwidth"])
    noise = np.array([sc.torque_noise.get(j, 0.0) for j in motors])
    noise = noise if np.any(noise) else None  # no draw at all: the sensors' stream unchanged
    return DigitalControl(rate=sc.control_rate, delay=sc.control_delay, sensors=sensors,
                          torque_noise=noise, seed=sc.seed)


def _closures_at(sc: Scenario, model: pin.Model, data: pin.Data) -> list[Closure]:
    """The scenario's [[closure]] tables as closures held where they are in ``data`` (at q0):
    to the world at the frame's pose, or to frame ``to`` at their relative pose."""
    out = []
    for i, spec in enumerate(sc.closures):
        c = Closure(spec["frame"], spec["to"], spec["kind"], spec["directions"],
                    name=spec["name"])
        check_closure(c, model, sc.source, f"closure[{i}]")  # the frames exist, and so on
        oM_a = data.oMf[model.getFrameId(c.frame)]
        placement = oM_a if c.to is None else data.oMf[model.getFrameId(c.to)].actInv(oM_a)
        out.append(replace(c, placement=pin.SE3(placement)))
    return out


def _passive_limits(arm: Arm) -> dict[str, tuple[float, float]]:
    """Joint ranges of every passive joint by psi label, read from the full (unlocked) model."""
    full = pin.buildModelFromXML(arm.urdf)
    out = {}
    for pairs in arm.description.locks.values():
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


# Samples per chunk in diagnose: Pinocchio's terms of a chunk are gathered, then one compiled
# kernel runs over it; large enough to amortize the calls, small in memory (the terms take
# ~2 kB per sample: 8 MB per chunk).
CHUNK = 4096
# What a non-physical state makes the diagnostics raise (a factorization or an SVD of non-finite
# numbers): the run is cut there, it is not an internal error.
NUMERIC = (np.linalg.LinAlgError, ReconfsimError, ArithmeticError, ValueError)
# How often (in samples) diagnose passes its checkpoint (reconfsim.core.checkpoints' test hook).
CHECKPOINT_EVERY = 256


@njit(cache=True)
def _chunk_terms(X, M, V, J, acc, R, p, logs, J_hat, R_hat, p_hat, logs_hat, g_hat, fed, ff_tau,
                 ff_force, layout, ref_p, law, active, passive, psi_d, psi_d_dot, kp, kd, K_omega,
                 rcond, damping, effort, A, residual, tau, qdd, wrench, energy, sigma):
    """For a chunk of samples, in place: the closures' rows A and residual g, tau, q'' and the
    closures' forces lambda (9)-(10), K = 1/2 q'^T M q' (20) and sigma_min of A_theta and A_psi
    (inf without passive joints), from what Pinocchio gave per sample.

    The same kernels as the right-hand side (:mod:`reconfsim.chain.rows`,
    :func:`reconfsim.arm.rates.control_rates` for Eq. (12) corrected and
    :func:`reconfsim.chain.projection.closed_chain_acceleration` for Eq. (9)), so one sample's tau
    and forces are what the integrator saw there; law = 0: tau = 0 (free mode), 1: the
    continuous law's, 2: tau as given (the torque a digital controller held there).

    Args:
        X: the chunk's states (S, nx); M, V: (S, nv, nv), (S, nv) at them.
        J, acc, R, p, logs: the closures' slots at each sample's q (the plant's); J_hat, R_hat,
            p_hat, logs_hat, g_hat: at its estimate q_hat (read with ``law``); where ``fed``,
            the feedforward ff_tau, ff_force of a timed path in place of g_hat, as in the
            right-hand side (:func:`reconfsim.arm.rates.compensated_force`).
        layout, ref_p: the closure set's; psi_d, psi_d_dot: the setpoint at each sample (S, k).
    """
    kind, a, t, start, axes = layout
    nv = M.shape[1]
    for i in range(M.shape[0]):
        v = X[i, nv:2 * nv]
        Ai, gamma = stack_motion(J[i], acc[i], R[i], p[i], v, kind, a, t, start, axes)
        A[i] = Ai
        residual[i] = stack_residual(p[i], logs[i], kind, a, t, ref_p, start, axes)
        if law == 1:
            A_hat, phi_hat = estimate_rows(J_hat[i], R_hat[i], p_hat[i], logs_hat[i], layout,
                                           ref_p)
            w = ff_tau.shape[1] if fed[i] else 0  # empty: G, as in the right-hand side
            g = compensated_force(A_hat, g_hat[i], ff_tau[i, :w], ff_force[i], active, passive)
            tau[i] = control_rates(v, X[i, 2 * nv:], A_hat, phi_hat, g, active, passive,
                                   psi_d[i], psi_d_dot[i], kp, kd, K_omega, rcond, damping,
                                   effort)[0]
        elif law == 0:
            tau[i] = 0.0
        qdd[i], wrench[i] = closed_chain_acceleration(M[i], V[i], Ai, gamma, tau[i])
        energy[i] = 0.5 * (v @ (M[i] @ v))
        sigma[i, 0] = sigma_min(Ai, active)
        sigma[i, 1] = sigma_min(Ai, passive) if len(passive) else np.inf


class _Chunk:
    """What Pinocchio gives per sample for a chunk of samples: the inputs of
    :func:`_chunk_terms` (the estimate's only with a law)."""

    def __init__(self, size: int, exp: Experiment):
        c, nv, law = exp.constraint, exp.system.nv, exp.system.law is not None
        F, K, m = len(c.slot_frames), len(c.closures), c.m
        h = size if law else 1  # free mode reads no estimate
        self.M, self.V = np.zeros((size, nv, nv)), np.zeros((size, nv))
        self.J, self.acc = np.zeros((size, F, 6, nv)), np.zeros((size, F, 6))
        self.R, self.p = np.tile(np.eye(3), (size, F, 1, 1)), np.zeros((size, F, 3))
        self.logs = np.zeros((size, K, 6))
        self.J_hat, self.R_hat = np.zeros((h, F, 6, nv)), np.tile(np.eye(3), (h, F, 1, 1))
        self.p_hat, self.logs_hat = np.zeros((h, F, 3)), np.zeros((h, K, 6))
        self.g_hat = np.zeros((h, nv))
        n_a, k = len(exp.arm.active), len(exp.arm.passive)
        self.fed = np.zeros(h, dtype=np.bool_)
        self.ff_tau, self.ff_force = np.zeros((h, n_a)), np.zeros((h, k))
        self.A = np.zeros((size, m, nv))

    def gather(self, exp: Experiment, i: int, x: np.ndarray, data, data_hat,
               feedforward: np.ndarray | None = None) -> None:
        """Sample i of the chunk at state x: one Pinocchio pass at q (and one at q_hat); the
        law's feedforward there (torque (n_a,) [N m], force (k,); None: none) replaces G, as
        in the right-hand side."""
        system, c = exp.system, exp.constraint
        model, nq, nv = exp.arm.model, system.nq, system.nv
        pin.computeAllTerms(model, data, x[:nq], x[nq:nq + nv])
        self.M[i], self.V[i] = data.M, data.nle
        if system.friction is not None:  # M q'' + V = tau + f(v), as in the right-hand side
            self.V[i] -= system.friction.force(x[nq:nq + nv])
        c.motion_into(data, self.J[i], self.acc[i], self.R[i], self.p[i])
        c.pose_into(data, None, self.R[i], self.p[i], self.logs[i])
        if system.law is not None:
            q_hat = system.q_hat(x)
            pin.computeJointJacobians(model, data_hat, q_hat)
            c.pose_into(data_hat, self.J_hat[i], self.R_hat[i], self.p_hat[i],
                        self.logs_hat[i])
            if system.has_gravity:
                self.g_hat[i] = pin.computeGeneralizedGravity(model, data_hat, q_hat)
            self.fed[i] = feedforward is not None  # in place of G, as in the right-hand side
            if feedforward is not None:
                self.ff_tau[i], self.ff_force[i] = feedforward


def diagnose(exp: Experiment, traj: Trajectory) -> dict[str, np.ndarray]:
    """Per-sample tau, Phi (all 6 directions), docking wrench, sigma_min, K, psi, psi_hat and
    the clearances (:mod:`reconfsim.arm.collision`).

    Per sample, Pinocchio's passes only (``computeAllTerms`` at q, the joint Jacobians at the
    controller's q_hat); per chunk of samples, one compiled kernel (the closures' rows, tau,
    the forces, K, the SVDs).

    Stops early, never raising, on Ctrl-C or at the first sample whose diagnostics fail or are
    not finite (a state that is finite but no longer physical, e.g. after a gain of 1e308): the
    per-sample arrays are then NaN from that sample on (and the clearances are left out),
    ``out["diagnosed"]`` is the number of samples diagnosed and ``out["stop"]`` is
    ``("interrupted" | "failed", message)``.
    """
    system, arm, c = exp.system, exp.arm, exp.constraint
    n, nv, m = len(traj.t), system.nv, c.m
    law = system.law is not None
    gains, psi_d, psi_d_dot = _law_inputs(system, traj.t)
    tau, phi = np.full((n, nv), np.nan), np.full((n, 6), np.nan)
    held = traj.extra.get("per_sample", {}).get("tau")
    mode = 0 if not law else (1 if held is None else 2)
    if held is not None:
        tau[:] = held
    wrench, residual = np.full((n, m), np.nan), np.full((n, m), np.nan)
    sigma, energy = np.full((n, 2), np.nan), np.full(n, np.nan)
    qdd = np.full((n, nv), np.nan)
    size = min(n, CHUNK)
    chunk = _Chunk(size, exp)
    data, data_hat = arm.model.createData(), arm.model.createData()
    ff = ([system.feedforward(ti) for ti in traj.t]
          if law and system.feedforward is not None else None)

    def finish(first: int, lo: int, hi: int) -> None:
        """The compiled kernel and the SVDs for rows lo:hi of the chunk at sample ``first``."""
        out, rows = slice(first + lo, first + hi), slice(lo, hi)
        hat = rows if law else slice(None)
        _chunk_terms(X[rows], chunk.M[rows], chunk.V[rows], chunk.J[rows], chunk.acc[rows],
                     chunk.R[rows], chunk.p[rows], chunk.logs[rows], chunk.J_hat[hat],
                     chunk.R_hat[hat], chunk.p_hat[hat], chunk.logs_hat[hat], chunk.g_hat[hat],
                     chunk.fed[hat], chunk.ff_tau[hat], chunk.ff_force[hat],
                     c.layout, c.ref_p, mode, arm.active, arm.passive,
                     np.ascontiguousarray(psi_d[out]), np.ascontiguousarray(psi_d_dot[out]),
                     *gains, chunk.A[rows], residual[out], tau[out], qdd[out], wrench[out],
                     energy[out], sigma[out])
        phi[out] = chunk.logs[rows, 0]  # the dock, closure 0: all six of its log6

    done, stop, first, j = 0, None, 0, 0
    try:
        for first in range(0, n, size):
            X = np.ascontiguousarray(traj.x[first:first + size])
            for j, x in enumerate(X):
                if (first + j) % CHECKPOINT_EVERY == 0:
                    checkpoints.reached("diagnose")
                chunk.gather(exp, j, x, data, data_hat, None if ff is None else ff[first + j])
            j = len(X)
            finish(first, 0, j)
            done, j = first + len(X), 0
    except KeyboardInterrupt:
        stop = "interrupted"
    except NUMERIC as exc:
        stop = exc
    if stop is not None and j > 0 and done == first:  # the chunk the loop left unfinished
        done = first + _salvage(finish, first, j)
    stop = _stop_reason(stop, traj.t, done)
    per_sample = (tau, phi, wrench, sigma, energy, residual, qdd)
    # a finite state can still give non-finite diagnostics (K = inf at q' = 1e200): stop there
    bad = _first_non_finite(per_sample, done)
    if bad is not None:
        done = bad
        stop = ("failed", f"the state is no longer physical at t = {traj.t[done]:g} s "
                "(non-finite torque, wrench, residual or energy)")
    for arr in per_sample:
        arr[done:] = np.nan
    out = _assembled(exp, traj, done, tau, phi, wrench, sigma, energy, residual)
    out["qdd"] = qdd  # for the peak speeds between samples (summary.hermite_peak), not written
    if law and system.timed:
        out["psi_setpoint"] = psi_d
    if stop is None and exp.clearance is not None:  # signed distances by coal, per sample
        found, stop = along_or_stop(exp.clearance, traj.x[:, :system.nq])
        if found is not None:
            out["clearance"] = found
    if stop is not None:
        out["stop"] = stop
    return out


def _salvage(finish, first: int, k: int) -> int:
    """After a failure in the chunk at ``first``: its first k gathered samples one by one
    (``finish(first, i, i + 1)``), up to the first that fails; how many succeeded."""
    for i in range(k):
        try:
            finish(first, i, i + 1)
        except NUMERIC:
            return i
    return k


def _stop_reason(stop, t: np.ndarray, done: int):
    """(why, message) of what stopped the diagnostics ("interrupted" or an exception), or None."""
    if isinstance(stop, Exception):
        return ("failed", f"diagnostics failed at t = {t[min(done, len(t) - 1)]:g} s ({stop})")
    if stop == "interrupted":
        return ("interrupted", f"interrupted while diagnosing, at t = {t[done - 1]:g} s"
                if done else "interrupted while diagnosing, before the first sample")
    return None


def _law_inputs(system: ClosedLoop, t: np.ndarray):
    """(the law's gains, psi_d (N, k), psi_d' (N, k)) at the sample times t [s], as the
    right-hand side used them; empty in free mode."""
    n = len(t)
    if system.law is None:
        return ((np.zeros(0), np.zeros(0), np.zeros((0, 0)), 0.0, 0.0, np.zeros(0)),
                np.zeros((n, 0)), np.zeros((n, 0)))
    if system.timed:
        psi_d, psi_d_dot = system.law.path.sample(t)
    else:
        psi_d, psi_d_dot = (np.broadcast_to(a, (n, len(a))) for a in system.step_setpoint)
    return system.gains, psi_d, psi_d_dot


def _first_non_finite(arrays, done: int) -> int | None:
    """The first of the ``done`` samples where an array (leading dimension: samples) is not
    finite, or None."""
    ok = np.ones(done, dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a[:done].reshape(done, -1)).all(axis=1)
    return None if ok.all() else int((~ok).argmax())


def _assembled(exp: Experiment, traj: Trajectory, done: int, tau, phi, wrench, sigma, energy,
               residual) -> dict:
    """The diagnostics' arrays as results report them: the dock's wrench in its 6 directions
    (0 where it holds nothing), the other closures' rows apart, psi and psi_hat from the
    states."""
    system, arm, c = exp.system, exp.arm, exp.constraint
    nq, nv, n = system.nq, system.nv, len(traj.t)
    r_dock = len(c.rows)
    dock = np.full((n, 6), np.nan)
    dock[:, c.rows] = wrench[:, :r_dock]
    dock[:done][:, [i for i in range(6) if i not in set(c.rows)]] = 0.0
    out = {"tau": tau, "phi": phi, "wrench": dock, "sigma_min_A_theta": sigma[:, 0],
           "sigma_min_A_psi": sigma[:, 1], "kinetic_energy": energy,
           "psi": traj.x[:, :nq][:, arm.passive]}
    if system.law is not None:
        out["psi_hat"] = traj.x[:, nq + nv:]
    out["phi_norm"] = np.linalg.norm(residual, axis=1)
    if len(c.closures) > 1:
        out.update(closure_wrench=wrench[:, r_dock:], closure_residual=residual)
    out["diagnosed"] = done
    return out
