"""One-step schemes for x' = f(x): classical RK4 and Dormand-Prince 5(4) with dense output.

The Dormand-Prince tableau and its continuous extension are read from ``scipy.integrate.RK45``
(the same method as MATLAB's ode45). scipy's solver objects are not used for stepping because
the closed chain needs a projection onto the constraint manifold after every accepted step,
which they do not allow.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.integrate import RK45

Rhs = Callable[[np.ndarray], np.ndarray]

_A, _B, _C, _E, _P = RK45.A, RK45.B, RK45.C, RK45.E, RK45.P
ORDER_ERROR_ESTIMATE = RK45.error_estimator_order  # 4


def rk4_step(f: Callable, x: np.ndarray, h: float, t: float | None = None) -> np.ndarray:
    """One classical Runge-Kutta step of size h [s]; local error O(h^5).

    Args:
        f: x' = f(x), or x' = f(x, t) when the step's start time ``t`` [s] is given (each stage
            is then evaluated at its own time: t, t + h/2, t + h/2, t + h).
    """
    if t is None:
        k1 = f(x)
        k2 = f(x + (0.5 * h) * k1)
        k3 = f(x + (0.5 * h) * k2)
        k4 = f(x + h * k3)
    else:
        k1 = f(x, t)
        k2 = f(x + (0.5 * h) * k1, t + 0.5 * h)
        k3 = f(x + (0.5 * h) * k2, t + 0.5 * h)
        k4 = f(x + h * k3, t + h)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def dopri5_step(f: Rhs, x: np.ndarray, h: float, k1: np.ndarray,
                K: np.ndarray) -> np.ndarray:
    """One Dormand-Prince step from x with f(x) = k1; fills the stages K (7 x n) in place.

    Returns:
        the 5th-order solution at t + h; K[6] = f(x_new) (first-same-as-last).
    """
    K[0] = k1
    for s in range(1, 6):
        K[s] = f(x + h * (K[:s].T @ _A[s, :s]))
    x_new = x + h * (K[:6].T @ _B)
    K[6] = f(x_new)
    return x_new


def dopri5_error(K: np.ndarray, h: float, scale: np.ndarray) -> float:
    """RMS of the embedded error estimate h K^T E over the tolerance scale (accept if <= 1)."""
    err = h * (K.T @ _E) / scale
    return float(np.sqrt(np.mean(err * err)))


def dopri5_dense(x: np.ndarray, h: float, K: np.ndarray, theta: float) -> np.ndarray:
    """The 4th-order continuous extension at t + theta h, theta in [0, 1]."""
    powers = theta ** np.arange(1, 5)
    return x + h * (K.T @ (_P @ powers))
