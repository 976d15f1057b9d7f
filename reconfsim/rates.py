"""The state derivative x' = [q', q'', psi_hat'] as one compiled kernel per evaluation.

The Pinocchio quantities (M, V, the EE Jacobians and bias acceleration, Phi at the estimate) are
computed by the caller; everything after them (the estimator (13), the controller (12) and the
projection dynamics (9)) runs here in one numba call, so the hot path pays one dispatch.
Joint order is Pinocchio's; x = [q (nq), q' (nv), psi_hat (k)] with nq = nv (1-DOF joints).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .control import reconfiguration_torque
from .dynamics import projected_acceleration
from .errors import SingularConfigurationError
from .estimator import passive_rate_terms


@njit(cache=True)
def check_finite(x):
    """Raise SingularConfigurationError on NaN or inf in x (else a factorization would fail with
    a vaguer message); inside the kernel it costs nothing next to the Python-level check."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            raise SingularConfigurationError("the state became non-finite (NaN or inf)")


@njit(cache=True)
def free_rates(x, M, V, J, gamma, rows):
    """x' = [q', q''] of the unactuated docked arm (tau = 0), Eq. (9).

    Args:
        x: [q, q'] (2 nv,).
        M, V: inertia and nonlinear effects at (q, q').
        J, gamma: the EE Jacobian (6 x nv) and bias acceleration (6,) in LOCAL.
        rows: the constrained directions (r,) into the 6-vectors.
    """
    check_finite(x)
    nv = M.shape[0]
    v = x[nv:2 * nv]
    qdd, _ = projected_acceleration(M, V, J[rows], gamma[rows], np.zeros(nv))
    out = np.empty(2 * nv)
    out[:nv] = v
    out[nv:] = qdd
    return out


@njit(cache=True)
def control_rates(v, psi_hat, J_hat, phi_hat, g_hat, rows, active, passive, psi_d, psi_d_dot,
                  kp, kd, K_omega, rcond, damping, effort):
    """(tau (nv,), psi_hat' (k,)): the estimator (13) and the corrected law (12) at q_hat.

    The law's derivative acts on the kinematic rate Q theta'; the estimator adds its closure
    correction to psi_hat' only (see :mod:`reconfsim.control`).

    Args:
        v: joint velocities; only theta' = v[active] is read (the sensed part).
        psi_hat: the estimate (k,).
        J_hat, phi_hat: the EE Jacobian (6 x nv) and log6 error (6,) at q_hat = (theta, psi_hat).
        g_hat: G(q_hat) (nv,).
        rows: the constrained directions (r,) into the 6-vectors.
        active, passive: index arrays of theta and psi in v.
        psi_d, psi_d_dot: the setpoint and its rate at this instant (k,) [m, rad], [m/s, rad/s]
            (a step: psi_d_dot = 0).
        kp, kd, K_omega, rcond, damping, effort: the law (see
            :class:`reconfsim.simulate.ControlLaw`); damping [N m s/rad] of the self-motion
            (r < n); effort (6,) [N m], inf for no limit.
    """
    A_hat = J_hat[rows]
    kinematic, correction = passive_rate_terms(A_hat, phi_hat[rows], v, K_omega, active,
                                               passive)
    # tracking: u = -Kp (psi_hat - psi_d(t)) - Kd (Q theta' - psi_d'(t)) + g_psi
    tau = reconfiguration_torque(A_hat, psi_hat, kinematic - psi_d_dot, v[active], psi_d, kp,
                                 kd, g_hat, active, passive, rcond, damping, effort)
    return tau, kinematic + correction


@njit(cache=True)
def closed_loop_rates(x, M, V, J, gamma, J_hat, phi_hat, g_hat, rows, active, passive, psi_d,
                      psi_d_dot, kp, kd, K_omega, rcond, damping, effort):
    """x' = [q', q'', psi_hat'] under the corrected reconfiguration law and estimator.

    Args:
        x: [q, q', psi_hat] (2 nv + k,).
        M, V, J, gamma, rows: as in :func:`free_rates`, at the true (q, q').
        J_hat, phi_hat, g_hat, active, passive, psi_d, psi_d_dot, kp, kd, K_omega, rcond,
            damping, effort: as in :func:`control_rates`.
    """
    check_finite(x)
    nv = M.shape[0]
    k = passive.shape[0]
    v = x[nv:2 * nv]
    tau, psi_hat_dot = control_rates(v, x[2 * nv:], J_hat, phi_hat, g_hat, rows, active,
                                     passive, psi_d, psi_d_dot, kp, kd, K_omega, rcond,
                                     damping, effort)
    qdd, _ = projected_acceleration(M, V, J[rows], gamma[rows], tau)
    out = np.empty(2 * nv + k)
    out[:nv] = v
    out[nv:2 * nv] = qdd
    out[2 * nv:] = psi_hat_dot
    return out
