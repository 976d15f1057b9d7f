"""A mission's events checked from its saved files (PHYSICS.md section 6): a capture at speed
against the momentum balance of a plastic impact, and the estimator's start at unlock against
Eq. (13) integrated here.

Every reference is computed in the test from trajectory.npz (q, v, psi_hat, the dock pose) on a
model built here from the saved URDF: M from ``pin.crba``, A the EE Jacobian's dock rows in
LOCAL, Phi = log6(oM_dock^-1 oM_ee). The summary's impulse is the only figure of the code's that
is read, and it is what is checked.
"""

import json

import numpy as np
import pinocchio as pin
import pytest

from reconfsim import cli
from reconfsim.output.store import with_psi

LOCAL = pin.ReferenceFrame.LOCAL
DT = 0.005  # [s] the missions' sampling (sim.dt's default)
ACTIVE = ("th1", "th2", "th3", "th4", "th5", "th6")
PSI = ("cyl1_length", "cyl1_twist", "cyl2_length", "cyl2_twist")  # psi order: L1 alpha1 L2 alpha2
ESTIMATOR_GAIN = 10.0  # [1/s] a reconfigure's default estimator_gain: K_omega = 10 I_6

# The approach is too fast for the motors (th2 saturates from 0.2 s to 1.06 s), so the arm lags
# its quintic path and is still closing in on the port when the move ends 0.15 s after it: the
# EE arrives at 2.4 cm/s, 3-6 mm off, inside the (default) envelope. The controller believes L1
# 2 mm and alpha1 5 mrad off; the reconfigure holds psi where it is while the estimator
# converges, and the lock waits for |psi_hat - psi_d| and |psi_hat'| <= 2e-4 for 0.2 s.
FAST_CAPTURE = """
name = "fast-capture"
[initial]
theta = [0.0, -1.3, 1.4, -0.8, 0.0, 0.0]
psi_hat_error = { L1 = 0.002, alpha1 = -0.005 }
[dock]
position = [1.8, 0.2, 1.2]
capture = { position = 0.01, angle = 0.05, speed = 0.05, angular_speed = 0.1 }
[[phase]]
kind = "move"
goal = { dock = true, seed = [0.0, 0.3, -1.5, 1.2, 0.0, 0.0] }
duration = 1.15
settle = 0.15
[[phase]]
kind = "dock"
[[phase]]
kind = "unlock"
[[phase]]
kind = "reconfigure"
target = { L1 = 1.0, alpha1 = 0.0, L2 = 1.0, alpha2 = 0.0 }
duration = 0.2
[[phase]]
kind = "lock"
psi_tolerance = 2e-4
rate_tolerance = 2e-4
dwell = 0.2
timeout = 5.0
[[phase]]
kind = "undock"
"""
PSI_D = np.array([1.0, 0.0, 1.0, 0.0])  # the reconfigure's target, psi order
SETTLE_TOL, DWELL = 2e-4, 0.2  # the lock's tolerances [m, rad; per s] and dwell [s]
BELIEF_ERROR = np.array([0.002, -0.005, 0.0, 0.0])  # psi order, as written above


def run(tmp_path, name, text):
    """Run a mission written to tmp_path; (arrays, summary)."""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    out = tmp_path / name
    assert cli.main(["run", "--scenario", str(path), "--out", str(out), "--no-plots"]) == 0
    with np.load(out / "trajectory.npz") as npz:
        arrays = with_psi({k: npz[k] for k in npz.files})  # psi: q's passive columns
    return arrays, json.loads((out / "summary.json").read_text())


class Kinematics:
    """The full arm (10 joints) built here from a result's URDF, with the indices by joint name."""

    def __init__(self, a: dict):
        self.model = pin.buildModelFromXML(str(a["model_urdf"]))
        self.data = self.model.createData()
        names = list(self.model.names[1:])
        assert names == [str(n) for n in a["joint_names"]]
        self.active = np.array([names.index(j) for j in ACTIVE])
        self.psi = np.array([names.index(j) for j in PSI])
        self.ee = self.model.getFrameId(str(a["ee_frame"]))
        self.dock = pin.SE3(a["dock_pose"])

    def mass(self, q):
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle

    def jacobian(self, q):
        """J_ee (6 x 10) in LOCAL and the pose error dock^-1 oM_ee at q."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.framesForwardKinematics(self.model, self.data, q)
        J = pin.getFrameJacobian(self.model, self.data, self.ee, LOCAL)
        return J, self.dock.inverse() * self.data.oMf[self.ee]

    def estimator_rate(self, q, v, psi_hat, free):
        """Eq. (13): psi_hat' = Q(theta, psi_hat) theta' - A_psi^T K_omega Phi(theta, psi_hat),
        Q = -pinv(A_psi) A_theta, for the unlocked coordinates ``free`` (indices into psi order);
        q carries theta and the locked joints, psi_hat the free coordinates' estimate."""
        q_hat = q.copy()
        q_hat[self.psi[free]] = psi_hat
        J, dM = self.jacobian(q_hat)
        A_theta, A_psi = J[:, self.active], J[:, self.psi[free]]
        return (-np.linalg.pinv(A_psi) @ A_theta @ v[self.active]
                - ESTIMATOR_GAIN * A_psi.T @ pin.log6(dM).vector)


