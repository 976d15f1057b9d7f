"""Pinocchio's own constrained solvers, used as independent references by the tests and ``bench``.

All calls into Pinocchio's version-specific constraint API live here (it changed between
Pinocchio 3 and 4).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

LOCAL = pin.ReferenceFrame.LOCAL


def kkt_acceleration(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                     tau: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """q'' and the contact wrench from the KKT system, ``pin.forwardDynamics(.., J, gamma)``,
    for a 6-D weld of ``frame`` (J = J_local, gamma = the frame's bias acceleration)."""
    pin.computeAllTerms(model, data, q, v)
    J = pin.getFrameJacobian(model, data, frame, LOCAL)
    gamma = pin.getFrameAcceleration(model, data, frame, LOCAL).vector
    qdd = pin.forwardDynamics(model, data, tau, J, gamma, 0.0)
    return qdd.copy(), data.lambda_c.copy()


class ProximalWeld:
    """``pin.constraintDynamics`` with a 6-D ``RigidConstraintModel`` welding a frame to oM_dock.

    Args:
        model: the robot model.
        frame: the welded frame id; oM_dock: its fixed pose in the world.
        baumgarte: None (the constraint's acceleration is zero: drift is left to the caller), or
            (Kp [1/s^2], Kd [1/s]) of Baumgarte's stabilization: the constraint's acceleration is
            asked to be -Kd Phi' - Kp Phi (Pinocchio's corrector), for integrating without a
            projection.
    """

    def __init__(self, model: pin.Model, frame: int, oM_dock: pin.SE3,
                 baumgarte: tuple[float, float] | None = None):
        f = model.frames[frame]
        self.model, self.data = model, model.createData()
        constraint = pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, f.parentJoint,
                                              f.placement, 0, oM_dock, LOCAL)
        if baumgarte is not None:
            constraint.setBaumgarteCorrectorParameters(
                pin.BaumgarteCorrectorParameters(*map(float, baumgarte)))
        self.models = pin.StdVec_RigidConstraintModel()
        self.models.append(constraint)
        self.datas = pin.StdVec_RigidConstraintData()
        self.datas.append(constraint.createData())
        pin.initConstraintDynamics(model, self.data, self.models, self.datas)
        # mu = 0 (no proximal damping), one iteration: the plain constrained solve
        self.settings = pin.ProximalSettings(1e-14, 0.0, 1)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.constraintDynamics(self.model, self.data, q, v, tau, self.models, self.datas,
                                      self.settings).copy()


class ProximalClosures:
    """``pin.constraintDynamics`` with one ``RigidConstraintModel`` per closure of a
    :class:`reconfsim.chain.closures.ClosureSet`: a 6-D weld as ``CONTACT_6D`` (LOCAL), a 3-D point
    closure as ``CONTACT_3D`` (LOCAL_WORLD_ALIGNED), to the world (joint 0 at the fixed pose) or
    between two joints.

    Args:
        model: the model the closures are bound to (with any frames they added).
        closures: the closure set; 2-D point closures have no Pinocchio counterpart.
        mu: proximal damping; 0 with one iteration is the plain constrained solve. With redundant
            closures take mu > 0 and more iterations (the proximal iteration converges to the
            least-squares multipliers).
    """

    def __init__(self, model: pin.Model, closures, mu: float = 0.0, iterations: int = 1):
        self.model, self.data = model, model.createData()
        self.models = pin.StdVec_RigidConstraintModel()
        self.datas = pin.StdVec_RigidConstraintData()
        for k, c in enumerate(closures.closures):
            full = len(closures.closure_rows[k]) == (6 if c.kind == "weld" else 3)
            if not full:
                raise ValueError(f"closure {c.name or k}: only full 3-D points and 6-D welds "
                                 "have a Pinocchio counterpart")
            fa = model.frames[closures.frames[k]]
            t = closures.targets[k]
            if t is None:
                joint2, placement2 = 0, closures.oM_fixed[k]
            else:
                ft = model.frames[t]
                joint2, placement2 = ft.parentJoint, ft.placement
            kind, frame = ((pin.ContactType.CONTACT_6D, LOCAL) if c.kind == "weld" else
                           (pin.ContactType.CONTACT_3D, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
            cm = pin.RigidConstraintModel(kind, model, fa.parentJoint, fa.placement, joint2,
                                          placement2, frame)
            self.models.append(cm)
            self.datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.models, self.datas)
        self.settings = pin.ProximalSettings(1e-14, mu, iterations)

    def acceleration(self, q: np.ndarray, v: np.ndarray,
                     tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q'', the stacked multipliers ``data.lambda_c``)."""
        qdd = pin.constraintDynamics(self.model, self.data, q, v, tau, self.models, self.datas,
                                     self.settings)
        return qdd.copy(), self.data.lambda_c.copy()


def kkt_with(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
             A: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q'' and the multipliers of the KKT system ``pin.forwardDynamics(.., A, gamma)`` for any
    full-row-rank constraint Jacobian A (m x nv) and bias A' q' (m,)."""
    pin.computeAllTerms(model, data, q, v)
    qdd = pin.forwardDynamics(model, data, tau, A, gamma, 0.0)
    return qdd.copy(), data.lambda_c.copy()
