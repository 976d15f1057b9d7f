"""A mission's physical surroundings (PHYSICS.md sections 6-7): contacts with the satellite and
between the arm's bodies are reported at every sample and, with ``on_collision = "stop"``, end
the mission where they start; the moves' motors are clipped at their URDF effort and the
summary says when.

Clearances are checked against the tests' own all-pairs coal reference at the saved
configurations (tests/coal_reference.py: its own rule of which pairs to skip, a fresh coal call
per pair, GJK run to 1e-10), to REF_TOL; torques against the computed-torque law evaluated here
on a model built from the saved URDF.
"""

import json

import numpy as np
import pinocchio as pin
import pytest
from coal_reference import reference

from reconfsim import cli
from reconfsim.arm.model import load_arm

# The built-in mission's dock and stowed start; a move that pitches link 1 down through the
# satellite's top face (clear by 24 cm at th2 = -0.1, 8 cm deep at th2 = 0.5).
MISSION = """
name = "{name}"
{top}
[initial]
theta = {theta}
[dock]
position = [1.8, 0.2, 1.2]
[[phase]]
kind = "move"
goal = {{ theta = {goal} }}
duration = {duration}
"""
STOWED = "[0.0, -1.3, 1.4, -0.8, 0.0, 0.0]"
INTO_SATELLITE = "[0.0, 0.6, 1.4, -0.8, 0.0, 0.0]"
# [m] the run's clearances keep coal's default GJK tolerance (1e-6), which stops up to ~4e-6 m
# short of the reference's converged distances; a penetration's depth by EPA between curved
# shapes moves by up to ~4e-4 of the depth between two calls (tests/test_collision.py)
REF_TOL = 1e-5
EPA_REL = 1e-3
# Docked at the canonical start (PHYSICS.md section 2), both cylinders locked.
DOCKED_START = """
[initial]
theta = [0.0, -0.7227342478134157, 1.4454684956268313, -0.7227342478134157, 0.0, 0.0]
docked = true
"""


def run(tmp_path, name, top="", theta=STOWED, goal=INTO_SATELLITE, duration=4.0):
    path = tmp_path / f"{name}.toml"
    path.write_text(MISSION.format(name=name, top=top, theta=theta, goal=goal,
                                   duration=duration))
    out = tmp_path / name
    code = cli.main(["run", "--scenario", str(path), "--out", str(out), "--no-plots"])
    return code, dict(np.load(out / "trajectory.npz")), json.loads(
        (out / "summary.json").read_text()), out


@pytest.fixture(scope="module")
def full_arm():
    return load_arm({}, ("cyl1", "cyl2"))


@pytest.fixture(scope="module")
def exact(full_arm):
    """The tests' own all-pairs coal reference (not reconfsim.arm.collision's pair rule)."""
    return reference(full_arm.urdf)


def exact_minima(exact, q):
    """(N, 2): satellite and self clearance [m] of each configuration, by the reference."""
    return exact.minima_along(q)


def agree(saved, expected):
    """The run's clearances equal the reference's to GJK's tolerance, and to EPA's in contact."""
    return np.all(np.abs(saved - expected) <= REF_TOL + EPA_REL * np.maximum(-expected, 0.0))


def test_a_move_into_the_satellite_is_reported_with_its_interval(tmp_path, exact, capsys):
    code, a, s, _ = run(tmp_path, "warn")
    assert code == 0 and not s["partial"]
    printed = capsys.readouterr().out
    contacts = s["clearance"]["contacts"]
    assert contacts and all(c["satellite"] for c in contacts)
    first = min(c["start_s"] for c in contacts)
    d = exact_minima(exact, a["q"])
    inside = np.flatnonzero(d[:, 0] < 0.0)
    # the interval starts at the first sample coal finds in contact and lasts to the end
    assert first == pytest.approx(a["t"][inside[0]], abs=1e-12)
    assert inside[-1] == len(a["t"]) - 1 and d[inside[0] - 1, 0] >= 0.0
    assert agree(a["clearance_satellite"], d[:, 0]) and agree(a["clearance_self"], d[:, 1])
    deepest = max(c["max_depth_m"] for c in contacts)
    assert deepest == pytest.approx(-d[:, 0].min(), abs=REF_TOL + EPA_REL * deepest)
    assert deepest > 0.05
    assert "CONTACT" in printed and "base_link" in printed


