"""Loop closures: a list of holonomic constraints between frames of a model, stacked by rows.

A closure joins a frame ``a`` of the model to a reference: either a fixed pose in the world B
(``to = None``) or a frame ``t`` fixed to another moving body, at a fixed placement in that body's
frame. Two kinds, with their directions:

- ``"point"``: the origins coincide along world axes ``x``, ``y``, ``z`` (any non-empty subset; a
  planar mechanism closes with ``["x", "y"]``): g = S (p_a - p_t) [m], p in B.
- ``"weld"``: the frames coincide, the SE(3) log of the relative pose t_M_a (corrected, see
  PHYSICS.md), six rows ``x y z rx ry rz`` in frame a's axes, or the orientation alone
  (``rx ry rz``): g = S log6(t_M_a) [m, rad]. (A subset of the translation rows is a point
  closure; other subsets are not holonomic in these coordinates and are refused.)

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

from .errors import ReconfsimError

LOCAL = pin.ReferenceFrame.LOCAL
WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
KINDS = ("point", "weld")
POINT_DIRECTIONS = ("x", "y", "z")
WELD_DIRECTIONS = ("x", "y", "z", "rx", "ry", "rz")
WELD_SUBSETS = (WELD_DIRECTIONS, ("rx", "ry", "rz"))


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
    if c.kind == "weld" and set(c.directions) not in [set(s) for s in WELD_SUBSETS]:
        raise ReconfsimError.at(source, f"{key}.directions", "a weld holds all six directions "
                                "or the three rotations rx, ry, rz; a subset of x, y, z is a "
                                f"point closure; got {list(c.directions)}")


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
        self.rows: list[np.ndarray] = []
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
            self.rows.append(rows)
            self.slices.append(slice(m, m + len(rows)))
            m += len(rows)
        self.m = m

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
                g[self.slices[k]] = self._point_offset(data, k)[self.rows[k]]
            else:
                g[self.slices[k]] = pin.log6(self._relative_pose(data, k)).vector[self.rows[k]]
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

    def residual_jacobian(self, data: pin.Data, out: np.ndarray) -> np.ndarray:
        """dg/dq (m x nv), exact off the manifold: S Jlog6(t_M_a) J_rel for welds."""
        for k, c in enumerate(self.closures):
            if c.kind == "point":
                out[self.slices[k]] = self._point_jacobian(data, k)[self.rows[k]]
            else:
                J, tMa = self._weld_jacobian(data, k)
                out[self.slices[k]] = (pin.Jlog6(tMa) @ J)[self.rows[k]]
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
            rows, sl, t = self.rows[k], self.slices[k], self.targets[k]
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

    def labels(self) -> list[str]:
        """One label per row, e.g. ``"loop1.x"``."""
        out = []
        for i, c in enumerate(self.closures):
            axes = POINT_DIRECTIONS if c.kind == "point" else WELD_DIRECTIONS
            out += [f"{c.name or 'closure' + str(i)}.{axes[j]}" for j in self.rows[i]]
        return out
