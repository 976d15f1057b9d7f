"""Eq. (9) against Pinocchio's KKT and proximal constrained solvers, on the canonical arm and on
the Panda from example-robot-data."""

from importlib.metadata import distribution

import numpy as np
import pinocchio as pin
import pytest
from conftest import consistent_states

import reconfsim as rs
from reconfsim.chain.oracles import ProximalWeld, kkt_acceleration

# Agreement of two exact solvers in double precision: cond(KKT) ~1e3 times eps, on |q''| ~ 10.
TOL = 1e-9


def test_closed_chain_matches_kkt_and_constraint_dynamics(constraint, q0):
    dyn = rs.ClosedChainDynamics(constraint)
    model = constraint.model
    kkt_data = model.createData()
    prox = ProximalWeld(model, constraint.frame, constraint.oM_dock)
    worst = 0.0
    for q, v, tau in consistent_states(constraint, q0, 120, seed=10):
        qdd, lam = dyn.evaluate(q, v, tau)
        qdd_kkt, lam_kkt = kkt_acceleration(model, kkt_data, q, v, tau, constraint.frame)
        qdd_prox = prox.acceleration(q, v, tau)
        worst = max(worst, np.abs(qdd - qdd_kkt).max(), np.abs(qdd - qdd_prox).max())
        assert np.abs(lam - lam_kkt).max() < 1e-8  # same wrench, same sign convention
    assert worst < TOL


def test_acceleration_keeps_the_constraint(constraint, q0):
    """A q'' + A' q' = 0: the acceleration-level constraint holds for Eq. (9)'s q''."""
    dyn = rs.ClosedChainDynamics(constraint)
    data = constraint.model.createData()
    for q, v, tau in consistent_states(constraint, q0, 10, seed=11):
        qdd = dyn.acceleration(q, v, tau)
        pin.computeAllTerms(constraint.model, data, q, v)
        J = pin.getFrameJacobian(constraint.model, data, constraint.frame, pin.LOCAL)
        gamma = pin.getFrameAcceleration(constraint.model, data, constraint.frame,
                                         pin.LOCAL).vector
        assert np.abs(J @ qdd + gamma).max() < 1e-10


@pytest.fixture(scope="module")
def panda():
    """The Panda with its fingers locked and the hand welded where it is at a random pose."""
    dist = distribution("example-robot-data")
    urdf = next(f for f in dist.files if str(f).endswith("panda_description/urdf/panda.urdf"))
    full = pin.buildModelFromUrdf(str(dist.locate_file(urdf)))
    fingers = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model = pin.buildReducedModel(full, fingers, pin.neutral(full))
    return model


def test_panda_welded_matches_kkt_and_constraint_dynamics(panda):
    """A robot nobody here wrote: 7 DOF welded in 6-D leaves one self-motion DOF."""
    model = panda
    frame = model.getFrameId("panda_hand")
    rng = np.random.default_rng(13)
    q_dock = pin.neutral(model) + 0.3 * rng.normal(size=model.nq)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q_dock)
    oM_dock = data.oMf[frame].copy()
    # the DockConstraint needs only model, frame and pose: build it on a stand-in Arm
    arm = rs.Arm(urdf="", model=model, visual_model=pin.GeometryModel(),
                 collision_model=pin.GeometryModel(), unlocked=(), ee_frame=frame,
                 active=np.arange(model.nv), passive=np.zeros(0, dtype=np.intp))
    constraint = rs.DockConstraint(arm, oM_dock)
    dyn = rs.ClosedChainDynamics(constraint)
    prox = ProximalWeld(model, frame, oM_dock)
    kkt_data = model.createData()
    states = consistent_states(constraint, q_dock, 100, seed=14, spread=0.2)
    for q, v, tau in states:
        qdd = dyn.acceleration(q, v, tau)
        assert np.abs(qdd - kkt_acceleration(model, kkt_data, q, v, tau, frame)[0]).max() < TOL
        assert np.abs(qdd - prox.acceleration(q, v, tau)).max() < TOL
    assert np.linalg.matrix_rank(rs.projector(constraint.velocity_jacobian(states[0][0])),
                                 tol=1e-9) == 1
