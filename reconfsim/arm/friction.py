"""Joint friction of the plant: viscous + regularized Coulomb on the unlocked passive joints (the
cylinders' seals and bearings) and on the motors (gears and bearings).

f_i(v_i) = -b_i v_i - F_c,i tanh(v_i / v_s)   [N or N m],

a generalized force in v's order (Pinocchio's). The Coulomb part is regularized: tanh(v / v_s)
replaces sign(v), so the force is smooth and the run integrable by the error-controlled
methods; the price is a creep: under a steady push F < F_c a joint slides at
v = v_s atanh(F / F_c), not 0 (with the default v_s = 1e-4 m/s, 1.5 mm over 10 s at
F = 0.9 F_c). Its stiffness, F_c / v_s [N s/m] over the joint's inertia, is a fast real pole
(-1e4 1/s for 1 N over 1 kg at v_s = 1e-4): the L-stable Radau integrator takes it in its stride,
fixed-step RK4 is refused by its step-size check.

The coefficients are the model's data: the URDF's ``<dynamics damping="b" friction="F_c"/>`` of
each joint (Pinocchio's ``model.damping`` and ``model.friction``), overridden per joint by a
scenario's ``[friction]`` table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

# The regularization velocity [m/s, rad/s] of the Coulomb part when the scenario gives none.
VELOCITY_SCALE = 1e-4


@njit(cache=True)
def friction_force(v, viscous, coulomb, velocity_scale):
    """f (nv,) = -b v - F_c tanh(v / v_s) [N, N m] at the joint velocities v (nv,)."""
    out = np.empty(v.shape[0])
    for i in range(v.shape[0]):
        out[i] = -viscous[i] * v[i] - coulomb[i] * np.tanh(v[i] / velocity_scale)
    return out


@dataclass(frozen=True)
class JointFriction:
    """Friction coefficients per joint, in v's order.

    Attributes:
        viscous: b (nv,) [N s/m, N m s/rad] >= 0.
        coulomb: F_c (nv,) [N, N m] >= 0.
        velocity_scale: v_s [m/s, rad/s] > 0 of the tanh regularization (one for all joints).
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    velocity_scale: float = VELOCITY_SCALE

    @property
    def any(self) -> bool:
        """True when some coefficient is not zero (else the plant is frictionless, and nothing
        is added to its equations: runs stay bit for bit those without friction)."""
        return bool(np.any(self.viscous) or np.any(self.coulomb))

    def force(self, v: np.ndarray) -> np.ndarray:
        """f(v) (nv,) [N, N m]: one compiled call (the right-hand side's)."""
        return friction_force(v, self.viscous, self.coulomb, self.velocity_scale)

    def forces(self, V: np.ndarray) -> np.ndarray:
        """f at every row of V (N, nv) [N, N m], as one array expression (the results')."""
        return -self.viscous * V - self.coulomb * np.tanh(V / self.velocity_scale)

    @classmethod
    def of_model(cls, model, velocity_scale: float = VELOCITY_SCALE) -> "JointFriction":
        """The URDF's ``<dynamics damping friction>`` of every joint of a Pinocchio model."""
        return cls(np.array(model.damping, dtype=float), np.array(model.friction, dtype=float),
                   float(velocity_scale))