def test_on_collision_stop_ends_the_mission_at_the_first_contact(tmp_path, exact, capsys):
    _, warned, ws, _ = run(tmp_path, "warn")
    start = min(c["start_s"] for c in ws["clearance"]["contacts"])
    code, a, s, _ = run(tmp_path, "stop", top='on_collision = "stop"')
    err = capsys.readouterr().err
    assert code == 3 and s["partial"]
    assert a["t"][-1] == pytest.approx(start, abs=1e-12)  # the moves check every sample
    d = exact_minima(exact, a["q"][-2:])
    assert d[0, 0] >= 0.0 > d[1, 0]
    assert np.array_equal(a["q"], warned["q"][:len(a["t"])])  # the same run, cut there
    assert "phase[0] (move)" in s["message"] and "contact at" in s["message"]
    assert len(err.strip().splitlines()) == 1 and "on_collision" in err


def test_on_collision_stop_ends_a_docked_reconfiguration_in_the_satellite(tmp_path, exact):
    """The paper's unfold from the canonical dock drives link 1 into the satellite from about
    5.3 s (issue 12): the docked phase stops at the first sample in contact."""
    docked = DOCKED_START + """
[[phase]]
kind = "unlock"
[[phase]]
kind = "reconfigure"
target = { L1 = 1.9, alpha1 = 3.141592653589793, L2 = 1.9, alpha2 = 0.0 }
duration = 8.0
"""
    (tmp_path / "d.toml").write_text('on_collision = "stop"\n' + docked)
    assert cli.main(["run", "--scenario", str(tmp_path / "d.toml"), "--out",
                     str(tmp_path / "d"), "--no-plots"]) == 3
    a = np.load(tmp_path / "d" / "trajectory.npz")
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    d = exact_minima(exact, a["q"])
    inside = np.flatnonzero(d[:, 0] < 0.0)
    assert s["partial"] and "phase[1] (reconfigure)" in s["message"]
    assert 4.5 < a["t"][inside[0]] < 6.0 and d[-1, 0] < 0.0
    assert len(a["t"]) == inside[0] + 1  # the first sample in contact is the last one kept
    assert s["clearance"]["contacts"][0]["bodies"] == ["link1_outer_tube", "base_link"]


def test_the_built_in_missions_keep_clear(tmp_path, exact):
    for name in ("mission", "mission-refold"):
        out = tmp_path / name
        assert cli.main(["run", "--scenario", name, "--out", str(out), "--no-plots"]) == 0
        a = np.load(out / "trajectory.npz")
        s = json.loads((out / "summary.json").read_text())
        d = exact_minima(exact, a["q"][::20])
        assert s["clearance"]["contacts"] == []
        assert d[:, 0].min() > 0.05 and d[:, 1].min() > 0.005  # elbow pair: 1.1 cm stowed
        assert agree(a["clearance_satellite"][::20], d[:, 0])
        assert agree(a["clearance_self"][::20], d[:, 1])
        assert not s["saturation"]["active"]


def test_the_old_stowed_pose_had_link_2_inside_link_1(tmp_path):
    """[0, -1.3, 2.6, -1.3, 0, 0] (the mission's start before this check existed): at L = 1 m the
    elbow folded to 2.6 rad puts link 2's outer tube 4.9 cm into link 1's."""
    code, a, s, _ = run(tmp_path, "old", theta="[0.0, -1.3, 2.6, -1.3, 0.0, 0.0]",
                        goal="[0.0, -1.3, 1.4, -0.8, 0.0, 0.0]")
    first = s["clearance"]["contacts"][0]
    assert code == 0 and first["start_s"] == 0.0 and not first["satellite"]
    assert first["max_depth_m"] > 0.03


# A move's computed-torque defaults (README "Mission"): double pole at -10 1/s
MOVE_KP, MOVE_KD = 100.0, 20.0  # [1/s^2], [1/s]


def computed_torque(model, theta0, goal, duration, t, q, v):
    """tau = M(q)(q''_d + K_d (q'_d - q') + K_p (q_d - q)) + h(q, q') (Spong et al. 2006, 8.3) at
    each sample, on ``model``, along the minimum-jerk path s(u) = 10u^3 - 15u^4 + 6u^5 from
    theta0 to goal in ``duration`` [s] (held at the goal after it)."""
    data = model.createData()
    out = np.empty_like(q)
    for i, (ti, qi, vi) in enumerate(zip(t, q, v)):
        u = min(ti / duration, 1.0)
        s = u ** 3 * (10 - 15 * u + 6 * u * u)
        ds = 30 * u * u * (1 - u) ** 2 / duration
        dds = 60 * u * (1 - u) * (1 - 2 * u) / duration ** 2
        q_d, v_d, a_d = theta0 + s * (goal - theta0), ds * (goal - theta0), dds * (goal - theta0)
        a = a_d + MOVE_KD * (v_d - vi) + MOVE_KP * (q_d - qi)
        out[i] = pin.rnea(model, data, qi, vi, a)
    return out


