"""The closed-loop system and the simulation loop: step -> drift correction -> record.

State x = [q (nq), q' (nv), psi_hat (k)] in Pinocchio's joint order; psi_hat (the estimator
state, Eq. 13) is present only when the reconfiguration controller runs. Every accepted step
ends on the constraint manifold: Gauss-Newton on q, then q' <- P q' (Eqs. 15-19).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pinocchio as pin

from . import integrate
from .constraint import DockConstraint, ee_jacobian, singular_values
from .control import PINV_RCOND, printed_torque, reconfiguration_torque
from .dynamics import ClosedChainDynamics
from .errors import SingularConfigurationError
from .estimator import passive_rate_estimate
from .model import Arm

# Below this sigma_min(A_theta) or sigma_min(A_psi) the closed chain is treated as singular: the
# canonical unfold stays above 0.5, and the controller's pinv and the estimator's normal
# equations lose ~8 digits at 1e-4.
SINGULAR_SIGMA = 1e-3
# How often [s of simulated time] the loop checks sigma_min while running.
SINGULAR_CHECK_PERIOD = 0.1


@dataclass(frozen=True)
class ControlLaw:
    """Reconfiguration targets and gains, in psi order (``Arm.passive_names``).

    Attributes:
        psi_d: target (k,) [m, rad].
        kp: proportional gains (k,) [N/m, N m/rad].
        kd: derivative gains (k,) [N s/m, N m s/rad].
        K_omega: estimator gain (r x r) [1/s], Eq. (14).
        printed_sign: use Eq. (12) as printed (positive feedback; diverges) instead of the fix.
    """

    psi_d: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    K_omega: np.ndarray
    printed_sign: bool = False


class ClosedLoop:
    """x' = f(x) for the docked arm, free (tau = 0) or under the reconfiguration controller.

    Args:
        arm: the loaded arm; its model's gravity is what the plant feels.
        constraint: the docking constraint.
        law: the controller and estimator; None simulates the free system (tau = 0, Sec. 3.1).
    """

    def __init__(self, arm: Arm, constraint: DockConstraint, law: ControlLaw | None = None):
        self.arm, self.constraint, self.law = arm, constraint, law
        self.dynamics = ClosedChainDynamics(constraint)
        model = arm.model
        self.nq, self.nv = model.nq, model.nv
        self.k = len(arm.passive) if law is not None else 0
        self.nx = self.nq + self.nv + self.k
        self._data_hat = model.createData()
        self._has_gravity = bool(np.any(model.gravity.linear != 0.0))
        self._zero_tau = np.zeros(self.nv)
        self._torque_fn = None
        if law is not None:
            self._torque_fn = printed_torque if law.printed_sign else reconfiguration_torque
        self.evaluations = 0

    # --- views into x -------------------------------------------------------------------------
    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q', psi_hat) views of x."""
        nq, nv = self.nq, self.nv
        return x[:nq], x[nq:nq + nv], x[nq + nv:]

    def q_hat(self, x: np.ndarray) -> np.ndarray:
        """The estimated configuration (theta, psi_hat) the controller sees."""
        q, _, psi_hat = self.split(x)
        q_hat = q.copy()
        q_hat[self.arm.passive] = psi_hat
        return q_hat

    # --- controller and estimator -------------------------------------------------------------
    def control(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tau (nv,) [N, N m], psi_hat' (k,)) from the measured theta, theta' and psi_hat."""
        law = self.law
        if law is None:
            return self._zero_tau, np.zeros(0)
        _, v, psi_hat = self.split(x)
        arm, c, data = self.arm, self.constraint, self._data_hat
        q_hat = self.q_hat(x)
        A_hat = ee_jacobian(arm.model, data, q_hat, c.frame)[c.rows]
        phi_hat = pin.log6(c.dockM_o * data.oMf[c.frame]).vector[c.rows]
        psi_hat_dot = passive_rate_estimate(A_hat, phi_hat, v, law.K_omega, arm.active,
                                            arm.passive)
        g_hat = (pin.computeGeneralizedGravity(arm.model, data, q_hat) if self._has_gravity
                 else self._zero_tau)
        tau = self._torque_fn(A_hat, psi_hat, psi_hat_dot, law.psi_d, law.kp, law.kd, g_hat,
                              arm.active, arm.passive, PINV_RCOND)
        return tau, psi_hat_dot

    def rhs(self, x: np.ndarray) -> np.ndarray:
        """x' = [q', q'', psi_hat'] with q'' from Eq. (9)."""
        self.evaluations += 1
        q, v, _ = self.split(x)
        tau, psi_hat_dot = self.control(x)
        qdd = self.dynamics.evaluate(q, v, tau)[0]
        return np.concatenate((v, qdd, psi_hat_dot))

    def project(self, x: np.ndarray) -> np.ndarray:
        """x with (q, q') moved onto the constraint manifold, Eqs. (15)-(19); psi_hat untouched."""
        q, v, psi_hat = self.split(x)
        q, v, _ = self.constraint.project(q, v)
        return np.concatenate((q, v, psi_hat))

    def sigma_min(self, x: np.ndarray) -> tuple[float, float]:
        """(sigma_min(A_theta), sigma_min(A_psi)) at the true configuration."""
        return singular_values(self.constraint.velocity_jacobian(self.split(x)[0]), self.arm)


@dataclass
class Trajectory:
    """Samples of a run at t = 0, dt, 2 dt, ...

    Attributes:
        t: sample times (N,) [s].
        x: states (N, nx).
        partial: True when the run stopped early; ``message`` says why.
        steps, evaluations: accepted integrator steps and right-hand-side calls.
        wall_s: wall time of the integration loop [s].
    """

    t: np.ndarray
    x: np.ndarray
    partial: bool = False
    message: str = ""
    steps: int = 0
    rejected: int = 0
    evaluations: int = 0
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class IntegratorSettings:
    """How to integrate.

    Attributes:
        method: "rk4" (fixed step dt) or "adaptive" (Dormand-Prince 5(4), error-controlled).
        dt: the RK4 step and the output sampling period [s].
        rtol, atol: the adaptive method's tolerances (relative, absolute in SI units).
        max_step: the adaptive method's largest step [s].
        drift_compensation: project onto the manifold after every step (Eqs. 15-19); off only
            to show why it is needed.
    """

    method: str = "rk4"
    dt: float = 0.005
    rtol: float = 1e-9
    atol: float = 1e-11
    max_step: float = 0.1
    drift_compensation: bool = True


INTEGRATORS = ("rk4", "adaptive")


def simulate(system: ClosedLoop, x0: np.ndarray, duration: float,
             settings: IntegratorSettings = IntegratorSettings(),
             progress: Callable[[float, np.ndarray], None] | None = None) -> Trajectory:
    """Integrate from x0 (on the manifold) for ``duration`` [s], sampling every ``settings.dt``.

    Stops early, keeping what it computed and marking the trajectory partial, on Ctrl-C, a
    non-finite state, or a singular configuration (sigma_min below :data:`SINGULAR_SIGMA`).

    Args:
        progress: called with (simulated time [s], state x) about every 0.5 % of the run.
    """
    dt = settings.dt
    n = int(round(duration / dt)) + 1
    t = dt * np.arange(n)
    X = np.empty((n, system.nx))
    X[0] = x0
    system.evaluations = 0
    traj = Trajectory(t=t, x=X)
    check_every = max(1, int(round(SINGULAR_CHECK_PERIOD / dt)))
    report_every = max(1, n // 200)
    start = time.perf_counter()
    filled = 1
    try:
        stepper = _rk4_samples if settings.method == "rk4" else _adaptive_samples
        for i, x in stepper(system, x0, t, settings, traj):
            if not np.all(np.isfinite(x)):
                raise SingularConfigurationError(f"the state became non-finite at t = {t[i]:g} s")
            X[i] = x
            filled = i + 1
            if i % check_every == 0:
                s_theta, s_psi = system.sigma_min(x)
                if min(s_theta, s_psi) < SINGULAR_SIGMA:
                    raise SingularConfigurationError(
                        f"singular configuration at t = {t[i]:g} s: sigma_min(A_theta) = "
                        f"{s_theta:.2e}, sigma_min(A_psi) = {s_psi:.2e} (threshold "
                        f"{SINGULAR_SIGMA:g})")
            if progress is not None and i % report_every == 0:
                progress(t[i], x)
    except KeyboardInterrupt:
        traj.partial, traj.message = True, f"interrupted at t = {t[filled - 1]:g} s"
    except (SingularConfigurationError, np.linalg.LinAlgError) as exc:
        traj.partial, traj.message = True, str(exc)
    traj.wall_s = time.perf_counter() - start
    traj.evaluations = system.evaluations
    traj.t, traj.x = t[:filled], X[:filled]
    return traj


def _identity(x: np.ndarray) -> np.ndarray:
    return x


def _rk4_samples(system, x, t, settings, traj):
    """Fixed-step RK4 with projection; every step is a sample."""
    f, h = system.rhs, settings.dt
    project = system.project if settings.drift_compensation else _identity
    for i in range(1, len(t)):
        x = project(integrate.rk4_step(f, x, h))
        traj.steps += 1
        yield i, x


def _adaptive_samples(system, x, t, settings, traj):
    """Dormand-Prince 5(4) with step-size control; samples from its dense output, projected."""
    f = system.rhs
    project = system.project if settings.drift_compensation else _identity
    rtol, atol = settings.rtol, settings.atol
    K = np.empty((7, system.nx))
    k1 = f(x)
    t_now, t_end = 0.0, t[-1]
    h = min(settings.dt, settings.max_step)
    i = 1
    exponent = -1.0 / (integrate.ORDER_ERROR_ESTIMATE + 1)
    while i < len(t):
        h = min(h, settings.max_step, t_end - t_now)
        x_new = integrate.dopri5_step(f, x, h, k1, K)
        scale = atol + rtol * np.maximum(np.abs(x), np.abs(x_new))
        err = integrate.dopri5_error(K, h, scale)
        if not math.isfinite(err):
            err = math.inf
        if err <= 1.0:
            t_next = t_now + h
            while i < len(t) and t[i] <= t_next + 1e-12 * t_end:
                theta = (t[i] - t_now) / h
                yield i, project(integrate.dopri5_dense(x, h, K, min(theta, 1.0)))
                i += 1
            x = project(x_new)
            # FSAL: f at the unprojected end point; the projection moves x by less than the
            # local error tolerance, so this k1 is as accurate as the step itself.
            k1 = K[6].copy()
            t_now = t_next
            traj.steps += 1
            factor = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** exponent)
        else:
            traj.rejected += 1
            factor = max(0.2, 0.9 * err ** exponent)
        h *= factor
        if h < 1e-12 * max(1.0, t_end):
            raise SingularConfigurationError(f"step size underflow at t = {t_now:g} s")
