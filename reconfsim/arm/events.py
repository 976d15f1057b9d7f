"""Mode switches of the whole cycle (Fig. 1, PHYSICS.md section 6) as instantaneous events.

* Capture (dock) and locking are plastic impacts on the rows J of the new constraint:
  ``v+ = v- - M^-1 J^T (J M^-1 J^T)^-1 J v-``; the impulse the arm exerts on the port or the
  locks is ``Lambda = (J M^-1 J^T)^-1 J v-`` (so ``M (v+ - v-) = -J^T Lambda``) [N s; N m s], and
  the kinetic energy lost is ``K(v-) - K(v+)`` [J].
* At capture the EE must be inside the port's envelope (position, angle, linear and angular
  speed); the residual misalignment is closed by projecting q onto Phi = 0 (Eqs. 15-19).
* Unlocking adds the cylinder's joints at their locked values with zero rate; locking removes them
  at their true values (the reduced model of :func:`reconfsim.arm.model.load_arm`).

Joint order inside a model is Pinocchio's; across models, states are carried in the full arm's
10-joint order (see :func:`to_model`, :func:`from_model`). Spatial rows are [linear; angular] in
the EE (LOCAL) frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from ..chain.closures import LOCAL
from ..core.errors import ReconfsimError, SingularConfigurationError
from .dock import DockConstraint
from .model import Arm
from .motion import ee_pose


@dataclass(frozen=True)
class Envelope:
    """The port's capture envelope: the largest EE position error [m], angle error [rad], EE
    linear speed [m/s] and angular speed [rad/s] at which it can latch."""

    position: float = 0.01
    angle: float = 0.05
    speed: float = 0.05
    angular_speed: float = 0.1


@dataclass
class Event:
    """One logged mode switch.

    Attributes:
        time: [s]; kind: "dock", "unlock", "lock" or "undock"; phase: its phase index.
        impulse: on the port (dock rows, EE frame) [N s; N m s] and, for "lock", on the locks in
            psi order [N s or N m s], by row name.
        energy_lost: K(v-) - K(v+) [J].
        misalignment: closed by the projection at capture: position [m] and angle [rad].
    """

    time: float
    kind: str
    phase: int
    impulse: dict = field(default_factory=dict)
    energy_lost: float = 0.0
    misalignment: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        out = {"time_s": self.time, "kind": self.kind, "phase": self.phase,
               "impulse": self.impulse, "energy_lost_J": self.energy_lost}
        if self.misalignment:
            out["misalignment"] = self.misalignment
        out.update(self.extra)
        return out


def plastic_impact(M: np.ndarray, J: np.ndarray,
                   v_minus: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(v+, Lambda, energy lost) of a plastic impact on the rows J (PHYSICS.md section 6).

    Args:
        M: joint-space inertia (nv x nv), symmetric positive definite.
        J: constraint rows (k x nv), full row rank.
        v_minus: velocity before the impact (nv,).

    Returns:
        v+ with J v+ = 0; Lambda (k,), the impulse the arm exerts on the constraint
        (``M (v+ - v-) = -J^T Lambda``); K(v-) - K(v+) [J].

    Raises:
        SingularConfigurationError: J M^-1 J^T is singular (J lost rank).
    """
    try:
        c = cho_factor(M)
        MiJt = cho_solve(c, J.T)
        Lam = cho_solve(cho_factor(J @ MiJt), J @ v_minus)
    except LinAlgError:
        raise SingularConfigurationError("impact: J M^-1 J^T is singular (the constraint rows "
                                         "lost rank)") from None
    v_plus = v_minus - MiJt @ Lam
    lost = 0.5 * (v_minus @ M @ v_minus - v_plus @ M @ v_plus)
    return v_plus, Lam, float(lost)


