"""The docking constraint: Phi (Eq. 5, via the SE(3) log), A (Eq. 8), the projector (Eq. 7) and
drift compensation (Eqs. 15-19).

Frames: B = universe, EE = frame ``ee``, D = the dock pose (the EE pose at docking). Spatial
vectors are [linear; angular] in the EE (LOCAL) frame. ``directions`` selects r rows of the
6-vector ``log6(dMee)`` = (x, y, z, rx, ry, rz); the selection is what the dock holds.
"""

from __future__ import annotations

from typing import Sequence

import math

import numpy as np
import pinocchio as pin
from numba import njit

from .dense import spd_solve, spd_solve_vector
from .closures import ALLOWED_SETS, Closure, ClosureSet, is_lower_pair  # the dock: a weld
from .errors import ReconfsimError, SingularConfigurationError
from .model import Arm

DIRECTIONS = ("x", "y", "z", "rx", "ry", "rz")
LOCAL = pin.ReferenceFrame.LOCAL
# Drift compensation stops when |Phi| is below this [m, rad]: round-off of log6 is ~1e-15.
PROJECTION_TOL = 1e-12
PROJECTION_MAX_ITER = 20


def direction_rows(directions: Sequence[str], source: str = "dock") -> np.ndarray:
    """Row indices into the LOCAL 6-vector for the constrained directions, in canonical order.

    Only sets for which A = S J_ee_local is the exact tangent of {S log6(dMee) = 0} are accepted
    (see :func:`is_lower_pair`); the others are refused with the list of what is allowed.
    """
    for d in directions:
        if d not in DIRECTIONS:
            raise ReconfsimError.at(source, "dock.directions", f"unknown direction {d!r}; "
                                    "allowed: " + ", ".join(DIRECTIONS))
    if len(set(directions)) != len(directions) or not directions:
        raise ReconfsimError.at(source, "dock.directions",
                                f"must be distinct and non-empty, got {list(directions)}")
    rows = np.array(sorted(DIRECTIONS.index(d) for d in directions), dtype=np.intp)
    if not is_lower_pair(rows):
        held = " ".join(DIRECTIONS[i] for i in rows)
        raise ReconfsimError.at(source, "dock.directions", f"[{held}] is not a lower pair (its "
                                "free motions form no subgroup of SE(3), so A = S J_ee is not "
                                "the tangent of S log6 = 0); allowed: " + ALLOWED_SETS)
    return rows


def check_counts(n_active: int, m_unlocked: int, r: int, source: str = "scenario",
                 key: str = "dock.directions") -> None:
    """Eq. (3), with r the closures' stacked rows: 2m <= r <= n (one weld has r <= 6), so the
    passive coordinates are observable and drivable and the chain not over-constrained."""
    if not 2 * m_unlocked <= r <= n_active:
        raise ReconfsimError.at(source, key, f"Eq. (3) needs 2m <= r <= n; got m = "
                                f"{m_unlocked} unlocked cylinders, r = {r} constrained rows "
                                f"(the dock's and the closures'), n = {n_active}")


