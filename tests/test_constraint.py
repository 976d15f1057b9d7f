"""Phi, A, the projector and drift compensation, Eqs. (5)-(8), (15)-(19)."""

import numpy as np
import pinocchio as pin
import pytest

import reconfsim as rs
from reconfsim.constraint import check_counts, direction_rows
from conftest import consistent_states


def test_phi_vanishes_at_docking(constraint, q0):
    assert np.linalg.norm(constraint.residual(q0)) < 1e-14


def test_A_matches_finite_differences_of_phi_on_the_manifold(constraint, q0):
    model = constraint.model
    h = 1e-6
    for q, _, _ in consistent_states(constraint, q0, 10, seed=1):
        A = constraint.velocity_jacobian(q)
        A_fd = np.column_stack([
            (constraint.residual(pin.integrate(model, q, h * e))
             - constraint.residual(pin.integrate(model, q, -h * e))) / (2 * h)
            for e in np.eye(model.nv)])
        # central differences: O(h^2) truncation ~1e-12, round-off ~1e-16 / h = 1e-10
        assert np.abs(A - A_fd).max() < 1e-8


def test_residual_jacobian_is_exact_off_the_manifold(constraint, q0):
    model = constraint.model
    q = q0 + 0.2
    h = 1e-6
    A_fd = np.column_stack([(constraint.residual(q + h * e) - constraint.residual(q - h * e))
                            / (2 * h) for e in np.eye(model.nv)])
    assert np.abs(constraint.residual_jacobian(q) - A_fd).max() < 1e-8
    # ... while the LOCAL Jacobian alone is not (that is why Gauss-Newton uses Jlog6 J)
    assert np.abs(constraint.velocity_jacobian(q) - A_fd).max() > 1e-3


def test_projector_is_symmetric_idempotent_and_annihilates_A(constraint, q0):
    for q, _, _ in consistent_states(constraint, q0, 20, seed=2):
        A = constraint.velocity_jacobian(q)
        P = rs.projector(A)
        assert np.abs(P - P.T).max() < 1e-13
        assert np.abs(P @ P - P).max() < 1e-13
        assert np.abs(A @ P).max() < 1e-13
        # rank n + 2m - r = 6 + 4 - 6
        assert np.linalg.matrix_rank(P, tol=1e-9) == 4


def test_projection_reaches_the_manifold_and_null_space(constraint, q0):
    rng = np.random.default_rng(3)
    q, v, iterations = constraint.project(q0 + 0.05 * rng.normal(size=10), rng.normal(size=10))
    assert np.linalg.norm(constraint.residual(q)) < 1e-12
    assert np.abs(constraint.velocity_jacobian(q) @ v).max() < 1e-13
    assert 1 <= iterations <= 6  # Gauss-Newton converges quadratically from 5 cm


@pytest.mark.parametrize("directions", [["x", "y", "z"], ["x", "y", "z", "rx", "ry"],
                                        ["x", "y", "rx", "ry", "rz"]])
def test_direction_subsets_are_holonomic(arm, q0, directions):
    """For a joint-like subset, null(S J_local) is the tangent space of {S log6 = 0}."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q0)
    c = rs.DockConstraint(arm, data.oMf[arm.ee_frame], directions)
    for q, v, _ in consistent_states(c, q0, 5, seed=4):
        A, dPhi = c.velocity_jacobian(q), c.residual_jacobian(q)
        assert A.shape == (len(directions), 10)
        # same row space: projecting one on the other's null space leaves nothing
        assert np.abs(dPhi @ rs.projector(A)).max() < 1e-10


def test_direction_names_and_eq3_are_checked():
    assert list(direction_rows(["rz", "x"])) == [0, 5]
    with pytest.raises(rs.ReconfsimError, match="unknown direction"):
        direction_rows(["x", "yaw"])
    with pytest.raises(rs.ReconfsimError, match="Eq. \\(3\\)"):
        check_counts(6, 2, 3)  # 2m = 4 > r = 3: under-actuated
    check_counts(6, 2, 4)
