"""The whole cycle of Fig. 1 (issue 13): phase lists, the mission runner and its one result.

Every figure is recomputed from the saved files (q, the dock pose, the goals) on freshly built
models, not read from the runner's own summary.
"""

import json

import numpy as np
import pinocchio as pin
import pytest
from coal_reference import reference

import reconfsim as rs
from reconfsim import cli
from reconfsim.arm import motion
from reconfsim.arm.setpoint import QuinticPath


def run_cli(*argv):
    return cli.main(["run", *argv, "--no-plots"])


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    out = tmp_path_factory.mktemp("mission")
    assert cli.main(["run", "--scenario", "mission", "--out", str(out)]) == 0
    # the timeline figure is written beside the result (a PNG file, signature and size)
    png = (out / "figures" / "mission_timeline.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    arrays = dict(np.load(out / "trajectory.npz"))
    summary = json.loads((out / "summary.json").read_text())
    return arrays, summary


@pytest.fixture(scope="module")
def full_arm(arm):
    return rs.load_arm(urdf=arm.urdf)


def test_q_is_continuous_across_every_event(mission):
    a, _ = mission
    t, q, v = a["t"], a["q"], a["v"]
    dt = np.diff(t)
    assert np.allclose(dt, 0.005, atol=1e-9)  # one sampling grid across all phases
    # a jump no larger than the saved rates allow over one sample (5 % for the rate's variation
    # inside a step, plus 1e-7: Radau's atol, to which its dense-output samples of q and v agree
    # where a rate crosses zero; a real jump at an event, a mis-mapped lock or capture, is mm)
    vmax = np.maximum(np.abs(v[:-1]), np.abs(v[1:]))
    jump = np.abs(np.diff(q, axis=0))
    assert np.all(jump <= 1.05 * dt[:, None] * vmax + 1e-7)
    # and the bound is not empty: the arm does move
    assert jump.max() > 1e-3


def test_locked_joints_are_frozen_and_unactuated(mission):
    a, _ = mission
    names = list(a["joint_names"])
    psi_cols = [names.index(j) for j in ("cyl1_length", "cyl1_twist", "cyl2_length",
                                         "cyl2_twist")]
    locked = a["locked"].all(axis=1)
    psi = a["q"][:, psi_cols]
    assert locked.any() and (~locked).any()
    # psi constant to 1e-12 within each stretch of locked samples
    starts = np.flatnonzero(np.diff(np.r_[0, locked.astype(int)]) == 1)
    ends = np.flatnonzero(np.diff(np.r_[locked.astype(int), 0]) == -1)
    for s, e in zip(starts, ends):
        assert np.abs(psi[s:e + 1] - psi[s]).max() <= 1e-12
        assert np.all(a["v"][s:e + 1][:, psi_cols] == 0.0)
    # passive joints never get a torque; the stowed psi is where the run starts
    assert np.all(a["tau"][:, psi_cols] == 0.0)
    assert np.allclose(psi[0], [1.0, 0.0, 1.0, 0.0])
    # unfolded at the end, the estimate carried through and accurate
    assert np.allclose(psi[-1], [1.9, np.pi, 1.9, 0.0], atol=2e-3)
    assert np.abs(a["psi_hat"][-1] - psi[-1]).max() < 1e-6


def test_the_chain_is_closed_in_every_docked_sample(mission, full_arm):
    a, _ = mission
    c = rs.DockConstraint(full_arm, pin.SE3(a["dock_pose"]))
    docked = np.flatnonzero(a["docked"])
    assert len(docked) > 1000
    phi = max(np.linalg.norm(c.residual(a["q"][i])) for i in docked)
    assert phi <= 1e-9


def test_the_last_goal_is_reached_and_needed_the_unfolding(mission, full_arm):
    a, s = mission
    goal = a["move_goals"][-1]
    shoulder = motion.shoulder_position(full_arm)
    assert np.linalg.norm(goal[:3, 3] - shoulder) >= 3.0
    p_end = motion.ee_pose(full_arm, a["q"][-1]).translation
    assert np.linalg.norm(p_end - goal[:3, 3]) <= 1e-3
    # the stowed arm (L = 1 m) cannot get there: IK fails, and says by how much
    stowed = motion.locked_arm(full_arm.urdf, motion.psi_dict([1.0, 0.0, 1.0, 0.0]), (0, 0, 0))
    with pytest.raises(rs.ReconfsimError, match="from the reachable set"):
        motion.solve_ik(stowed, pin.SE3(goal), a["q"][0][full_arm.active], orientation=False)
    assert s["final_ee_error_m"] <= 1e-3


def test_result_layout_and_event_log(mission, full_arm):
    a, s = mission
    n = len(a["t"])
    assert a["q"].shape == a["v"].shape == a["tau"].shape == (n, 10)
    assert list(a["joint_names"]) == list(full_arm.joint_names)
    assert a["phase"].shape == a["docked"].shape == (n,) and a["locked"].shape == (n, 2)
    assert a["psi_hat"].shape == (n, 4)
    kinds = list(a["phase_kinds"])
    assert kinds == ["move", "dock", "unlock", "reconfigure", "lock", "undock", "move"]
    assert a["move_goals"].shape == (2, 4, 4)
    # the flags follow the phases: docked from the capture to the undock, unlocked between
    for k, kind in enumerate(kinds):
        mask = a["phase"] == k
        if kind == "move":
            assert not a["docked"][mask].any() and a["locked"][mask].all()
        if kind in ("reconfigure", "lock"):
            assert a["docked"][mask].all() and not a["locked"][mask].any()
    ev = {e["kind"]: e for e in s["events"]}
    assert list(ev) == ["dock", "unlock", "lock", "undock"]
    # each event sits between the sample at its time, the last of an earlier phase (or of the
    # lock's own wait), and the first of a later phase
    for e in s["events"]:
        k = _sample_at(a, e["time_s"])
        assert a["phase"][k] <= e["phase"] < a["phase"][k + 1]


def _sample_at(a, time_s):
    """The index of the sample at an event's time (the state just before it)."""
    (k,) = np.flatnonzero(np.isclose(a["t"], time_s, rtol=0, atol=1e-9))
    return int(k)


def _mass(model, q):
    M = pin.crba(model, model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle


def test_the_approach_ends_at_the_port_at_rest(mission, full_arm):
    """The built-in approach settles on the port: at the capture's time the saved state puts the
    EE on the port (IK to 1e-10, computed torque on a perfect model) with no EE velocity, so the
    capture costs nothing (a capture at speed is checked in tests/test_mission_events.py)."""
    a, s = mission
    dock = next(e for e in s["events"] if e["kind"] == "dock")
    k = _sample_at(a, dock["time_s"])
    model, data = full_arm.model, full_arm.model.createData()
    pin.computeJointJacobians(model, data, a["q"][k])
    pin.framesForwardKinematics(model, data, a["q"][k])
    dM = pin.SE3(a["dock_pose"]).inverse() * data.oMf[full_arm.ee_frame]
    J = pin.getFrameJacobian(model, data, full_arm.ee_frame, pin.ReferenceFrame.LOCAL)
    assert np.linalg.norm(pin.log6(dM).vector) < 1e-9
    assert np.abs(J @ a["v"][k]).max() < 1e-9


def test_the_lock_impulse_balances_momentum(mission, full_arm):
    """Locking the docked arm is a plastic impact on J = [A; S_psi] (PHYSICS.md section 6): from
    the saved v- at the lock's time and the summary's impulses (port rows, then each lock by its
    psi name), v+ = v- - M^-1 J^T Lambda must satisfy J v+ = 0; with n = r = 6 J is square and
    v+ = 0, so all of K(v-) is lost. M from crba, A the EE Jacobian in LOCAL, computed here."""
    a, s = mission
    ev = next(e for e in s["events"] if e["kind"] == "lock")
    k = _sample_at(a, ev["time_s"])
    q, v = a["q"][k], a["v"][k]
    model, data = full_arm.model, full_arm.model.createData()
    pin.computeJointJacobians(model, data, q)
    A = pin.getFrameJacobian(model, data, full_arm.ee_frame, pin.ReferenceFrame.LOCAL)
    joints = {"L1": "cyl1_length", "alpha1": "cyl1_twist", "L2": "cyl2_length",
              "alpha2": "cyl2_twist"}  # PHYSICS.md section 2
    names = list(a["joint_names"])
    locks = list(ev["impulse"]["locks"])
    assert sorted(locks) == sorted(joints)
    S = np.zeros((4, 10))
    S[np.arange(4), [names.index(joints[n]) for n in locks]] = 1.0
    J = np.vstack((A, S))
    Lam = np.array([ev["impulse"]["port"][d] for d in ("x", "y", "z", "rx", "ry", "rz")]
                   + [ev["impulse"]["locks"][n] for n in locks])
    M = _mass(model, q)
    v_plus = v - np.linalg.solve(M, J.T @ Lam)
    # round-off of the code's and these solves: at most cond(M) cond(J) eps = 2.2e4 * 5.6 * 2.2e-16
    # ~ 3e-11 relative (measured 4e-14); an impulse weighted by anything but M^-1 leaves J v+ of
    # the order of J v-
    assert np.abs(J @ v_plus).max() <= 1e-9 * np.abs(J @ v).max()
    assert np.abs(v_plus).max() <= 1e-9 * np.abs(v).max()
    assert np.abs(S @ v).max() > 1e-6  # the passive joints still creep when they lock
    lost = 0.5 * v @ M @ v - 0.5 * v_plus @ M @ v_plus
    assert ev["energy_lost_J"] == pytest.approx(lost, rel=1e-9)
    # after the lock the docked arm cannot move (n = r = 6): it is at rest when it undocks
    assert ev["energy_lost_J"] == pytest.approx(0.5 * v @ M @ v, rel=1e-9)
    assert next(e for e in s["events"] if e["kind"] == "undock")["max_joint_rate_before"] <= 1e-12


def test_mission_refold_comes_back(tmp_path, full_arm):
    assert run_cli("--scenario", "mission-refold", "--out", str(tmp_path)) == 0
    a = np.load(tmp_path / "trajectory.npz")
    names = list(a["joint_names"])
    psi = a["q"][:, [names.index(j) for j in ("cyl1_length", "cyl1_twist", "cyl2_length",
                                              "cyl2_twist")]]
    assert np.allclose(psi[0], [1.9, np.pi, 1.9, 0.0]) and np.allclose(psi[-1], [1, 0, 1, 0],
                                                                       atol=2e-3)
    stowed = np.array([0.0, -1.3, 1.4, -0.8, 0.0, 0.0])
    assert np.abs(a["q"][-1][full_arm.active] - stowed).max() < 1e-6


# --- a mission of the single-phase loop is that run ---------------------------------------

def test_a_two_phase_mission_reproduces_the_unfold(tmp_path):
    """unlock + reconfigure from the canonical docked start is today's unfold: the runner
    hands the same x0 and dock pose to the same ClosedLoop and Radau: the samples are identical
    (any change of an input by one ulp moves Radau's step sequence, and the samples by ~1e-7)."""
    ref = rs.run("unfold", ["sim.duration=10", "sim.dt=0.005"])  # the mission's 5 ms
    path = tmp_path / "two.toml"
    path.write_text("""
[initial]
theta = [0.0, -0.7227342478134157, 1.4454684956268313, -0.7227342478134157, 0.0, 0.0]
docked = true
psi_hat_error = { L1 = 0.05, alpha1 = 0.1, L2 = -0.05, alpha2 = -0.1 }
[[phase]]
kind = "unlock"
[[phase]]
kind = "reconfigure"
target = { L1 = 1.9, alpha1 = 3.141592653589793, L2 = 1.9, alpha2 = 0.0 }
duration = 10.0
""")
    assert run_cli("--scenario", str(path), "--out", str(tmp_path / "out")) == 0
    a = np.load(tmp_path / "out" / "trajectory.npz")
    assert len(a["t"]) == len(ref.trajectory.t)
    nq = ref.experiment.system.nq
    assert np.array_equal(a["q"], ref.trajectory.x[:, :nq])
    assert np.array_equal(a["v"], ref.trajectory.x[:, nq:2 * nq])
    assert np.array_equal(a["tau"], ref.diagnostics["tau"])
    assert np.array_equal(a["psi_hat"], ref.diagnostics["psi_hat"])


# --- bad input: one line, exit 2, nothing written -------------------------------------------

BASE = """
[initial]
theta = [0.0, -1.3, 1.4, -0.8, 0.0, 0.0]
[dock]
position = [1.8, 0.2, 1.2]
"""


@pytest.mark.parametrize("phases, key, what", [
    ('[[phase]]\nkind = "unlock"\n', "phase[0] (unlock)", "needs the arm docked"),
    ('[[phase]]\nkind = "dock"\n[[phase]]\nkind = "reconfigure"\nduration = 1.0\n'
     'target = { L1 = 1.5 }\n', "phase[1] (reconfigure)", "needs a prior dock and unlock"),
    ('[[phase]]\nkind = "dock"\n[[phase]]\nkind = "unlock"\n[[phase]]\nkind = "move"\n'
     'duration = 1.0\ngoal = "dock"\n', "phase[2] (move)", "undocked with every lock group locked"),
    ('[[phase]]\nkind = "dock"\n[[phase]]\nkind = "lock"\n', "phase[1] (lock)",
     "must follow a reconfigure"),
    ('[[phase]]\nkind = "dock"\n[[phase]]\nkind = "unlock"\n[[phase]]\nkind = "undock"\n',
     "phase[2] (undock)", "needs every lock group locked"),
    ('[[phase]]\nkind = "fly"\n', "phase[0].kind", "must be one of move, dock"),
    ('[[phase]]\nkind = "move"\nduration = 1.0\ngoal = "dock"\nspeed = 2\n',
     "phase[0] (move).speed", "unknown key"),
    ('[[phase]]\nkind = "move"\ngoal = "dock"\n', "phase[0] (move).duration", "required"),
    ('[[phase]]\nkind = "move"\nduration = nan\ngoal = "dock"\n', "phase[0] (move).duration",
     "must be finite"),
    ('[[phase]]\nkind = "dock"\n[[phase]]\nkind = "unlock"\n[[phase]]\nkind = "reconfigure"\n'
     'duration = 1.0\ntarget = { L9 = 1.5 }\n', "phase[2] (reconfigure).target.L9",
     "unknown key"),
])
def test_bad_phase_lists_are_one_line_errors(tmp_path, capsys, phases, key, what):
    path = tmp_path / "bad.toml"
    path.write_text(BASE + phases)
    out = tmp_path / "out"
    assert run_cli("--scenario", str(path), "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: bad.toml: {key}: ") and what in err, err
    assert "\n" not in err and not out.exists()


def test_an_unreachable_move_goal_says_how_far(tmp_path, capsys):
    path = tmp_path / "far.toml"
    path.write_text(BASE + '[[phase]]\nkind = "move"\nduration = 2.0\n'
                    'goal = { position = [3.0, 0.5, 1.6] }\n')
    out = tmp_path / "out"
    assert run_cli("--scenario", str(path), "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: far.toml: phase[0] (move).goal: unreachable: the goal is "
                          "3.348 m from the shoulder (th2) and 1.")
    assert "\n" not in err and not out.exists()


def test_a_capture_outside_the_envelope_is_bad_input(tmp_path, capsys):
    """The approach ends 2 cm short of the port: the capture names the phase and the miss."""
    path = tmp_path / "miss.toml"
    path.write_text(BASE.replace("[dock]", "[dock]\ncapture = { position = 0.01 }") +
                    '[[phase]]\nkind = "move"\nduration = 4.0\n'
                    'goal = { position = [1.78, 0.2, 1.2], rpy = [0.0, 0.0, 0.0], '
                    'seed = [0.0, 0.3, -1.5, 1.2, 0.0, 0.0] }\n[[phase]]\nkind = "dock"\n')
    out = tmp_path / "out"
    assert run_cli("--scenario", str(path), "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: miss.toml: phase[1] (dock): capture missed at t = 5 s: "
                          "position error 0.02 m exceeds the envelope's 0.01 m by 0.01 m"), err
    assert not out.exists()


def test_a_lock_that_never_settles_is_partial(tmp_path, capsys):
    path = tmp_path / "slow.toml"
    path.write_text(BASE + """
[[phase]]
kind = "move"
duration = 2.0
goal = { dock = true, seed = [0.0, 0.3, -1.5, 1.2, 0.0, 0.0] }
[[phase]]
kind = "dock"
[[phase]]
kind = "unlock"
[[phase]]
kind = "reconfigure"
target = { L1 = 1.2 }
duration = 1.0
[[phase]]
kind = "lock"
timeout = 2.0
""")
    out = tmp_path / "out"
    assert run_cli("--scenario", str(path), "--out", str(out)) == 3
    err = capsys.readouterr().err
    assert "phase[4] (lock): the reconfiguration did not settle within the 2 s timeout" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["partial"] is True
    a = np.load(out / "trajectory.npz")
    # written up to the timeout: 3 s of approach and settle, 1 s reconfigure, 2 s waiting
    assert a["t"][-1] == pytest.approx(6.0)
    assert not a["locked"][-1].any()


def test_a_move_uses_the_belief_and_the_plant_the_truth(tmp_path, full_arm):
    """The controller believes L1 is 1 cm longer than it is: its IK and its computed torque
    use that model, the plant the true one, so the EE ends 1 cm short along link 1 (exact for a
    prismatic L1; with G = 0 the loop comes to rest at q = q_d)."""
    path = tmp_path / "belief.toml"
    path.write_text(BASE.replace("[dock]", "[initial.psi_hat_error]\nL1 = 0.01\n[dock]")
                    + '[[phase]]\nkind = "move"\nduration = 3.0\nsettle = 2.0\n'
                    'goal = { position = [1.5, 0.3, 0.9] }\n')
    assert run_cli("--scenario", str(path), "--out", str(tmp_path / "out")) == 0
    a = np.load(tmp_path / "out" / "trajectory.npz")
    q_end = a["q"][-1]
    miss = motion.ee_pose(full_arm, q_end).translation - np.array([1.5, 0.3, 0.9])
    data = full_arm.model.createData()
    pin.forwardKinematics(full_arm.model, data, q_end)
    x_link1 = data.oMi[full_arm.model.getJointId("th2")].rotation[:, 0]
    assert np.allclose(miss, -0.01 * x_link1, atol=1e-9)  # only the belief L1 + 1 cm gives it
    # on the way, computed torque with the wrong inertia leaves the quintic path; with the
    # right model it follows it to RK4's round-off (test_motion: < 1e-9 rad)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    path = QuinticPath.between(a["q"][0][full_arm.active],
                              np.array(s["moves"][0]["theta_goal_rad"]), 3.0)
    off = max(np.abs(a["q"][i][full_arm.active] - path.state(t)[0]).max()
              for i, t in enumerate(a["t"]))
    assert off > 1e-6


def test_a_misaligned_capture_is_closed_and_reported(tmp_path, full_arm):
    """The approach stops 3 mm from the port (inside a 5 mm envelope): the capture projects q
    onto Phi = 0, reports the 3 mm, and the docked samples after it are on the manifold."""
    path = tmp_path / "offset.toml"
    path.write_text(BASE.replace("[dock]", "[dock]\ncapture = { position = 0.005 }") +
                    '[[phase]]\nkind = "move"\nduration = 3.0\n'
                    'goal = { position = [1.797, 0.2, 1.2], rpy = [0.0, 0.0, 0.0], '
                    'seed = [0.0, 0.3, -1.5, 1.2, 0.0, 0.0] }\n[[phase]]\nkind = "dock"\n'
                    '[[phase]]\nkind = "hold"\nduration = 0.5\n')
    assert run_cli("--scenario", str(path), "--out", str(tmp_path / "out")) == 0
    a = np.load(tmp_path / "out" / "trajectory.npz")
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["events"][0]["misalignment"]["position_m"] == pytest.approx(0.003, abs=1e-9)
    c = rs.DockConstraint(full_arm, pin.SE3(a["dock_pose"]))
    docked = np.flatnonzero(a["docked"])
    assert len(docked) == 100  # 0.5 s held at 5 ms (the capture sample itself is the move's)
    assert max(np.linalg.norm(c.residual(a["q"][i])) for i in docked) < 1e-12


def _html_animation(path):
    """{node: {track: (times, values)}} of the animation a meshcat static HTML file plays (its
    commands are embedded as base64 msgpack blobs, one of them ``set_animation``)."""
    import base64
    import re

    import umsgpack

    for blob in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)",
                           path.read_text(encoding="utf-8")):
        msg = umsgpack.unpackb(base64.b64decode(blob))
        if msg.get("type") == "set_animation":
            return {an["path"]: {tr["name"]: ([k["time"] for k in tr["keys"]],
                                              [k["value"] for k in tr["keys"]])
                                 for tr in an["clip"]["tracks"]} for an in msg["animations"]}
    raise AssertionError(f"{path} plays no animation")


