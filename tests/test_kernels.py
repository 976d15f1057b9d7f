"""The compiled hot path against plain numpy and Pinocchio: the Q-form of the controller
(PHYSICS.md section 1) against pinv(P_aa) P_ap, gravity compensation, saturation, the fused
right-hand side against an independent computation, the small dense algebra."""

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from conftest import consistent_states

import reconfsim as rs
from reconfsim.arm.control import PINV_RCOND, reconfiguration_torque
from reconfsim.chain.oracles import kkt_acceleration
from reconfsim.core import dense
from reconfsim.core.dense import spd_solve_vector

# Both sides are exact formulas in double precision on matrices with cond ~1e2: 1e-10 relative.
REL = 1e-10
NO_LIMIT = np.full(6, np.inf)


def _printed_form(A, psi_hat, psi_rate, psi_d, kp, kd, g, active, passive):
    """Eq. (12) corrected, literally: pinv(P_aa) P_ap u + g_theta, with numpy only."""
    P = np.eye(A.shape[1]) - np.linalg.pinv(A) @ A
    u = -kp * (psi_hat - psi_d) - kd * psi_rate + g[passive]
    tau = np.zeros(A.shape[1])
    tau[active] = (np.linalg.pinv(P[np.ix_(active, active)], rcond=PINV_RCOND)
                   @ P[np.ix_(active, passive)] @ u + g[active])
    return tau


@pytest.mark.parametrize("directions", [rs.DIRECTIONS, ("x", "y", "z", "rx", "ry")])
def test_torque_equals_the_pseudo_inverse_form(arm, q0, directions):
    """r = 6 takes the Q-form, r = 5 the pinv path; both equal pinv(P_aa) P_ap u + g_theta and
    give P [tau_theta; 0] = P G + P [0; u_pd] (without the self-motion damping: tests/
    test_self_motion.py)."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q0)
    c = rs.DockConstraint(arm, data.oMf[arm.ee_frame], directions)
    rng = np.random.default_rng(3)
    k = len(arm.passive)
    for q, _, _ in consistent_states(c, q0, 20, seed=4):
        A = c.velocity_jacobian(q)
        psi_hat, psi_rate, psi_d = (rng.normal(size=k) for _ in range(3))
        kp, kd, g = rng.uniform(1, 10, k), rng.uniform(1, 40, k), rng.normal(size=arm.model.nv)
        args = (psi_hat, psi_rate, psi_d, kp, kd, g, arm.active, arm.passive)
        theta_rate = rng.normal(size=len(arm.active))

        def torque(effort):
            return reconfiguration_torque(A, psi_hat, psi_rate, theta_rate, psi_d, kp, kd, g,
                                          arm.active, arm.passive, PINV_RCOND, 0.0, effort)
        tau = torque(NO_LIMIT)
        ref = _printed_form(A, *args)
        assert np.abs(tau - ref).max() <= REL * np.abs(ref).max()
        assert np.all(tau[arm.passive] == 0.0)
        P = np.eye(arm.model.nv) - np.linalg.pinv(A) @ A
        u_pd = np.zeros(arm.model.nv)
        u_pd[arm.passive] = -kp * (psi_hat - psi_d) - kd * psi_rate
        assert np.abs(P @ tau - P @ (g + u_pd)).max() <= REL * np.abs(ref).max()
        # saturation clips each motor at its limit and leaves the others alone
        effort = 0.5 * np.abs(tau[arm.active]).max() * rng.uniform(0.5, 1.5, 6)
        clipped = torque(effort)
        assert np.array_equal(clipped[arm.active], np.clip(tau[arm.active], -effort, effort))


def _independent_control(exp, x, gravity_model):
    """(tau, psi_hat', Q theta') from numpy and Pinocchio calls the simulator does not use:
    framesForwardKinematics + computeFrameJacobian at q_hat, np.linalg.pinv for Q (13), the
    literal pinv(P_aa) form of (12), G from RNEA at zero velocity and acceleration."""
    system, c, arm = exp.system, exp.constraint, exp.arm
    model, law = gravity_model, system.law
    data = model.createData()
    th, ps = arm.active, arm.passive
    q, v, psi_hat = system.split(x)
    q_hat = q.copy()
    q_hat[ps] = psi_hat
    pin.framesForwardKinematics(model, data, q_hat)
    phi_hat = pin.log6(c.dockM_o * data.oMf[c.frame]).vector
    A_hat = pin.computeFrameJacobian(model, data, q_hat, c.frame, pin.LOCAL)
    kinematic = -np.linalg.pinv(A_hat[:, ps]) @ A_hat[:, th] @ v[th]
    psi_hat_dot = kinematic - A_hat[:, ps].T @ law.K_omega @ phi_hat
    g = pin.rnea(model, data, q_hat, np.zeros(model.nv), np.zeros(model.nv))
    tau = _printed_form(A_hat, psi_hat, kinematic, law.psi_d, law.kp, law.kd, g, th, ps)
    return tau, psi_hat_dot, kinematic, A_hat, g


def _gravity_experiment(overrides=()):
    return rs.prepare(rs.load_scenario("unfold", ["sim.gravity=[0.3, -0.5, -2.0]",
                                                  "control.saturate=false", *overrides]))


def _random_states(exp, n, seed):
    rng = np.random.default_rng(seed)
    system = exp.system
    for q, v, _ in consistent_states(exp.constraint, exp.x0[:system.nq], n, seed=seed):
        psi_hat = q[exp.arm.passive] + 0.05 * rng.normal(size=system.k)
        yield np.concatenate((q, 0.3 * v, psi_hat))


def test_gravity_is_compensated_and_the_pd_acts_on_the_passive_coordinates():
    """P (tau - G) = P [0; u_pd] at random states (Eq. 12 corrected, PHYSICS.md section 1), with
    G(q_hat) from RNEA and u_pd = -Kp (psi_hat - psi_d) - Kd Q theta' from np.linalg.pinv."""
    exp = _gravity_experiment()
    system, arm = exp.system, exp.arm
    law = system.law
    model = arm.model
    for x in _random_states(exp, 10, seed=21):
        tau, _ = system.control(x)
        _, _, kinematic, A_hat, g = _independent_control(exp, x, model)
        assert np.abs(g).max() > 1.0  # gravity matters at these states [N, N m]
        P = np.eye(model.nv) - np.linalg.pinv(A_hat) @ A_hat
        u_pd = np.zeros(model.nv)
        u_pd[arm.passive] = -law.kp * (x[-system.k:] - law.psi_d) - law.kd * kinematic
        scale = np.abs(tau).max()
        assert np.abs(P @ (tau - g) - P @ u_pd).max() <= REL * scale


