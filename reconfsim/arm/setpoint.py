"""A time-parameterised path through waypoints, quintic between them: the reconfiguration
setpoint psi_d(t), psi_d'(t) and the motion controller's joint path q_d(t), q_d'(t), q_d''(t).

Each segment is the minimum-jerk quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (zero speed and
acceleration at both ends); its peak speed is 15/8 of the mean, so a segment of step d_i per
coordinate takes T = max_i 15/8 |d_i| / v_i to keep every |psi_d'_i| <= v_i (the speed limit).
After the last waypoint the path holds it. Coordinates in the caller's order (psi order,
``Arm.passive_names``, for a setpoint; joint order for a motion), SI units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

# peak of s'(tau) over [0, 1], at tau = 1/2: 30 (1/4)(1/4)
QUINTIC_PEAK_RATE = 1.875


@njit(cache=True)
def quintic_state(t, times, points):
    """(position (k,), rate (k,), acceleration (k,)) at t [s] on the path through ``points``
    (n, k) at ``times``."""
    n = times.shape[0]
    k = points.shape[1]
    if t >= times[n - 1]:
        return points[n - 1].copy(), np.zeros(k), np.zeros(k)
    if t <= times[0]:
        return points[0].copy(), np.zeros(k), np.zeros(k)
    i = np.searchsorted(times, t, side="right") - 1
    T = times[i + 1] - times[i]
    tau = (t - times[i]) / T
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / T
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T)
    d = points[i + 1] - points[i]
    return points[i] + s * d, ds * d, dds * d


@njit(cache=True)
def quintic_setpoint(t, times, points):
    """(position, rate) of :func:`quintic_state`: what the reconfiguration law reads."""
    position, rate, _ = quintic_state(t, times, points)
    return position, rate


class _Setpoint:
    """What every setpoint path does with its (position, rate) at t, ``path(t)``."""

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(psi_d (N, k), psi_d' (N, k)) at the times t (N,) [s]."""
        out = [self(ti) for ti in t]
        return np.array([a for a, _ in out]), np.array([b for _, b in out])


@dataclass(frozen=True)
class QuinticPath(_Setpoint):
    """A setpoint through waypoints, quintic on each segment.

    Attributes:
        times: knot times (n,) [s], times[0] = 0, increasing.
        points: the waypoints (n, k) [m, rad], points[0] the start, points[-1] the target.
    """

    times: np.ndarray
    points: np.ndarray

    @classmethod
    def through(cls, points: np.ndarray, speed_limit: np.ndarray) -> "QuinticPath":
        """The path through ``points`` (n, k) whose |psi_d'| peaks at ``speed_limit`` (k,)
        [m/s, rad/s] on each segment's slowest-to-finish coordinate; still segments dropped."""
        points = np.atleast_2d(np.asarray(points, float))
        keep, times = [points[0]], [0.0]
        for p in points[1:]:
            T = float(np.max(QUINTIC_PEAK_RATE * np.abs(p - keep[-1]) / speed_limit))
            if T > 0:
                keep.append(p)
                times.append(times[-1] + T)
        return cls(np.array(times), np.array(keep))

    @classmethod
    def between(cls, start: np.ndarray, goal: np.ndarray, duration: float) -> "QuinticPath":
        """One segment from ``start`` to ``goal`` (k,) in ``duration`` > 0 [s]: the motion
        controller's minimum-jerk joint path."""
        return cls(np.array([0.0, float(duration)]),
                   np.array([np.asarray(start, float), np.asarray(goal, float)]))

    @property
    def duration(self) -> float:
        """When the setpoint reaches the last waypoint [s]."""
        return float(self.times[-1])

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, rate) at t [s]: psi_d, psi_d' for the reconfiguration law."""
        return quintic_setpoint(float(t), self.times, self.points)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, rate, acceleration) at t [s]: q_d, q_d', q_d'' for computed torque."""
        return quintic_state(float(t), self.times, self.points)


