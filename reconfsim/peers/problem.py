"""What every peer simulates: the arm reconfsim expands, docked at the same pose, from the same
state, under the same torque function, measured by the same functions.

Joint order: Pinocchio's (``Arm.joint_names``: th1 th2 cyl1_twist cyl1_length th3 cyl2_twist
cyl2_length th4 th5 th6 for the canonical arm); every joint has one coordinate (q' = v). Each
peer maps its own coordinates to this order by joint name. Frames: the dock pose D and the EE
frame ``ee`` as in :class:`reconfsim.arm.dock.DockConstraint`; Phi = log6(D^-1 oM_ee),
[linear (m); angular (rad)].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

# the unfold's torques are sampled every 1 ms: the loop's fast pole (-89 1/s at the start, an 11 ms
# transient) must be resolved by the linear pieces, or the open-loop run drifts from the unfold
TAU_SAMPLE_S = 0.02
SAMPLE_S = 0.01  # every peer's state is compared at t = 0, 10 ms, 20 ms, ... [s]


@dataclass
class Problem:
    """One case for every peer.

    Attributes:
        name: "free" (tau = 0, the energy test of Sec. 3.1) or "driven" (the unfold's torques).
        urdf: the expanded URDF (unlocked cylinders; the locked model is not used here).
        joint_names: Pinocchio's joint order.
        ee_link: the URDF link of the EE frame (its frame is the link's origin).
        dock: the dock pose D in the world (= the satellite's base frame).
        q0, v0: the initial state [m, rad; m/s, rad/s] on the manifold.
        duration: simulated time [s].
        tau: tau(t) (nv,) [N, N m] in joint order, piecewise linear between ``tau_knots``;
            None for tau = 0.
        tau_knots: (times (N,), torques (N, nv)) behind ``tau``; None for tau = 0.
        passive: indices into q of psi (L1 alpha1 L2 alpha2), psi order.
    """

    name: str
    urdf: str
    joint_names: tuple[str, ...]
    ee_link: str
    dock: pin.SE3
    q0: np.ndarray
    v0: np.ndarray
    duration: float
    tau: Callable[[float], np.ndarray] | None
    tau_knots: tuple[np.ndarray, np.ndarray] | None
    passive: np.ndarray

    @property
    def sample_times(self) -> np.ndarray:
        return np.arange(round(self.duration / SAMPLE_S) + 1) * SAMPLE_S

    def steps_per_sample(self, step: float) -> int:
        """How many fixed steps of ``step`` [s] make one sample; refused unless they divide it."""
        count = round(SAMPLE_S / step)
        if abs(count * step - SAMPLE_S) > 1e-12:
            raise ValueError(f"the step {step} s does not divide the sampling {SAMPLE_S} s")
        return count


def piecewise_linear(times: np.ndarray, values: np.ndarray) -> Callable[[float], np.ndarray]:
    """tau(t) linear between the knots (times (N,), values (N, nv)), held after the last."""
    times, values = np.asarray(times, float), np.asarray(values, float)

    def tau(t: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
        w = min(max((t - times[k]) / (times[k + 1] - times[k]), 0.0), 1.0)
        return (1.0 - w) * values[k] + w * values[k + 1]

    return tau


def build_problems(duration: float = 10.0) -> dict[str, Problem]:
    """The two cases of issue "Side by side with MuJoCo and Drake", gravity off:

    - free: the built-in ``energy`` scenario's start (q'(0) in null(A), K0 = 3.2e-2 J), tau = 0;
    - driven: the built-in ``unfold``'s start and its own torque history tau(t) (sampled every
      20 ms, linear between samples), applied open loop.
    """
    from .. import api
    from ..scenarios.load import load
    from ..docked.experiment import prepare

    out = {}
    free = prepare(load("energy"))
    unfold_run = api.run("unfold", [f"sim.duration={duration!r}", f"sim.dt={TAU_SAMPLE_S!r}"],
                         plots=False)
    unfold = prepare(load("unfold", [f"sim.duration={duration!r}"]))
    for name, exp in (("free", free), ("driven", unfold)):
        arm, nq = exp.arm, exp.system.nq
        frame = arm.model.frames[arm.ee_frame]
        knots = ((unfold_run.arrays["t"], unfold_run.arrays["tau"]) if name == "driven"
                 else None)
        out[name] = Problem(
            name=name, urdf=arm.urdf, joint_names=arm.joint_names, ee_link=frame.name,
            dock=pin.SE3(exp.constraint.oM_dock),
            q0=exp.x0[:nq].copy(), v0=exp.x0[nq:2 * nq].copy(), duration=duration,
            tau=None if knots is None else piecewise_linear(*knots), tau_knots=knots,
            passive=np.asarray(arm.passive))
    return out


class Measures:
    """The figures of a trajectory (q, v at :attr:`Problem.sample_times`), computed with
    Pinocchio on reconfsim's model for every peer alike."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.model = pin.buildModelFromXML(problem.urdf)
        self.model.gravity = pin.Motion.Zero()
        self.data = self.model.createData()
        self.frame = self.model.getFrameId(problem.ee_link)
        if tuple(self.model.names[1:]) != problem.joint_names:
            raise ValueError("the URDF's joint order is not the problem's")

    def phi(self, q: np.ndarray) -> np.ndarray:
        """Phi = log6(D^-1 oM_ee) [m; rad] (6,)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.log6(self.problem.dock.actInv(self.data.oMf[self.frame])).vector

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def of(self, Q: np.ndarray, V: np.ndarray) -> dict[str, float]:
        """std K / K0, max |Phi| position [m] and orientation [rad] over the samples."""
        K = np.array([self.kinetic_energy(q, v) for q, v in zip(Q, V)])
        phi = np.array([self.phi(q) for q in Q])
        return {"std_K_over_K0": float(np.std(K) / K[0]) if K[0] > 0 else float("nan"),
                "max_abs_K_minus_K0_over_K0": float(np.abs(K - K[0]).max() / K[0])
                if K[0] > 0 else float("nan"),
                "max_phi_position_m": float(np.linalg.norm(phi[:, :3], axis=1).max()),
                "max_phi_orientation_rad": float(np.linalg.norm(phi[:, 3:], axis=1).max())}

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T