def test_rhs_matches_an_independent_numpy_and_kkt_computation():
    """ClosedLoop.rhs (two Pinocchio passes, one kernel) against a reference built from other
    parts (see _independent_control) and Pinocchio's KKT solver for q'', under gravity.
    KKT and Eq. (9) agree to ~1e-11 on |q''| ~ 10 (test_dynamics), hence 1e-9."""
    exp = _gravity_experiment()
    system, c, model = exp.system, exp.constraint, exp.arm.model
    data = model.createData()
    for x in _random_states(exp, 10, seed=6):
        q, v, _ = system.split(x)
        tau, psi_hat_dot, _, _, _ = _independent_control(exp, x, model)
        qdd, _ = kkt_acceleration(model, data, q, v, tau, c.frame)
        expected = np.concatenate((v, qdd, psi_hat_dot))
        assert np.abs(system.rhs(x) - expected).max() <= 1e-9 * max(1.0, np.abs(qdd).max())


def test_dense_kernels_match_scipy_and_numpy():
    """The hot path's hand-written algebra (reconfsim.core.dense) against LAPACK through scipy and
    numpy: Cholesky and its solves, Gaussian elimination with pivoting (also for a matrix whose
    first pivot is 0), the products. Exact formulas on cond ~1e2: 1e-10 relative."""
    rng = np.random.default_rng(7)
    for n, k in ((6, 10), (4, 1), (10, 3)):
        B = rng.normal(size=(n, n + 2))
        G = B @ B.T
        R = rng.normal(size=(n, k))
        ref = scipy.linalg.cho_solve(scipy.linalg.cho_factor(G), R)
        L = dense.cholesky(G)
        assert np.abs(L - np.linalg.cholesky(G)).max() <= REL * np.abs(L).max()
        assert np.abs(dense.cholesky_solve(L, R) - ref).max() <= REL * np.abs(ref).max()
        assert np.abs(spd_solve_vector(G, R[:, 0]) - ref[:, 0]).max() <= REL * np.abs(ref).max()
        M = rng.normal(size=(n, n))
        M[0, 0] = 0.0  # pivoting needed
        sol = scipy.linalg.solve(M, R)
        assert np.abs(dense.lu_solve_matrix(M, R) - sol).max() <= REL * np.abs(sol).max()
        assert np.abs(dense.lu_solve(M, R[:, 0]) - sol[:, 0]).max() <= REL * np.abs(sol).max()
        assert np.abs(dense.gram(B) - G).max() <= REL * np.abs(G).max()
        assert np.abs(dense.matmul(B.T, R) - B.T @ R).max() <= REL * np.abs(B.T @ R).max()
        assert np.abs(dense.matvec(B, B[0]) - B @ B[0]).max() <= REL * np.abs(B @ B[0]).max()
        assert np.abs(dense.tmatvec(B, R[:, 0]) - B.T @ R[:, 0]).max() <= REL * np.abs(
            B.T @ R[:, 0]).max()
    with pytest.raises(np.linalg.LinAlgError):
        dense.cholesky(np.diag([1.0, -1.0]))
    with pytest.raises(np.linalg.LinAlgError):
        dense.cholesky(np.full((2, 2), np.nan))
    with pytest.raises(np.linalg.LinAlgError):
        dense.lu_solve(np.array([[1.0, 2.0], [2.0, 4.0]]), np.ones(2))
