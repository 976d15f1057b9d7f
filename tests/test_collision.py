"""Clearance (reconfsim.arm.collision): coal's signed distances against analytic ones, the pair rule,
and the unfold's contacts in a run's summary."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from coal_reference import CONSTANT_TOL, random_configurations, reference

import reconfsim as rs
from reconfsim.arm.collision import Clearance, contact_intervals, reference_q

# coal's GJK/EPA tolerance is 1e-6 (relative to the shapes' sizes of ~1 m): 1e-5 m covers it.
DIST_TOL = 1e-5
# EPA's penetration depth between two curved shapes (a tube through a drum) stops on a polytope
# of the Minkowski difference: measured 6e-4 m short for 0.12 m here; allow 1e-3 m.
EPA_CURVED_TOL = 1e-3
D1, R_TUBE, OUTER = 0.2, 0.04, 0.95       # th2 height, link-1 outer tube radius and length [m]
TOP = -0.08                               # satellite box's top face, z in B [m]
R_DRUM, L_DRUM = 0.08, 0.12               # shoulder drum radius and length [m]


@pytest.fixture(scope="module")
def big_satellite():
    """The canonical arm on a 4 m satellite: link 1's closest point is always over its top."""
    arm = rs.load_arm({"satellite_size": 4.0})
    return arm, Clearance(arm)


def _pair(clearance: Clearance, first: str, second: str) -> int:
    return next(k for k, p in enumerate(clearance.pairs) if p.names == (first, second))


def _q(arm, th2: float) -> np.ndarray:
    theta = [0.0, th2, 0.3, 0.2, 0.1, 0.0]
    return arm.q_from(theta, [1.0, 0.4, 1.3, 0.2])


@pytest.mark.parametrize("th2", [0.0, 0.15, 0.2, 0.5, 0.8])
def test_tube_to_box_matches_the_analytic_distance(big_satellite, th2):
    """Link 1's outer tube (a cylinder from th2 along x_link1) pitched down by th2 over the box:
    its lowest point is the far rim, z = d1 - OUTER sin th2 - R cos th2; above the face the
    distance is z - TOP, below it the penetration depth TOP - z (the box is wide, so the
    shortest way out is along the face normal)."""
    arm, cl = big_satellite
    z_low = D1 - OUTER * math.sin(th2) - R_TUBE * math.cos(th2)
    d = cl.distances(_q(arm, th2))[_pair(cl, "link1_outer_tube", "base_link")]
    assert d == pytest.approx(z_low - TOP, abs=DIST_TOL)


def test_tube_over_shoulder_drum_matches_the_analytic_distance(big_satellite):
    """Link 1 level (th2 = 0): the tube's underside at d1 - R over the drum's top face."""
    arm, cl = big_satellite
    d = cl.distances(_q(arm, 0.0))[_pair(cl, "link1_outer_tube", "shoulder_yaw")]
    assert d == pytest.approx((D1 - R_TUBE) - L_DRUM / 2, abs=DIST_TOL)
    # pointing straight down, the tube goes through the drum: it gets out sideways
    d = cl.distances(_q(arm, math.pi / 2))[_pair(cl, "link1_outer_tube", "shoulder_yaw")]
    assert d == pytest.approx(-(R_DRUM + R_TUBE), abs=EPA_CURVED_TOL)


def _all_pairs(arm):
    """Every pair of geometries on different joints, in a fresh GeometryModel (independent of
    the rule), with the distances at q."""
    gm = arm.collision_model.copy()
    gm.removeAllCollisionPairs()
    names = {}
    for i, j in itertools.combinations(range(gm.ngeoms), 2):
        gi, gj = gm.geometryObjects[i], gm.geometryObjects[j]
        if gi.parentJoint != gj.parentJoint:
            gm.addCollisionPair(pin.CollisionPair(i, j))
            names[len(names)] = {arm.model.frames[gi.parentFrame].name,
                                 arm.model.frames[gj.parentFrame].name}
    data, gdata = arm.model.createData(), pin.GeometryData(gm)

    def at(q):
        pin.computeDistances(arm.model, data, gm, gdata, q)
        return {frozenset(names[k]): r.min_distance for k, r in enumerate(gdata.distanceResults)}
    return at


