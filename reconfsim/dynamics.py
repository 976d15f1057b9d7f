"""Closed-chain forward dynamics by the projection method, Eqs. (1), (7), (9), (10), (20).

One Pinocchio pass (``computeAllTerms``) per evaluation gives M, V = C(q, v) v + G(q), the EE
Jacobian and the EE bias acceleration; the small dense algebra runs in a numba kernel.
Joint order is Pinocchio's; spatial vectors are [linear; angular] in the EE (LOCAL) frame.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from .constraint import DockConstraint, projector_parts

LOCAL = pin.ReferenceFrame.LOCAL


@njit(cache=True)
def projected_acceleration(M, V, A, gamma, tau):
    """q'' from Eqs. (9)-(10) and the constraint wrench.

    M_C q'' = P (tau - V) + C_C q',  M_C = M + P M - (P M)^T,  C_C q' = -M A^+ (A' q'),
    with P = I - A^+ A (7) and A^+ = A^T (A A^T)^-1.

    Args:
        M: joint-space inertia (nv x nv) [kg, kg m, kg m^2].
        V: nonlinear effects C(q, v) v + G(q) (nv,) [N, N m].
        A: constraint Jacobian (r x nv), full row rank.
        gamma: A' q', the EE bias acceleration at q'' = 0 (r,) [m/s^2, rad/s^2].
        tau: generalized forces (nv,) [N, N m].

    Returns:
        (qdd (nv,), lam (r,)): lam is the wrench the dock exerts on the EE in the EE frame,
        [N; N m], solving M q'' + V = tau + A^T lam.
    """
    X, P = projector_parts(A)  # A^+ = X^T, P of Eq. (7)
    PM = P @ M
    M_C = M + PM - PM.T
    rhs = P @ (tau - V) - M @ (X.T @ gamma)
    qdd = np.linalg.solve(M_C, rhs)
    lam = X @ (M @ qdd + V - tau)
    return qdd, lam


class ClosedChainDynamics:
    """The docked arm's dynamics: q'' = f(q, q', tau) on the constraint manifold.

    Args:
        constraint: the docking constraint (arm model, EE frame, dock pose, directions).
    """

    def __init__(self, constraint: DockConstraint):
        self.constraint = constraint
        self.model = constraint.model
        self.data = self.model.createData()
        self.frame = constraint.frame
        self.rows = constraint.sel  # of what constraint.terms returns

    def evaluate(self, q: np.ndarray, v: np.ndarray,
                 tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q'' [m/s^2, rad/s^2] (nv,), docking wrench on the EE in EE frame [N; N m] (r,)).

        Implements Eqs. (9)-(10): one Pinocchio pass, then :func:`projected_acceleration`.
        """
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)  # M, nle, J, and data.a at q'' = 0
        J, gamma = self.constraint.terms(data, v)
        return projected_acceleration(data.M, data.nle, J[self.rows], gamma[self.rows], tau)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' of Eq. (9) [m/s^2, rad/s^2] (nv,)."""
        return self.evaluate(q, v, tau)[0]

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """K = 1/2 q'^T M q' [J], Eq. (20)."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N, N m] (nv,)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
