"""The simulation loop of any closed-chain system: step -> drift correction -> record.

A system (the docked arm's :class:`reconfsim.arm.closed_loop.ClosedLoop`, a mechanism's
:class:`reconfsim.chain.mechanism.MechanismSystem`) gives x' = rhs(x[, t]), ``project`` (Eqs.
15-19), its end stops and singular values. Every accepted step ends on the constraint manifold:
Gauss-Newton on q, then q' <- P q'. Integrators: classical RK4, Dormand-Prince 5(4) and Radau IIA.
"""

from __future__ import annotations

import math
import time
from functools import partial
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
from numba import njit
from scipy.integrate import RK45, Radau

from ..core import integrate
from ..core.errors import ReconfsimError, SingularConfigurationError
from .stability import StepSizeError, StepSizeMonitor

# Below this sigma_min(A_theta) or sigma_min(A_psi) the closed chain is treated as singular: the
# canonical unfold stays above 0.5, and the controller's pinv and the estimator's normal
# equations lose ~8 digits at 1e-4. A's rows are [m] and [rad] (Phi's translation and rotation)
# and its columns per [rad] or per [m], so sigma_min is in mixed units: 1 m counts as 1 rad,
# as in the estimator's K_omega = gain I (the arm's lengths are ~1 m, so the two are comparable).
SINGULAR_SIGMA = 1e-3
# How often [s of simulated time] the loop checks sigma_min while running.
SINGULAR_CHECK_PERIOD = 0.1


class System(Protocol):
    """What :func:`simulate` integrates: a closed-chain system with state x (nx,).

    Attributes:
        nx: the state's size; timed: the rhs depends on t (it is then called as rhs(x, t));
        evaluations: rhs calls so far; monitor: None or monitor(x, t), called at every sample
            (it raises to stop the run there, e.g. at a contact).
    """

    nx: int
    timed: bool
    evaluations: int
    monitor: Callable[[np.ndarray, float], None] | None

    def rhs(self, x: np.ndarray, *t: float) -> np.ndarray: ...

    def project(self, x: np.ndarray) -> np.ndarray:
        """x moved onto the constraint manifold (Eqs. 15-19)."""

    def warm_up(self, x: np.ndarray) -> None:
        """Compile or load every kernel the loop calls."""

    def end_stops(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices into x, lower, upper) of the ranges the run must stay in."""

    def end_stop(self, x: np.ndarray, t: float) -> "EndStopError":
        """The error naming the coordinate of x past its range."""

    def sigma_min(self, x: np.ndarray) -> tuple[float, float]:
        """The singular values the loop's singularity check compares (SINGULAR_SIGMA)."""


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
    rejected: int | None = 0
    evaluations: int = 0
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)


INTEGRATORS = ("rk4", "adaptive", "radau")
# Per-method rtol, atol and max_step [s] of the error-controlled methods. Dormand-Prince's step
# is bounded by stability (the closed loop's fast pole reaches -214 1/s as the arm unfolds: about
# 3.3 / 214 s = 15 ms; RK4's bound is 2.8 / 214 s = 13 ms), so tight tolerances cost it little.
# Radau's step is bounded by accuracy only: at rtol = 1e-5 the unfold takes 160 steps, its final
# state is 7e-9 from RK4 at 5 ms and every sample is within 1.5e-6 of Dormand-Prince at 1e-9.
METHOD_DEFAULTS = {"adaptive": {"rtol": 1e-9, "atol": 1e-11, "max_step": 0.1},
                   "radau": {"rtol": 1e-5, "atol": 1e-7, "max_step": math.inf}}