def test_a_move_faster_than_the_motors_saturates_them_and_says_so(tmp_path, capsys):
    """A 0.3 s move asks more than 50 N m of th2: every saved torque is the computed-torque law
    (evaluated here on the locked arm built from the saved URDF) clipped at the URDF effort, and
    the summary's saturation is when and where that law exceeds the effort."""
    goal = np.array([0.0, -0.1, 1.4, -0.8, 0.0, 0.0])
    code, a, s, _ = run(tmp_path, "fast", goal=str(goal.tolist()), duration=0.3)
    printed = capsys.readouterr().out
    assert code == 0
    full = pin.buildModelFromXML(str(a["model_urdf"]))
    full.gravity = pin.Motion(a["gravity"], np.zeros(3))  # the run's (zero: Pinocchio's is -9.81 z)
    names = list(full.names[1:])
    act = [names.index(j) for j in ("th1", "th2", "th3", "th4", "th5", "th6")]
    cylinders = [full.getJointId(j) for j in ("cyl1_twist", "cyl1_length", "cyl2_twist",
                                              "cyl2_length")]
    locked = pin.buildReducedModel(full, cylinders, a["q"][0])  # psi stays at its start
    assert list(locked.names[1:]) == ["th1", "th2", "th3", "th4", "th5", "th6"]
    effort = locked.effortLimit
    t, q, v = a["t"], a["q"][:, act], a["v"][:, act]
    wanted = computed_torque(locked, q[0], goal, 0.3, t, q, v)
    # the code's and this RNEA: the same sums on two copies of one model (measured 0 apart;
    # 1e-9 N m would allow another order of the sums)
    np.testing.assert_allclose(a["tau"][:, act], np.clip(wanted, -effort, effort), rtol=0,
                               atol=1e-9)
    over = np.abs(wanted) > effort
    hit = np.flatnonzero(over.any(axis=1))
    sat = s["saturation"]
    assert sat["active"] and sat["samples"] == len(hit) > 10 and sat["phases"] == [0]
    assert sat["first_s"] == t[hit[0]] and sat["last_s"] == t[hit[-1]]
    assert sat["joints"] == [n for n, h in zip(locked.names[1:], over.any(axis=0)) if h]
    assert "th2" in sat["joints"] and "saturation         ACTIVE" in printed


def test_on_collision_must_be_warn_or_stop(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(MISSION.format(name="bad", top='on_collision = "explode"', theta=STOWED,
                                   goal=STOWED, duration=1.0))
    assert cli.main(["run", "--scenario", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "on_collision" in err and "warn, stop" in err
    assert not (tmp_path / "o").exists()


def test_a_docked_hold_in_contact_stops_at_once(tmp_path):
    """Docked with both cylinders locked nothing moves: the hold checks its one configuration."""
    path = tmp_path / "hold.toml"
    path.write_text('on_collision = "stop"\n[initial]\ntheta = [0.0, -1.3, 2.6, -1.3, 0.0, 0.0]\n'
                    'docked = true\n[[phase]]\nkind = "hold"\nduration = 1.0\n')
    assert cli.main(["run", "--scenario", str(path), "--out", str(tmp_path / "o"),
                     "--no-plots"]) == 3
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["partial"] and s["samples"] == 1 and "phase[0] (hold): contact at" in s["message"]


def test_a_lock_that_settles_before_a_contact_is_not_stopped_by_it(tmp_path):
    """The lock integrates in 10 s chunks and locks at the first sample that settles; a contact
    later in the chunk is never reached (the arm is locked and still by then). One cylinder
    unlocked (cyl2): the monitor maps the 8-joint plant to the full order."""
    text = DOCKED_START + """
[[phase]]
kind = "unlock"
cylinders = ["cyl2"]
[[phase]]
kind = "reconfigure"
target = { L2 = 1.289687, alpha2 = 0.5 }
duration = 3.0
[[phase]]
kind = "lock"
[[phase]]
kind = "undock"
[[phase]]
kind = "hold"
duration = 0.5
"""
    runs = {}
    for mode in ("warn", "stop"):
        path = tmp_path / f"{mode}.toml"
        path.write_text(f'on_collision = "{mode}"\n' + text)
        assert cli.main(["run", "--scenario", str(path), "--out", str(tmp_path / mode),
                         "--no-plots"]) == 0
        runs[mode] = np.load(tmp_path / mode / "trajectory.npz")
    assert np.array_equal(runs["warn"]["q"], runs["stop"]["q"])
    d = reference(str(runs["stop"]["model_urdf"])).minima_along(runs["stop"]["q"])
    assert (d > 0).all()  # no contact in any sample, by the tests' own coal reference
