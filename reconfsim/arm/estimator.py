"""The passive-joint estimator, Eqs. (13)-(14): psi has no sensors, so it is integrated from the
measured theta' and corrected by the closure error at the estimate (corrected, see PHYSICS.md:
the first line of (13) is the rate).

Index arrays ``active``/``passive`` select theta and psi (psi order) from Pinocchio's v.
Units: Phi mixes [m] and [rad] rows, so K_omega = gain I weighs 1 m of position error like
1 rad of orientation error; the error decays at about gain * lambda_min(A_psi^T A_psi) [1/s].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..core.dense import cholesky, cholesky_solve_vector, matvec


def estimator_gain(gain: float, r: int, W: np.ndarray | None = None) -> np.ndarray:
    """K_omega = W^T K W, Eq. (14), with K = gain * I_r [1/s] and W the weight (default I_r)."""
    W = np.eye(r) if W is None else np.asarray(W, dtype=float)
    return W.T @ (gain * np.eye(r)) @ W


@njit(cache=True)
def passive_rate_terms(A_hat, phi_hat, v, K_omega, active, passive):
    """The two terms of Eq. (13): psi_hat' = Q(theta, psi_hat) theta' - A_psi^T K_omega Phi.

    Args:
        A_hat: constraint Jacobian at q_hat = (theta, psi_hat) (r x nv).
        phi_hat: Phi at q_hat (r,) [m, rad].
        v: joint velocities (nv,); only theta' = v[active] (the sensed part) is read.
        K_omega: estimator gain (r x r) [1/s].
        active, passive: index arrays of theta and psi in v.

    Returns:
        (Q theta', -A_psi^T K_omega Phi), both (k,) [m/s, rad/s], with Q = -pinv(A_psi) A_theta:
        the kinematic rate the measured theta' implies, and the closure correction.
    """
    r, k = A_hat.shape[0], passive.shape[0]
    # pinv(A_psi) b by the normal equations: A_psi has full column rank away from singularities
    b = np.zeros(r)  # A_theta theta'
    for i in range(r):
        s = 0.0
        for j in range(active.shape[0]):
            s += A_hat[i, active[j]] * v[active[j]]
        b[i] = s
    H = np.empty((k, k))  # A_psi^T A_psi
    rhs = np.zeros(k)
    weighted = matvec(K_omega, phi_hat)
    correction = np.zeros(k)
    for a in range(k):
        pa = passive[a]
        for c in range(a + 1):
            pc = passive[c]
            s = 0.0
            for i in range(r):
                s += A_hat[i, pa] * A_hat[i, pc]
            H[a, c] = s
            H[c, a] = s
        s = 0.0
        w = 0.0
        for i in range(r):
            s += A_hat[i, pa] * b[i]
            w += A_hat[i, pa] * weighted[i]
        rhs[a] = s
        correction[a] = -w
    return -cholesky_solve_vector(cholesky(H), rhs), correction