def test_pair_rule_keeps_contacts_a_motion_makes(arm):
    """The pairs a motion can bring into contact are checked; the excluded ones are nested in
    one link, constant, or touch at the stowed reference by construction."""
    cl = Clearance(arm)
    checked = {frozenset(p.names) for p in cl.pairs}
    for pair in (("link1_outer_tube", "base_link"), ("link1_outer_tube", "shoulder_yaw"),
                 ("link2_outer_tube", "link1_outer_tube"), ("wrist_yaw", "cyl2_housing")):
        assert frozenset(pair) in checked, pair
    at = _all_pairs(arm)
    ref = at(reference_q(arm))
    for label, reason in cl.excluded.items():
        key = frozenset(label.split(" / "))
        if reason.startswith("meet at"):
            assert ref[key] <= 0.0, label
    assert cl.excluded["shoulder_yaw / base_link"] == "constant distance"
    assert ref[frozenset(("shoulder_yaw", "base_link"))] == pytest.approx(0.02, abs=DIST_TOL)
    assert cl.excluded["link1_distal_inner_tube / link1_outer_tube"] == "same link"
    # every checked pair's distance does change with the motion
    rng = np.random.default_rng(3)
    lo, hi = arm.model.lowerPositionLimit, arm.model.upperPositionLimit
    qs = np.clip(lo + (hi - lo) * rng.random((20, arm.model.nq)), -math.pi, math.pi)
    d = np.array([cl.distances(q) for q in qs])
    assert (np.ptp(d, axis=0) > 1e-4).all()


# Clearance's coal calls keep coal's default GJK tolerance (1e-6): against the reference's GJK run
# to 1e-10 they stop up to 4.1e-6 m short (measured over 900 random configurations): 1e-5 m.
REFERENCE_TOL = 1e-5
# EPA's depth between two curved shapes stops on a polytope of their Minkowski difference: two
# calls with different starting guesses gave depths up to 3.5e-4 of the depth apart (3.8e-5 m at
# 0.109 m, a tube through a drum); penetrations get 1e-3 of their depth on top.
EPA_REL = 1e-3
RESAMPLED = 300  # random configurations (the pair rule itself samples 48)


def test_every_constant_distance_exclusion_is_constant(arm):
    """Each pair the rule drops as "constant distance" keeps its distance, to coal's GJK scatter
    (CONSTANT_TOL, 1e-6 m), over 300 fresh configurations uniform in the full URDF ranges (the
    rule samples 48 in [-pi, pi]); a real dependence moves a distance by centimetres."""
    ref = reference(arm.urdf)
    index = {ref.names(p): p for p in itertools.combinations(range(len(ref.body)), 2)}
    constant = [label for label, why in Clearance(arm).excluded.items()
                if why == "constant distance"]
    assert len(constant) >= 5  # the drums on their mounts and the wrist's drums
    pairs = [index[frozenset(label.split(" / "))] for label in constant]
    d = np.array([ref.distances(q, pairs)
                  for q in random_configurations(ref.model, RESAMPLED, seed=271)])
    varying = {k: v for k, v in zip(constant, np.ptp(d, axis=0)) if not v < CONSTANT_TOL}
    assert not varying, varying


def test_clearance_minima_equal_an_all_pairs_coal_reference(arm):
    """Clearance's satellite and self minima at 300 random configurations (full URDF ranges)
    equal those of every pair kept by the tests' own rule (tests/coal_reference.py: rigid groups
    from the URDF tree, the joints' design contacts written out, constant pairs found by its own
    sampling), each distance a fresh coal call. A pair the module drops that the rule keeps
    shows as a minimum the module misses."""
    ref = reference(arm.urdf)
    cl = Clearance(arm)
    Q = random_configurations(ref.model, RESAMPLED, seed=272)
    expected = ref.minima_along(Q)
    got = np.array([cl.minima(q) for q in Q])
    missing = {ref.names(p) for p in ref.pairs} - {frozenset(p.names) for p in cl.pairs}
    excess = np.abs(got - expected) - (REFERENCE_TOL + EPA_REL * np.maximum(-expected, 0.0))
    worst = excess.max(axis=0)  # satellite, self [m] beyond the tolerance
    assert worst.max() <= 0.0, (worst, missing)
    # the sample is not vacuous: contacts of both kinds, and clear configurations
    assert (expected < 0).any(axis=0).all() and (expected > 0).any(axis=0).all()


