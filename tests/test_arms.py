"""Any reconfigurable arm, described as data (a scenario's ``[arm]`` table): the second shipped
arm (boom7: 7 motors, 4 passive joints in 3 lock groups, one of them a single revolute joint)
and variants of it generated here (a passive joint moved, two lock groups merged, a motor
added), each checked against what nobody here wrote: Eq. (9) against Pinocchio's KKT and
proximal constrained solvers, the free motion's kinetic energy (conserved: no torque, no
gravity, ideal closures), and a reconfiguration against its own target."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import consistent_states
from helpers import builtin, check_contract, listing, run_main, toml

import reconfsim as rs
from reconfsim.arm.description import CANONICAL
from reconfsim.arm.model import default_model_path
from reconfsim.chain.oracles import ProximalWeld, kkt_acceleration
from reconfsim.docked.experiment import prepare

BOOM7 = builtin("boom7-extend")
MOTORS = BOOM7["arm"]["active"]


def variant(edit) -> dict:
    """boom7-extend, changed by ``edit(scenario dict)``."""
    sc = copy.deepcopy(BOOM7)
    edit(sc)
    return sc


def _moved(sc):
    """The knuckle becomes a motor and the wrist's yaw the single passive revolute joint."""
    sc["arm"]["active"] = ["base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch",
                           "knuckle", "wrist_roll", "tool_pitch"]
    sc["arm"]["locks"] = {"boom1": ["ext1"], "boom2": ["roll2", "ext2"], "yaw": ["wrist_yaw"]}
    sc["initial"] = {"theta": [0.0, -0.8, 1.6, -0.8, 0.0, 0.2, 0.3],
                     "psi": {"ext1": 0.9, "roll2": 0.0, "ext2": 0.9, "wrist_yaw": 0.3}}
    sc["target"] = {"psi": {"ext1": 1.3, "roll2": 1.0, "ext2": 1.2, "wrist_yaw": -0.2}}
    sc["estimator"]["initial_error"] = {"wrist_yaw": 0.05}


def _merged(sc):
    """Both booms in one lock group, locked and freed together."""
    sc["arm"]["locks"] = {"booms": ["ext1", "roll2", "ext2"], "knuckle": ["knuckle"]}


def _added(sc):
    """The knuckle becomes an eighth motor: two lock groups, m = 3 < r = 6 < n_a = 8."""
    sc["arm"]["active"] = MOTORS[:4] + ["knuckle"] + MOTORS[4:]
    sc["arm"]["locks"] = {"boom1": ["ext1"], "boom2": ["roll2", "ext2"]}
    theta = BOOM7["initial"]["theta"]
    sc["initial"] = {"theta": theta[:4] + [0.2] + theta[4:],
                     "psi": {"ext1": 0.9, "roll2": 0.0, "ext2": 0.9}}
    sc["target"] = {"psi": {"ext1": 1.35, "roll2": -1.0, "ext2": 1.1}}
    sc["estimator"]["initial_error"] = {"ext1": 0.02, "roll2": 0.05, "ext2": 0.02}


ARMS = {"boom7": lambda sc: None, "passive-moved": _moved, "groups-merged": _merged,
        "motor-added": _added}


def write(folder: Path, sc: dict, name: str = "arm.toml") -> Path:
    path = folder / name
    path.write_text(toml(sc), encoding="utf-8")
    return path


def free(sc: dict, duration: float = 10.0) -> dict:
    """The free motion of the same arm: every group unlocked, no torque, K0 = 2e-3 J."""
    out = {k: sc[k] for k in ("name", "arm", "initial")}
    start = dict(out["initial"]["psi"])
    # mid-range slides: the drift stays inside the joint ranges for the whole run
    out["initial"] = {**out["initial"], "psi": {n: (1.15 if n.startswith("ext") else v)
                                                 for n, v in start.items()}}
    return {**out, "mode": "free", "free": {"kinetic_energy": 2e-3},
            "sim": {"duration": duration, "integrator": "rk4", "dt": 0.005}}