@dataclass(frozen=True)
class IntegratorSettings:
    """How to integrate.

    Attributes:
        method: one of :data:`INTEGRATORS`: "rk4" (classical, fixed step dt), "adaptive"
            (Dormand-Prince 5(4), explicit, error-controlled) or "radau" (Radau IIA of order 5,
            implicit and L-stable, error-controlled: for the stiff closed loop).
        dt: the RK4 step and the output sampling period [s].
        rtol, atol: the error-controlled methods' tolerances (relative, absolute in SI units).
        max_step: the error-controlled methods' largest step [s].
            For these three, None takes the method's entry in :data:`METHOD_DEFAULTS`.
        drift_compensation: project onto the manifold after every step (Eqs. 15-19); off only
            to show why it is needed.
    """

    method: str = "rk4"
    dt: float = 0.005
    rtol: float | None = None
    atol: float | None = None
    max_step: float | None = None
    drift_compensation: bool = True

    def resolved(self, key: str) -> float:
        """rtol, atol or max_step in effect; NaN for rk4, which has none (a value given is
        ignored there)."""
        if self.method not in METHOD_DEFAULTS:
            return math.nan
        value = getattr(self, key)
        return METHOD_DEFAULTS[self.method][key] if value is None else value


class EndStopError(ReconfsimError):
    """A passive joint reached the end of its range: the simulator models no end-stop impact.

    Attributes:
        details: {"joint", "value", "limit", "t_s"} [m or rad, s] for the summary.
    """

    def __init__(self, message: str, details: dict | None = None):
        super().__init__(message)
        self.details = details or {}