def test_contact_intervals_from_distances():
    """Runs of d < 0 become intervals with their deepest point."""
    from reconfsim.arm.collision import ClearanceSamples, Pair

    t = np.arange(8) * 0.5
    d = np.array([[0.1, 1], [-0.1, 1], [-0.3, 1], [0.2, 1], [0.1, -0.2], [-0.05, -0.1],
                  [0.1, 1], [0.1, 1]], float)
    s = ClearanceSamples(d[:, 0], d[:, 1], np.zeros(8, int), np.ones(8, int), d)
    pairs = [Pair(1, 0, ("a", "base_link"), True), Pair(2, 1, ("b", "a"), False)]
    out = contact_intervals(t, s, pairs)
    assert [(c["bodies"], c["start_s"], c["end_s"], c["max_depth_m"]) for c in out] == [
        (["a", "base_link"], 0.5, 1.0, 0.3), (["b", "a"], 2.0, 2.5, 0.2),
        (["a", "base_link"], 2.5, 2.5, 0.05)]


def _run(tmp_path, *extra):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "reconfsim", "run", "--scenario", "unfold",
                        "--no-plots", "--out", str(out), *extra], capture_output=True,
                       text=True, timeout=300)
    return r, out


def test_unfold_reports_link1_in_the_satellite(tmp_path):
    """The paper's unfold drives link 1 into the satellite from about 5.2 s (PHYSICS.md sec. 7)
    and the shoulder drum into link 1 later; the summary says so, the arrays agree."""
    r, out = _run(tmp_path, "--set", "sim.duration=12")
    assert r.returncode == 0, r.stderr
    # about 5.2 s as the issue measured it with the derivative on psi_hat'; 5.33 s with it on the
    # measured rate Q theta' (issue 10), which moves the early transient slightly
    assert "CONTACT         link1_outer_tube / base_link from 5.3" in r.stdout
    s = json.loads((out / "summary.json").read_text())
    c = s["clearance"]
    first = c["contacts"][0]
    assert first["bodies"] == ["link1_outer_tube", "base_link"] and first["satellite"]
    assert 5.1 <= first["start_s"] <= 5.4
    assert any(x["bodies"] == ["link1_outer_tube", "shoulder_yaw"] and 8.7 < x["start_s"] < 9.4
               for x in c["contacts"])
    with np.load(out / "trajectory.npz") as npz:
        t, sat, q = npz["t"], npz["clearance_satellite"], npz["q"]
    i = np.flatnonzero(sat < 0)[0]
    assert t[i] == first["start_s"]
    # the same depth from an independent GeometryModel with every pair
    arm = rs.load_arm()
    at = _all_pairs(arm)
    k = int(np.argmin(sat))
    assert sat.min() == c["satellite"]["min_m"]
    # (GJK/EPA warm starts differ between the two models: within their tolerance)
    assert at(q[k])[frozenset(c["satellite"]["pair"])] == pytest.approx(sat[k], abs=DIST_TOL)