@pytest.fixture(scope="module")
def fast(tmp_path_factory):
    """(arrays, summary, kinematics, k): k is the sample at the capture's time (the state just
    before it); k + 1 the first docked, unlocked sample."""
    a, s = run(tmp_path_factory.mktemp("fast"), "fast", FAST_CAPTURE)
    kin = Kinematics(a)
    dock = next(e for e in s["events"] if e["kind"] == "dock")
    (k,) = np.flatnonzero(np.isclose(a["t"], dock["time_s"], rtol=0, atol=1e-9))
    assert not a["docked"][k] and a["docked"][k + 1] and not a["locked"][k + 1].any()
    return a, s, kin, int(k)


def _dock_event(s):
    return next(e for e in s["events"] if e["kind"] == "dock")


def test_the_fast_approach_arrives_moving_inside_the_envelope(fast):
    """The premise of the capture tests: at the capture the EE moves at > 1 cm/s and is
    millimetres off the port, within the envelope; the summary's figures are those of the saved
    state (EE velocity J v in LOCAL, pose error from forward kinematics computed here)."""
    a, s, kin, k = fast
    J, dM = kin.jacobian(a["q"][k])
    w = J @ a["v"][k]
    speed, offset = np.linalg.norm(w[:3]), np.linalg.norm(dM.translation)
    assert 0.01 < speed <= 0.05 and 1e-3 < offset <= 0.01
    ev = _dock_event(s)
    # the same quantities from the same saved doubles: round-off of one FK and one product
    assert ev["approach_speed_m_s"] == pytest.approx(speed, rel=1e-12)
    assert ev["approach_angular_speed_rad_s"] == pytest.approx(np.linalg.norm(w[3:]), rel=1e-12)
    assert ev["misalignment"]["position_m"] == pytest.approx(offset, rel=1e-12)
    assert ev["misalignment"]["angle_rad"] == pytest.approx(
        np.linalg.norm(pin.log3(dM.rotation)), rel=1e-12)


def test_the_capture_impulse_balances_momentum(fast):
    """Plastic capture of the 6-DOF locked arm (both cylinders locked, r = 6): with the saved
    v- and the summary's port impulse Lambda, v+ = v- - M^-1 A^T Lambda must satisfy A v+ = 0,
    and with n = r = 6 (A square, regular) v+ = 0. M is the active block of the full arm's M
    (locked cylinders have no rate), A the EE Jacobian's active columns at the saved q-; an
    impulse weighted by anything but M^-1 leaves A v+ of the order of A v-."""
    a, s, kin, k = fast
    q, v = a["q"][k], a["v"][k]
    act = kin.active
    M = kin.mass(q)[np.ix_(act, act)]
    J, _ = kin.jacobian(q)
    A = J[:, act]
    Lam = np.array([_dock_event(s)["impulse"]["port"][d] for d in ("x", "y", "z", "rx", "ry",
                                                                   "rz")])
    v_minus = v[act]
    v_plus = v_minus - np.linalg.solve(M, A.T @ Lam)
    # round-off: Lambda round-trips through JSON exactly (repr); the code's and these solves
    # differ by at most cond(M) cond(A) eps = 1.5e4 * 10 * 2.2e-16 ~ 3e-11 relative (measured
    # 6e-15): 1e-10
    assert np.abs(A @ v_plus).max() <= 1e-10 * np.abs(A @ v_minus).max()
    assert np.abs(v_plus).max() <= 1e-10 * np.abs(v_minus).max()
    assert np.abs(Lam[:3]).max() > 0.1  # [N s] a real impulse: ~15 kg at 2.4 cm/s


