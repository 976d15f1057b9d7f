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

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pinocchio as pin

from .errors import ReconfsimError, SingularConfigurationError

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


class ClosureSet:
    """The stacked closures of one model: m rows in declaration order, each closure's rows in
    the canonical order of its directions.

    Args:
        model: the mechanism's model. A frame is added to it for each closure whose reference
            sits on a moving body at a placement other than that frame's origin (``<name>_ref``),
            so that its Jacobians come from Pinocchio; the caller creates its Data afterwards.
        closures: the declared closures (checked with :func:`check_closure`).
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
        self.sel = np.arange(m)  # the rows the kernels take from what :meth:`terms` returns

    def _reference_frame(self, c: Closure, i: int) -> int:
        fid = self.model.getFrameId(c.to)
        if c.placement.isIdentity():
            return fid
        f = self.model.frames[fid]
        name = f"{c.name or 'closure'}_{i}_ref"  # unique: closure names need not be
        frame = pin.Frame(name, f.parentJoint, fid, f.placement * c.placement,
                          pin.FrameType.OP_FRAME)
        return self.model.addFrame(frame, False)

    # --- positions --------------------------------------------------------------------------
    def _relative_pose(self, data: pin.Data, k: int) -> pin.SE3:
        """t_M_a of weld k from current ``data.oMf``."""
        t = self.targets[k]
        oM_t = self.oM_fixed[k] if t is None else data.oMf[t]
        return oM_t.actInv(data.oMf[self.frames[k]])

    def _point_offset(self, data: pin.Data, k: int) -> np.ndarray:
        """p_a - p_t [m] in B of point closure k."""
        t = self.targets[k]
        p_t = self.oM_fixed[k].translation if t is None else data.oMf[t].translation
        return data.oMf[self.frames[k]].translation - p_t

    def update_placements(self, data: pin.Data) -> None:
        """Frame poses of every frame the closures read, from current ``data.oMi``."""
        for k, fid in enumerate(self.frames):
            pin.updateFramePlacement(self.model, data, fid)
            if self.targets[k] is not None:
                pin.updateFramePlacement(self.model, data, self.targets[k])

    def residual_at(self, data: pin.Data, out: np.ndarray | None = None) -> np.ndarray:
        """g (m,) [m, rad] from ``data`` with current placements (:meth:`update_placements`)."""
        g = np.empty(self.m) if out is None else out
        for k, c in enumerate(self.closures):
            if c.kind == "point":
                g[self.slices[k]] = self._point_offset(data, k)[self.closure_rows[k]]
            else:
                g[self.slices[k]] = pin.log6(self._relative_pose(data, k)).vector[self.closure_rows[k]]
        return g

    # --- Jacobians (after pin.computeJointJacobians or computeAllTerms at q) ----------------
    def _weld_jacobian(self, data: pin.Data, k: int) -> tuple[np.ndarray, pin.SE3]:
        """(J_a - Ad(a_M_t) J_t in frame a (6 x nv), t_M_a): the relative twist's Jacobian."""
        J = pin.getFrameJacobian(self.model, data, self.frames[k], LOCAL)
        tMa = self._relative_pose(data, k)
        t = self.targets[k]
        if t is not None:
            J = J - tMa.inverse().action @ pin.getFrameJacobian(self.model, data, t, LOCAL)
        return J, tMa

    def _point_jacobian(self, data: pin.Data, k: int) -> np.ndarray:
        """d(p_a - p_t)/dq in B (3 x nv)."""
        J = pin.getFrameJacobian(self.model, data, self.frames[k], WORLD_ALIGNED)[:3]
        t = self.targets[k]
        if t is not None:
            J = J - pin.getFrameJacobian(self.model, data, t, WORLD_ALIGNED)[:3]
        return J

    def residual_jacobian_at(self, data: pin.Data, out: np.ndarray) -> np.ndarray:
        """dg/dq (m x nv), exact off the manifold: S Jlog6(t_M_a) J_rel for welds."""
        for k, c in enumerate(self.closures):
            if c.kind == "point":
                out[self.slices[k]] = self._point_jacobian(data, k)[self.closure_rows[k]]
            else:
                J, tMa = self._weld_jacobian(data, k)
                out[self.slices[k]] = (pin.Jlog6(tMa) @ J)[self.closure_rows[k]]
        return out

    def velocity_terms(self, data: pin.Data, v: np.ndarray, A: np.ndarray,
                       gamma: np.ndarray) -> None:
        """Fill A (m x nv), Eq. (8) per closure, and gamma = A' q' (m,) [m/s^2, rad/s^2].

        Needs ``pin.computeAllTerms(model, data, q, v)`` (joint Jacobians, ``data.a`` at q'' = 0)
        and :meth:`update_placements`. Point rows: the difference of the two origins' classical
        accelerations in B. Weld rows, with X = Ad(a_M_t), v_rel = v_a - X v_t (frame a):
        d/dt v_rel = a_a - X a_t + v_rel x (X v_t), since d/dt X = -ad(v_rel) X.
        """
        model = self.model
        for k, c in enumerate(self.closures):
            rows, sl, t = self.closure_rows[k], self.slices[k], self.targets[k]
            fa = self.frames[k]
            if c.kind == "point":
                A[sl] = self._point_jacobian(data, k)[rows]
                acc = pin.getFrameClassicalAcceleration(model, data, fa, WORLD_ALIGNED).linear
                if t is not None:
                    acc = acc - pin.getFrameClassicalAcceleration(model, data, t,
                                                                  WORLD_ALIGNED).linear
                gamma[sl] = acc[rows]
            else:
                J, tMa = self._weld_jacobian(data, k)
                A[sl] = J[rows]
                acc = pin.getFrameAcceleration(model, data, fa, LOCAL)
                if t is not None:
                    aMt = tMa.inverse()
                    v_t = aMt.act(pin.getFrameVelocity(model, data, t, LOCAL))
                    v_rel = pin.Motion(J @ v)
                    acc = acc - aMt.act(pin.getFrameAcceleration(model, data, t, LOCAL)) \
                        + v_rel.cross(v_t)
                gamma[sl] = acc.vector[rows]

    # --- the stacked rows as the closed-loop kernels take them ---------------------------------
    def jacobian_at(self, data: pin.Data, out: np.ndarray) -> np.ndarray:
        """A (m x nv), Eq. (8) per closure, from joint Jacobians and placements in ``data``."""
        for k, c in enumerate(self.closures):
            rows, sl = self.closure_rows[k], self.slices[k]
            out[sl] = (self._point_jacobian(data, k) if c.kind == "point"
                       else self._weld_jacobian(data, k)[0])[rows]
        return out

    def terms(self, data: pin.Data, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A (m x nv), A' q' (m,)) after ``pin.computeAllTerms`` at (q, q'): the rows
        :attr:`sel` of these are what Eqs. (9)-(10) stack (here all of them)."""
        A, gamma = np.empty((self.m, self.model.nv)), np.empty(self.m)
        self.update_placements(data)
        self.velocity_terms(data, v, A, gamma)
        return A, gamma

    def kinematics(self, data: pin.Data, q: np.ndarray | None = None
                   ) -> tuple[np.ndarray, None, np.ndarray]:
        """(A (m x nv), None, g (m,)) at q (or at the joint Jacobians already in ``data``): the
        stacked counterpart of a single dock's (J_ee, dMee, log6)."""
        if q is not None:
            pin.computeJointJacobians(self.model, data, q)
        self.update_placements(data)
        return self.jacobian_at(data, np.empty((self.m, self.model.nv))), None, \
            self.residual_at(data)

    def project_on(self, data: pin.Data, q: np.ndarray, v: np.ndarray, tol: float,
                   max_iter: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Drift compensation on the stacked rows, Eqs. (15)-(19): Gauss-Newton
        q <- q - G^+ g with G = dg/dq (exact off the manifold) until |g| < tol, then
        v <- v - A^+ A v. Full row rank is required (the arm's closures; a rank-deficient
        mechanism has :class:`reconfsim.mechanisms.MechanismSystem`'s projection).

        Raises:
            SingularConfigurationError: the rows lost rank, or no convergence in max_iter.
        """
        q, G = q.copy(), np.empty((self.m, self.model.nv))
        try:
            for it in range(max_iter + 1):
                pin.computeJointJacobians(self.model, data, q)
                self.update_placements(data)
                g = self.residual_at(data)
                norm = float(np.sqrt(g @ g))
                if norm < tol:
                    break
                if it == max_iter:
                    raise SingularConfigurationError(
                        f"drift compensation did not converge: |Phi| = {norm:.3e}")
                self.residual_jacobian_at(data, G)
                q -= G.T @ np.linalg.solve(G @ G.T, g)
            A = self.jacobian_at(data, G)
            return q, v - A.T @ np.linalg.solve(A @ A.T, A @ v), it
        except np.linalg.LinAlgError:
            raise SingularConfigurationError("the closures' Jacobian lost rank") from None

    def labels(self) -> list[str]:
        """One label per row, e.g. ``"loop1.x"``."""
        out = []
        for i, c in enumerate(self.closures):
            axes = POINT_DIRECTIONS if c.kind == "point" else WELD_DIRECTIONS
            out += [f"{c.name or 'closure' + str(i)}.{axes[j]}" for j in self.closure_rows[i]]
        return out
