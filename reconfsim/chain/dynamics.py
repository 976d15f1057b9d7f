"""Closed-chain forward dynamics by the projection method, Eqs. (1), (7), (9), (10), (20), for any
closure set (the arm's dock and closures, or a mechanism's loops).

One Pinocchio pass (``computeAllTerms``) per evaluation gives M, V = C(q, v) v + G(q) and, per
frame the closures read, the Jacobian and bias acceleration; the closures' rows and the small
dense algebra run in one numba kernel. Joint order is Pinocchio's; spatial vectors are
[linear; angular].
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from .closures import ClosureSet
from .projection import closed_chain_acceleration
from .rows import stack_motion

FULL_RANK = -1.0  # the ``rtol`` of reconfsim.chain.projection for closures of full row rank


@njit(cache=True)
def projected_acceleration(M, V, A, gamma, tau):
    """(q'' (nv,), lambda (m,)) of Eqs. (9)-(10) for A of full row rank: M_C q'' = P (tau - V)
    + C_C q', M_C = M + P M - (P M)^T, C_C q' = -M A^+ (A' q'); lambda, the closures' force
    along their rows (the dock's wrench on the EE in the EE frame [N; N m]), solves
    M q'' + V = tau + A^T lambda (:func:`reconfsim.chain.projection.closed_chain_acceleration`)."""
    qdd, lam, _ = closed_chain_acceleration(M, V, A, gamma, tau, FULL_RANK)
    return qdd, lam


@njit(cache=True)
def slot_acceleration(M, V, J, acc, R, p, v, layout, tau, rtol):
    """(q'', lambda, rank) of Eqs. (9)-(10) from the closures' gathered slots (one dispatch)."""
    A, gamma = stack_motion(J, acc, R, p, v, layout[0], layout[1], layout[2], layout[3],
                            layout[4])
    return closed_chain_acceleration(M, V, A, gamma, tau, rtol)


class ClosedChainDynamics:
    """q'' = f(q, q', tau) on the constraint manifold of a closure set.

    Args:
        closures: the closures (for the arm, its :class:`reconfsim.arm.dock.DockConstraint`).
        rank_rtol: None: the closures keep full row rank (Cholesky); a number: the SVD rank
            threshold of :mod:`reconfsim.chain.projection` (redundant closures, singular positions).
    """

    def __init__(self, closures: ClosureSet, rank_rtol: float | None = None):
        self.constraint = self.closures = closures
        self.model = closures.model
        self.data = self.model.createData()
        self.rtol = FULL_RANK if rank_rtol is None else float(rank_rtol)
        self._terms = closures.buffers()

    def evaluate(self, q: np.ndarray, v: np.ndarray,
                 tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q'' [m/s^2, rad/s^2] (nv,), the closures' force along their rows (m,)).

        Implements Eqs. (9)-(10): one Pinocchio pass, then :func:`slot_acceleration`.
        """
        model, data, c = self.model, self.data, self.closures
        pin.computeAllTerms(model, data, q, v)  # M, nle, joint Jacobians, data.a at q'' = 0
        b = c.gather_motion(data, self._terms)
        qdd, lam, _ = slot_acceleration(data.M, data.nle, b.J, b.acc, b.R, b.p, v, c.layout,
                                        tau, self.rtol)
        return qdd, lam

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' of Eq. (9) [m/s^2, rad/s^2] (nv,)."""
        return self.evaluate(q, v, tau)[0]

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """K = 1/2 q'^T M q' [J], Eq. (20)."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N, N m] (nv,)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