def simulate(system: System, x0: np.ndarray, duration: float,
             settings: IntegratorSettings = IntegratorSettings(),
             progress: Callable[[float, np.ndarray], None] | None = None) -> Trajectory:
    """Integrate from x0 (on the manifold) for ``duration`` [s], sampling every ``settings.dt``.

    Stops early, keeping what it computed and marking the trajectory partial, on Ctrl-C, a
    non-finite state, a singular configuration (sigma_min below :data:`SINGULAR_SIGMA`), a
    passive joint at the end of its range (:class:`EndStopError`; the sample past the stop is
    kept), or, for RK4, a step outside RK4's stability region for the closed loop's fastest pole
    (:class:`reconfsim.chain.stability.StepSizeError`, checked at t = 0 and along the run; a
    divergence of an RK4 run at such a step is reported as a step-size problem too).

    Args:
        duration: a multiple of ``settings.dt`` [s] (the scenario loader checks it).
        progress: called with (simulated time [s], state x) about every 0.5 % of the run.
    """
    if settings.method not in INTEGRATORS:
        raise ReconfsimError.at("IntegratorSettings", "method", f"unknown integrator "
                                f"{settings.method!r}; allowed: {', '.join(INTEGRATORS)}")
    dt = settings.dt
    n = int(round(duration / dt)) + 1
    t = dt * np.arange(n)
    X = np.empty((n, system.nx))
    X[0] = x0
    traj = Trajectory(t=t, x=X)
    check_every = max(1, int(round(SINGULAR_CHECK_PERIOD / dt)))
    report_every = max(1, n // 200)
    period = getattr(system, "control_period", None)
    if period is not None:  # a digital controller: RK4 steps between its instants
        monitor = StepSizeMonitor(system.rhs, digital_step(period, dt), system,
                                  name="the RK4 step between the controller's instants",
                                  advice="the plant's own poles moved faster than its checks "
                                  "(a stiff friction: raise friction.velocity_scale)",
                                  # the plant step follows the plant's own poles (a friction's)
                                  choose=partial(plant_step, period, dt))
        rate_monitor = system.rate_monitor()
    else:
        monitor = StepSizeMonitor(system.rhs, dt, system) if settings.method == "rk4" else None
        rate_monitor = None
    stops = system.end_stops()
    start = time.perf_counter()
    filled = 1
    try:
        system.warm_up(x0)
        start = time.perf_counter()
        if monitor is not None:
            monitor.check(x0, 0.0)
        if rate_monitor is not None:
            rate_monitor.check(x0, 0.0)
        if system.monitor is not None:
            system.monitor(x0, 0.0)
        if period is not None:
            samples = _digital_samples(system, x0, t, settings, traj, monitor)
        else:
            samples = _STEPPERS[settings.method](system, x0, t, settings, traj)
        for i, x in samples:
            if not math.isfinite(x @ x):  # NaN, inf or overflow anywhere in x
                raise SingularConfigurationError(f"the state became non-finite at t = {t[i]:g} s")
            X[i] = x
            filled = i + 1
            if outside_range(x, *stops) >= 0:
                raise system.end_stop(x, t[i])
            if i % check_every == 0:
                check_regular(system, x, t[i])
            if system.monitor is not None:  # at every sample: a run it stops ends at the first
                system.monitor(x, t[i])     # sample that shows what it found (e.g. a contact)
            if monitor is not None and t[i] >= monitor.next_t:
                monitor.check(x, t[i])
            if rate_monitor is not None and t[i] >= rate_monitor.next_t:
                rate_monitor.check(x, t[i])
            if progress is not None and i % report_every == 0:
                progress(t[i], x)
    except KeyboardInterrupt:
        traj.partial, traj.message = True, f"interrupted at t = {t[filled - 1]:g} s"
    except EndStopError as exc:
        traj.partial, traj.message = True, str(exc)
        traj.extra["end_stop"] = exc.details
    except StepSizeError as exc:  # RK4's, or a digital controller's sampled loop
        traj.partial, traj.message = True, str(exc)
        traj.extra[exc.key] = exc.details
    except SingularConfigurationError as exc:
        traj.partial, traj.message = True, str(exc)
        if " t = " not in traj.message:
            traj.message += f" after t = {t[filled - 1]:g} s"
    except np.linalg.LinAlgError as exc:  # a factorization in a kernel: A lost rank
        traj.partial = True
        traj.message = (f"a linear solve failed after t = {t[filled - 1]:g} s ({exc}): the "
                        "closed chain became singular or the state diverged")
    if traj.partial and _failed(traj.message):
        # a run that blew up at an unstable step or control rate: say so, not "singular"
        for check in (rate_monitor, monitor):
            explained = (None if check is None
                         else check.explain(X[filled - 1], float(t[filled - 1])))
            if explained is not None:
                traj.message, traj.extra[explained.key] = str(explained), explained.details
                traj.extra.pop("end_stop", None)
                break
    traj.wall_s = time.perf_counter() - start
    traj.evaluations = system.evaluations
    traj.extra["stability_checks"] = 0 if monitor is None else monitor.checks
    if rate_monitor is not None:
        traj.extra["control_rate_checks"] = rate_monitor.checks
    traj.t, traj.x = t[:filled], X[:filled]
    for key, values in traj.extra.get("per_sample", {}).items():
        traj.extra["per_sample"][key] = values[:filled]
    return traj


def _failed(message: str) -> bool:
    """True for a stop that an unstable RK4 step can cause (a numerical failure or an end stop
    reached by a spurious oscillation), not Ctrl-C or the step check itself."""
    return not message.startswith(("interrupted", "step size", "control rate"))


# A joint that starts at the end of its range (boom7's stowed slides) moves past it by
# round-off while it is held there (measured: 4e-13 m at the first sample of a planned path):
# that is not a stop. 1 nm or 1 nrad past it is.
END_STOP_SLACK = 1e-9  # [m, rad]


@njit(cache=True)
def outside_range(x, index, lower, upper):
    """The first k with x[index[k]] more than :data:`END_STOP_SLACK` outside [lower[k],
    upper[k]], or -1 (one compiled call per sample: the end-stop check costs ~0.3 us)."""
    for k in range(index.shape[0]):
        value = x[index[k]]
        if value < lower[k] - END_STOP_SLACK or value > upper[k] + END_STOP_SLACK:
            return k
    return -1


def check_regular(system: System, x: np.ndarray, t: float) -> None:
    """Raise SingularConfigurationError if x is at a singularity (sigma_min < SINGULAR_SIGMA)."""
    s_theta, s_psi = system.sigma_min(x)
    if min(s_theta, s_psi) < SINGULAR_SIGMA:
        raise SingularConfigurationError(
            f"singular configuration at t = {t:g} s: sigma_min(A_theta) = {s_theta:.2e}, "
            f"sigma_min(A_psi) = {s_psi:.2e} (threshold {SINGULAR_SIGMA:g})")


def _identity(x: np.ndarray) -> np.ndarray:
    return x


def _staged(system, t0: float, h: float, nodes):
    """f(x) for a one-step scheme of :mod:`reconfsim.core.integrate` whose s-th evaluation is at
    t0 + nodes[s] h (a setpoint path makes the rhs depend on t); the plain rhs otherwise."""
    if not system.timed:
        return system.rhs
    times = iter([t0 + c * h for c in nodes])
    return lambda x: system.rhs(x, next(times))


DOPRI_NODES = tuple(RK45.C[1:6]) + (1.0,)  # stages 2..7 (the first is given, FSAL)


def _rk4_samples(system, x, t, settings, traj):
    """Fixed-step RK4 with projection; every step is a sample."""
    h = settings.dt
    project = system.project if settings.drift_compensation else _identity
    for i in range(1, len(t)):
        x = project(integrate.rk4_step(system.rhs, x, h, t[i - 1] if system.timed else None))
        traj.steps += 1
        yield i, x


def _adaptive_samples(system, x, t, settings, traj):
    """Dormand-Prince 5(4) with step-size control; samples from its dense output, projected."""
    project = system.project if settings.drift_compensation else _identity
    rtol, atol = settings.resolved("rtol"), settings.resolved("atol")
    max_step = settings.resolved("max_step")
    K = np.empty((7, system.nx))
    k1 = system.rhs(x, 0.0) if system.timed else system.rhs(x)
    t_now, t_end = 0.0, t[-1]
    h = min(settings.dt, max_step)
    i = 1
    exponent = -1.0 / (integrate.ORDER_ERROR_ESTIMATE + 1)
    # A system may measure the error only along its constraint manifold (``tangent_part``): the
    # projection after the step removes the rest, which near a singular position is where the
    # equations' ill-conditioned part lives (a mechanism's collinear passage).
    tangent = getattr(system, "tangent_part", None) if settings.drift_compensation else None
    while i < len(t):
        h = min(h, max_step, t_end - t_now)
        x_new = integrate.dopri5_step(_staged(system, t_now, h, DOPRI_NODES), x, h, k1, K)
        scale = atol + rtol * np.maximum(np.abs(x), np.abs(x_new))
        err = integrate.dopri5_error(K if tangent is None else tangent(x, K), h, scale)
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


def _radau_samples(system, x, t, settings, traj):
    """Radau IIA of order 5 (``scipy.integrate.Radau``) with projection after every step.

    scipy's solvers have no hook for a projection, so it is applied to ``solver.y`` between
    steps, and ``solver.f`` is re-evaluated there. That is sound for Radau, a one-step method:
    the next step starts from (y, f) alone; the previous collocation polynomial only seeds
    Newton's iteration. (Keeping the f of the unprojected point corrupts the error estimate, which
    uses f + Z E: at rtol = 1e-4, atol = 1e-6 the step size then collapses at t = 4.2 s.)
    Samples come from the step's dense output, projected.
    """
    project = system.project if settings.drift_compensation else _identity
    max_step = settings.resolved("max_step")
    t_end = t[-1]
    traj.rejected = None  # scipy does not report its rejected steps

    def f(t_now, y):
        # scipy's finite-difference Jacobian passes column views; give the kernels one layout
        y = np.ascontiguousarray(y)
        dx = system.rhs(y, t_now) if system.timed else system.rhs(y)
        if not math.isfinite(dx @ dx):  # scipy's LU would fail on it with a bare ValueError
            raise SingularConfigurationError(f"the state became non-finite at t = {t_now:g} s")
        return dx

    solver = Radau(f, 0.0, x, t_end, rtol=settings.resolved("rtol"),
                   atol=settings.resolved("atol"), max_step=max_step,
                   first_step=min(settings.dt, max_step))
    i = 1
    while i < len(t):
        message = solver.step()
        if solver.status == "failed":
            raise SingularConfigurationError(
                f"the Radau solver stopped at t = {solver.t:g} s: {message}")
        traj.steps += 1
        j = int(np.searchsorted(t, solver.t + 1e-12 * t_end, side="right"))
        if j > i:
            samples = solver.dense_output()(t[i:j]).T.copy()  # (j - i, nx), C order
            for k in range(i, j):
                yield k, project(samples[k - i])
            i = j
        # a step may span many samples, or grind below one near a singularity: check every end
        check_regular(system, solver.y, solver.t)
        if settings.drift_compensation:
            solver.y = project(solver.y)
            solver.f = f(solver.t, solver.y)


# The fraction of RK4's stable step that a digital run's plant steps take (the plant's poles
# move along the run; the step-size monitor re-checks them).
PLANT_STEP_SAFETY = 0.5


def digital_step(period: float, dt: float, plant_bound: float = math.inf) -> float:
    """The largest RK4 step [s] of a run with a digital controller of period T: min(T, dt),
    and at most half RK4's stable step for the plant's own fastest pole (``plant_bound`` [s]:
    the plant under a held torque has none of the law's poles; a stiff friction has its own)."""
    return min(period, dt, PLANT_STEP_SAFETY * plant_bound)


# At most this many RK4 steps of the plant per controller period or output sample: a plant
# stiffer than that (a Coulomb friction regularized over a tiny velocity scale) is refused.
MAX_PLANT_STEPS = 1000


def plant_step(period: float, dt: float, bound: float, pole: complex, t: float) -> float:
    """:func:`digital_step` for the plant's RK4 bound [s] and pole [1/s] at time t [s]; raises
    StepSizeError when that step is below 1 / :data:`MAX_PLANT_STEPS` of the period or sample."""
    h = digital_step(period, dt, bound)
    if h < min(period, dt) / MAX_PLANT_STEPS:
        raise StepSizeError(
            f"step size: the plant is too stiff at t = {t:g} s for RK4 between the "
            f"controller's instants: its fastest pole {pole.real:.3g} 1/s needs steps below "
            f"{bound:.3g} s, over {MAX_PLANT_STEPS} per period or sample; a regularized Coulomb "
            "friction's "
            "stiffness is F_c / v_s: raise friction.velocity_scale or lower the coefficients",
            {"t_s": t, "dt_s": h, "stable_bound_s": bound, "pole_re_1_s": pole.real,
             "pole_im_1_s": pole.imag})
    return h


# Two instants closer than this fraction of the controller's period are one (a sampling instant
# k T and an output sample i dt that agree to round-off).
SAME_INSTANT = 1e-9


def _digital_samples(system, x, t, settings, traj, monitor):
    """A digital controller's run: at each of its instants k T ``system.sample`` (the law, the
    estimator's step, the held torque), between them fixed-step RK4 of the plant under that
    torque, projected after every step. The steps end on every instant k T and every output
    sample i dt (T and dt need not divide each other), at most ``monitor.dt`` [s] long
    (:func:`digital_step`, updated by the loop as the plant's poles move).
    Records per sample the torque held from that instant on (right-continuous, as psi_hat is),
    the motors' last encoder reading and ``tau_peak``: each motor's largest |torque| held at any
    instant of [t[i-1], t[i]] (at 200 Hz a 20 ms sample sees one hold in four: the peak and the
    saturation must not depend on the sampling)."""
    period = system.control_period
    tol = SAME_INSTANT * period
    project = system.project if settings.drift_compensation else _identity
    active = system.arm.active
    n, nv, n_motors = len(t), system.nv, len(active)
    tau, sensed = np.full((n, nv), np.nan), np.full((n, n_motors), np.nan)
    peak = np.full((n, n_motors), np.nan)
    traj.extra["per_sample"] = {"tau": tau, "theta_sensed": sensed, "tau_peak": peak}
    x = system.sample(x, 0.0)
    tau[0], sensed[0] = system.held_tau, system.sampler.sensed
    peak[0] = np.abs(tau[0, active])
    t_now, k = 0.0, 0  # the time reached and the controller's instants passed
    for i in range(1, n):
        held = np.abs(tau[i - 1, active])  # the hold in effect from t[i-1]
        while True:
            t_tick = (k + 1) * period
            tick = t_tick <= t[i] + tol
            target = t_tick if t_tick < t[i] - tol else t[i]
            steps = max(1, math.ceil((target - t_now) / monitor.dt - 1e-9))
            h = (target - t_now) / steps
            for _ in range(steps):
                x = project(integrate.rk4_step(system.rhs, x, h, None))
            traj.steps += steps
            t_now = target
            if tick:
                k += 1
                x = system.sample(x, k * period)
                np.maximum(held, np.abs(system.held_tau[active]), out=held)
            if target == t[i]:
                break
        tau[i], sensed[i] = system.held_tau, system.sampler.sensed
        peak[i] = held
        yield i, x


_STEPPERS = {"rk4": _rk4_samples, "adaptive": _adaptive_samples, "radau": _radau_samples}
