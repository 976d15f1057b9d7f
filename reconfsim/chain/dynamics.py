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

@njit(cache=True)
def slot_acceleration(M, V, J, acc, R, p, v, layout, tau):
    """(q'', lambda) of Eqs. (9)-(10) from the closures' gathered slots (one dispatch)."""
    A, gamma = stack_motion(J, acc, R, p, v, layout[0], layout[1], layout[2], layout[3],
                            layout[4])
    return closed_chain_acceleration(M, V, A, gamma, tau)


class ClosedChainDynamics:
    """q'' = f(q, q', tau) on the constraint manifold of a closure set.

    Args:
        closures: the closures, of full row rank (for the arm, its
            :class:`reconfsim.arm.dock.DockConstraint`; a mechanism whose rank drops has
            :class:`reconfsim.chain.mechanism.MechanismSystem`).
    """

    def __init__(self, closures: ClosureSet):
        self.constraint = self.closures = closures
        self.model = closures.model
        self.data = self.model.createData()
        self._terms = closures.buffers()

    def evaluate(self, q: np.ndarray, v: np.ndarray,
                 tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q'' [m/s^2, rad/s^2] (nv,), the closures' force along their rows (m,)).

        Implements Eqs. (9)-(10): one Pinocchio pass, then :func:`slot_acceleration`.
        """
        model, data, c = self.model, self.data, self.closures
        pin.computeAllTerms(model, data, q, v)  # M, nle, joint Jacobians, data.a at q'' = 0
        b = c.gather_motion(data, self._terms)
        return slot_acceleration(data.M, data.nle, b.J, b.acc, b.R, b.p, v, c.layout, tau)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' of Eq. (9) [m/s^2, rad/s^2] (nv,)."""
        return self.evaluate(q, v, tau)[0]

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """K = 1/2 q'^T M q' [J], Eq. (20)."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N, N m] (nv,)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
