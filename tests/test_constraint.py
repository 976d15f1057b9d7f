"""Phi, A, the projector and drift compensation, Eqs. (5)-(8), (15)-(19)."""

import itertools

import numpy as np
import pinocchio as pin
import pytest
from conftest import LOWER_PAIRS, consistent_states

import reconfsim as rs
from reconfsim.arm.dock import check_counts, direction_rows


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


ALL_SETS = [tuple(rs.DIRECTIONS[i] for i in c) for n in range(1, 7)
            for c in itertools.combinations(range(6), n)]


def _on_manifold(model, frame, dockM_o, rows, q, iterations=30):
    """q moved onto {S log6(dMee) = 0} by Gauss-Newton with Jlog6, written independently of
    DockConstraint (which refuses the sets that are not lower pairs)."""
    data = model.createData()
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
        dMee = dockM_o * data.oMf[frame]
        err = pin.log6(dMee).vector[rows]
        if np.linalg.norm(err) < 1e-13:
            return q
        q = q - np.linalg.pinv((pin.Jlog6(dMee) @ J)[rows]) @ err
    raise AssertionError("did not converge")


def test_lower_pairs_are_the_sets_where_S_J_local_is_the_exact_tangent(constraint, q0):
    """For every one of the 63 direction sets: null(S J_local) equals the tangent space of
    {S log6 = 0} (the row space of S Jlog6 J) at random points of that manifold exactly for the
    21 lower pairs; the others are refused at load with the list of what is allowed."""
    assert len(LOWER_PAIRS) == 21
    model, frame = constraint.model, constraint.frame
    rng = np.random.default_rng(8)
    data = model.createData()
    for directions in ALL_SETS:
        rows = np.array([rs.DIRECTIONS.index(d) for d in directions])
        worst = 0.0
        for _ in range(3):
            q = _on_manifold(model, frame, constraint.dockM_o, rows,
                             q0 + 0.3 * rng.normal(size=model.nv))
            pin.framesForwardKinematics(model, data, q)
            J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
            dMee = constraint.dockM_o * data.oMf[frame]
            A, dPhi = J[rows], (pin.Jlog6(dMee) @ J)[rows]
            # same row space: dPhi has nothing outside the row space of A
            worst = max(worst, np.abs(dPhi @ (np.eye(model.nv) - np.linalg.pinv(A) @ A)).max())
        exact = worst < 1e-10  # round-off of log6 and its Jacobian ~1e-14; refused sets: O(0.1)
        assert exact == (directions in LOWER_PAIRS), (directions, worst)
        if exact:
            assert [rs.DIRECTIONS[i] for i in direction_rows(directions)] == list(directions)
        else:
            assert worst > 1e-3
            with pytest.raises(rs.ReconfsimError, match="not a lower pair.*allowed: rx ry rz"):
                direction_rows(directions)


def test_direction_names_and_eq3_are_checked():
    assert list(direction_rows(["rz", "x", "ry"])) == [0, 4, 5]
    with pytest.raises(rs.ReconfsimError, match="unknown direction"):
        direction_rows(["x", "yaw"])
    with pytest.raises(rs.ReconfsimError, match="Eq. \\(3\\)"):
        check_counts(6, 4, 3)  # m = 4 > r = 3: under-actuated
    check_counts(6, 4, 4)