@njit(cache=True)
def timed_state(t, times, points, rates, torque_start, torque_end, force_start, force_end):
    """(position (k,), rate (k,), torque (n_a,), force (k,)) at t [s] on a timed path: cubic
    Hermite through the knots' positions and rates (exact for a constant acceleration on each
    interval); the feedforward torque and its generalized force linear from ``*_start[i]`` to
    ``*_end[i]`` in the progress along interval i (the position's share of the chord, the
    Hermite's own: the time's share on an interval that does not move); the last knot held,
    without feedforward, after the end."""
    n = times.shape[0]
    k, m = points.shape[1], torque_start.shape[1]
    if t >= times[n - 1] or t < times[0]:
        i = n - 1 if t >= times[n - 1] else 0
        return points[i].copy(), np.zeros(k), np.zeros(m), np.zeros(k)
    i = np.searchsorted(times, t, side="right") - 1
    h = times[i + 1] - times[i]
    s = (t - times[i]) / h
    s2, s3 = s * s, s * s * s
    position = ((2.0 * s3 - 3.0 * s2 + 1.0) * points[i] + (s3 - 2.0 * s2 + s) * h * rates[i]
                + (3.0 * s2 - 2.0 * s3) * points[i + 1] + (s3 - s2) * h * rates[i + 1])
    rate = ((6.0 * s2 - 6.0 * s) / h * (points[i] - points[i + 1])
            + (3.0 * s2 - 4.0 * s + 1.0) * rates[i] + (3.0 * s2 - 2.0 * s) * rates[i + 1])
    # the feedforward is linear in the progress along the interval's chord, not in time: the
    # torques are smooth in the path's parameter, while the speed (and with it the time taken)
    # can change by orders within an interval (from rest: s. grows as sqrt(s))
    step = points[i + 1] - points[i]
    length = np.dot(step, step)
    w = s
    if length > 0.0:
        m0 = h * np.dot(np.ascontiguousarray(rates[i]), step) / length
        m1 = h * np.dot(np.ascontiguousarray(rates[i + 1]), step) / length
        w = (3.0 * s2 - 2.0 * s3) + (s3 - 2.0 * s2 + s) * m0 + (s3 - s2) * m1
    return (position, rate, torque_start[i] + w * (torque_end[i] - torque_start[i]),
            force_start[i] + w * (force_end[i] - force_start[i]))


@njit(cache=True)
def timed_setpoint(t, times, points, rates, torque_start, torque_end, force_start, force_end):
    """(position, rate) of :func:`timed_state`: what the reconfiguration law reads."""
    position, rate, _, _ = timed_state(t, times, points, rates, torque_start, torque_end,
                                       force_start, force_end)
    return position, rate


@dataclass(frozen=True)
class TimedPath(_Setpoint):
    """A setpoint with its feedforward: psi_d(t), psi_d'(t) through knots, and the motors'
    torques that drive the docked chain along it (a time-optimal timing,
    :mod:`reconfsim.planning.time_optimal`).

    Attributes:
        times: knot times (n,) [s], times[0] = 0, increasing.
        points, rates: psi and psi' at the knots (n, k) [m, rad], [m/s, rad/s].
        torque_start, torque_end: the motors' torque on the path at each interval's ends
            (n - 1, n_a) [N m] in theta order (gravity's share included), linear in between.
        force_start, force_end: the generalized force on psi they give there (n - 1, k)
            [N, N m], Q^T tau: what the law keeps at its estimate between the knots
            (:func:`reconfsim.arm.control.feedforward_force`).
    """

    times: np.ndarray
    points: np.ndarray
    rates: np.ndarray
    torque_start: np.ndarray
    torque_end: np.ndarray
    force_start: np.ndarray
    force_end: np.ndarray

    @property
    def duration(self) -> float:
        """When the setpoint reaches the last knot [s]."""
        return float(self.times[-1])

    def _args(self, t):
        return (float(t), self.times, self.points, self.rates, self.torque_start,
                self.torque_end, self.force_start, self.force_end)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(psi_d, psi_d') at t [s]."""
        return timed_setpoint(*self._args(t))

    def feedforward(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(the motors' torque (n_a,) [N m], its generalized force on psi (k,)) at t [s]; None
        outside [0, duration) (the law's own gravity compensation then)."""
        if not 0.0 <= t < self.times[-1]:
            return None
        return timed_state(*self._args(t))[2:]
