"""Motion-control mode (Fig. 2, PHYSICS.md section 6): the undocked arm with both cylinders
locked, an open chain of its motors.

* :func:`locked_arm` builds the reduced model (``pin.buildReducedModel``) at given psi: the plant
  at the true psi, the controller's model at its estimate psi_hat.
* :func:`solve_ik`: damped least squares on the SE(3) log error in the EE (LOCAL) frame, with
  Sugihara's error-dependent damping; failure says how far the goal is from what the arm reaches.
* :class:`ComputedTorque`: ``tau = M_hat(q) (q''_d + K_d (q'_d - q') + K_p (q_d - q)) + h_hat(q, q')``
  on the controller's model (Spong, Hutchinson, Vidyasagar, *Robot Modeling and Control*, 2006,
  Sec. 8.3), computed in one RNEA pass.
* :func:`simulate_motion`: the plant's forward dynamics (``pin.aba``) under that law, classical
  RK4 (:func:`reconfsim.core.integrate.rk4_step`) with a fixed step, sampled every step.

Joint order: the locked arm's q = theta, its motors in Pinocchio's order (rad); frames: B =
universe, EE = the description's ``ee``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ..chain.closures import WELD_DIRECTIONS, Closure, ClosureSet
from ..core.errors import ReconfsimError, SingularConfigurationError
from ..core.integrate import rk4_step
from .description import CANONICAL, ArmDescription
from .model import Arm, load_arm
from .setpoint import QuinticPath

# IK stops when |S log6(goal^-1 oM_ee)| is below this [m, rad]: log6 round-off is ~1e-15.
IK_TOL = 1e-10
IK_MAX_ITER = 300
# Sugihara's damping lambda = |e|^2 + IK_DAMPING_FLOOR: large far from the goal (robust at the
# workspace boundary), vanishing near it (quadratic convergence); the floor keeps singular J
# invertible.
IK_DAMPING_FLOOR = 1e-8
IK_MAX_STEP = 0.5  # [rad] per iteration; a longer DLS step is cut (keeps the iteration local)
POSITION = ("x", "y", "z")  # a position-only goal: the translation rows of the weld


def locked_arm(urdf: str, psi: Mapping[str, float], gravity: Sequence[float],
               description: ArmDescription = CANONICAL) -> Arm:
    """The arm with every lock group locked at ``psi`` (by psi label) [m, rad]: its motors only.

    Args:
        urdf: the expanded URDF of the full arm (``Arm.urdf``).
        psi: every passive joint's value (canonical: L1, alpha1, L2, alpha2).
        gravity: gravitational acceleration in B [m/s^2].
        description: the arm's roles.
    """
    return load_arm(urdf=urdf, unlocked=(), locked_psi=dict(psi), gravity=gravity,
                    description=description)


def psi_dict(values: Sequence[float], description: ArmDescription = CANONICAL
             ) -> dict[str, float]:
    """Every passive joint's value by psi label from a vector in psi order."""
    return dict(zip(description.labels, (float(x) for x in values)))


def ee_pose(arm: Arm, q: np.ndarray) -> pin.SE3:
    """oM_ee at q (a copy)."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    return pin.SE3(data.oMf[arm.ee_frame])


def shoulder_position(arm: Arm) -> np.ndarray:
    """Position in B [m] of the second motor's joint origin, the shoulder the reach is measured
    from (canonical: th2; it does not depend on q there: th1 turns about z through the base
    origin and th2 sits on that axis); taken at the neutral configuration."""
    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, pin.neutral(arm.model))
    return data.oMi[arm.model.getJointId(arm.motor_along_chain(1))].translation.copy()


def _dls(arm: Arm, oM_goal: pin.SE3, q: np.ndarray, directions: tuple[str, ...],
         tol: float) -> tuple[np.ndarray, float]:
    """Damped least squares from q towards the EE weld to ``oM_goal`` in ``directions``: the
    closures' one solve (:meth:`reconfsim.chain.closures.ClosureSet.solve`); returns (q, |S e|)."""
    model = arm.model
    goal = ClosureSet(model, [Closure(model.frames[arm.ee_frame].name, None, "weld",
                                      directions, oM_goal, "goal")], "goal")
    q, _, norm = goal.solve(q, tol, IK_MAX_ITER, damping=IK_DAMPING_FLOOR, max_step=IK_MAX_STEP,
                            lower=model.lowerPositionLimit, upper=model.upperPositionLimit,
                            strict=False)
    return q, norm