@pytest.mark.parametrize("name", list(ARMS))
def test_eq9_matches_pinocchio_kkt_and_proximal_on_any_arm(tmp_path, name):
    """Eq. (9) on the arm's docked closed chain against pin.forwardDynamics' KKT and
    pin.constraintDynamics, at 40 random consistent states: two exact solvers agree to
    round-off (cond(KKT) ~1e3 times eps on |q''| ~ 10), so 1e-9."""
    exp = prepare(rs.load_scenario(str(write(tmp_path, variant(ARMS[name])))))
    constraint, model = exp.constraint, exp.arm.model
    dyn = rs.ClosedChainDynamics(constraint)
    prox = ProximalWeld(model, constraint.frame, constraint.oM_dock)
    data = model.createData()
    worst = 0.0
    for q, v, tau in consistent_states(constraint, exp.x0[:model.nq], 40, seed=3, spread=0.2):
        qdd = dyn.acceleration(q, v, tau)
        qdd_kkt, _ = kkt_acceleration(model, data, q, v, tau, constraint.frame)
        worst = max(worst, np.abs(qdd - qdd_kkt).max(),
                    np.abs(qdd - prox.acceleration(q, v, tau)).max())
    assert worst < 1e-9, worst


@pytest.mark.parametrize("name", list(ARMS))
def test_free_motion_keeps_its_energy_on_any_arm(tmp_path, name):
    """No torque, no gravity, ideal closures: K is constant. RK4 at 5 ms on motions of
    ~0.05 rad/s has a local error far below 1e-12 K0 per step; what remains is round-off."""
    res = rs.run(write(tmp_path, free(variant(ARMS[name]))))
    s = res.summary
    assert not res.partial, s["message"]
    assert s["duration_s"] == pytest.approx(10.0)
    assert s["std_K_over_K0"] <= 1e-12, s["std_K_over_K0"]
    assert s["max_phi"] <= 1e-10


@pytest.mark.parametrize("name", list(ARMS))
def test_reconfiguration_reaches_its_target_on_any_arm(tmp_path, name):
    """The controller (Eq. 12), the estimator (Eq. 13) and drift compensation on the arm's
    own roles: the target within 1e-5 after 80 s (the slow pole Kp/Kd = 1/6 1/s leaves
    ~1e-6 of a ~1 m/rad step), |Phi| at the Gauss-Newton tolerance, the estimate within 1e-6
    within 3 s."""
    res = rs.run(write(tmp_path, variant(ARMS[name])), out=tmp_path / "out")
    s = res.summary
    assert not res.partial, s["message"]
    assert s["max_abs_final_error"] <= 1e-5, s["final_error"]
    assert s["max_phi"] <= 1e-10
    assert s["estimator"]["time_below_1e-6_s"] <= 3.0
    figures = {p.name for p in (tmp_path / "out" / "figures").iterdir()}
    assert {"fig4_lengths.png", "fig5_twists.png", "fig6_active_angles.png",
            "fig7_torques.png"} <= figures
    arrays = rs.read_result(tmp_path / "out").arrays
    sc = variant(ARMS[name])
    assert [str(n) for n in arrays["active_joints"]] == sc["arm"]["active"]
    assert [str(n) for n in arrays["passive_names"]] == [
        j for group in sc["arm"]["locks"].values() for j in group]


