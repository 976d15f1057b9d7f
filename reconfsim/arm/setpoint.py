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


@dataclass(frozen=True)
class QuinticPath:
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

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(psi_d (N, k), psi_d' (N, k)) at the times t (N,) [s]."""
        out = [self(ti) for ti in t]
        return np.array([a for a, _ in out]), np.array([b for _, b in out])