def test_mission_replay_shows_the_dock_while_docked_and_the_lock_state(tmp_path, full_arm):
    """The HTML replay that ``run --html`` writes, decoded from the file: at every keyframe (at
    least 30 per second of sim time, at sample times) the port's triad is visible exactly when
    the saved sample is docked, each housing carries the sleeve of its saved lock state, placed
    where forward kinematics of the saved q puts the housing."""
    path = tmp_path / "short.toml"
    path.write_text(BASE + """
[[phase]]
kind = "move"
duration = 1.5
settle = 0.0
goal = { dock = true, seed = [0.0, 0.3, -1.5, 1.2, 0.0, 0.0] }
[[phase]]
kind = "dock"
[[phase]]
kind = "unlock"
cylinders = ["cyl2"]
[[phase]]
kind = "reconfigure"
target = { L2 = 1.05 }
duration = 0.5
""")
    out = tmp_path / "out"
    assert run_cli("--scenario", str(path), "--out", str(out), "--html",
                   str(tmp_path / "r.html")) == 0
    clips = _html_animation(tmp_path / "r.html")
    a = np.load(out / "trajectory.npz")
    t = a["t"]
    times, visible = clips["/meshcat/dock"][".visible"]
    idx = np.searchsorted(t, np.array(times) - 1e-9)  # played at speed 1: key time = sim time
    assert np.allclose(t[idx], times, rtol=0, atol=1e-9) and len(idx) >= 30 * t[-1]
    assert idx[0] == 0 and idx[-1] == len(t) - 1
    assert visible == [bool(d) for d in a["docked"][idx]]
    assert any(a["docked"][idx]) and not all(a["docked"][idx])
    for k, cyl in enumerate(("cyl1", "cyl2")):
        for state, shown in (("locked", a["locked"][idx, k]), ("unlocked", ~a["locked"][idx, k])):
            key_times, values = clips[f"/meshcat/locks/{cyl}/{state}"][".visible"]
            assert key_times == times and values == [bool(x) for x in shown]
    assert not all(a["locked"][idx, 1]) and all(a["locked"][idx, 0])
    data = full_arm.model.createData()
    pin.forwardKinematics(full_arm.model, data, a["q"][-1])
    housing = data.oMi[full_arm.model.getJointId("cyl2_twist")].translation
    _, positions = clips["/meshcat/locks/cyl2/locked"][".position"]
    assert np.allclose(positions[-1], housing, rtol=0, atol=1e-9)  # float64 in the file