def test_the_canonical_arm_as_data_is_the_builtin_arm(tmp_path):
    """The canonical xacro written out as an [arm] table (its joints' names as labels) runs
    the same unfold as the built-in description, to round-off."""
    arm = {"file": "reconf6.urdf.xacro", "active": list(CANONICAL.active), "ee": "ee",
           "locks": {"cyl1": ["cyl1_length", "cyl1_twist"], "cyl2": ["cyl2_length", "cyl2_twist"]}}
    target = {"L1": 1.9, "alpha1": math.pi, "L2": 1.9, "alpha2": 0.0}
    error = {"L1": 0.05, "alpha1": 0.1, "L2": -0.05, "alpha2": -0.1}
    label = dict(zip(CANONICAL.labels, CANONICAL.passive_joints))
    short = {"duration": 4.0, "dt": 0.005}
    as_data = {"name": "a", "arm": arm, "initial": {"psi": {label[n]: v for n, v in
                                                               CANONICAL.psi0.items()},
                                                      "theta": list(CANONICAL.theta0)},
               "target": {"psi": {label[n]: v for n, v in target.items()}},
               "estimator": {"initial_error": {label[n]: v for n, v in error.items()}},
               "sim": short}
    builtin_arm = {"name": "b", "target": {"psi": target}, "estimator": {"initial_error": error},
                   "sim": short}
    a = rs.run(write(tmp_path, as_data, "a.toml")).arrays
    b = rs.run(write(tmp_path, builtin_arm, "b.toml")).arrays
    assert np.abs(a["q"] - b["q"]).max() < 1e-12
    assert np.abs(a["tau"] - b["tau"]).max() < 1e-9


def _urdf_with(tmp_path: Path, old: str, new: str) -> str:
    """boom7's URDF with one text replaced, written next to the scenario."""
    path = default_model_path().parent / "boom7.urdf.xacro"
    text = rs.expand_urdf({}, path)
    assert old in text
    (tmp_path / "edited.urdf").write_text(text.replace(old, new), encoding="utf-8")
    return "edited.urdf"


def _singular_start(sc):
    """The wrist's roll made passive with the wrist straight: its axis is boom 2's, so roll2
    and wrist_roll move the chain alike and psi cannot be told from theta (sigma_min(A_psi) = 0)."""
    sc["arm"]["active"] = ["base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch",
                           "knuckle", "wrist_yaw", "tool_pitch"]
    sc["arm"]["locks"] = {"boom1": ["ext1"], "boom2": ["roll2", "ext2"], "roll": ["wrist_roll"]}
    sc["initial"] = {"theta": [0.0, -0.8, 1.6, 0.0, 0.0, 0.0, 0.3],
                     "psi": {"ext1": 0.9, "roll2": 0.0, "ext2": 0.9, "wrist_roll": 0.0}}
    sc["target"] = {"psi": {"ext1": 1.0}}
    sc["estimator"] = {}


BAD_ROLES = {
    "unknown joint": (lambda sc, tmp: sc["arm"]["active"].__setitem__(0, "elbow"),
                      "arm.active: unknown joint 'elbow'; allowed: base_yaw, shoulder_pitch"),
    "active and passive": (
        lambda sc, tmp: sc["arm"]["locks"].__setitem__("knuckle", ["wrist_yaw"]),
        "arm.locks.knuckle: joint 'wrist_yaw' is already in arm.active"),
    "two lock groups": (
        lambda sc, tmp: sc["arm"]["locks"].__setitem__("knuckle", ["knuckle", "ext1"]),
        "arm.locks.knuckle: joint 'ext1' is already in arm.locks.boom1"),
    "continuous": (lambda sc, tmp: sc["arm"].__setitem__("file", _urdf_with(
        tmp, '<joint name="knuckle" type="revolute">', '<joint name="knuckle" type="continuous">')),
        "arm.locks.knuckle: joint 'knuckle' is continuous"),
    "floating": (lambda sc, tmp: sc["arm"].__setitem__("file", _urdf_with(
        tmp, '<joint name="knuckle" type="revolute">', '<joint name="knuckle" type="floating">')),
        "arm.locks.knuckle: joint 'knuckle' is floating"),
    "planar": (lambda sc, tmp: sc["arm"].__setitem__("file", _urdf_with(
        tmp, '<joint name="knuckle" type="revolute">', '<joint name="knuckle" type="planar">')),
        "arm.locks.knuckle: joint 'knuckle' is planar"),
    "in no role": (lambda sc, tmp: sc["arm"]["active"].remove("tool_pitch"),
                   "arm: movable joints tool_pitch are in neither arm.active nor arm.locks"),
    "empty lock group": (lambda sc, tmp: sc["arm"]["locks"].__setitem__("knuckle", []),
                         "arm.locks.knuckle: an empty lock group"),
    "m > r": (lambda sc, tmp: sc.__setitem__("dock", {"directions": ["x", "y", "z"]}),
              "dock.directions: Eq. (3) needs m <= r <= n_a; got m = 4 unlocked passive "
              "joints, r = 3"),
    "no ee frame": (lambda sc, tmp: sc["arm"].__setitem__("ee", "gripper"),
                    "arm.ee: no frame 'gripper' in the model"),
    "unobservable psi": (lambda sc, tmp: _singular_start(sc),
                         "initial: at or near a singular configuration"),
    "theta count": (lambda sc, tmp: sc["initial"].__setitem__("theta", [0.0] * 6),
                    "initial.theta: must be 7 angles [rad] (one per motor of arm.active"),
    "unknown group": (lambda sc, tmp: sc.__setitem__("unlock", ["cyl1"]),
                      "unlock: unknown lock group 'cyl1'; allowed: boom1, boom2, knuckle"),
    "psi of a locked group": (
        lambda sc, tmp: (sc.__setitem__("unlock", ["boom1"]),
                         sc.__setitem__("target", {"psi": {"knuckle": 0.1}})),
        "target.psi.knuckle: not allowed here; knuckle belongs to a locked group"),
}