def solve_ik(arm: Arm, oM_goal: pin.SE3, seed: np.ndarray, orientation: bool = True,
             source: str = "scenario", key: str = "goal") -> np.ndarray:
    """theta with oM_ee(theta) = oM_goal (position only if ``orientation`` is False).

    Args:
        arm: the model IK runs on (for a controller: built at psi_hat).
        oM_goal: the goal pose in B.
        seed: the starting theta (the solution found is the one DLS reaches from it).
        source, key: named in the error message.

    Raises:
        ReconfsimError: no solution from the seed; the message gives the remaining position
            error of a position-only solve, i.e. how far the goal is from the reachable set in
            that direction, its distance from the shoulder (the second motor) and the arm's psi.
    """
    rows = WELD_DIRECTIONS if orientation else POSITION
    q, norm = _dls(arm, oM_goal, seed, rows, IK_TOL)
    if norm < IK_TOL:
        return q
    q_pos, gap = _dls(arm, oM_goal, seed, POSITION, IK_TOL)
    reach = np.linalg.norm(ee_pose(arm, q_pos).translation - shoulder_position(arm))
    dist = np.linalg.norm(oM_goal.translation - shoulder_position(arm))
    psi = ", ".join(f"{j}={v:.4g}" for j, v in arm.locked_q.items())
    if gap >= IK_TOL:
        what = (f"unreachable: the goal is {dist:.3f} m from the shoulder "
                f"({arm.motor_along_chain(1)}) and "
                f"{gap:.3f} m from the reachable set (the closest EE position found is "
                f"{reach:.3f} m from the shoulder)")
    else:
        what = (f"the position is reachable but not with that orientation: DLS ends "
                f"{norm:.3g} (|log6| [m, rad]) from the goal")
    raise ReconfsimError.at(source, key, f"{what}; IK on the controller's model ({psi})")


class ComputedTorque:
    """tau = M_hat(q) (q''_d + K_d (q'_d - q') + K_p (q_d - q)) + h_hat(q, q') (PHYSICS.md section 6).

    With a perfect model the closed loop is e'' + K_d e' + K_p e = 0, e = q_d - q.

    Args:
        model_hat: the controller's model (built at psi_hat: the only psi it knows).
        path: q_d(t), a :class:`reconfsim.arm.setpoint.QuinticPath` (its ``state``).
        kp, kd: gains [1/s^2], [1/s] (scalars: the same for every joint).
        effort: the motors' torque limits [N m] (nv,), the plant's URDF ``effort``: the torque
            applied is the law's clipped to them (a motor delivers no more); None: unlimited.
    """

    def __init__(self, model_hat: pin.Model, path: QuinticPath, kp: float, kd: float,
                 effort: np.ndarray | None = None):
        self.model, self.data = model_hat, model_hat.createData()
        self.path, self.kp, self.kd = path, kp, kd
        self.effort = None if effort is None else np.asarray(effort, dtype=float)

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The applied tau [N m] (nv,) from the measured theta, theta' at time t [s]."""
        q_d, v_d, a_d = self.path.state(t)
        a = a_d + self.kd * (v_d - v) + self.kp * (q_d - q)
        # RNEA(q, v, a) = M(q) a + C(q, v) v + G(q): M_hat a + h_hat in one pass
        tau = pin.rnea(self.model, self.data, q, v, a).copy()
        if self.effort is not None:  # a saturated motor gives its limit exactly
            np.clip(tau, -self.effort, self.effort, out=tau)
        return tau


@dataclass
class MotionSamples:
    """Samples of a motion-control run at t = 0, dt, ...: t (N,) [s], q, v, tau (N, 6);
    ``stopped``: what the monitor raised at the last sample (None: the run is whole)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    evaluations: int = 0
    stopped: str | None = None


def simulate_motion(plant: pin.Model, law, q0: np.ndarray, v0: np.ndarray, duration: float,
                    dt: float, monitor=None) -> MotionSamples:
    """Integrate q'' = ABA(q, q', tau(t, q, q')) on the plant with classical RK4, step dt [s].

    The locked arm is unconstrained and, under computed torque with K_p = 100, K_d = 20, its
    poles are -10 1/s: RK4 at 5 ms is far inside its stability bound (2.8 / 10 s).

    Args:
        monitor: ``monitor(q, t)`` at every sample; a :class:`ReconfsimError` it raises (e.g.
            a contact, :class:`reconfsim.arm.collision.ContactStop`) ends the run at that sample,
            kept, with the message in ``stopped``.
    """
    data = plant.createData()
    nv = plant.nv
    n = int(round(duration / dt)) + 1
    t = dt * np.arange(n)
    Q, V, TAU = np.empty((n, nv)), np.empty((n, nv)), np.empty((n, nv))
    x = np.concatenate((np.asarray(q0, float), np.asarray(v0, float)))
    count = 0

    def f(xk, tk):
        nonlocal count
        count += 1
        qk, vk = xk[:nv], xk[nv:]
        # data.ddq is reused: the copy keeps this stage's acceleration
        return np.concatenate((vk, pin.aba(plant, data, qk, vk, law(tk, qk, vk))))

    for i in range(n):
        q, v = x[:nv], x[nv:]
        Q[i], V[i], TAU[i] = q, v, law(t[i], q, v)
        if monitor is not None:
            try:
                monitor(q, t[i])
            except ReconfsimError as exc:
                k = i + 1
                return MotionSamples(t[:k], Q[:k], V[:k], TAU[:k], count, str(exc))
        if i == n - 1:
            break
        x = rk4_step(f, x, dt, t[i])
        if not np.isfinite(x).all():
            raise SingularConfigurationError(f"the state became non-finite at t = {t[i + 1]:g} s")
    return MotionSamples(t, Q, V, TAU, count)
