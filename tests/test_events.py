"""Capture and locking as plastic impacts (PHYSICS.md section 6), checked against momentum
balance, Kelvin's theorem and Pinocchio's own impulse solver (``pin.impulseDynamics``)."""

import numpy as np
import pinocchio as pin
import pytest

import reconfsim as rs
from reconfsim.arm import events, motion


def docked(urdf, unlocked, directions, theta=None):
    """An arm with the given cylinders unlocked, docked where its EE is at the canonical start."""
    arm = rs.load_arm(urdf=urdf, unlocked=unlocked)
    theta = rs.canonical_theta0() if theta is None else theta
    q = arm.q_from(theta, [1.0, 0.0, 1.0, 0.0][:len(arm.passive)] if len(arm.passive) == 4
                   else [1.0, 0.0][:len(arm.passive)])
    c = rs.DockConstraint(arm, motion.ee_pose(arm, q), directions)
    return arm, c, q


def check_plastic(arm, J, q, v_minus, v_plus, Lam, lost):
    """The laws of a plastic impact, each independent of the code's formula."""
    M = events.mass_matrix(arm.model, q)
    dv = v_plus - v_minus
    scale = np.abs(M @ v_minus).max()
    # momentum balance: the only impulse on the arm is -J^T Lambda (round-off of two solves)
    assert np.allclose(M @ dv, -J.T @ Lam, atol=1e-12 * scale)
    # plastic: the constrained rows stop
    assert np.abs(J @ v_plus).max() < 1e-12 * np.abs(J @ v_minus).max()
    # Kelvin: the energy lost equals the kinetic energy of the velocity jump
    assert lost == pytest.approx(0.5 * dv @ M @ dv, rel=1e-10)
    assert lost > 0
    # Pinocchio's own solver of the same impact (restitution 0)
    data = arm.model.createData()
    v_pin = pin.impulseDynamics(arm.model, data, q, v_minus, J, 0.0, 0.0)
    assert np.allclose(v_plus, v_pin, atol=1e-10 * np.abs(v_minus).max())
    assert np.allclose(Lam, -data.impulse_c, atol=1e-9 * np.abs(Lam).max())


def test_capture_of_an_unlocked_arm_moving_at_the_dock(arm):
    """10 DOF, r = 6: the capture leaves a 4-dimensional motion (v+ != 0)."""
    arm, c, q = docked(arm.urdf, ("cyl1", "cyl2"), rs.DIRECTIONS)
    v = np.random.default_rng(1).normal(scale=0.05, size=arm.model.nv)
    envelope = events.Envelope(speed=1.0, angular_speed=1.0)
    q_plus, v_plus, ev = events.capture(arm, c, q, v, envelope, 1.0, 3, "t.toml: phase[3] (dock)")
    A = c.velocity_jacobian(q)
    Lam = np.array(list(ev.impulse["port"].values()))
    check_plastic(arm, A, q, v, v_plus, Lam, ev.energy_lost)
    assert np.linalg.norm(v_plus) > 0.1 * np.linalg.norm(v)  # the passive motion survives
    assert np.array_equal(q_plus, q)  # already aligned: nothing to close
    assert ev.misalignment["position_m"] < 1e-12


def test_capture_of_the_locked_arm_stops_it(arm):
    """n = r = 6 with both cylinders locked: v+ = 0 and all the kinetic energy is lost."""
    arm6, c, q = docked(arm.urdf, (), rs.DIRECTIONS)
    v = np.random.default_rng(2).normal(scale=0.02, size=6)
    q_plus, v_plus, ev = events.capture(arm6, c, q, v, events.Envelope(speed=1, angular_speed=1),
                                        0.0, 1, "t")
    K = 0.5 * v @ events.mass_matrix(arm6.model, q) @ v
    assert np.abs(v_plus).max() < 1e-14
    assert ev.energy_lost == pytest.approx(K, rel=1e-12)
    check_plastic(arm6, c.velocity_jacobian(q), q, v, v_plus,
                  np.array(list(ev.impulse["port"].values())), ev.energy_lost)


def test_arriving_at_rest_costs_nothing(arm):
    arm6, c, q = docked(arm.urdf, (), rs.DIRECTIONS)
    _, v_plus, ev = events.capture(arm6, c, q, np.zeros(6), events.Envelope(), 0.0, 1, "t")
    assert ev.energy_lost == 0.0 and not np.any(v_plus)
    assert max(abs(x) for x in ev.impulse["port"].values()) == 0.0
    arm10, c10, q10 = docked(arm.urdf, ("cyl1", "cyl2"), rs.DIRECTIONS)
    v_lock, ev = events.lock(arm10, c10, q10, np.zeros(10), 0.0, 2)
    assert ev.energy_lost == 0.0 and not np.any(v_lock)