def test_the_capture_loses_the_kinetic_energy_of_the_jump(fast):
    """Energy lost = K(v-) - K(v+) with K = 1/2 v^T M v, v+ from the momentum balance above (here
    0: all of the approach's kinetic energy, several mJ, goes into the latch)."""
    a, s, kin, k = fast
    q, v = a["q"][k], a["v"][k]
    act = kin.active
    M = kin.mass(q)[np.ix_(act, act)]
    J, _ = kin.jacobian(q)
    ev = _dock_event(s)
    Lam = np.array([ev["impulse"]["port"][d] for d in ("x", "y", "z", "rx", "ry", "rz")])
    v_minus = v[act]
    v_plus = v_minus - np.linalg.solve(M, J[:, act].T @ Lam)
    lost = 0.5 * v_minus @ M @ v_minus - 0.5 * v_plus @ M @ v_plus
    assert lost > 1e-3
    assert ev["energy_lost_J"] == pytest.approx(lost, rel=1e-9)  # two quadratic forms' round-off


def test_saved_phi_and_ee_positions_are_the_kinematics_of_the_saved_q(fast):
    """phi (the pose error to the port) and ee_position at every sample equal forward
    kinematics of the saved q computed here; the docked samples are on Phi = 0 (the capture
    closed its 3-6 mm), the approach's are not."""
    a, _, kin, k = fast
    phi = np.empty((len(a["t"]), 6))
    ee = np.empty((len(a["t"]), 3))
    for i, q in enumerate(a["q"]):
        _, dM = kin.jacobian(q)
        phi[i] = pin.log6(dM).vector
        ee[i] = kin.data.oMf[kin.ee].translation
    np.testing.assert_allclose(a["phi"], phi, rtol=0, atol=1e-12)  # log6 round-off ~1e-15
    np.testing.assert_allclose(a["ee_position"], ee, rtol=0, atol=1e-12)
    docked = a["docked"]
    assert np.abs(phi[docked]).max() < 1e-9 and np.linalg.norm(phi[k, :3]) > 1e-3


def test_the_estimator_starts_from_the_belief_at_unlock(fast):
    """PHYSICS.md section 6: at unlock psi_hat starts from the controller's belief, its error
    carried over. The belief is psi(0) + psi_hat_error through the locked approach (no
    estimator runs there), and the first unlocked sample is that belief integrated over one
    step of Eq. (13), by the trapezoidal rule, from the state after the capture: theta+ (the
    next sample's theta, which it leaves at most dt^2 |theta''| / 2 ~ 4e-7 rad behind) at rest
    (v+ = 0, n = r = 6)."""
    a, _, kin, k = fast
    psi0 = a["psi"][0]
    np.testing.assert_array_equal(a["psi_hat"][:k + 1], np.tile(psi0 + BELIEF_ERROR, (k + 1, 1)))
    free = np.arange(4)
    q1, v1, h1 = a["q"][k + 1], a["v"][k + 1], a["psi_hat"][k + 1]
    h0 = a["psi_hat"][k]
    f0 = kin.estimator_rate(q1, np.zeros(10), h0, free)
    f1 = kin.estimator_rate(q1, v1, h1, free)
    predicted = h0 + DT / 2 * (f0 + f1)
    # the trapezoidal rule's error dt^3 |f''| / 12 with f'' ~ lambda f', lambda ~ 17 1/s the
    # estimator's fastest rate and |f'| ~ |f1 - f0| / dt <= 2 /s^2: ~4e-7 (measured 3.9e-7);
    # the theta+ stand-in adds ~1e-8. A start from the true psi is off by the 2-5 mm, mrad error.
    assert np.abs(h1 - predicted).max() < 2e-6
    assert np.abs((h1 - a["psi"][k + 1]) - BELIEF_ERROR).max() < 0.2 * np.abs(BELIEF_ERROR).max()