class DockConstraint(ClosureSet):
    """The arm's closures: the dock, Phi(q) = S log6(oM_dock^-1 oM_ee), a weld of the EE to a
    fixed pose, first; then any further closures (:mod:`reconfsim.closures`), stacked by rows.

    With the dock alone (``stacked`` False) every method takes the one-frame path: the EE
    Jacobian, pose and log in LOCAL, r = len(rows) of the 6-vectors; the kernels select
    :attr:`sel` = rows from the 6-vectors :meth:`terms` returns. With more closures they get the
    m stacked rows (sel = 0..m-1) from the closure set's methods, and r = m.

    Args:
        arm: the loaded arm.
        oM_dock: the dock pose D in B.
        directions: constrained EE directions (subset of :data:`DIRECTIONS`, a lower pair).
        extra: further closures on the arm's model (frame names), after the dock's rows.
        source: the file named in errors.
    """

    def __init__(self, arm: Arm, oM_dock: pin.SE3, directions: Sequence[str] = DIRECTIONS,
                 extra: Sequence[Closure] = (), source: str = "dock"):
        self.oM_dock = pin.SE3(oM_dock)
        self.dockM_o = self.oM_dock.inverse()
        rows = direction_rows(directions, source)
        frame_name = arm.model.frames[arm.ee_frame].name
        dock = Closure(frame_name, None, "weld", tuple(DIRECTIONS[i] for i in rows),
                       self.oM_dock, "dock")
        super().__init__(arm.model, (dock, *extra), source)
        self.frame = arm.ee_frame
        self.rows = rows  # the dock's rows into the LOCAL 6-vector (x, y, z, rx, ry, rz)
        self.stacked = bool(extra)
        self.r = self.m
        if not self.stacked:
            self.sel = rows
        self.data = self.model.createData()

    def terms(self, data: pin.Data, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """After ``pin.computeAllTerms`` at (q, q'): (J, gamma) whose rows :attr:`sel` are A
        (Eq. 8) and A' q'; the dock alone: the EE Jacobian and bias acceleration in LOCAL."""
        if self.stacked:
            return ClosureSet.terms(self, data, v)
        return (pin.getFrameJacobian(self.model, data, self.frame, LOCAL),
                pin.getFrameAcceleration(self.model, data, self.frame, LOCAL).vector)

    def kinematics(self, data: pin.Data, q: np.ndarray | None = None
                   ) -> tuple[np.ndarray, pin.SE3 | None, np.ndarray]:
        """(J, dMee, err) whose rows :attr:`sel` are A and Phi. The dock alone: J_ee in LOCAL
        (6 x nv), dMee = oM_dock^-1 oM_ee and log6(dMee) (6,) [m, rad], the one place where
        the EE Jacobian, pose and SE(3) log are read (Eq. 5 with the log, corrected, see
        PHYSICS.md); stacked: (A, None, g) of :meth:`ClosureSet.kinematics`.

        Args:
            data: a Data of this model. With ``q``, its joint Jacobians and placements are
                computed at q first; without, they must be current (e.g. after computeAllTerms).
        """
        if self.stacked:
            return ClosureSet.kinematics(self, data, q)
        if q is not None:
            # computeFrameJacobian(model, data, q, ...) would not leave data at q for the pose
            pin.computeJointJacobians(self.model, data, q)
        J = pin.getFrameJacobian(self.model, data, self.frame, LOCAL)
        dMee = self.dockM_o * pin.updateFramePlacement(self.model, data, self.frame)
        return J, dMee, pin.log6(dMee).vector

    def residual(self, q: np.ndarray) -> np.ndarray:
        """Phi(q) = S log6(dMee), stacked with the other closures' residuals [m, rad] (r,)."""
        return self.kinematics(self.data, q)[2][self.sel]

    def velocity_jacobian(self, q: np.ndarray) -> np.ndarray:
        """A(q) (r x nv): the selected rows of the EE Jacobian in LOCAL (and the other closures'
        rows), Eq. (8) on the manifold."""
        return self.kinematics(self.data, q)[0][self.sel]

    def residual_jacobian(self, q: np.ndarray) -> np.ndarray:
        """dPhi/dq (r x nv) = S Jlog6(dMee) J_ee_local (stacked: dg/dq): exact off the manifold."""
        if self.stacked:
            pin.computeJointJacobians(self.model, self.data, q)
            self.update_placements(self.data)
            return self.residual_jacobian_at(self.data, np.empty((self.m, self.model.nv)))
        J, dMee, _ = self.kinematics(self.data, q)
        return (pin.Jlog6(dMee) @ J)[self.rows]

    def project(self, q: np.ndarray, v: np.ndarray,
                tol: float = PROJECTION_TOL) -> tuple[np.ndarray, np.ndarray, int]:
        """Drift compensation, Eqs. (15)-(19): Gauss-Newton on q, then v <- P v.

        Returns:
            (q, v, iterations). q is moved by the minimum-norm step dq = -A^+ Phi until
            |Phi| < tol; v is projected onto null(A(q)).

        Raises:
            SingularConfigurationError: A lost rank or the iteration did not converge.
        """
        if self.stacked:
            return self.project_on(self.data, q, v, tol, PROJECTION_MAX_ITER)
        rows = self.rows
        q = q.copy()
        try:
            for it in range(PROJECTION_MAX_ITER + 1):
                J, dMee, err = self.kinematics(self.data, q)
                norm = selected_norm(err, rows)
                if norm < tol:
                    break
                if it == PROJECTION_MAX_ITER:
                    raise SingularConfigurationError(
                        f"drift compensation did not converge: |Phi| = {norm:.3e}")
                # every joint is 1-DOF (revolute or prismatic), so q + dq is pin.integrate
                q -= gauss_newton_step(pin.Jlog6(dMee), J, err, rows)
            return q, velocity_projection(J, rows, v), it
        except np.linalg.LinAlgError:
            raise SingularConfigurationError("the constraint Jacobian A lost rank") from None


@njit(cache=True)
def selected_norm(err, rows):
    """|S err|: the Euclidean norm of the constrained rows of a 6-vector."""
    s = 0.0
    for i in rows:
        s += err[i] * err[i]
    return math.sqrt(s)


@njit(cache=True)
def gauss_newton_step(Jlog, J, err, rows):
    """dq = A^+ Phi with A = S Jlog6 J (r x nv) and Phi = S err: the minimum-norm correction,
    Eqs. (15)-(18); q - dq is the next iterate."""
    A = (Jlog @ J)[rows]
    return A.T @ spd_solve_vector(A @ A.T, err[rows])


@njit(cache=True)
def velocity_projection(J, rows, v):
    """P v = v - A^+ A v with A = S J (Eq. 19): v moved onto null(A), the tangent space."""
    A = J[rows]
    return v - A.T @ spd_solve_vector(A @ A.T, A @ v)


@njit(cache=True)
def projector_parts(A):
    """(X, P) with X = (A A^T)^-1 A, so that A^+ = X^T, and P = I - A^+ A, Eq. (7): the one
    place the projector is built (A of full row rank; else LinAlgError from the Cholesky)."""
    X = spd_solve(A @ A.T, A)
    P = -(A.T @ X)
    for i in range(P.shape[0]):
        P[i, i] += 1.0
    return X, P


def projector(A: np.ndarray) -> np.ndarray:
    """P = I - A^+ A, Eq. (7), with A^+ = A^T (A A^T)^-1 (A of full row rank)."""
    return projector_parts(np.ascontiguousarray(A, dtype=float))[1]


def singular_values(A: np.ndarray, arm: Arm) -> tuple[float, float]:
    """(sigma_min(A_theta), sigma_min(A_psi)): the smallest singular values of the active and
    passive column blocks of A; near zero is a singularity of the closed chain."""
    if not len(arm.passive):
        return float(_sigma_min(A, arm.active)), math.inf
    return float(_sigma_min(A, arm.active)), float(_sigma_min(A, arm.passive))


def singular_values_batch(A: np.ndarray, arm: Arm) -> np.ndarray:
    """(k, 2): :func:`singular_values` for a stack of k Jacobians (k, r, nv), in one batched
    LAPACK call per block (for diagnostics over many samples)."""
    out = np.full((len(A), 2), np.inf)
    out[:, 0] = np.linalg.svd(A[:, :, arm.active], compute_uv=False).min(axis=1)
    if len(arm.passive):
        out[:, 1] = np.linalg.svd(A[:, :, arm.passive], compute_uv=False).min(axis=1)
    return out


@njit(cache=True)
def _sigma_min(A, columns):
    """The smallest singular value of A[:, columns] (LAPACK gesdd through numba)."""
    return np.linalg.svd(np.ascontiguousarray(A[:, columns]))[1].min()
