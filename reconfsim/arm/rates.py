"""The state derivative x' = [q', q'', psi_hat'] as one compiled kernel per evaluation.

The Pinocchio quantities (M, V, and per frame a closure reads: its Jacobian, bias acceleration
and pose at q; its Jacobian, pose and the welds' logs at the estimate) are gathered by the caller
(:meth:`reconfsim.chain.closures.ClosureSet.gather_motion`, ``gather_pose``); everything after
them (the
closures' rows, :mod:`reconfsim.chain.rows`; the estimator (13), the controller (12) and the
projection dynamics (9)) runs here in one numba call, so the hot path pays one dispatch.
Joint order is Pinocchio's; x = [q (nq), q' (nv), psi_hat (k)] with nq = nv (1-DOF joints).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..chain.projection import closed_chain_acceleration
from ..chain.rows import stack_jacobian, stack_motion, stack_residual
from ..core.errors import SingularConfigurationError
from .control import feedforward_force, reconfiguration_torque
from .estimator import passive_rate_terms

@njit(cache=True)
def check_finite(x):
    """Raise SingularConfigurationError on NaN or inf in x (else a factorization would fail with
    a vaguer message); inside the kernel it costs nothing next to the Python-level check."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            raise SingularConfigurationError("the state became non-finite (NaN or inf)")


@njit(cache=True)
def free_rates(x, M, V, J, acc, R, p, layout):
    """x' = [q', q''] of the unactuated closed chain (tau = 0), Eq. (9).

    Args:
        x: [q, q'] (2 nv,).
        M, V: inertia and nonlinear effects at (q, q').
        J, acc, R, p: the closures' slots at (q, q') (:class:`reconfsim.chain.closures.Terms`).
        layout: the closure set's (kind, a, t, start, axes).
    """
    check_finite(x)
    nv = M.shape[0]
    v = x[nv:2 * nv]
    A, gamma = stack_motion(J, acc, R, p, v, layout[0], layout[1], layout[2], layout[3],
                            layout[4])
    qdd = closed_chain_acceleration(M, V, A, gamma, np.zeros(nv))[0]
    out = np.empty(2 * nv)
    out[:nv] = v
    out[nv:] = qdd
    return out


@njit(cache=True)
def held_rates(x, M, V, J, acc, R, p, layout, tau, k):
    """x' = [q', q'', 0 (k,)] of the docked arm under a torque tau (nv,) held by a digital
    controller (zero-order hold): Eq. (9) with tau fixed; the estimate psi_hat (k,) is the
    controller's, updated at its sampling instants only."""
    check_finite(x)
    nv = M.shape[0]
    v = x[nv:2 * nv]
    A, gamma = stack_motion(J, acc, R, p, v, layout[0], layout[1], layout[2], layout[3],
                            layout[4])
    out = np.zeros(2 * nv + k)
    out[:nv] = v
    out[nv:2 * nv] = closed_chain_acceleration(M, V, A, gamma, tau)[0]
    return out


@njit(cache=True)
def estimate_rows(Jh, Rh, ph, logs_h, layout, ref_p):
    """(A, Phi) at the estimate q_hat from its gathered slots: what the controller can compute."""
    kind, a, t, start, axes = layout
    return (stack_jacobian(Jh, Rh, ph, kind, a, t, start, axes),
            stack_residual(ph, logs_h, kind, a, t, ref_p, start, axes))


@njit(cache=True)
def control_rates(v, psi_hat, A_hat, phi_hat, g_hat, active, passive, psi_d, psi_d_dot,
                  kp, kd, K_omega, rcond, damping, effort):
    """(tau (nv,), psi_hat' (k,)): the estimator (13) and the corrected law (12) at q_hat.

    The law's derivative acts on the kinematic rate Q theta'; the estimator adds its closure
    correction to psi_hat' only (see :mod:`reconfsim.arm.control`).

    Args:
        v: joint velocities; only theta' = v[active] is read (the sensed part).
        psi_hat: the estimate (k,).
        A_hat, phi_hat: the closures' stacked Jacobian (r x nv) and residual (r,) at
            q_hat = (theta, psi_hat).
        g_hat: G(q_hat) (nv,).
        active, passive: index arrays of theta and psi in v.
        psi_d, psi_d_dot: the setpoint and its rate at this instant (k,) [m, rad], [m/s, rad/s]
            (a step: psi_d_dot = 0).
        kp, kd, K_omega, rcond, damping, effort: the law (see
            :class:`reconfsim.arm.closed_loop.ControlLaw`); damping [N m s/rad] of the self-motion
            (r < n); effort (n,) [N m], inf for no limit.
    """
    kinematic, correction = passive_rate_terms(A_hat, phi_hat, v, K_omega, active, passive)
    # tracking: u = -Kp (psi_hat - psi_d(t)) - Kd (Q theta' - psi_d'(t)) + g_psi
    tau = reconfiguration_torque(A_hat, psi_hat, kinematic - psi_d_dot, v[active], psi_d, kp,
                                 kd, g_hat, active, passive, rcond, damping, effort)
    return tau, kinematic + correction


@njit(cache=True)
def compensated_force(A_hat, g_hat, ff_tau, ff_force, active, passive):
    """What the law compensates at q_hat: G(q_hat), or while a timed path lasts (``ff_tau``
    not empty) its feedforward's generalized force in its place
    (:func:`reconfsim.arm.control.feedforward_force`)."""
    if ff_tau.shape[0] == 0:
        return g_hat
    return feedforward_force(A_hat, ff_tau, ff_force, active, passive, g_hat.shape[0])


@njit(cache=True)
def closed_loop_rates(x, M, V, J, acc, R, p, Jh, Rh, ph, logs_h, g_hat, ff_tau, ff_force, layout,
                      ref_p, active, passive, psi_d, psi_d_dot, kp, kd, K_omega, rcond, damping,
                      effort):
    """x' = [q', q'', psi_hat'] under the corrected reconfiguration law and estimator.

    Args:
        x: [q, q', psi_hat] (2 nv + k,).
        M, V, J, acc, R, p, layout: as in :func:`free_rates`, at the true (q, q').
        Jh, Rh, ph, logs_h: the closures' slots at the estimate q_hat; g_hat: G(q_hat);
            ref_p: the closure set's fixed reference points.
        ff_tau, ff_force: a timed path's feedforward at this instant ((n_a,), (k,)), or empty:
            :func:`compensated_force`.
        active, passive, psi_d, psi_d_dot, kp, kd, K_omega, rcond, damping, effort: as in
            :func:`control_rates`.
    """
    check_finite(x)
    nv = M.shape[0]
    k = passive.shape[0]
    v = x[nv:2 * nv]
    A_hat, phi_hat = estimate_rows(Jh, Rh, ph, logs_h, layout, ref_p)
    g = compensated_force(A_hat, g_hat, ff_tau, ff_force, active, passive)
    tau, psi_hat_dot = control_rates(v, x[2 * nv:], A_hat, phi_hat, g, active, passive,
                                     psi_d, psi_d_dot, kp, kd, K_omega, rcond, damping, effort)
    A, gamma = stack_motion(J, acc, R, p, v, layout[0], layout[1], layout[2], layout[3],
                            layout[4])
    qdd = closed_chain_acceleration(M, V, A, gamma, tau)[0]
    out = np.empty(2 * nv + k)
    out[:nv] = v
    out[nv:2 * nv] = qdd
    out[2 * nv:] = psi_hat_dot
    return out
