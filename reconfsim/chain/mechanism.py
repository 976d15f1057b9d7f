"""A closed-chain mechanism: any 1-DOF-joint model + loop closures + force elements, as a system
for :func:`reconfsim.chain.stepping.simulate` (its ``System`` protocol).

State x = [q (nv), q' (nv)] in Pinocchio's joint order, plus the time t [s] as a last component
when a force element depends on time (``simulate`` calls ``rhs(x)`` without t; the clock state
has t' = 1 and is left alone by the projection).

The dynamics are the projection method, Eqs. (7), (9), (10), with the closures stacked:
M_C q'' = P (tau - V) - M A^+ (A' q'), M_C = M + P M - (P M)^T, P = I - A^+ A, where A^+ and P
come from a rank-revealing SVD of A (m x nv): singular values at or below
``RANK_RTOL * sigma_max`` count as zero. So redundant closures (a parallelogram closed twice,
Bricard's linkage, a four-bar at its singular position) are handled, not refused; the numerical
rank is reported per sample. The multipliers are the minimum-norm ones,
lambda = (A^+)^T (M q'' + V - tau): M q'' + V = tau + A^T lambda, lambda the generalized
constraint force along the closure rows [N, N m] (unique when A has full row rank).
Drift compensation (Eqs. 15-19): Gauss-Newton with the same truncated pseudo-inverse of the exact
residual Jacobian, converged in q (not only in g), then the velocity's projection on null(A); both
M-orthogonal (least kinetic-energy change), where the paper's Eq. (19) is Euclidean.

Through singular positions (a rank that drops at isolated configurations, e.g. the collinear
passages of a four-bar), the motion continues on the branch its velocity is tangent to (another
branch would need an impulse), without stalling. Four things make it so, each measured on the
N-four-bar (tests/test_singular_passage.py):

- Gauss-Newton (the closure set's one solve, in its mechanisms' mode) stops on its step |dq|,
  not on |g| alone: near a singular position
  |g| ~ sigma_min d for a distance d off the branch, so |g| < 1e-12 left d ~ 1e-6 there, and the
  dynamics, which keep g's level set, followed that level set onto the other branch.
- The soft band (:data:`SOFT_RTOL`): along a direction of A whose singular value is in it, the
  velocity projection and the normal acceleration -A^+ A' q' do not act (they are ill-determined
  by q at round-off there); the velocity keeps its component along it.
- The projections are M-orthogonal (:func:`reconfsim.chain.projection.tangent_projector`): a Euclidean one changes the
  kinetic energy at first order in what it removes, 2.5e-8 J per passage of a four-bar.
- The error-controlled stepper measures its error on the tangent space (:meth:`tangent_part`):
  normal to it the equations are ill-conditioned near a singular position (the level set's
  sensitivity grows as 1/sigma_min), and the projections remove that part anyway; measuring it
  made the steps shrink geometrically into every passage.

Outside the band the dynamics are Eq. (9) exactly, by Cholesky factors (no SVD) where a cheap
rigorous bound shows the band is far (:func:`reconfsim.chain.projection.gram_factor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from ..core.errors import ReconfsimError, SingularConfigurationError
from .closures import PROJECTION_TOL, Closure, ClosureSet
from .forces import ForceSet, JointTorque, Spring
from .projection import soft_dynamics, tangent_projector

# Rank-revealing threshold, relative to the largest singular value of A. A redundant closure's
# extra singular values sit at round-off (measured <= 1e-15 sigma_max on the double
# parallelogram of tests/test_mechanisms.py); the same 1e-8 as the controller's pinv rcond keeps
# A^+ within 1e8 of sigma_max^-1 where a closure is merely close to singular.
RANK_RTOL = 1e-8
# The soft band, relative to sigma_max: a direction of A whose singular value is below
# 2 SOFT_RTOL sigma_max is not trusted to carry the velocity projection or the normal
# acceleration, and below SOFT_RTOL sigma_max it carries neither (a C2 blend between). Near an
# isolated singular position sigma_min ~ k |distance to it|, and the singular vector of sigma_min
# depends on q with a gain ~ 1/sigma_min^2: q known to round-off (~eps / sigma_min after
# Gauss-Newton) fixes that direction to ~eps / sigma_min^2, 5e-7 of a velocity at 2e-5 sigma_max.
# Closer in, projecting the velocity on it tilts the motion, and -A^+ A' q' along it is a noisy
# numerator over sigma_min. 1e-5 keeps clear of closure sets that are merely badly scaled
# everywhere (Talos' four closures of tests/test_closures.py: sigma_min ~ 8e-5 sigma_max at
# regular configurations; Andrews' stays above 0.19).
SOFT_RTOL = 1e-5



@dataclass(frozen=True)
class Mechanism:
    """What a mechanism is made of (names, not ids).

    Attributes:
        model: its Pinocchio model (gravity set); every joint 1-DOF (nq = nv).
        closures, springs, torques: the declared elements.
        source: named in error messages.
    """

    model: pin.Model
    closures: tuple[Closure, ...] = ()
    springs: tuple[Spring, ...] = ()
    torques: tuple[JointTorque, ...] = ()
    source: str = "mechanism"


class MechanismSystem:
    """x' = f(x) of a mechanism; ``rhs``, ``project``, ``warm_up``, ``sigma_min``,
    ``evaluations`` and ``nx`` as :class:`reconfsim.arm.closed_loop.ClosedLoop`.

    Args:
        mechanism: the model and its elements. Its model is copied (closures may add frames).
    """

    def __init__(self, mechanism: Mechanism):
        model = pin.Model(mechanism.model)
        if model.nq != model.nv:
            raise ReconfsimError.at(mechanism.source, "model", "every joint must be 1-DOF "
                                    "(revolute or prismatic, not continuous or floating)")
        self.mechanism = mechanism
        self.closures = ClosureSet(model, mechanism.closures, mechanism.source)
        self.forces = ForceSet(model, mechanism.springs, mechanism.torques, mechanism.source)
        self.model = model
        self.data = model.createData()
        self.nq = self.nv = model.nv
        self.m = self.closures.m
        self.clock = self.forces.time_dependent
        self.nx = 2 * self.nv + (1 if self.clock else 0)
        self.A = np.zeros((self.m, self.nv))  # the stacked A of the last evaluate
        self._terms = self.closures.buffers()
        self._tau = np.zeros(self.nv)
        self.evaluations = 0

    # --- dynamics -----------------------------------------------------------------------------
    def time(self, x: np.ndarray) -> float:
        """t [s] carried in x (0 without a time-dependent force)."""
        return float(x[-1]) if self.clock else 0.0

    def evaluate(self, t: float, q: np.ndarray, v: np.ndarray):
        """(q'' (nv,), lambda (m,), rank, tau (nv,)) at (t, q, q'): one Pinocchio pass, then
        :func:`reconfsim.chain.projection.soft_dynamics`. Leaves ``data`` at (q, q') with M and the frame poses."""
        model, data, cs = self.model, self.data, self.closures
        pin.computeAllTerms(model, data, q, v)
        self.A, gamma = cs.motion_terms(data, v, self._terms)
        tau = self.forces.generalized(data, t, v, self._tau)
        qdd, lam, rank = soft_dynamics(data.M, data.nle, tau, self.A, gamma, RANK_RTOL,
                                       SOFT_RTOL)
        return qdd, lam, rank, tau

    def rhs(self, x: np.ndarray) -> np.ndarray:
        """x' = [q', q'' (Eq. 9), (1)]."""
        self.evaluations += 1
        nv = self.nv
        v = x[nv:2 * nv]
        qdd = self.evaluate(self.time(x), x[:nv], v)[0]
        out = np.empty(self.nx)
        out[:nv] = v
        out[nv:2 * nv] = qdd
        if self.clock:
            out[-1] = 1.0
        return out

    # --- the manifold -------------------------------------------------------------------------
    def residual(self, q: np.ndarray) -> np.ndarray:
        """g(q) (m,) [m, rad]."""
        return self.closures.residual(q)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """A(q) (m x nv) (= dg/dq on the manifold)."""
        return self.closures.velocity_jacobian(q)

    def mass(self, q: np.ndarray) -> np.ndarray:
        """M(q) (nv x nv, its upper triangle filled) [kg, kg m, kg m^2]."""
        return pin.crba(self.model, self.data, q)

    def project_qv(self, q: np.ndarray, v: np.ndarray,
                   tol: float = PROJECTION_TOL) -> tuple[np.ndarray, np.ndarray, int]:
        """Drift compensation, Eqs. (15)-(19), through singular positions: the closure set's
        Gauss-Newton in its mechanisms' mode (M-orthogonal steps, converged in q:
        :meth:`reconfsim.chain.closures.ClosureSet.solve`), then v <- Pi v, Pi the M-orthogonal
        projector on null(A) with the soft band's directions kept
        (:func:`reconfsim.chain.projection.tangent_projector`). Returns (q, v, rank of A(q)).
        """
        q, _, _ = self.closures.solve(q, tol, rank_rtol=RANK_RTOL, soft=SOFT_RTOL,
                                      mass=self.mass)
        M = self.mass(q)
        Pi, rank = tangent_projector(M, self.jacobian(q), RANK_RTOL, SOFT_RTOL)
        return q, Pi @ v, rank

    def tangent_part(self, x: np.ndarray, K: np.ndarray) -> np.ndarray:
        """K (k x nx), rows of state derivatives at x, with their q' and q'' parts projected on
        the tangent space at x M-orthogonally (:func:`tangent_projector`; the clock untouched).

        The error-controlled stepper measures its error on this (:mod:`reconfsim.chain.stepping`):
        what is normal to the manifold, the projections after the step remove, and near a
        singular position that part is ill-conditioned (the dynamics keep g's level set, whose
        normal sensitivity grows as 1/sigma_min): measuring it made the steps shrink
        geometrically into each collinear passage of a four-bar.
        """
        nv = self.nv
        q = x[:nv]
        Pi = tangent_projector(self.mass(q), self.jacobian(q), RANK_RTOL, SOFT_RTOL)[0]
        out = K.copy()
        out[:, :nv] = K[:, :nv] @ Pi.T
        out[:, nv:2 * nv] = K[:, nv:2 * nv] @ Pi.T
        return out

    def project(self, x: np.ndarray) -> np.ndarray:
        """x with (q, q') moved onto the constraint manifold; the clock untouched."""
        if not math.isfinite(x @ x):
            raise SingularConfigurationError("the state became non-finite (NaN or inf)")
        nv = self.nv
        q, v, _ = self.project_qv(x[:nv], x[nv:2 * nv])
        out = x.copy()
        out[:nv], out[nv:2 * nv] = q, v
        return out

    def warm_up(self, x: np.ndarray) -> None:
        """Evaluate, project and measure once (numba loads or compiles its kernels here, not in
        the timed loop); resets ``evaluations``."""
        self.rhs(x)
        self.project(x)
        self.tangent_part(x, np.zeros((1, self.nx)))
        self.evaluations = 0

    def velocity_jacobian(self, q: np.ndarray) -> np.ndarray:
        """A(q) (m x nv), possibly rank-deficient: its null space is the tangent space."""
        return self.jacobian(q)

    # The integration loop's other hooks (reconfsim.chain.stepping): the mechanism carries its own
    # clock in x, so the stepper passes no t; no contact monitor.
    timed = False
    monitor = None

    def end_stops(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices into x, lower, upper): every joint's URDF range [m, rad]; a run that leaves
        one stops there (no end-stop impact is modelled), as the arm's passive joints do."""
        index = np.arange(self.nq, dtype=np.intp)
        return (index, self.model.lowerPositionLimit.copy(),
                self.model.upperPositionLimit.copy())

    def end_stop(self, x: np.ndarray, t: float):
        """The :class:`reconfsim.chain.stepping.EndStopError` naming the joint of x past its range."""
        from .stepping import EndStopError

        index, lower, upper = self.end_stops()
        k = int(np.flatnonzero((x[index] < lower) | (x[index] > upper))[0])
        name, value = self.model.names[k + 1], float(x[k])
        limit = float(upper[k] if value > upper[k] else lower[k])
        return EndStopError(f"end stop: joint {name} = {value:.6g} passed its limit {limit:g} "
                            f"at t = {t:g} s; end-stop impacts are not modelled, so the run "
                            "stops here", {"joint": name, "value": value, "limit": limit,
                                           "t_s": t})

    def sigma_min(self, x: np.ndarray) -> tuple[float, float]:
        """(inf, inf): a mechanism has no active/passive split, and its rank drops are handled
        by the rank-revealing projector (reported per sample), so the loop's singularity check
        (:func:`reconfsim.chain.stepping.check_regular`) never stops it."""
        return math.inf, math.inf

    # --- energy ---------------------------------------------------------------------------
    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """K = 1/2 q'^T M q' [J], Eq. (20)."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravity's and the springs' potential energy [J] at q."""
        U = float(pin.computePotentialEnergy(self.model, self.data, q))
        pin.forwardKinematics(self.model, self.data, q)
        return U + self.forces.spring_energy(self.data)


def initial_state(system: MechanismSystem, q0: Sequence[float], v0: Sequence[float],
                  source: str = "initial") -> np.ndarray:
    """x0 on the manifold: q0 projected by Gauss-Newton, v0 by P; t = 0 when clocked.

    Raises:
        ReconfsimError: q0 is too far from the manifold for Gauss-Newton.
    """
    try:
        q, v, _ = system.project_qv(np.asarray(q0, float), np.asarray(v0, float))
    except SingularConfigurationError as exc:
        raise ReconfsimError.at(source, "initial.q", f"cannot close the loops from here ({exc})"
                                ) from None
    x0 = np.concatenate((q, v, [0.0] if system.clock else []))
    return x0