def mass_matrix(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """M(q), symmetrized (crba fills the upper triangle)."""
    M = pin.crba(model, model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


def ee_velocity(arm: Arm, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The EE spatial velocity [m/s; rad/s] in LOCAL."""
    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, q, v)
    return pin.getFrameVelocity(arm.model, data, arm.ee_frame, LOCAL).vector.copy()


def capture(arm: Arm, constraint: DockConstraint, q: np.ndarray, v: np.ndarray,
            envelope: Envelope, time: float, phase: int, where: str,
            ) -> tuple[np.ndarray, np.ndarray, Event]:
    """Dock: check the envelope, apply the plastic impact, close the misalignment.

    Args:
        arm, constraint: the arm as it is (any cylinders locked) and the dock it latches to.
        q, v: its state just before capture (arm order).
        where: ``"file: phase[i] (dock)"`` for the error message.

    Returns:
        (q+, v+, event). q+ is on Phi = 0 (Gauss-Newton, Eqs. 15-18), v+ in null(A(q+)).

    Raises:
        ReconfsimError: the EE is outside the envelope (which limit, by how much).
    """
    dM = constraint.dockM_o * ee_pose(arm, q)
    pos = float(np.linalg.norm(dM.translation))
    ang = float(np.linalg.norm(pin.log3(dM.rotation)))
    w = ee_velocity(arm, q, v)
    speed, rate = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
    for name, value, limit, unit in (("position error", pos, envelope.position, "m"),
                                     ("angle error", ang, envelope.angle, "rad"),
                                     ("EE speed", speed, envelope.speed, "m/s"),
                                     ("EE angular speed", rate, envelope.angular_speed, "rad/s")):
        if value > limit:
            raise ReconfsimError(f"{where}: capture missed at t = {time:g} s: {name} "
                                 f"{value:.4g} {unit} exceeds the envelope's {limit:g} {unit} "
                                 f"by {value - limit:.4g} {unit}")
    A = constraint.velocity_jacobian(q)
    v_plus, Lam, lost = plastic_impact(mass_matrix(arm.model, q), A, v)
    q_plus, v_plus, _ = constraint.project(q, v_plus)
    names = [("x", "y", "z", "rx", "ry", "rz")[i] for i in constraint.rows]
    event = Event(time, "dock", phase, impulse={"port": dict(zip(names, Lam.tolist()))},
                  energy_lost=lost,
                  misalignment={"position_m": pos, "angle_rad": ang,
                                "joint_correction_rad": float(np.abs(q_plus - q).max())},
                  extra={"approach_speed_m_s": speed, "approach_angular_speed_rad_s": rate})
    return q_plus, v_plus, event


def lock(arm: Arm, constraint: DockConstraint, q: np.ndarray, v: np.ndarray, time: float,
         phase: int) -> tuple[np.ndarray, Event]:
    """Lock every unlocked cylinder of a docked arm: plastic impact on J = [A; S_psi].

    Returns:
        (v+, event): v+ in the arm's order with J v+ = 0 (zero passive rates), the impulses on
        the port (dock rows) and on the locks (psi order).
    """
    A = constraint.velocity_jacobian(q)
    S = np.zeros((len(arm.passive), arm.model.nv))
    S[np.arange(len(arm.passive)), arm.passive] = 1.0
    J = np.vstack((A, S))
    M = mass_matrix(arm.model, q)
    if np.linalg.matrix_rank(J) < len(J):
        # n = r = 6 with both locked: [A; S] is square; if A_theta is regular it has full rank.
        # Otherwise the dock rows are redundant with the locks: solve on a row basis.
        J = _row_basis(J)
    v_plus, Lam, lost = plastic_impact(M, J, v)
    names = [("x", "y", "z", "rx", "ry", "rz")[i] for i in constraint.rows]
    r = len(names)
    impulse = {"port": dict(zip(names, Lam[:r].tolist())),
               "locks": dict(zip(arm.passive_names, Lam[r:].tolist()))}
    v_plus[arm.passive] = 0.0  # to round-off already (J v+ = 0); exact, as the joints go
    return v_plus, Event(time, "lock", phase, impulse=impulse, energy_lost=lost)


def _row_basis(J: np.ndarray) -> np.ndarray:
    """A maximal set of independent rows of J, in order (QR with pivoting on J^T)."""
    from scipy.linalg import qr

    _, R, piv = qr(J.T, pivoting=True)
    rank = int((np.abs(np.diag(R)) > 1e-10 * abs(R[0, 0])).sum())
    return J[np.sort(piv[:rank])]


def model_index(arm: Arm, full_names: tuple[str, ...]) -> np.ndarray:
    """Indices into a full-order vector (q or v, 10 joints) of ``arm``'s joints, in its order."""
    index = {n: i for i, n in enumerate(full_names)}
    return np.array([index[n] for n in arm.joint_names], dtype=np.intp)


def to_model(arm: Arm, full_names: tuple[str, ...], x_full: np.ndarray) -> np.ndarray:
    """The entries of a full-order vector (or the rows of a stack of them) that ``arm`` has."""
    return np.asarray(x_full)[..., model_index(arm, full_names)]


def from_model(arm: Arm, full_names: tuple[str, ...], x_arm: np.ndarray,
               fill: np.ndarray) -> np.ndarray:
    """Full-order vectors: ``arm``'s entries from x_arm (one vector or a stack), the others
    from ``fill`` (one full-order vector)."""
    x_arm = np.asarray(x_arm)
    out = np.array(np.broadcast_to(fill, x_arm.shape[:-1] + (len(full_names),)), dtype=float)
    out[..., model_index(arm, full_names)] = x_arm
    return out