@pytest.mark.parametrize("case", list(BAD_ROLES))
def test_bad_roles_are_refused_in_one_line(work, capsys, case):
    edit, message = BAD_ROLES[case]
    sc = copy.deepcopy(BOOM7)
    edit(sc, work)
    path = write(work, sc)
    before = listing(work)
    rc, out, err = run_main(["run", "--scenario", str(path), "--out", str(work / "out")], capsys)
    assert rc == 2, err
    check_contract(rc, out, err, work / "out", work, before)
    assert f"error: arm.toml: {message}" in err, err


def test_plan_on_any_arm_finds_a_dock_whose_run_keeps_the_margins(tmp_path):
    """boom7's commanded extension breaks the self margin (5 cm) from its dock; the search
    about that dock (the arm's own reach: a 0.8 m box) finds one that keeps every margin, and
    the written scenario, run, keeps the clearance margins the planner traced (coal's GJK to
    ~1e-6 m; the run follows the path within its own lag, so 1 cm) and reaches its target."""
    import tomllib

    out = tmp_path / "planned.toml"
    sc = variant(lambda s: None)  # with an obstacle far off the path: it must go with the plan
    sc["obstacle"] = [{"name": "mast", "shape": "box", "size": [0.2, 0.2, 2.0],
                       "position": [-2.0, -2.0, 1.0]}]
    planned = rs.plan(str(write(tmp_path, sc, "boom7.toml")), write=out)
    assert not planned.result.feasible_here and planned.chosen is not None
    written = tomllib.loads(out.read_text(encoding="utf-8"))
    assert written["arm"]["locks"] == BOOM7["arm"]["locks"]
    assert written["obstacle"] == [{**sc["obstacle"][0], "rpy": [0.0, 0.0, 0.0]}]
    assert written["estimator"]["gain"] == BOOM7["estimator"]["gain"]
    assert written["name"] == "planned"  # run --scenario planned.toml writes runs/planned
    res = rs.run(str(out), out=tmp_path / "run")
    s = res.summary
    assert not res.partial, s["message"]
    assert s["max_abs_final_error"] <= 1e-5
    margins = planned.margins
    assert s["clearance"]["satellite"]["min_m"] >= margins.satellite - 0.01
    assert s["clearance"]["self"]["min_m"] >= min(margins.self,
                                                    planned.chosen.best.self_floor) - 0.01
    assert s["min_sigma_A_theta"] >= margins.sigma_theta - 0.02


