"""The reconfiguration law when the dock and closures leave the arm a self-motion (r < n): Eq. (12)
drives psi only, so the law adds the joint damping -d N_theta theta' (reconfsim.arm.control).

Checked against what the code does not compute itself: the null space of A_theta by SVD
(scipy.linalg.null_space), the power balance dK/dt = tau . q' with K from Pinocchio's crba, and
the behaviour of the paper's unfold docked through a revolute joint (5 rows).
"""

import json

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import null_space

from reconfsim import cli
from reconfsim.arm.control import PINV_RCOND, reconfiguration_torque
from reconfsim.chain.stepping import IntegratorSettings, simulate
from reconfsim.docked.experiment import prepare
from reconfsim.scenarios.load import load

REVOLUTE_DOCK = 'dock.directions=["x", "y", "z", "rx", "ry"]'  # free about the port's z: r = 5
ACTIVE = np.array([0, 1, 4, 7, 8, 9])
PASSIVE = np.array([3, 2, 6, 5])
DAMPING = 0.3  # [N m s/rad]


def law_torque(A, theta_rate, damping):
    """The law's torque with no PD force (kp = kd = 0, psi_hat = psi_d, no gravity)."""
    k = len(PASSIVE)
    return reconfiguration_torque(A, np.zeros(k), np.zeros(k), theta_rate, np.zeros(k),
                                  np.zeros(k), np.zeros(k), np.zeros(A.shape[1]), ACTIVE, PASSIVE,
                                  PINV_RCOND, damping, np.full(6, np.inf))


def test_the_damping_acts_on_the_null_space_of_a_theta_only():
    rng = np.random.default_rng(7)
    for r in (4, 5):
        for _ in range(10):
            A = rng.standard_normal((r, 10))
            theta_rate = rng.standard_normal(6)
            Z = null_space(A[:, ACTIVE])  # orthonormal basis of the self-motions (6 - r)
            expected = -30.0 * Z @ (Z.T @ theta_rate)
            tau = law_torque(A, theta_rate, 30.0)
            assert np.allclose(tau[ACTIVE], expected, atol=1e-12)
            assert np.all(tau[PASSIVE] == 0.0)
    A = rng.standard_normal((6, 10))  # r = n: no self-motion, the law is Eq. (12) alone
    assert np.array_equal(law_torque(A, np.ones(6), 30.0), law_torque(A, np.ones(6), 0.0))


@pytest.fixture(scope="module")
def damped_self_motion():
    """The canonical docked start with a revolute dock, no PD force (kp = kd = 0) and an initial
    rate along the self-motion (theta' in null(A_theta), psi' = 0) with K0 = 0.1 J; Radau at
    rtol 1e-10 for 3 s. d = 0.3 N m s/rad, a tenth of the default, so the decay (about 6 1/s at
    first) is resolved by the 5 ms samples."""
    exp = prepare(load("unfold", [REVOLUTE_DOCK, "control.kp=0", "control.kd=0",
                                  f"control.self_motion_damping={DAMPING}",
                                  "estimator.initial_error={}", "sim.duration=3"]))
    nq, arm = exp.system.nq, exp.arm
    q0 = exp.x0[:nq]
    A = exp.constraint.velocity_jacobian(q0)
    v0 = np.zeros(arm.model.nv)
    v0[arm.active] = null_space(A[:, arm.active])[:, 0]
    M = pin.crba(arm.model, arm.model.createData(), q0)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle (PHYSICS.md section 4)
    v0 *= np.sqrt(0.2 / (v0 @ M @ v0))
    x0 = exp.x0.copy()
    x0[nq:2 * nq] = v0
    traj = simulate(exp.system, x0, 3.0, IntegratorSettings(method="radau", dt=0.005,
                                                            rtol=1e-10, atol=1e-12))
    assert not traj.partial
    return exp, traj


def test_the_self_motion_loses_exactly_the_power_of_the_damping(damped_self_motion):
    """K(T) - K(0) = integral of tau . q' dt = -d integral |N_theta theta'|^2 dt, with K from
    crba and N_theta from the SVD null space of the frame Jacobian's rows at each sample."""
    exp, traj = damped_self_motion
    arm, nq = exp.arm, exp.system.nq
    model, data = arm.model, arm.model.createData()
    frame = model.getFrameId("ee")
    K, power = [], []
    for x in traj.x:
        q, v = x[:nq], x[nq:2 * nq]
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        K.append(0.5 * v @ M @ v)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        A = pin.getFrameJacobian(model, data, frame, pin.LOCAL)[:5]
        Z = null_space(A[:, arm.active])
        power.append(-DAMPING * np.sum((Z.T @ v[arm.active]) ** 2))
    K, power = np.array(K), np.array(power)
    # the trapezoid over the 5 ms samples errs by 2e-5 J of the 4.4e-2 J lost: Richardson's
    # extrapolation against 10 ms cancels its h^2 term (measured: dK - work = 9.4e-9 J); allowed
    # 1e-7 J, 10 times the h^4 remainder seen, 1e4 times Radau's rtol on K
    fine = np.trapezoid(power, traj.t)
    work = fine + (fine - np.trapezoid(power[::2], traj.t[::2])) / 3
    assert abs((K[-1] - K[0]) - work) <= 1e-7
    assert K[-1] < 0.7 * K[0] and np.all(np.diff(K) <= 1e-12)  # it decays, never gains


def test_a_revolute_dock_unfold_is_damped_and_reaches_its_target(tmp_path):
    """The paper's unfold docked through a revolute joint (r = 5): with the default damping
    (3 N m s/rad) the run is
    the r = 6 one's (final error ~1e-6, peak joint rate 0.41 rad/s, sigma_min(A_theta) 0.53);
    without it (self_motion_damping = 0) the self-motion drifts: th4 and th5 wind past their
    2 pi limits and the peak rate is 1.4 rad/s."""
    out = {}
    for d in (3.0, 0.0):
        folder = tmp_path / f"d{d:g}"
        assert cli.main(["run", "--scenario", "unfold", "--set", REVOLUTE_DOCK, "--set",
                         f"control.self_motion_damping={d}", "--out", str(folder),
                         "--no-plots"]) == 0
        out[d] = json.loads((folder / "summary.json").read_text())
    damped, drifting = out[3.0], out[0.0]
    assert damped["max_abs_final_error"] < 1e-5
    assert damped["peak_active_speed_rad_s"] < 0.6 and not damped["limit_excursions"]
    assert damped["min_sigma_A_theta"] > 0.4
    assert drifting["peak_active_speed_rad_s"] > 1.0 and drifting["limit_excursions"]


@pytest.mark.parametrize("key, value", [("control.self_motion_damping", "-1"),
                                        ("control.self_motion_damping", "nan"),
                                        ("control.self_motion_damping", '"a lot"')])
def test_the_damping_must_be_a_number_in_range(tmp_path, capsys, key, value):
    assert cli.main(["run", "--scenario", "unfold", "--set", f"{key}={value}", "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err and not (tmp_path / "o").exists()