def test_an_undocked_hold_keeps_still(tmp_path):
    """hold after a move: computed torque on the spot, the arm at rest stays at rest (G = 0:
    tau = 0 exactly, so q cannot drift)."""
    path = tmp_path / "hold.toml"
    path.write_text(BASE + '[[phase]]\nkind = "move"\nduration = 2.0\n'
                    'goal = { theta = [0.3, -1.0, 2.0, -1.0, 0.2, 0.1] }\n'
                    '[[phase]]\nkind = "hold"\nduration = 1.0\n')
    assert run_cli("--scenario", str(path), "--out", str(tmp_path / "out")) == 0
    a = np.load(tmp_path / "out" / "trajectory.npz")
    held = a["phase"] == 1
    assert held.sum() == 200
    assert np.abs(a["q"][held] - a["q"][held][0]).max() < 1e-12
    assert np.abs(a["q"][held][0][[0, 1, 4, 7, 8, 9]]
                  - [0.3, -1.0, 2.0, -1.0, 0.2, 0.1]).max() < 1e-10


def test_the_mission_keeps_clear_of_the_satellite_joint_limits_and_singularities(mission,
                                                                                  full_arm):
    """Issue 13 item 4 with the margins of the planning issue, recomputed from the saved q on
    freshly built models: coal distances to the satellite >= 5 cm (the arm moves, docks and
    unfolds clear of it), sigma_min(A_theta) >= 0.2 and sigma_min(A_psi) >= 0.3 while docked,
    every joint inside its URDF range.

    The distances are the tests' own all-pairs reference (tests/coal_reference.py: every arm
    geometry against the satellite box but the two drums on their mounts) at every 4th sample
    and at the saved minimum; there the saved clearance agrees with it, so its minimum over
    every sample is the satellite clearance."""
    a, _ = mission
    q = a["q"]
    ref = reference(str(a["model_urdf"]))
    satellite = [p for p, sat in zip(ref.pairs, ref.satellite) if sat]
    rows = np.union1d(np.arange(0, len(q), 4), [int(a["clearance_satellite"].argmin())])
    d = np.array([ref.distances(q[i], satellite).min() for i in rows])
    assert d.min() >= 0.05
    # Clearance keeps coal's default GJK tolerance (1e-6): up to ~4e-6 m from the reference's
    assert np.abs(a["clearance_satellite"][rows] - d).max() <= 1e-5
    assert a["clearance_satellite"].min() >= 0.05
    model = full_arm.model
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)
    data = model.createData()
    sigma = []
    for i in np.flatnonzero(a["docked"])[::20]:
        pin.computeJointJacobians(model, data, q[i])
        A = pin.getFrameJacobian(model, data, full_arm.ee_frame, pin.ReferenceFrame.LOCAL)
        sigma.append([np.linalg.svd(A[:, cols], compute_uv=False).min()
                      for cols in (full_arm.active, full_arm.passive)])
    sigma = np.array(sigma)
    assert sigma[:, 0].min() >= 0.2 and sigma[:, 1].min() >= 0.3


@pytest.mark.parametrize("override, key", [
    ("phase[3].target.L1=2.5", "phase[3].target.L1: 2.5 is outside the joint range [0.9, 2]"),
    ("phase[0].goal={theta = [0, -1.3, 7.0, -0.8, 0, 0]}",
     "phase[0].goal.theta[2]: 7 is outside the joint range"),
])
def test_a_target_outside_its_joint_range_is_refused_before_anything_moves(tmp_path, capsys,
                                                                           override, key):
    """As a single run's target.psi: exit 2, one line, nothing written (the run went to the
    end stop, exit 3, before)."""
    out = tmp_path / "out"
    assert run_cli("--scenario", "mission", "--set", override, "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err and not out.exists()
