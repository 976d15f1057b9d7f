"""The reconfiguration law, Eqs. (11)-(12), in the corrected form of PHYSICS.md section 1, with the
derivative on the measured kinematic rate and motor torque limits.

u = -K_p (psi_hat - psi_d(t)) - K_d (Q(theta, psi_hat) theta' - psi_d'(t)) + g_psi,
tau_theta = sat(pinv(P_aa) P_ap u + g_theta),   tau_psi = 0,

with P (7), Q = -pinv(A_psi) A_theta and g evaluated at the estimate q_hat = (theta, psi_hat):
the passive joints have no sensors. The derivative acts on Q theta', the passive rate the
measured theta' implies through the closure; the estimator's correction -A_psi^T K_omega Phi
(Eq. 13) stays in psi_hat' only (on the derivative it kicks th1 to ~80 N m at t = 0 when the
estimate starts off). Unsaturated, P [tau_theta; 0] = P G + P [0; u_pd]: gravity compensation
plus a PD force on the passive coordinates. sat clips each motor at its URDF ``effort``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..chain.projection import projector_parts
from ..core.dense import (cholesky, cholesky_solve_vector, gram, lu_solve_matrix, matvec,
                          spd_solve_vector)

# pinv(P_aa) cut-off: P_aa has rank n + 2m - r (4 for the paper's case), its zero eigenvalues are
# round-off (~1e-16) and its smallest true one is O(0.1) away from singularities.
PINV_RCOND = 1e-8
# The self-motion damping's default [N m s/rad] (r < n). The self-motion of the canonical arm
# docked through a revolute joint has an inertia of 0.02-0.1 kg m^2 along the unfold, so its pole
# -d/I stays within -30..-170 1/s: the drift is gone in tens of ms, and the pole stays inside
# RK4's reach at 5 ms (|lambda| dt < 2.8) and near the loop's own fastest (-214 1/s). d = 10 put
# it at -557 1/s, d = 30 at -816 1/s: refused for RK4 at 5 ms.
SELF_MOTION_DAMPING = 3.0


@njit(cache=True)
def reconfiguration_torque(A_hat, psi_hat, psi_rate, theta_rate, psi_d, kp, kd, g_hat, active,
                           passive, rcond, damping, effort):
    """Generalized forces of Eq. (12), corrected (see PHYSICS.md): passive entries exactly 0.

    tau_theta = pinv(P_aa) P_ap u + g_theta, clipped to +-effort. With r = n (A_theta square)
    this is computed as the minimum-norm solution of Q^T tau = u, Q = -A_theta^-1 A_psi
    (PHYSICS.md section 1): the same vector without P or an SVD. Otherwise (r < n) P_aa is
    formed and pseudo-inverted, and the self-motion is damped (:func:`self_motion_damping`):
    Eq. (12) drives psi only, and the n - r motions of theta that leave psi still would be left
    to drift.

    Args:
        A_hat: constraint Jacobian at q_hat (r x nv).
        psi_hat: the estimated passive coordinates (k,) [m, rad].
        psi_rate: the derivative term's input: the measured kinematic passive rate
            Q(theta, psi_hat) theta' less the setpoint's rate psi_d'(t) (k,) [m/s, rad/s].
        psi_d: the setpoint psi_d(t) (k,) [m, rad].
        kp, kd: gains per passive coordinate (k,) [N/m or N m/rad], [N s/m or N m s/rad].
        g_hat: gravity torques G(q_hat) (nv,) [N, N m].
        active, passive: index arrays of theta and psi in v.
        theta_rate: the measured theta' (n,) [rad/s] (read when r < n).
        rcond: relative cut-off of pinv(P_aa) (used when r < n).
        damping: the self-motion damping d [N m s/rad] (used when r < n).
        effort: motor torque limits per active joint (6,) [N m]; inf: no saturation.

    Returns:
        tau (nv,) [N, N m].
    """
    u = -kp * (psi_hat - psi_d) - kd * psi_rate + g_hat[passive]
    n, k = active.shape[0], passive.shape[0]
    A_theta = np.empty((A_hat.shape[0], n))
    for i in range(A_hat.shape[0]):
        for j in range(n):
            A_theta[i, j] = A_hat[i, active[j]]
    if A_hat.shape[0] == n:
        # Q = -A_theta^-1 A_psi, column by column; tau_theta = Q (Q^T Q)^-1 u
        A_psi = np.empty((n, k))
        for i in range(n):
            for c in range(k):
                A_psi[i, c] = -A_hat[i, passive[c]]
        Q = lu_solve_matrix(A_theta, A_psi)
        H = gram(np.ascontiguousarray(Q.T))  # Q^T Q
        tau_theta = matvec(Q, cholesky_solve_vector(cholesky(H), u))
    else:
        tau_theta = (_pinv_form(A_hat, u, active, passive, rcond)
                     - self_motion_damping(A_theta, theta_rate, damping))
    tau = np.zeros(A_hat.shape[1])
    for i in range(active.shape[0]):
        value = tau_theta[i] + g_hat[active[i]]
        # motor saturation at the URDF effort; a NaN passes (clipped it would look finite)
        if value > effort[i]:
            value = effort[i]
        elif value < -effort[i]:
            value = -effort[i]
        tau[active[i]] = value
    return tau


@njit(cache=True)
def self_motion_damping(A_theta, theta_rate, damping):
    """d N_theta theta', N_theta = I - A_theta^+ A_theta: the part of theta' that moves no
    passive coordinate (A_theta theta' = 0 with psi' = 0), times d.

    Its negative is dissipative: along a motion of the closed chain, theta' = -A_theta^+ A_psi
    psi' + N_theta z, so its power is -d |N_theta theta'|^2 <= 0 and it does no work on the
    motions that move psi with z = 0 (N_theta A_theta^+ = 0). psi still feels it through the
    inertia that couples z and psi, as it feels any motion of z. At the estimate (A_theta at
    q_hat): exact when psi_hat = psi.
    """
    along = A_theta.T @ spd_solve_vector(A_theta @ A_theta.T, A_theta @ theta_rate)
    return damping * (theta_rate - along)


@njit(cache=True)
def _pinv_form(A_hat, u, active, passive, rcond):
    """pinv(P_aa) P_ap u with P = I - A^+ A, Eq. (7), at q_hat."""
    P = projector_parts(A_hat)[1]
    P_aa = P[active][:, active]
    P_ap = P[active][:, passive]
    return np.linalg.pinv(P_aa, rcond) @ (P_ap @ u)


@njit(cache=True)
def feedforward_force(A_hat, tau, force, active, passive, nv):
    """The generalized force (nv,) that the law compensates as it does gravity (in place of
    G(q_hat) while a timed path lasts) for a feedforward of motor torques ``tau`` (n_a,) meant to
    give the generalized force ``force`` (k,) on psi: tau on the motors, and on psi the part of
    ``force`` that tau does not give at the estimate, force - Q_hat^T tau (Q_hat = -A_theta^-1
    A_psi at q_hat, r = n). The law's torque is then tau plus the minimum-norm torque of that
    remainder (and of its PD force): exactly ``force`` on psi whatever internal forces tau
    holds, so a feedforward interpolated between two points of a path keeps its force to second
    order, where its internal forces (which differ from point to point) alone would spoil it at
    first order."""
    n = active.shape[0]
    A_theta = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            A_theta[i, j] = A_hat[i, active[j]]
    # Q^T tau = -A_psi^T A_theta^-T tau
    w = np.linalg.solve(A_theta.T, tau)
    out = np.zeros(nv)
    for j in range(n):
        out[active[j]] = tau[j]
    for c in range(passive.shape[0]):
        given = 0.0
        for i in range(n):
            given -= A_hat[i, passive[c]] * w[i]
        out[passive[c]] = force[c] - given
    return out
