"""Force elements of a mechanism: point-to-point springs/dampers and joint torques.

Each element adds a generalized force (nv,) [N, N m] to tau of the equations of motion
M q'' + V = tau + A^T lambda, and says how much energy it stores (springs) or has done (torques),
so that an energy balance K + U + D - W = const can be checked (D: what the dampers dissipated,
integrated from the sampled power by the caller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from ..core.errors import ReconfsimError

WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class Spring:
    """A linear spring (and viscous damper) between the origins of two frames.

    Force on frame ``a``'s origin, with d = p_a - p_b in B, L = |d|, u = d / L:
    F_a = -(stiffness (L - rest_length) + damping u . d') u, and -F_a on b's origin.

    Attributes:
        a, b: frame names (a frame of the ground, e.g. a fixed link, anchors it).
        stiffness [N/m]; rest_length [m]; damping [N s/m].
    """

    a: str
    b: str
    stiffness: float
    rest_length: float
    damping: float = 0.0


@dataclass(frozen=True)
class JointTorque:
    """A generalized force on one joint: tau(t) = value + amplitude sin(2 pi frequency t + phase).

    Attributes:
        joint: the joint's name; value [N m or N]; amplitude [N m or N]; frequency [Hz];
        phase [rad].
    """

    joint: str
    value: float
    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0

    @property
    def time_dependent(self) -> bool:
        return self.amplitude != 0.0

    def at(self, t: float) -> float:
        """tau(t) [N m or N]."""
        if self.amplitude == 0.0:
            return self.value
        return self.value + self.amplitude * math.sin(2.0 * math.pi * self.frequency * t
                                                      + self.phase)


class ForceSet:
    """All force elements of one model, bound to frame and joint ids.

    Args:
        model: the mechanism's model.
        springs, torques: the declared elements.
    """

    def __init__(self, model: pin.Model, springs: Sequence[Spring] = (),
                 torques: Sequence[JointTorque] = (), source: str = "forces"):
        self.model = model
        self.springs = tuple(springs)
        self.torques = tuple(torques)
        self.spring_frames = []
        for i, s in enumerate(self.springs):
            for which, name in (("a", s.a), ("b", s.b)):
                if not model.existFrame(name):
                    raise ReconfsimError.at(source, f"spring[{i}].{which}",
                                            f"no frame {name!r} in the model")
            if s.a == s.b:
                raise ReconfsimError.at(source, f"spring[{i}].b", "must differ from a")
            self.spring_frames.append((model.getFrameId(s.a), model.getFrameId(s.b)))
        self.torque_index = []
        names = list(model.names)
        for i, tq in enumerate(self.torques):
            if tq.joint not in names[1:]:
                raise ReconfsimError.at(source, f"torque[{i}].joint", f"no joint {tq.joint!r}; "
                                        "allowed: " + ", ".join(names[1:]))
            self.torque_index.append(model.joints[model.getJointId(tq.joint)].idx_v)
        self.time_dependent = any(tq.time_dependent for tq in self.torques)

    def _spring_geometry(self, data: pin.Data, k: int):
        fa, fb = self.spring_frames[k]
        d = (pin.updateFramePlacement(self.model, data, fa).translation
             - pin.updateFramePlacement(self.model, data, fb).translation)
        return d, math.sqrt(d @ d)

    def generalized(self, data: pin.Data, t: float, v: np.ndarray,
                    out: np.ndarray) -> np.ndarray:
        """tau (nv,) [N, N m] at time t [s]; ``data`` holds joint placements and Jacobians at q
        (``computeAllTerms`` or ``computeJointJacobians``). Overwrites ``out``."""
        out[:] = 0.0
        for k, s in enumerate(self.springs):
            fa, fb = self.spring_frames[k]
            d, L = self._spring_geometry(data, k)
            J = (pin.getFrameJacobian(self.model, data, fa, WORLD_ALIGNED)[:3]
                 - pin.getFrameJacobian(self.model, data, fb, WORLD_ALIGNED)[:3])
            u = d / L
            F = -(s.stiffness * (L - s.rest_length) + s.damping * (u @ (J @ v))) * u
            out += J.T @ F
        for idx, tq in zip(self.torque_index, self.torques):
            out[idx] += tq.at(t)
        return out

    def spring_energy(self, data: pin.Data) -> float:
        """U = sum 1/2 k (L - L0)^2 [J] at the placements in ``data``."""
        U = 0.0
        for k, s in enumerate(self.springs):
            L = self._spring_geometry(data, k)[1]
            U += 0.5 * s.stiffness * (L - s.rest_length) ** 2
        return U

    def damper_power(self, data: pin.Data, v: np.ndarray) -> float:
        """Power the dampers dissipate, sum c (u . d')^2 >= 0 [W]."""
        P = 0.0
        for k, s in enumerate(self.springs):
            if s.damping == 0.0:
                continue
            fa, fb = self.spring_frames[k]
            d, L = self._spring_geometry(data, k)
            J = (pin.getFrameJacobian(self.model, data, fa, WORLD_ALIGNED)[:3]
                 - pin.getFrameJacobian(self.model, data, fb, WORLD_ALIGNED)[:3])
            P += s.damping * ((d / L) @ (J @ v)) ** 2
        return P

    def torque_power(self, t: float, v: np.ndarray) -> float:
        """sum tau_j(t) q'_j [W]."""
        return sum(tq.at(t) * v[idx] for idx, tq in zip(self.torque_index, self.torques))

    def constant_torque_work(self, q: np.ndarray, q0: np.ndarray) -> float:
        """Work [J] of the constant parts of the torques from q0 to q: value (q_j - q0_j), exact
        for 1-DOF joints (q_j is the joint coordinate)."""
        return sum(tq.value * (q[idx] - q0[idx]) for idx, tq in zip(self.torque_index,
                                                                   self.torques))