def _stowed_reach(arm_table: dict) -> float:
    """An upper bound of the stowed arm's reach from its shoulder [m]: the sum of the distances
    between consecutive joint origins from the second motor to the docking frame, each fixed
    by the geometry once the lock groups are locked at their stowed values (the triangle
    inequality)."""
    import pinocchio as pin

    sc = rs.load_scenario(str(BOOM7_MISSION_PATH))
    arm = rs.load_arm(urdf=sc.arm_urdf, unlocked=(), description=sc.arm,
                      locked_psi=dict(sc.psi0))
    model, data = arm.model, arm.model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    chain = list(range(model.getJointId(sc.arm.active[1]), model.njoints))
    points = [data.oMi[j].translation for j in chain] + [data.oMf[arm.ee_frame].translation]
    return float(sum(np.linalg.norm(b - a) for a, b in zip(points, points[1:])))


BOOM7_MISSION_PATH = Path(rs.__file__).parent / "scenario_files" / "boom7-mission.toml"


@pytest.mark.parametrize("merged", [False, True], ids=["boom7", "groups-merged"])
def test_a_mission_on_any_arm_reaches_beyond_the_stowed_arm(tmp_path, merged):
    """boom7's cycle (approach, dock, unlock, extend, lock, undock, reach), and the same with
    two lock groups merged: the last move ends within 1 mm of a goal farther from the shoulder
    than the stowed arm reaches; no contact on the way."""
    mission = builtin("boom7-mission")
    if merged:
        mission["arm"]["locks"] = {"booms": ["ext1", "roll2", "ext2"], "knuckle": ["knuckle"]}
        unlock = next(p for p in mission["phase"] if p["kind"] == "unlock")
        unlock["groups"] = ["booms", "knuckle"]
    res = rs.run(write(tmp_path, mission, "mission.toml"), out=tmp_path / "out")
    s = res.summary
    assert not res.partial, s["message"]
    reach = s["moves"][-1]
    assert reach["final_ee_error_m"] <= 1e-3
    assert reach["goal_distance_from_shoulder_m"] > _stowed_reach(mission["arm"]) + 0.3
    assert s["max_phi_docked"] <= 1e-10
    target = next(p for p in mission["phase"] if p["kind"] == "reconfigure")["target"]
    for name, value in target.items():  # locked at the target it settled to (the lock's 1e-3)
        assert s["final_psi"][name] == pytest.approx(value, abs=1e-3), name
    assert s["clearance"]["contacts"] == [] and s["clearance"]["self"]["min_m"] > 0


def test_an_obstacle_is_checked_like_the_satellite(tmp_path):
    """A ball put on the axis of boom7's tool drum (a cylinder of radius 1.8 and length 2.5 tube
    radii about the tool body's y axis) at a chosen gap from its end cap: the clearance at the
    start is that gap (coal's GJK to ~1e-6 m), named by the pair; overlapping it, a run with
    on_collision = "stop" stops at once."""
    import pinocchio as pin

    rho, gap, half = 0.05, 0.03, 2.5 * 0.035 / 2
    sc = variant(lambda s: None)
    sc["sim"] = {"duration": 0.2, "dt": 0.005}
    exp = prepare(rs.load_scenario(str(write(tmp_path, sc))))
    model, data = exp.arm.model, exp.arm.model.createData()
    pin.framesForwardKinematics(model, data, exp.x0[:model.nq])
    tool = data.oMf[model.getFrameId("tool_body")]
    for d, expected in ((gap, gap), (-0.02, None)):
        centre = tool.translation + (half + d + rho) * tool.rotation[:, 1]
        sc["obstacle"] = [{"name": "ball", "shape": "sphere", "size": [rho],
                           "position": [float(x) for x in centre]}]
        if expected is None:
            sc["on_collision"] = "stop"
        res = rs.run(write(tmp_path, sc))
        a = res.arrays
        pairs = [str(p) for p in a["clearance_pairs"]]
        if expected is not None:
            assert not res.partial
            assert pairs[int(a["clearance_satellite_pair"][0])] == "tool_body / obstacle_ball"
            assert a["clearance_satellite"][0] == pytest.approx(expected, abs=1e-6)
        else:
            assert res.partial and "obstacle_ball" in res.summary["message"], res.summary


