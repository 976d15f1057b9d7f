"""Loop closures: a list of holonomic constraints between frames of a model, stacked by rows.

A closure joins a frame ``a`` of the model to a reference: either a fixed pose in the world B
(``to = None``) or a frame ``t`` fixed to another moving body, at a fixed placement in that body's
frame. Two kinds, with their directions:

- ``"point"``: the origins coincide along world axes ``x``, ``y``, ``z`` (any non-empty subset; a
  planar mechanism closes with ``["x", "y"]``): g = S (p_a - p_t) [m], p in B.
- ``"weld"``: the frames coincide in the selected rows of the SE(3) log of the relative pose
  t_M_a (corrected, see PHYSICS.md), rows ``x y z rx ry rz`` in frame a's axes:
  g = S log6(t_M_a) [m, rad]. Any lower pair is allowed (:func:`is_lower_pair`: all six, the
  orientation alone, a cylindrical or planar pair, ...; the arm's dock is such a weld to the
  world); other subsets are not holonomic in these coordinates and are refused.

For the stacked rows this module gives the residual g(q) (Eq. 5 generalised), its exact Jacobian
dg/dq (Gauss-Newton, Eqs. 15-18, valid off the manifold too), the velocity Jacobian A (Eq. 8,
A = dg/dq on the manifold) and the bias acceleration A' q' (the rows' acceleration at q'' = 0).
Every joint is 1-DOF here (nq = nv), so dq lives in the same space as q'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from ..core.errors import ReconfsimError, SingularConfigurationError
from .projection import gauss_newton_iteration, mass_correction
from .rows import (KIND_POINT, KIND_WELD, stack_jacobian, stack_motion, stack_residual,
                   stack_residual_jacobian)

# Gauss-Newton stops when |g| is below this [m, rad]: round-off of log6 is ~1e-15.
PROJECTION_TOL = 1e-12
PROJECTION_MAX_ITER = 20
# In the mechanisms' mode, a Gauss-Newton step that shrinks by less than this factor has reached
# the round-off floor (its steps then hover at ~eps |x| / sigma_min; Newton contracts
# quadratically, and by 1/2 per step where g is quadratic at a singular position).
ROUNDOFF_CONTRACTION = 0.9

LOCAL = pin.ReferenceFrame.LOCAL
WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
KINDS = ("point", "weld")
POINT_DIRECTIONS = ("x", "y", "z")
WELD_DIRECTIONS = ("x", "y", "z", "rx", "ry", "rz")
# The lower-pair weld subsets, in words (every set that passes is_lower_pair, 21 in all).
ALLOWED_SETS = ("rx ry rz with any of x y z; x y z alone or with two or three rotations; a "
                "rotation pair with the translations on the same two axes (cylindrical, e.g. "
                "x y rx ry); a rotation pair alone or with the translation along the third axis "
                "(planar, e.g. x ry rz)")


def is_lower_pair(rows: Sequence[int]) -> bool:
    """True if the free (unconstrained) LOCAL directions of a weld span a Lie subalgebra of se(3).

    Then {S log6(t_M_a) = 0} is that subgroup (a lower pair: rigid, prismatic, revolute,
    cylindrical, spherical, planar, or translations/one rotation combined with translations)
    and its tangent at every point is exactly null(S J_rel_local), so A = S J_local (Eq. 8) and
    A' q' = S (bias acceleration) are exact. Otherwise null(S J_local) leaves {S log6 = 0} at
    second order, and a free run loses energy (x y z rx: 7.7 % in 10 s at K0 = 3.2 J).
    """
    free = [i for i in range(6) if i not in set(int(r) for r in rows)]
    basis = np.eye(6)[free]
    for i in free:
        for j in free:
            bracket = pin.Motion(np.eye(6)[i]).cross(pin.Motion(np.eye(6)[j])).vector
            # every bracket of unit axes is 0 or +-1 on one axis: exact arithmetic
            if np.abs(bracket - basis.T @ (basis @ bracket)).max() > 0.0:
                return False
    return True


@dataclass(frozen=True)
class Closure:
    """One loop closure, as declared (names, not ids).

    Attributes:
        frame: the closing frame a (a frame name of the model).
        to: the frame t's body it closes on (a frame name), or None for the world B.
        kind: "point" or "weld".
        directions: constrained directions (see the module docstring).
        placement: the reference's pose [m] in frame ``to`` (or in B when ``to`` is None); for a
            point closure only its translation counts.
        name: a label for messages and result files.
    """

    frame: str
    to: str | None
    kind: str
    directions: tuple[str, ...]
    placement: pin.SE3 = field(default_factory=pin.SE3.Identity)
    name: str = ""

    @property
    def rows(self) -> np.ndarray:
        """Indices of the constrained rows into the closure's 3-vector (point) or 6-vector (weld)."""
        axes = POINT_DIRECTIONS if self.kind == "point" else WELD_DIRECTIONS
        return np.array(sorted(axes.index(d) for d in self.directions), dtype=np.intp)