def test_trajectory_clearance_equals_every_pair_exactly(arm):
    """along() skips pairs by a Lipschitz bound: its minima and contacts equal those of every
    checked pair computed at every sample (the reference) along a fast, large motion, and where
    the arm holds still (repeated samples: every bound is tight there)."""
    cl = Clearance(arm)
    t = np.concatenate((np.zeros(20), np.linspace(0.0, 1.0, 200)))  # still, then moving
    q0, q1 = reference_q(arm), reference_q(arm)
    q1[arm.active] += [1.2, 1.6, -0.9, 0.8, 1.0, -1.5]  # swings link 1 through the satellite
    Q = q0 + np.outer(t, q1 - q0)
    fast = cl.along(Q)
    full = np.array([cl.distances(q) for q in Q])
    sat, own = full[:, cl.satellite_mask].min(axis=1), full[:, ~cl.satellite_mask].min(axis=1)
    assert (sat < 0).any() and (sat > 0).any()  # the motion makes and breaks a contact
    np.testing.assert_allclose(fast.satellite, sat, atol=DIST_TOL)
    np.testing.assert_allclose(fast.self, own, atol=DIST_TOL)
    assert np.array_equal(np.nan_to_num(fast.distances, nan=1.0) < 0, full < 0)


def test_on_collision_stop_ends_the_run_partial(tmp_path):
    r, out = _run(tmp_path, "--set", "on_collision=\"stop\"")
    assert r.returncode == 3, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["partial"] and "contact at t = " in s["message"]
    assert "link1_outer_tube / base_link" in s["message"]
    # checked every 0.1 s (and at every Radau step): stops within a few tenths of the contact
    # the contact starts at 5.33 s (5.2 s with the derivative on psi_hat', before issue 10)
    assert 5.3 <= s["duration_s"] <= 5.3 + 0.5
    assert s["clearance"]["contacts"][0]["start_s"] == pytest.approx(5.33, abs=0.1)


def test_on_collision_bad_value(tmp_path):
    r, out = _run(tmp_path, "--set", "on_collision=\"maybe\"")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "on_collision: must be one of" in r.stderr
    assert not out.exists()


def test_lever_bound_holds_and_is_tight(arm):
    """|d_k(q + dq) - d_k(q)| <= levers[k] . |dq| (what along() relies on) at random q and
    steps; the largest ratio is near 1, so the bound is not vacuous. GJK's 1e-6 m scatter over
    steps of ~1e-2 m allows ratios up to 1 + 1e-3."""
    from reconfsim.arm.collision import _sample_configurations

    cl = Clearance(arm)
    W = cl._levers()
    rng = np.random.default_rng(5)
    worst = 0.0
    for q in _sample_configurations(arm.model, 150, seed=7):
        dq = 1e-2 * rng.normal(size=arm.model.nq)
        bound = (np.abs(dq) * W).sum(axis=1)
        worst = max(worst, (np.abs(cl.distances(q + dq) - cl.distances(q)) / bound).max())
    print(f"largest |dd| / bound: {worst:.3f}")
    assert 0.6 < worst <= 1.0 + 1e-3


def test_replay_draws_bodies_in_contact_red(tmp_path):
    """The replay's keyframes swap a part for its red copy exactly while it is in contact."""
    from reconfsim.output.replay import viewer as viz

    r, out = _run(tmp_path, "--set", "sim.duration=7")
    assert r.returncode == 0, r.stderr
    run = viz.load_run(out)
    server = viz.MeshcatServer()
    try:
        scene = viz.Scene(server.vis, run.arm, run.dock, run.q_hat is not None)
        idx = viz.replay_frames(run.t)
        anim = scene.animation(run, idx, 1.0)
    finally:
        server.close()
    clips = {p.lower(): c for p, c in anim.clips.items()}
    red = clips["/meshcat/contact/visuals/link1_outer_tube_0"].tracks["visible"]
    normal = clips["/meshcat/arm/visuals/link1_outer_tube_0"].tracks["visible"]
    times = run.t[idx]
    shown = np.array(red.values, bool)
    assert list(red.frames) == list(times) and not (shown & np.array(normal.values, bool)).any()
    with np.load(out / "trajectory.npz") as npz:
        first = npz["t"][np.flatnonzero(npz["clearance_satellite"] < 0)[0]]
    assert not shown[times < first].any() and shown[times >= first].all()
    assert "/meshcat/contact/visuals/wrist_roll_0" not in clips  # never in contact


def test_clearance_figure_is_written(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "reconfsim", "run", "--scenario", "unfold",
                        "--set", "sim.duration=1", "--out", str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    png = out / "figures" / "clearance.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
