"""The reconfiguration law, Eqs. (11)-(12), in the corrected form of PHYSICS.md section 1.

u = -K_p (psi_hat - psi_d) - K_d psi_hat' + g_psi,   tau_theta = pinv(P_aa) P_ap u + g_theta,
tau_psi = 0, with P (7) and g evaluated at the estimate q_hat = (theta, psi_hat): the passive
joints have no sensors. Then P [tau_theta; 0] = P G + P [0; u_pd]: gravity compensation plus a
PD force on the passive coordinates.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# pinv(P_aa) cut-off: P_aa has rank n + 2m - r (4 for the paper's case), its zero eigenvalues are
# round-off (~1e-16) and its smallest true one is O(0.1) away from singularities.
PINV_RCOND = 1e-8


@njit(cache=True)
def reconfiguration_torque(A_hat, psi_hat, psi_hat_dot, psi_d, kp, kd, g_hat, active, passive,
                           rcond):
    """Generalized forces of Eq. (12), corrected (see PHYSICS.md): passive entries exactly 0.

    Args:
        A_hat: constraint Jacobian at q_hat (r x nv).
        psi_hat, psi_hat_dot: the estimated passive state (k,) [m, rad], [m/s, rad/s].
        psi_d: target (k,) [m, rad].
        kp, kd: gains per passive coordinate (k,) [N/m or N m/rad], [N s/m or N m s/rad].
        g_hat: gravity torques G(q_hat) (nv,) [N, N m].
        active, passive: index arrays of theta and psi in v.
        rcond: relative cut-off of pinv(P_aa).

    Returns:
        tau (nv,) [N, N m].
    """
    n = A_hat.shape[1]
    A_pinv = np.linalg.solve(A_hat @ A_hat.T, A_hat).T
    P = np.eye(n) - A_pinv @ A_hat  # Eq. (7) at q_hat
    na, k = active.shape[0], passive.shape[0]
    u = np.empty(k)
    for j in range(k):
        u[j] = -kp[j] * (psi_hat[j] - psi_d[j]) - kd[j] * psi_hat_dot[j] + g_hat[passive[j]]
    P_aa = np.empty((na, na))
    P_ap = np.empty((na, k))
    for i in range(na):
        for j in range(na):
            P_aa[i, j] = P[active[i], active[j]]
        for j in range(k):
            P_ap[i, j] = P[active[i], passive[j]]
    tau_theta = np.linalg.pinv(P_aa, rcond) @ (P_ap @ u)
    tau = np.zeros(n)
    for i in range(na):
        tau[active[i]] = tau_theta[i] + g_hat[active[i]]
    return tau


@njit(cache=True)
def printed_torque(A_hat, psi_hat, psi_hat_dot, psi_d, kp, kd, g_hat, active, passive, rcond):
    """Eq. (12) as the paper prints it (positive PD feedback), for demonstrating that it diverges.

    Same arguments as :func:`reconfiguration_torque`.
    """
    return reconfiguration_torque(A_hat, psi_hat, psi_hat_dot, psi_d, -kp, -kd, g_hat, active,
                                  passive, rcond)