def test_a_docked_start_hands_its_belief_to_the_estimator(tmp_path):
    """Docked from the start at a psi off the canonical one, cyl2 unlocked alone: the first
    sample's psi_hat is psi(0) + psi_hat_error as the file writes them (for L2, alpha2 the
    estimator's initial state), and every step after it follows Eq. (13) on the 8 unlocked joints
    (trapezoidal rule between consecutive samples, error ~dt^3 |f''| / 12 < 2e-7, measured)."""
    psi0 = np.array([1.2, 0.3, 1.1, -0.2])
    error = np.array([0.0, 0.0, 0.005, 0.03])
    a, _ = run(tmp_path, "docked", """
[initial]
theta = [0.0, -0.7227342478134157, 1.4454684956268313, -0.7227342478134157, 0.0, 0.0]
psi = { L1 = 1.2, alpha1 = 0.3, L2 = 1.1, alpha2 = -0.2 }
psi_hat_error = { L2 = 0.005, alpha2 = 0.03 }
docked = true
[[phase]]
kind = "unlock"
cylinders = ["cyl2"]
[[phase]]
kind = "reconfigure"
target = { L2 = 1.1, alpha2 = -0.2 }
duration = 0.1
""")
    kin = Kinematics(a)
    assert np.array_equal(a["psi"][0], psi0)
    assert np.array_equal(a["psi_hat"][0], psi0 + error)
    free = np.array([2, 3])
    worst = 0.0
    for i in range(len(a["t"]) - 1):
        f0 = kin.estimator_rate(a["q"][i], a["v"][i], a["psi_hat"][i, free], free)
        f1 = kin.estimator_rate(a["q"][i + 1], a["v"][i + 1], a["psi_hat"][i + 1, free], free)
        step = a["psi_hat"][i, free] + DT / 2 * (f0 + f1) - a["psi_hat"][i + 1, free]
        worst = max(worst, np.abs(step).max())
    assert worst < 1e-6
    # the error decays (gain 10 1/s, at least 5 % over the 0.1 s) and has not vanished
    e = np.abs(a["psi_hat"][:, free] - a["psi"][:, free])
    assert (e[-1] < 0.95 * e[0]).all() and (e[-1] > 0.1 * e[0]).all()


def test_the_lock_waits_for_the_dwell_of_its_settle_test(fast):
    """The lock comes at the first sample that ends DWELL / dt consecutive lock-phase samples
    with |psi_hat - psi_d| and |psi_hat'| within their tolerances, psi_hat' from Eq. (13) at each
    saved state (computed here); no sample sits within 1e-9 of a tolerance, so round-off cannot
    move the decision."""
    a, s, kin, _ = fast
    lock = next(e for e in s["events"] if e["kind"] == "lock")
    rows = np.flatnonzero(a["phase"] == lock["phase"])
    err = np.abs(a["psi_hat"][rows] - PSI_D).max(axis=1)
    rate = np.array([np.abs(kin.estimator_rate(a["q"][i], a["v"][i], a["psi_hat"][i],
                                               np.arange(4))).max() for i in rows])
    assert np.abs(np.concatenate((err, rate)) - SETTLE_TOL).min() > 1e-9
    ok = (err <= SETTLE_TOL) & (rate <= SETTLE_TOL)
    need = round(DWELL / DT)
    streak = np.convolve(ok, np.ones(need, int), "valid") == need  # True: ok for need samples
    first = int(np.flatnonzero(streak)[0]) + need - 1
    assert rows[first] == rows[-1] and a["t"][rows[-1]] == lock["time_s"]
    assert not ok[0] and first > need  # it did wait: the first samples were not settled


def test_the_lock_impulse_balances_momentum_with_both_cylinders_unlocked(fast):
    """Lock on J = [A; S_psi] (10 x 10) from the saved v- and the summary's impulses by name:
    v+ = v- - M^-1 J^T Lambda has J v+ = 0 and, J square, v+ = 0; the energy lost is K(v-)."""
    a, s, kin, _ = fast
    ev = next(e for e in s["events"] if e["kind"] == "lock")
    (k,) = np.flatnonzero(np.isclose(a["t"], ev["time_s"], rtol=0, atol=1e-9))
    q, v = a["q"][k], a["v"][k]
    J, _ = kin.jacobian(q)
    column = dict(zip(("L1", "alpha1", "L2", "alpha2"), kin.psi))
    locks = list(ev["impulse"]["locks"])
    S = np.zeros((len(locks), 10))
    S[np.arange(len(locks)), [column[n] for n in locks]] = 1.0
    J = np.vstack((J, S))
    Lam = np.array([ev["impulse"]["port"][d] for d in ("x", "y", "z", "rx", "ry", "rz")]
                   + [ev["impulse"]["locks"][n] for n in locks])
    M = kin.mass(q)
    v_plus = v - np.linalg.solve(M, J.T @ Lam)
    # round-off: <= cond(M) cond(J) eps ~ 3e-11 relative (tests/test_phases.py); 1e-9
    assert np.abs(J @ v_plus).max() <= 1e-9 * np.abs(J @ v).max()
    assert np.abs(v_plus).max() <= 1e-9 * np.abs(v).max()
    assert np.abs(S @ v).max() > 1e-6  # the passive joints still move when they lock
    assert ev["energy_lost_J"] == pytest.approx(0.5 * v @ M @ v, rel=1e-9)
    assert sorted(locks) == ["L1", "L2", "alpha1", "alpha2"]