def test_a_sweep_varies_any_arm_and_its_own_keys(tmp_path):
    """A sweep over boom7's own xacro argument and one of its passive joints' targets: every
    point runs, and each row is the run of the same overrides (one loader, one pipeline); a key
    of another arm is refused in one line."""
    import pyarrow.parquet as pq

    from reconfsim.studies import study as studies
    from reconfsim.studies import sweep as sweeps

    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "boom7-extend"\nset = ["sim.duration=10.0", "sim.dt=0.02"]\n'
                    '[grid]\n"arm.args.tube_density" = [1.2, 2.4]\n'
                    '"target.psi.ext1" = [1.2, 1.3]\n', encoding="utf-8")
    summary = sweeps.sweep(str(spec), out=tmp_path / "out", workers=1, progress=False)
    assert summary["computed"] == 4 and summary["ok"] == 4, summary
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pydict()
    assert rows["status"] == ["ok"] * 4
    for density, ext1, err in zip(rows["arm.args.tube_density"], rows["target.psi.ext1"],
                                  rows["final_error.ext1"]):
        single = rs.run("boom7-extend", ["sim.duration=10.0", "sim.dt=0.02",
                                         f"arm.args.tube_density={density!r}",
                                         f"target.psi.ext1={ext1!r}"])
        # a worker pins BLAS to one thread: LAPACK's sums in another order (boom7's r < n law
        # takes a pseudo-inverse), round-off the 10 s run carries to ~1e-12 of the value
        assert single.summary["final_error"]["ext1"] == pytest.approx(err, rel=1e-9)
    # a table of theta by motor: its keys are the motors
    base = variant(lambda sc: sc["initial"].__setitem__("theta", dict(zip(
        MOTORS, sc["initial"]["theta"]))))
    write(tmp_path, base, "by_motor.toml")
    spec.write_text(f'scenario = "{tmp_path / "by_motor.toml"}"\n'
                    '[grid]\n"initial.theta.wrist_yaw" = [0.3, 0.35]\n', encoding="utf-8")
    assert len(sweeps.resolve_points(studies.load(str(spec)))) == 2
    spec.write_text(f'scenario = "{tmp_path / "by_motor.toml"}"\n'
                    '[grid]\n"initial.theta.ext1" = [0.3]\n', encoding="utf-8")
    with pytest.raises(rs.ReconfsimError, match="allowed: initial.theta.base_yaw"):
        studies.load(str(spec))
    spec.write_text('scenario = "boom7-extend"\n[grid]\n"target.psi.L1" = [1.2]\n',
                    encoding="utf-8")
    with pytest.raises(rs.ReconfsimError, match="grid.target.psi.L1: unknown key; allowed: "
                       "target.psi.ext1, target.psi.roll2"):
        sweeps.sweep(str(spec), out=tmp_path / "out2", workers=1, progress=False)


def test_the_shoulder_and_the_elbow_are_counted_along_the_chain(tmp_path):
    """The reach is measured from the second motor and the assembly mode is the sign of the
    third, both along the chain: listing the motors in another order changes neither."""
    from reconfsim.arm import motion
    from reconfsim.planning.planner import Continuation

    def swapped(sc):
        a = sc["arm"]["active"]
        a[1], a[2], a[3] = a[3], a[1], a[2]   # wrist_pitch, shoulder_pitch, elbow_pitch
        t = sc["initial"]["theta"]
        t[1], t[2], t[3] = t[3], t[1], t[2]

    arms = [prepare(rs.load_scenario(str(write(tmp_path, variant(e), f"{k}.toml"))))
            for k, e in enumerate((lambda sc: None, swapped))]
    # on the locked arm, as a mission's moves measure it (the slides at their stowed 0.9 m)
    shoulders = [motion.shoulder_position(motion.locked_arm(
        e.arm.urdf, e.scenario.psi0, (0.0, 0.0, 0.0), e.arm.description)) for e in arms]
    np.testing.assert_array_equal(shoulders[0], shoulders[1])
    conts = [Continuation(e.arm, e.constraint, e.clearance) for e in arms]
    assert [c.elbow for c in conts] == ["elbow_pitch", "elbow_pitch"]
    assert [c.elbow_index for c in conts] == [2, 3]
