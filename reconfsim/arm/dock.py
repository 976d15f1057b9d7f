"""The arm's docking constraint: the dock is the first closure of the arm's closure set, a weld
of the EE to the dock pose, Phi = S log6(oM_dock^-1 oM_ee) (Eq. 5 with the SE(3) log) and
A = S J_ee (Eq. 8) in the EE (LOCAL) frame; Eq. (3)'s counts; the singular values of A's blocks.

Frames: B = universe, EE = frame ``ee``, D = the dock pose (the EE pose at docking). Spatial
vectors are [linear; angular]. ``directions`` selects r rows of the 6-vector
``log6(dMee)`` = (x, y, z, rx, ry, rz); the selection is what the dock holds.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin
from numba import njit

from ..chain.closures import (  # noqa: F401
    ALLOWED_SETS,
    PROJECTION_MAX_ITER,
    PROJECTION_TOL,
    Closure,
    ClosureSet,
    is_lower_pair,
)
from ..chain.projection import projector  # noqa: F401  (part of the package's API)
from ..core.errors import ReconfsimError
from .model import Arm

DIRECTIONS = ("x", "y", "z", "rx", "ry", "rz")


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


def check_counts(n_active: int, m_passive: int, r: int, source: str = "scenario",
                 key: str = "dock.directions") -> None:
    """Eq. (3) for any arm, with r the closures' stacked rows: m <= r <= n_a, m the unlocked
    passive joints (the paper's 2 per cylinder), n_a the motors (one weld has r <= 6), so the
    passive coordinates are observable and drivable and the chain not over-constrained."""
    if not m_passive <= r <= n_active:
        raise ReconfsimError.at(source, key, f"Eq. (3) needs m <= r <= n_a; got m = "
                                f"{m_passive} unlocked passive joints, r = {r} constrained rows "
                                f"(the dock's and the closures'), n_a = {n_active} motors")


class DockConstraint(ClosureSet):
    """The arm's closures: the dock first, Phi(q) = S log6(oM_dock^-1 oM_ee), a weld of the EE to
    the fixed pose D (Eq. 5 with the SE(3) log, corrected, see PHYSICS.md); then any further
    closures (:mod:`reconfsim.chain.closures`), stacked by rows. It is a :class:`ClosureSet` like a
    mechanism's, with no path of its own.

    Args:
        arm: the loaded arm.
        oM_dock: the dock pose D in B.
        directions: constrained EE directions (subset of :data:`DIRECTIONS`, a lower pair).
        extra: further closures on the arm's model (frame names), after the dock's rows.
        source: the file named in errors.

    Attributes:
        frame: the EE frame id; rows: the dock's rows into the LOCAL 6-vector
            (x, y, z, rx, ry, rz), the first of the stacked rows; r: every stacked row (the
            dock's and the other closures').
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
        self.rows = rows
        self.r = self.m


def singular_values(A: np.ndarray, arm: Arm) -> tuple[float, float]:
    """(sigma_min(A_theta), sigma_min(A_psi)): the smallest singular values of the active and
    passive column blocks of A; near zero is a singularity of the closed chain."""
    if not len(arm.passive):
        return float(sigma_min(A, arm.active)), math.inf
    return float(sigma_min(A, arm.active)), float(sigma_min(A, arm.passive))


@njit(cache=True)
def sigma_min(A, columns):
    """The smallest singular value of A[:, columns] (LAPACK gesdd through numba)."""
    return np.linalg.svd(np.ascontiguousarray(A[:, columns]))[1].min()
