"""The docked arm's closed loop: x' = f(x) under the reconfiguration controller (12) and the
passive-joint estimator (13), or free (tau = 0, the energy test of Sec. 3.1).

State x = [q (nq), q' (nv), psi_hat (k)] in Pinocchio's joint order; psi_hat (the estimator
state, Eq. 13) is present only when the reconfiguration controller runs. Integrated by
:func:`reconfsim.chain.stepping.simulate`.

The plant may carry joint friction (:mod:`reconfsim.arm.friction`, a generalized force added to
the motors' torques in Eq. 9), and the controller may be digital (:mod:`reconfsim.arm.digital`):
the right-hand side is then the plant under the torque held since the last sampling instant,
with psi_hat' = 0, and ``sample`` is the controller's step at an instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from ..chain.dynamics import ClosedChainDynamics, slot_acceleration
from ..chain.stepping import EndStopError, outside_range
from ..core.errors import SingularConfigurationError
from .control import PINV_RCOND, SELF_MOTION_DAMPING
from .digital import DigitalControl, Sampler
from .dock import DockConstraint, singular_values
from .friction import JointFriction
from .model import Arm
from .rates import (closed_loop_rates, compensated_force, control_rates, estimate_rows,
                    free_rates, held_rates)

# The compiled law's "no feedforward" (a timed path's torques and force are (n_a,), (k,)).
NO_FEEDFORWARD = (np.zeros(0), np.zeros(0))


@dataclass(frozen=True)
class ControlLaw:
    """Reconfiguration targets and gains, in psi order (``Arm.passive_names``).

    Attributes:
        psi_d: target (k,) [m, rad].
        kp: proportional gains (k,) [N/m, N m/rad].
        kd: derivative gains (k,) [N s/m, N m s/rad].
        K_omega: estimator gain (r x r) [1/s], Eq. (14).
        printed_sign: use Eq. (12) as printed (positive feedback; diverges) instead of the fix.
        effort: motor torque limits of th1..th6 [N m] (the URDF ``effort``); None: unlimited.
        self_motion_damping: d [N m s/rad] of the joint damping -d N_theta theta' on the
            motions of theta that leave psi still, when the dock and closures leave any (r < n;
            :func:`reconfsim.arm.control.self_motion_damping`).
        path: a setpoint psi_d(t), psi_d'(t) ending at psi_d (e.g. a
            :class:`reconfsim.arm.setpoint.QuinticPath`); None: a step to psi_d at t = 0.
        feedforward: (the motors' torque on the path (n_a,) [N m], theta order, gravity's share
            included, and its generalized force on psi (k,)) at t [s], or None when it is over:
            compensated by the law in place of its gravity term, before the clip
            (:func:`reconfsim.arm.control.feedforward_force`; a timed path's,
            :meth:`reconfsim.arm.setpoint.TimedPath.feedforward`; needs r = n); None: none.
    """

    psi_d: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    K_omega: np.ndarray
    printed_sign: bool = False
    effort: np.ndarray | None = None
    self_motion_damping: float = SELF_MOTION_DAMPING
    path: Callable[[float], tuple[np.ndarray, np.ndarray]] | None = None
    feedforward: Callable[[float], tuple[np.ndarray, np.ndarray]] | None = None


class ClosedLoop:
    """x' = f(x) for the docked arm, free (tau = 0) or under the reconfiguration controller.

    Args:
        arm: the loaded arm; its model's gravity is what the plant feels.
        constraint: the docking constraint.
        law: the controller and estimator; None simulates the free system (tau = 0, Sec. 3.1).
        friction: the joints' friction in the plant; None, or all coefficients 0: none.
        digital: the controller sampled at a fixed rate (needs ``law``); None: continuous.

    Attributes:
        law_args, gains: what the compiled law takes after its per-sample inputs (the index
            arrays of theta and psi; Kp, Kd, K_omega, the pinv cut-off, the self-motion
            damping and the efforts), with the printed sign applied; step_setpoint: (psi_d,
            0), the setpoint of a law without a path.
        control_period: the digital controller's T [s]; None: continuous.
        held_tau: the torque (nv,) [N, N m] the digital controller holds.
    """

    def __init__(self, arm: Arm, constraint: DockConstraint, law: ControlLaw | None = None,
                 friction: JointFriction | None = None, digital: DigitalControl | None = None):
        self.arm, self.constraint, self.law = arm, constraint, law
        self.friction = friction if friction is not None and friction.any else None
        self.digital = digital
        self.dynamics = ClosedChainDynamics(constraint)
        model = arm.model
        self.nq, self.nv = model.nq, model.nv
        self.k = len(arm.passive) if law is not None else 0
        self.nx = self.nq + self.nv + self.k
        self._data = self.dynamics.data
        self._data_hat = model.createData()
        # the closures' per-frame quantities: the plant's at q, the controller's at q_hat
        self._plant, self._hat = constraint.buffers(), constraint.buffers()
        self.has_gravity = bool(np.any(model.gravity.linear != 0.0))
        self._zero_tau = np.zeros(self.nv)
        # x indices of q_hat = (theta, psi_hat): q's own entries, the passive ones from psi_hat
        self._q_hat_index = np.arange(self.nq)
        self._q_hat_index[arm.passive] = self.nq + self.nv + np.arange(len(arm.passive))
        if law is not None:
            # Eq. (12) as printed is the corrected law with the PD gains' sign flipped
            sign = -1.0 if law.printed_sign else 1.0
            effort = (np.full(len(arm.active), np.inf) if law.effort is None
                      else np.asarray(law.effort, dtype=float))
            self.law_args = (arm.active, arm.passive)
            self.gains = (sign * law.kp, sign * law.kd, law.K_omega, PINV_RCOND,
                           float(law.self_motion_damping), effort)
            self.step_setpoint = (law.psi_d, np.zeros(self.k))
        # the right-hand side depends on t only through a setpoint path
        self.timed = law is not None and law.path is not None
        self.feedforward = None if law is None else law.feedforward
        self.evaluations = 0
        self.monitor: Callable[[np.ndarray, float], None] | None = None  # e.g. a contact stop
        self.held_tau = np.zeros(self.nv)
        self.control_period = None if digital is None else digital.period
        self.check_control_rate = True
        if digital is not None:
            if law is None:
                raise ValueError("a digital controller needs a law")
            self.sampler = Sampler(self, digital)

    # --- views into x -------------------------------------------------------------------------
    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q', psi_hat) views of x."""
        nq, nv = self.nq, self.nv
        return x[:nq], x[nq:nq + nv], x[nq + nv:]

    def q_hat(self, x: np.ndarray) -> np.ndarray:
        """The estimated configuration (theta, psi_hat) the controller sees."""
        return x[self._q_hat_index]  # one gather: theta from q, psi from psi_hat

    # --- controller and estimator -------------------------------------------------------------
    def _gather_estimate(self, x: np.ndarray, t: float = 0.0):
        """(the closures' slots, G, the feedforward) at q_hat: what the controller can compute.
        The feedforward at t [s] is (the motors' torques on the path, their generalized force)
        while the law's path lasts, else two empty arrays: the compiled law then compensates its
        force in place of G (:func:`reconfsim.arm.rates.compensated_force`; it holds gravity's
        share)."""
        model, data = self.arm.model, self._data_hat
        q_hat = self.q_hat(x)
        pin.computeJointJacobians(model, data, q_hat)
        hat = self.constraint.gather_pose(data, self._hat)
        g_hat = (pin.computeGeneralizedGravity(model, data, q_hat) if self.has_gravity
                 else self._zero_tau)
        ff = None if self.feedforward is None else self.feedforward(t)
        return hat, g_hat, (NO_FEEDFORWARD if ff is None else ff)

    def estimate_terms(self, x: np.ndarray, t: float = 0.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A (r x nv), Phi (r,), G (nv,)) at q_hat: the closures' stacked rows and residual
        and gravity (with the feedforward at t [s]), as the controller computes them."""
        hat, g_hat, ff = self._gather_estimate(x, t)
        A_hat, phi_hat = estimate_rows(hat.J, hat.R, hat.p, hat.logs, self.constraint.layout,
                                       self.constraint.ref_p)
        return A_hat, phi_hat, compensated_force(A_hat, g_hat, *ff, self.arm.active,
                                                 self.arm.passive)

    def setpoint(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(psi_d, psi_d') at t [s]: the law's path, or its step."""
        return self.law.path(t) if self.timed else self.step_setpoint

    def control(self, x: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(tau (nv,) [N, N m], psi_hat' (k,)) from the measured theta, theta' and psi_hat."""
        if self.law is None:
            return self._zero_tau, np.zeros(0)
        _, v, psi_hat = self.split(x)
        return control_rates(v, psi_hat, *self.estimate_terms(x, t), *self.law_args,
                             *self.setpoint(t), *self.gains)

    def rhs(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:
        """x' = [q', q'', psi_hat'] with q'' from Eq. (9): two Pinocchio passes (the plant at q,
        the controller at q_hat) and one compiled kernel (:mod:`reconfsim.arm.rates`); t [s] only
        matters to a setpoint path. Digital: one pass, the held torque, psi_hat' = 0."""
        self.evaluations += 1
        model, data, c = self.arm.model, self._data, self.constraint
        nq = self.nq
        v = x[nq:nq + self.nv]
        pin.computeAllTerms(model, data, x[:nq], v)
        b = c.gather_motion(data, self._plant)
        # M q'' + V = tau + f(v): friction enters as V - f (nothing is added without it)
        V = data.nle if self.friction is None else data.nle - self.friction.force(v)
        if self.law is None:
            return free_rates(x, data.M, V, b.J, b.acc, b.R, b.p, c.layout)
        if self.digital is not None:
            return held_rates(x, data.M, V, b.J, b.acc, b.R, b.p, c.layout, self.held_tau,
                              self.k)
        psi_d, psi_d_dot = self.law.path(t) if self.timed else self.step_setpoint
        hat, g_hat, ff = self._gather_estimate(x, t)
        return closed_loop_rates(x, data.M, V, b.J, b.acc, b.R, b.p, hat.J, hat.R,
                                 hat.p, hat.logs, g_hat, *ff, c.layout, c.ref_p,
                                 *self.law_args, psi_d, psi_d_dot, *self.gains)

    def plant_acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' (nv,) of Eq. (9) under the generalized force tau (nv,) and the plant's friction."""
        data, c = self._data, self.constraint
        pin.computeAllTerms(self.arm.model, data, q, v)
        b = c.gather_motion(data, self._plant)
        V = data.nle if self.friction is None else data.nle - self.friction.force(v)
        return slot_acceleration(data.M, V, b.J, b.acc, b.R, b.p, v, c.layout, tau)[0]

    def rate_monitor(self):
        """The digital controller's stability check along a run
        (:class:`reconfsim.arm.sampled_loop.SampledLoopMonitor`), or None when
        ``check_control_rate`` is off (to watch an unstable rate diverge)."""
        if self.digital is None or not self.check_control_rate:
            return None
        from .sampled_loop import SampledLoopMonitor

        return SampledLoopMonitor(self)

    def sample(self, x: np.ndarray, t: float) -> np.ndarray:
        """The digital controller's instant t [s] (:meth:`reconfsim.arm.digital.Sampler.tick`):
        x with the estimate of this instant; the torque it holds from now in ``held_tau``."""
        return self.sampler.tick(x, t)

    def project(self, x: np.ndarray) -> np.ndarray:
        """x with (q, q') moved onto the constraint manifold, Eqs. (15)-(19); psi_hat untouched.

        Raises:
            SingularConfigurationError: x is not finite, or the projection failed.
        """
        if not math.isfinite(x @ x):  # NaN, inf or overflow: say so, not "did not converge"
            raise SingularConfigurationError("the state became non-finite (NaN or inf)")
        q, v, psi_hat = self.split(x)
        q, v, _ = self.constraint.project(q, v)
        return np.concatenate((q, v, psi_hat))

    def warm_up(self, x: np.ndarray) -> None:
        """Compile, or load from numba's cache, every kernel the loop calls: a one-off cost of
        the process that should not count as simulation time. Resets ``evaluations``."""
        self.rhs(x)
        if self.digital is not None:  # the law's kernels too, and a fresh controller
            self.control(x)
            self.sampler.reset()
            self.held_tau = np.zeros(self.nv)
        off = x.copy()
        off[:self.nq] += 1e-9  # off the manifold, so the Gauss-Newton step runs too
        self.project(off)
        self.sigma_min(x)
        outside_range(x, *self.end_stops())
        self.evaluations = 0

    def end_stops(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices into x, lower, upper) of the passive joints' URDF ranges [m, rad]: the
        telescoping tubes' length limits and the twists' angle limits."""
        model, passive = self.arm.model, self.arm.passive
        return (passive.copy(), model.lowerPositionLimit[passive].copy(),
                model.upperPositionLimit[passive].copy())

    def end_stop(self, x: np.ndarray, t: float) -> "EndStopError":
        """The error naming the passive joint of x that is past its range, its value and limit."""
        index, lower, upper = self.end_stops()
        k = int(outside_range(x, index, lower, upper))
        name, value = self.arm.passive_joints[k], float(x[index[k]])
        unit = self.arm.description.unit(self.arm.passive_names[k])
        side, limit = ("upper", upper[k]) if value > upper[k] else ("lower", lower[k])
        return EndStopError(
            f"end stop: {name} reached its {side} limit {limit:g} {unit} at t = {t:g} s "
            f"({name} = {value:.6g} {unit}); end-stop impacts are not modelled, so the run "
            "stops here", {"joint": name, "value": value, "limit": float(limit), "t_s": t})

    def velocity_jacobian(self, q: np.ndarray) -> np.ndarray:
        """A(q) (r x nv), Eq. (8): its null space is the tangent space (step-size checks)."""
        return self.constraint.velocity_jacobian(q)

    def sigma_min(self, x: np.ndarray) -> tuple[float, float]:
        """(sigma_min(A_theta), sigma_min(A_psi)) at the true configuration; in free mode (no
        estimator or controller, whose solves need those blocks) sigma_min(A) twice: only the
        closures' rows must stay independent."""
        A = self.constraint.velocity_jacobian(self.split(x)[0])
        if self.law is None:
            s = float(np.linalg.svd(A, compute_uv=False).min())
            return s, s
        return singular_values(A, self.arm)