def check_closure(c: Closure, model: pin.Model, source: str, key: str) -> None:
    """Raise a one-line ReconfsimError unless ``c`` can be built on ``model``."""
    if c.kind not in KINDS:
        raise ReconfsimError.at(source, f"{key}.kind", f"must be one of {', '.join(KINDS)}, "
                                f"got {c.kind!r}")
    for which, name in (("frame", c.frame), ("to", c.to)):
        if name is not None and not model.existFrame(name):
            raise ReconfsimError.at(source, f"{key}.{which}", f"no frame {name!r} in the model")
    if c.to is not None and c.to == c.frame:
        raise ReconfsimError.at(source, f"{key}.to", "must differ from frame")
    axes = POINT_DIRECTIONS if c.kind == "point" else WELD_DIRECTIONS
    bad = [d for d in c.directions if d not in axes]
    if bad or not c.directions or len(set(c.directions)) != len(c.directions):
        raise ReconfsimError.at(source, f"{key}.directions", f"must be distinct, non-empty, "
                                f"from {', '.join(axes)}; got {list(c.directions)}")
    if c.kind == "weld" and not is_lower_pair(c.rows):
        raise ReconfsimError.at(source, f"{key}.directions", f"{' '.join(c.directions)} is not "
                                "a lower pair (its free motions form no subgroup of SE(3), so "
                                "A = S J is not the tangent of S log6 = 0); allowed: "
                                + ALLOWED_SETS)


class Terms:
    """Buffers for what Pinocchio gives per slot (a frame a closure reads) and per closure.

    Attributes:
        J: (F, 6, nv) frame Jacobians in LOCAL; acc: (F, 6) bias accelerations in LOCAL
            [m/s^2, rad/s^2]; R, p: (F, 3, 3), (F, 3) poses in B [m]; logs: (K, 6) each weld's
            log6(t_M_a) [m, rad]; jlogs: (K, 6, 6) each weld's Jlog6(t_M_a).
    """

    def __init__(self, slots: int, closures: int, nv: int):
        self.J = np.zeros((slots, 6, nv))
        self.acc = np.zeros((slots, 6))
        self.R = np.zeros((slots, 3, 3))
        self.R[:] = np.eye(3)
        self.p = np.zeros((slots, 3))
        self.logs = np.zeros((closures, 6))
        self.jlogs = np.zeros((closures, 6, 6))