def test_lock_impact_on_a_partly_constrained_arm(arm):
    """cyl1 unlocked (8 DOF), the dock holding position only (r = 3): locking cyl1 leaves a
    3-dimensional motion; the lock impulses are the last rows."""
    arm8, c, q = docked(arm.urdf, ("cyl1",), ("x", "y", "z"))
    rng = np.random.default_rng(3)
    v = rng.normal(scale=0.05, size=arm8.model.nv)
    v, _, _ = c.project(q, v)  # a consistent docked state: v in null(A)
    v_plus, ev = events.lock(arm8, c, q, v, 5.0, 4)
    S = np.zeros((2, arm8.model.nv))
    S[[0, 1], arm8.passive] = 1.0
    J = np.vstack((c.velocity_jacobian(q), S))
    Lam = np.array(list(ev.impulse["port"].values()) + list(ev.impulse["locks"].values()))
    check_plastic(arm8, J, q, v, v_plus, Lam, ev.energy_lost)
    assert list(ev.impulse["locks"]) == ["L1", "alpha1"]
    assert np.all(v_plus[arm8.passive] == 0.0) and np.linalg.norm(v_plus) > 0.01


def test_capture_closes_the_misalignment_and_reports_it(arm):
    arm6, c, q = docked(arm.urdf, (), rs.DIRECTIONS)
    q_off = q + np.array([0.0, 0.002, 0.0, 0.0, 0.0, 0.001])  # th2 by 2 mrad: ~4 mm at the EE
    dM = c.dockM_o * motion.ee_pose(arm6, q_off)
    q_plus, _, ev = events.capture(arm6, c, q_off, np.zeros(6), events.Envelope(), 0.0, 1, "t")
    assert np.linalg.norm(c.residual(q_plus)) < 1e-12
    assert ev.misalignment["position_m"] == pytest.approx(np.linalg.norm(dM.translation))
    assert ev.misalignment["angle_rad"] == pytest.approx(np.linalg.norm(pin.log3(dM.rotation)))
    assert 1e-3 < ev.misalignment["position_m"] < 1e-2


@pytest.mark.parametrize("offset, speed, what", [
    (0.012, 0.0, "position error"), (0.0, 0.06, "EE speed")])
def test_a_capture_outside_the_envelope_names_the_phase_and_the_miss(arm, offset, speed, what):
    arm6, c, q = docked(arm.urdf, (), rs.DIRECTIONS)
    q_off = q.copy()
    q_off[1] += offset / 1.5  # th2: the EE is ~1.5 m away
    v = np.zeros(6)
    v[0] = speed / 1.6  # th1: the EE is ~1.6 m from its axis
    with pytest.raises(rs.ReconfsimError) as err:
        events.capture(arm6, c, q_off, v, events.Envelope(position=0.01, speed=0.05), 12.5, 1,
                       "m.toml: phase[1] (dock)")
    msg = str(err.value)
    assert msg.startswith("m.toml: phase[1] (dock): capture missed at t = 12.5 s: " + what)
    assert "\n" not in msg
    # by how much, computed here: the EE's distance to the port, or |w x r| about th1's axis
    if offset:
        miss = np.linalg.norm(motion.ee_pose(arm6, q_off).translation
                              - c.oM_dock.translation) - 0.01
    else:
        miss = v[0] * np.hypot(1.6, 0.2) - 0.05
    by = float(msg.split(" by ")[1].split()[0])
    assert miss > 0
    assert by == pytest.approx(miss, rel=1e-3)  # printed to 4 digits


def test_a_capture_just_inside_the_envelope_latches(arm):
    arm6, c, q = docked(arm.urdf, (), rs.DIRECTIONS)
    v = np.zeros(6)
    v[0] = 0.04 / np.hypot(1.6, 0.2)  # EE at 0.04 m/s, the envelope allows 0.05
    _, v_plus, ev = events.capture(arm6, c, q, v, events.Envelope(speed=0.05), 0.0, 1, "t")
    assert ev.extra["approach_speed_m_s"] == pytest.approx(0.04, rel=1e-9)
    assert np.abs(v_plus).max() < 1e-14
