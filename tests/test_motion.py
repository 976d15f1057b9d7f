"""Motion-control mode: IK on the controller's model, the quintic path, computed torque."""

import numpy as np
import pinocchio as pin
import pytest

import reconfsim as rs
from reconfsim.arm import motion
from reconfsim.arm.setpoint import QuinticPath

STOWED = motion.psi_dict([1.0, 0.0, 1.0, 0.0])
UNFOLDED = motion.psi_dict([1.9, 0.0, 1.9, 0.0])
SEED = np.array([0.0, -0.7, 1.4, -0.7, 0.0, 0.0])


@pytest.fixture(scope="module")
def urdf(arm):
    return arm.urdf


def far_goal(arm6):
    """A point 3 m in front of the shoulder (th2), orientation free."""
    return pin.SE3(np.eye(3), motion.shoulder_position(arm6) + np.array([3.0, 0.0, 0.0]))


def test_ik_stowed_arm_cannot_reach_3_m_the_unfolded_one_can(urdf):
    stowed = motion.locked_arm(urdf, STOWED, (0, 0, 0))
    unfolded = motion.locked_arm(urdf, UNFOLDED, (0, 0, 0))
    goal = far_goal(stowed)
    with pytest.raises(rs.ReconfsimError) as err:
        motion.solve_ik(stowed, goal, SEED, orientation=False, source="t.toml", key="phase[0]")
    msg = str(err.value)
    assert msg.startswith("t.toml: phase[0]: unreachable") and "\n" not in msg
    # PHYSICS.md section 6: the stowed reach is about 2.25 m, so the gap is about 0.75 m
    gap = float(msg.split(" m from the reachable set")[0].split()[-1])
    assert 0.7 <= gap <= 0.85
    q = motion.solve_ik(unfolded, goal, SEED, orientation=False)
    # checked by forward kinematics on a freshly built model, not by the solver's residual
    fresh = rs.load_arm(urdf=urdf, unlocked=(), locked_psi=UNFOLDED)
    assert np.linalg.norm(motion.ee_pose(fresh, q).translation - goal.translation) < 1e-9


def test_ik_with_orientation_matches_the_goal_pose(urdf):
    unfolded = motion.locked_arm(urdf, UNFOLDED, (0, 0, 0))
    goal = pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([2.5, 0.4, 1.0]))
    q = motion.solve_ik(unfolded, goal, SEED)
    err = pin.log6(goal.inverse() * motion.ee_pose(unfolded, q)).vector
    assert np.linalg.norm(err) < 1e-9  # IK_TOL = 1e-10 on the same quantity


def test_quintic_path_ends_at_rest():
    q0, q1 = np.zeros(2), np.array([1.0, -2.0])
    p = QuinticPath.between(q0, q1, 4.0)
    for t in (0.0, 4.0):
        qd, vd, ad = p.state(t)
        assert np.allclose(vd, 0.0, atol=1e-15) and np.allclose(ad, 0.0, atol=1e-15)
    assert np.allclose(p.state(4.0)[0], q1) and np.allclose(p.state(2.0)[0], 0.5 * q1)  # symmetric
    # rate and acceleration are the derivatives of the position (central differences, O(h^2))
    h = 1e-5
    for t in (0.7, 1.9, 3.3):
        assert np.allclose((p.state(t + h)[0] - p.state(t - h)[0]) / (2 * h), p.state(t)[1], atol=1e-8)
        assert np.allclose((p.state(t + h)[1] - p.state(t - h)[1]) / (2 * h), p.state(t)[2], atol=1e-8)


def test_computed_torque_with_a_perfect_model_tracks_to_round_off(urdf):
    arm6 = motion.locked_arm(urdf, UNFOLDED, (0.0, 0.0, -1.0))  # some gravity: h must be right
    q1 = motion.solve_ik(arm6, far_goal(arm6), SEED, orientation=False)
    path = QuinticPath.between(SEED, q1, 5.0)
    run = motion.simulate_motion(arm6.model, motion.ComputedTorque(arm6.model, path, 100.0, 20.0),
                                 SEED, np.zeros(6), 6.0, 0.005)
    err = np.array([run.q[i] - path.state(t)[0] for i, t in enumerate(run.t)])
    # the error dynamics e'' + Kd e' + Kp e = 0 start at e = 0: only RK4's O(h^4) truncation on a
    # degree-5 path remains, ~1e-11 rad at 5 ms; a missing term in tau gives >= 1e-4 rad
    assert np.abs(err).max() < 1e-9
    # the torque is what the plant needs: tau = M q''_d + h along the path (RNEA on a fresh model)
    fresh = rs.load_arm(urdf=urdf, unlocked=(), locked_psi=UNFOLDED, gravity=(0.0, 0.0, -1.0))
    data = fresh.model.createData()
    i = len(run.t) // 3
    qd, vd, ad = path.state(run.t[i])
    M = pin.crba(fresh.model, data, qd)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(fresh.model, data, qd, vd)
    assert np.allclose(run.tau[i], M @ ad + h, atol=1e-7)


def test_a_model_built_at_a_wrong_psi_hat_gives_the_predicted_ee_error(urdf):
    """The controller believes L1 is 1 cm longer than it is. With G = 0 the loop comes to rest
    at q = q_d (tau = 0 there only if K_p (q_d - q) = 0), so the EE misses the goal by what the
    kinematics at the true psi put there: -J_psi (psi_hat - psi), exact for a prismatic L1 (it
    translates the distal chain rigidly along link 1)."""
    true_psi = UNFOLDED
    believed = dict(UNFOLDED, L1=UNFOLDED["L1"] + 0.01)
    plant = motion.locked_arm(urdf, true_psi, (0, 0, 0))
    ctrl = motion.locked_arm(urdf, believed, (0, 0, 0))
    goal = far_goal(ctrl)
    q1 = motion.solve_ik(ctrl, goal, SEED, orientation=False)
    run = motion.simulate_motion(plant.model, motion.ComputedTorque(
        ctrl.model, QuinticPath.between(SEED, q1, 5.0), 100.0, 20.0), SEED, np.zeros(6), 8.0, 0.005)
    p_end = motion.ee_pose(plant, run.q[-1]).translation
    miss = p_end - goal.translation
    # first order: the full model's EE Jacobian column of cyl1_length (LOCAL_WORLD_ALIGNED)
    full = rs.load_arm(urdf=urdf)
    q_full = full.q_from(q1, [true_psi[n] for n in full.passive_names])
    J = pin.computeFrameJacobian(full.model, full.model.createData(), q_full, full.ee_frame,
                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    predicted = -J[:3, full.passive[0]] * 0.01
    # residual PD transient 3 s after the path: (1 + 10 t) e^-10t ~ 1e-12 of the last error
    assert np.linalg.norm(miss) == pytest.approx(0.01, abs=1e-9)
    assert np.linalg.norm(miss - predicted) < 1e-9
    assert np.allclose(run.q[-1], q1, atol=1e-8)