class ClosureSet:
    """The stacked closures of one model: m rows in declaration order, each closure's rows in
    the canonical order of its directions. Every kind of run builds one: the arm's dock is its
    first closure (a weld of the EE to a fixed pose), a mechanism's loops are closures like any.

    Python reads Pinocchio's quantities per slot (each frame a closure reads); the kernels of
    :mod:`reconfsim.chain.rows` stack the rows.

    Args:
        model: the model. A frame is added to it for each closure whose reference sits on a
            moving body at a placement other than that frame's origin (``<name>_<i>_ref``), so
            that its Jacobians come from Pinocchio; the caller creates its Data afterwards.
        closures: the declared closures (checked with :func:`check_closure`).
        source: named in error messages.
    """

    def __init__(self, model: pin.Model, closures: Sequence[Closure], source: str = "closures"):
        self.model = model
        self.closures = tuple(closures)
        self.frames: list[int] = []
        self.targets: list[int | None] = []  # frame id of the reference; None: fixed in B
        self.oM_fixed: list[pin.SE3 | None] = []
        self.closure_rows: list[np.ndarray] = []  # each closure's rows into its 3/6-vector
        self.slices: list[slice] = []
        m = 0
        for i, c in enumerate(self.closures):
            check_closure(c, model, source, f"closure[{i}]")
            self.frames.append(model.getFrameId(c.frame))
            if c.to is None:
                self.targets.append(None)
                self.oM_fixed.append(pin.SE3(c.placement))
            else:
                self.targets.append(self._reference_frame(c, i))
                self.oM_fixed.append(None)
            rows = c.rows
            self.closure_rows.append(rows)
            self.slices.append(slice(m, m + len(rows)))
            m += len(rows)
        self.m = m
        # the kernels' layout (reconfsim.chain.rows)
        slot_ids: list[int] = []

        def slot(fid: int) -> int:
            if fid not in slot_ids:
                slot_ids.append(fid)
            return slot_ids.index(fid)

        K = len(self.closures)
        self.kind = np.array([KIND_WELD if c.kind == "weld" else KIND_POINT
                              for c in self.closures], dtype=np.intp)
        self.a = np.array([slot(f) for f in self.frames], dtype=np.intp)
        self.t = np.array([-1 if t is None else slot(t) for t in self.targets], dtype=np.intp)
        self.slot_frames = tuple(slot_ids)
        self.ref_p = np.zeros((K, 3))
        for k, M in enumerate(self.oM_fixed):
            if M is not None:
                self.ref_p[k] = M.translation
        self.start = np.array([s.start for s in self.slices] + [m], dtype=np.intp)
        self.axes = (np.concatenate(self.closure_rows) if K else np.zeros(0)).astype(np.intp)
        self.layout = (self.kind, self.a, self.t, self.start, self.axes)
        # poses are read where a kernel needs them: a moving reference, or a point's world rows
        needs = set()
        for k in range(K):
            if self.targets[k] is not None or self.kind[k] == KIND_POINT:
                needs.add(int(self.a[k]))
                if self.t[k] >= 0:
                    needs.add(int(self.t[k]))
        self._pose_slots = tuple(sorted(needs))
        self._welds = tuple(k for k in range(K) if self.kind[k] == KIND_WELD)
        self._fixedM_o = [None if M is None else M.inverse() for M in self.oM_fixed]
        self.data = model.createData()
        self._own = self.buffers()

    def _reference_frame(self, c: Closure, i: int) -> int:
        fid = self.model.getFrameId(c.to)
        if c.placement.isIdentity():
            return fid
        f = self.model.frames[fid]
        name = f"{c.name or 'closure'}_{i}_ref"  # unique: closure names need not be
        frame = pin.Frame(name, f.parentJoint, fid, f.placement * c.placement,
                          pin.FrameType.OP_FRAME)
        return self.model.addFrame(frame, False)

    def buffers(self) -> Terms:
        """A new set of buffers (one per Data a caller keeps: e.g. the plant's and the
        controller's)."""
        return Terms(len(self.slot_frames), len(self.closures), self.model.nv)

    # --- gathering Pinocchio's per-frame quantities ------------------------------------------
    # Into arrays (a Terms' or one sample's row of a chunk's): J (F, 6, nv), acc (F, 6), R
    # (F, 3, 3), p (F, 3), logs (K, 6), jlogs (K, 6, 6), F the slots and K the closures.
    def _poses_into(self, data: pin.Data, R: np.ndarray, p: np.ndarray) -> None:
        for f in self._pose_slots:
            M = pin.updateFramePlacement(self.model, data, self.slot_frames[f])
            R[f] = M.rotation
            p[f] = M.translation

    def motion_into(self, data: pin.Data, J: np.ndarray, acc: np.ndarray, R: np.ndarray,
                    p: np.ndarray) -> None:
        """J, acc (and the poses a kernel reads) after ``pin.computeAllTerms`` at (q, q'),
        whose ``data.a`` is the bias acceleration at q'' = 0."""
        model = self.model
        for f, fid in enumerate(self.slot_frames):
            J[f] = pin.getFrameJacobian(model, data, fid, LOCAL)
            acc[f] = pin.getFrameAcceleration(model, data, fid, LOCAL).vector
        if self._pose_slots:
            self._poses_into(data, R, p)

    def pose_into(self, data: pin.Data, J: np.ndarray | None, R: np.ndarray, p: np.ndarray,
                  logs: np.ndarray, jlogs: np.ndarray | None = None) -> None:
        """J (unless None), the poses and every weld's log6 (and Jlog6 into ``jlogs``) after the
        joint Jacobians and placements of ``data`` are current (``pin.computeJointJacobians``;
        without J, the placements suffice: ``pin.forwardKinematics``)."""
        model = self.model
        if J is not None:
            for f, fid in enumerate(self.slot_frames):
                J[f] = pin.getFrameJacobian(model, data, fid, LOCAL)
        if self._pose_slots:
            self._poses_into(data, R, p)
        for k in self._welds:
            oM_a = pin.updateFramePlacement(model, data, self.frames[k])
            t = self.targets[k]
            # t_M_a: the relative pose whose log is the weld's residual (Eq. 5, with the log)
            tMa = (self._fixedM_o[k] * oM_a if t is None
                   else pin.updateFramePlacement(model, data, t).actInv(oM_a))
            logs[k] = pin.log6(tMa).vector
            if jlogs is not None:
                jlogs[k] = pin.Jlog6(tMa)

    def gather_motion(self, data: pin.Data, buf: Terms) -> Terms:
        """:meth:`motion_into` the buffers ``buf``."""
        self.motion_into(data, buf.J, buf.acc, buf.R, buf.p)
        return buf

    def gather_pose(self, data: pin.Data, buf: Terms, jlog: bool = False,
                    jacobians: bool = True) -> Terms:
        """:meth:`pose_into` the buffers ``buf`` (Jlog6 too with ``jlog``; the Jacobians unless
        ``jacobians`` is False)."""
        self.pose_into(data, buf.J if jacobians else None, buf.R, buf.p, buf.logs,
                       buf.jlogs if jlog else None)
        return buf

    # --- the stacked rows ----------------------------------------------------------------------
    def motion_terms(self, data: pin.Data, v: np.ndarray, buf: Terms | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(A (m x nv), A' q' (m,)) after ``pin.computeAllTerms`` at (q, q'): Eq. (8) and the
        bias acceleration of Eqs. (9)-(10)."""
        b = self.gather_motion(data, self._own if buf is None else buf)
        return stack_motion(b.J, b.acc, b.R, b.p, v, *self.layout)

    def pose_terms(self, data: pin.Data, q: np.ndarray | None = None,
                   buf: Terms | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(A (m x nv), g (m,)) at q, or at the joint Jacobians already in ``data``: Eq. (8)
        and the residual, Eq. (5) generalised [m, rad]."""
        if q is not None:
            pin.computeJointJacobians(self.model, data, q)
        b = self.gather_pose(data, self._own if buf is None else buf)
        kind, a, t, start, axes = self.layout
        return (stack_jacobian(b.J, b.R, b.p, *self.layout),
                stack_residual(b.p, b.logs, kind, a, t, self.ref_p, start, axes))

    def residual_at(self, data: pin.Data, buf: Terms | None = None) -> np.ndarray:
        """g (m,) [m, rad] at the placements in ``data`` (after forward kinematics); the welds'
        logs are left in ``buf``."""
        b = self.gather_pose(data, self._own if buf is None else buf, jacobians=False)
        kind, a, t, start, axes = self.layout
        return stack_residual(b.p, b.logs, kind, a, t, self.ref_p, start, axes)

    def residual(self, q: np.ndarray) -> np.ndarray:
        """g(q) (m,) [m, rad]."""
        return self.pose_terms(self.data, q)[1]

    def velocity_jacobian(self, q: np.ndarray) -> np.ndarray:
        """A(q) (m x nv), Eq. (8): its null space is the tangent space on the manifold."""
        return self.pose_terms(self.data, q)[0]

    def residual_terms(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(g (m,), dg/dq (m x nv)) at q; dg/dq exact off the manifold (Gauss-Newton)."""
        pin.computeJointJacobians(self.model, self.data, q)
        b = self.gather_pose(self.data, self._own, jlog=True)
        kind, a, t, start, axes = self.layout
        return (stack_residual(b.p, b.logs, kind, a, t, self.ref_p, start, axes),
                stack_residual_jacobian(b.J, b.R, b.p, b.jlogs, *self.layout))

    def residual_jacobian(self, q: np.ndarray) -> np.ndarray:
        """dg/dq (m x nv) at q, exact off the manifold: S Jlog6(t_M_a) J_rel for welds."""
        return self.residual_terms(q)[1]

    # --- the one Gauss-Newton solve --------------------------------------------------------------
    def solve(self, q: np.ndarray, tol: float = PROJECTION_TOL,
              max_iter: int = PROJECTION_MAX_ITER, columns: np.ndarray | None = None,
              rank_rtol: float | None = None, damping: float | None = None,
              max_step: float | None = None, lower: np.ndarray | None = None,
              upper: np.ndarray | None = None, strict: bool = True,
              mass: Callable[[np.ndarray], np.ndarray] | None = None,
              soft: float = 0.0) -> tuple[np.ndarray, int, float]:
        """q with g(q) = 0 near the given q: Gauss-Newton on the exact residual Jacobian G,
        Eqs. (15)-(18), dq = -G^+ g until |g| < tol [m, rad].

        The variants every caller needs are options of this one iteration:

        Args:
            columns: the coordinates moved (e.g. theta with psi held, the continuation of a
                path); default all.
            rank_rtol: None: G has full row rank, G^+ = G^T (G G^T)^-1 (the arm's closures);
                a number: rank-revealing G^+ by SVD, singular values <= rank_rtol sigma_max
                count as zero (redundant closures, singular positions).
            damping: damped least squares, dq = -G^T (G G^T + lambda I)^-1 g with Sugihara's
                lambda = |g|^2 + damping (robust far from a solution, quadratic near it; an
                inverse-kinematics solve is this with the goal as a weld closure).
            max_step: the largest |dq_i| of an iteration [m, rad]; a longer step is scaled.
            lower, upper: the moved coordinates are clipped to these after each step.
            strict: raise when it does not converge; else return the last iterate.
            mass: the mechanisms' mode (with ``rank_rtol`` and the soft band ``soft``): M(q)
                at an iterate, for the least-M-norm steps (:func:`reconfsim.chain.projection.
                mass_correction`; least squares from where |g| stops falling), and convergence
                in q as well as in g: |g| < tol and a step |dq| < tol, or one that no longer
                contracts (q at its round-off floor, ~eps / sigma_min). Near a singular position
                |g| ~ sigma_min d for a distance d off the branch, so |g| alone left d ~ 1e-6,
                and the dynamics followed that level set onto the other branch.

        Returns:
            (q, iterations, |g|).

        Raises:
            SingularConfigurationError: strict, and no convergence in max_iter iterations or G
                lost rank (full-rank mode).
        """
        if mass is not None:
            return self._solve_in_q(q, tol, max_iter, rank_rtol, soft, mass)
        q, it, norm, _ = self._iterate(q, None, tol, max_iter, columns, rank_rtol, damping,
                                       max_step, lower, upper, strict)
        return q, it, norm

    def _iterate(self, q, v, tol, max_iter, columns=None, rank_rtol=None, damping=None,
                 max_step=None, lower=None, upper=None, strict=True):
        """:meth:`solve`'s Gauss-Newton (full-rank, rank-revealing or damped), each iteration
        one Pinocchio pass and one kernel (:func:`reconfsim.chain.projection.
        gauss_newton_iteration`), which also projects ``v`` (Eq. 19) once converged. Returns
        (q, iterations, |g|, P v or None)."""
        q = np.array(q, dtype=float)
        nv = self.model.nv
        cols = np.arange(nv) if columns is None else np.asarray(columns, dtype=np.intp)
        rtol, damp = (-1.0 if rank_rtol is None else rank_rtol,
                      -1.0 if damping is None else damping)
        v_in = np.zeros(nv) if v is None else np.ascontiguousarray(v, dtype=float)
        model, data, b = self.model, self.data, self._own
        norm = math.inf
        for it in range(max_iter + 1):
            pin.computeJointJacobians(model, data, q)
            self.pose_into(data, b.J, b.R, b.p, b.logs, b.jlogs)
            try:
                norm, dq, v_out = gauss_newton_iteration(b.J, b.R, b.p, b.logs, b.jlogs,
                                                         self.layout, self.ref_p, cols, rtol,
                                                         damp, v_in, tol, v is not None)
            except np.linalg.LinAlgError:
                if strict:
                    raise SingularConfigurationError("the closures' Jacobian lost rank") from None
                break
            if norm < tol:
                return q, it, norm, (None if v is None else v_out)
            if it == max_iter:
                break
            if max_step is not None:
                largest = np.abs(dq).max()
                if largest > max_step:
                    dq *= max_step / largest
            # every joint is 1-DOF (revolute or prismatic), so q - dq is pin.integrate
            q[cols] -= dq
            if lower is not None:
                q[cols] = np.clip(q[cols], lower, upper)
        if strict:
            raise SingularConfigurationError(
                f"drift compensation did not converge: |Phi| = {norm:.3e}")
        return q, it, norm, None

    def _solve_in_q(self, q, tol, max_iter, rank_rtol, soft, mass):
        """:meth:`solve`'s mechanisms' mode (see its ``mass``)."""
        q = np.array(q, dtype=float)
        previous, previous_norm, weighted = math.inf, math.inf, True
        dq = np.zeros_like(q)
        for it in range(max_iter + 1):
            M = mass(q)  # first: it may overwrite the joint Jacobians
            g, G = self.residual_terms(q)
            norm = math.sqrt(g @ g)
            if weighted and tol <= norm and previous_norm <= norm:
                # far from the manifold an M-orthogonal Newton path can wander (light links
                # swing): from the last point, least-squares steps as Eqs. (15)-(18)
                weighted = False
                q += dq
                continue
            dq = mass_correction(M, G, g, rank_rtol, soft, weighted)
            step = math.sqrt(dq @ dq)
            if norm < tol and (step < tol or step > ROUNDOFF_CONTRACTION * previous
                               or it == max_iter):
                return q, it, norm
            if it == max_iter:
                break
            q -= dq  # 1-DOF joints: q + dq is pin.integrate
            previous, previous_norm = step, norm
        raise SingularConfigurationError(f"drift compensation did not converge: |g| = "
                                         f"{norm:.3e}")

    def project(self, q: np.ndarray, v: np.ndarray, tol: float = PROJECTION_TOL
                ) -> tuple[np.ndarray, np.ndarray, int]:
        """Drift compensation, Eqs. (15)-(19), for closures of full row rank: :meth:`solve` on
        q, then v <- P v at the new q (a mechanism's, whose rank may drop, are
        :meth:`reconfsim.chain.mechanism.MechanismSystem.project_qv`).

        Returns:
            (q, v, iterations): q on the manifold (|g| < tol), v in null(A(q)).

        Raises:
            SingularConfigurationError: A lost rank or no convergence.
        """
        q, it, _, v = self._iterate(q, v, tol, PROJECTION_MAX_ITER)
        return q, v, it

    def labels(self) -> list[str]:
        """One label per row, e.g. ``"loop1.x"``."""
        out = []
        for i, c in enumerate(self.closures):
            axes = POINT_DIRECTIONS if c.kind == "point" else WELD_DIRECTIONS
            out += [f"{c.name or 'closure' + str(i)}.{axes[j]}" for j in self.closure_rows[i]]
        return out
