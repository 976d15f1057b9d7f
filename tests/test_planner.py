"""Setpoint paths and their tracking (reconfsim.arm.setpoint, the tracking law), and the planner
(reconfsim.planning.planner): a refused plan, a found plan simulated within its margins."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import reconfsim as rs
from reconfsim.arm.setpoint import QuinticPath
from reconfsim.chain.stepping import IntegratorSettings, simulate
from reconfsim.docked.experiment import prepare
from reconfsim.output.store import with_psi
from reconfsim.scenarios.arm import from_dict


def test_quintic_path_passes_its_waypoints_at_the_speed_limit():
    """psi_d hits every waypoint at its knot with zero rate; psi_d' is the derivative of psi_d
    (central differences, O(h^2) ~ 1e-8 here); the limiting coordinate peaks at its limit."""
    points = np.array([[1.0, 0.0], [1.5, 1.0], [1.5, -0.5]])
    limit = np.array([0.1, 0.2])
    path = QuinticPath.through(points, limit)
    # segment 1: L needs 1.875 * 0.5 / 0.1 = 9.375 s, alpha 1.875 * 1 / 0.2: L limits
    assert path.times == pytest.approx([0.0, 9.375, 9.375 + 1.875 * 1.5 / 0.2])
    for tk, p in zip(path.times, points):
        psi, rate = path(tk)
        assert psi == pytest.approx(p, abs=1e-15) and rate == pytest.approx(0.0, abs=1e-15)
    t = np.linspace(0.01, path.duration - 0.01, 500)
    h = 1e-4
    psi_d, rate = path.sample(t)
    fd = (path.sample(t + h)[0] - path.sample(t - h)[0]) / (2 * h)
    assert np.abs(fd - rate).max() < 1e-7
    assert np.abs(rate[t < 9.375, 0]).max() == pytest.approx(0.1, rel=1e-4)
    assert np.abs(rate[t > 9.375, 1]).max() == pytest.approx(0.2, rel=1e-4)
    assert (np.abs(rate) <= limit * (1 + 1e-12)).all()


def _tracking(duration=1.0, integrator="rk4", **target):
    # unsaturated: the tests compare the law itself (random rates would clip the wrist motors)
    raw = {"target": {"psi": {"L1": 1.3, "alpha1": 0.4, "L2": 1.2, "alpha2": 0.1},
                      "speed_limit": 0.5, **target},
           "control": {"saturate": False},
           "sim": {"duration": duration, "integrator": integrator}}
    return prepare(from_dict(raw, "test.toml"))


def test_tracking_torque_is_the_pd_on_the_setpoint_error():
    """tau = pinv(P_aa) P_ap u + g_theta with u = -Kp (psi_hat - psi_d(t)) - Kd (Q theta' -
    psi_d'(t)): its projection P [tau; 0] equals P [0; u] (G = 0), Eq. (12) corrected with the
    derivative on the measured kinematic rate Q theta' = -pinv(A_psi) A_theta theta' (numpy), and
    psi_d(t) from the path."""
    exp = _tracking()
    system, arm, c = exp.system, exp.arm, exp.constraint
    law, th, ps = system.law, arm.active, arm.passive
    rng = np.random.default_rng(0)
    for t in (0.3, 0.75, 1.2):
        q = exp.x0[:system.nq].copy()
        q, v, _ = c.project(q + 0.05 * rng.normal(size=system.nq), rng.normal(size=system.nv))
        psi_hat = q[ps] + 0.01 * rng.normal(size=system.k)
        x = np.concatenate((q, v, psi_hat))
        q_hat = q.copy()
        q_hat[ps] = psi_hat
        A = c.velocity_jacobian(q_hat)
        rate = -np.linalg.pinv(A[:, ps]) @ A[:, th] @ v[th]  # Q theta', the measured rate
        psi_d, rate_d = law.path(t)
        assert np.abs(rate_d).max() > 0.05  # mid-path: the rate term matters
        u = np.zeros(system.nv)
        u[ps] = -law.kp * (psi_hat - psi_d) - law.kd * (rate - rate_d)
        tau, _ = system.control(x, t)
        P = rs.projector(A)
        assert np.abs(P @ tau - P @ u).max() < 1e-9 * np.abs(u).max()


def test_time_reaches_every_stage_rk4_keeps_its_order():
    """With a time-dependent setpoint, RK4's error falls ~16x per halving of h only if every
    stage sees its own time (a setpoint held over the step would make it first order)."""
    exp = _tracking()
    end = {}
    for h in (0.008, 0.004, 0.002):
        traj = simulate(exp.system, exp.x0, 0.96, IntegratorSettings("rk4", dt=h))
        end[h] = traj.x[-1]
    ratio = np.abs(end[0.008] - end[0.004]).max() / np.abs(end[0.004] - end[0.002]).max()
    assert 12 < ratio < 24


@pytest.mark.parametrize("integrator", ["adaptive", "radau"])
def test_integrators_agree_on_a_tracked_path(integrator):
    """Dormand-Prince and Radau on the same path end where RK4 at 2 ms does (their tolerances:
    ~1e-6 for Radau at rtol 1e-5, far less for Dormand-Prince at 1e-9)."""
    exp = _tracking(duration=2.0)
    ref = simulate(exp.system, exp.x0, 2.0, IntegratorSettings("rk4", dt=0.002)).x[-1]
    got = simulate(exp.system, exp.x0, 2.0, IntegratorSettings(integrator, dt=0.002)).x[-1]
    assert np.abs(got - ref).max() < (1e-5 if integrator == "radau" else 1e-8)


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_plan_refuses_the_canonical_dock_and_its_end_is_where_the_unfold_ends():
    """From the canonical dock every path ends with link 1 in the satellite (PHYSICS.md sec. 7):
    the plan says so in one line and exits 1; the continuation's theta at the target equals the
    final state of the simulated unfold (an independent solver: the closed-loop dynamics,
    settled to ~1e-6), so the refusal is about the configuration the arm really reaches."""
    from reconfsim.planning import planner

    r = _cli("plan", "--scenario", "unfold", "--no-dock-search")
    assert r.returncode == 1, r.stderr
    line = next(x for x in r.stdout.splitlines() if "no path from this dock" in x)
    assert "ends in an assembly mode colliding with the satellite (th3 > 0" in line
    sc = rs.load_scenario("unfold")
    res = planner.plan(sc, search_docks=False)
    given = res.here.tried[0]
    assert given.complete and given.end["satellite"] < -0.3
    run = rs.run(sc)
    theta_sim = run.trajectory.x[-1, run.experiment.arm.active]
    assert np.abs(given.theta_end - theta_sim).max() < 1e-4


def test_plan_finds_a_dock_whose_run_keeps_the_margins(tmp_path):
    """A dock found by the search (here a one-point region at the issue's (1.6, 0.2, 1.0) m),
    written as a scenario and simulated: the run keeps the planned margins and follows the
    path; the self margin is the start's own clearance (the stowed elbow, 1.2 cm)."""
    out = tmp_path / "planned.toml"
    r = _cli("plan", "--scenario", "unfold", "--dock-region", "x=1.6:1.6,y=0.2:0.2,z=1.0:1.0",
             "--write", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "no path from this dock" in r.stdout and out.is_file()
    # the planner prefers the commanded target to a 2 pi equivalent when both keep the margins
    import tomllib

    assert tomllib.loads(out.read_text())["target"]["psi"] == {
        "L1": 1.9, "alpha1": math.pi, "L2": 1.9, "alpha2": 0.0}
    _run_keeps_margins(str(out), tmp_path / "run")


def test_builtin_unfold_safe_keeps_its_margins(tmp_path):
    """The issue's acceptance on `run --scenario unfold-safe`, recomputed from its files."""
    _run_keeps_margins("unfold-safe", tmp_path / "run")


PSI_NAMES = ("L1", "alpha1", "L2", "alpha2")
CYLINDER_JOINTS = ("cyl1_length", "cyl1_twist", "cyl2_length", "cyl2_twist")  # psi's order
MARGIN = 0.05  # the planner's satellite and self margins [m] (planner.Margins)


def _quintic_path(spec: dict):
    """psi_d(t) and psi_d''(t) of a scenario's [target] path, written out here: straight
    segments through the waypoints, each a quintic 10 s^3 - 15 s^4 + 6 s^5 whose duration puts
    the limiting coordinate's peak rate (15/8 of its mean) at its speed limit."""
    psi0 = np.array([spec["initial"]["psi"][n] for n in PSI_NAMES])
    points = [psi0]
    for w in spec["target"].get("waypoints", []) + [spec["target"]["psi"]]:
        points.append(np.array([w.get(n, points[-1][i]) for i, n in enumerate(PSI_NAMES)]))
    limit = np.array([spec["target"]["speed_limit"][n] for n in PSI_NAMES])
    durations = [15 / 8 * np.max(np.abs(b - a) / limit) for a, b in zip(points, points[1:])]
    knots = np.concatenate(([0.0], np.cumsum(durations)))

    def at(t):
        k = min(int(np.searchsorted(knots, t, side="right")) - 1, len(durations) - 1)
        s = min((t - knots[k]) / durations[k], 1.0)
        step = points[k + 1] - points[k]
        return (points[k] + step * (10 * s**3 - 15 * s**4 + 6 * s**5),
                step * (60 * s - 180 * s**2 + 120 * s**3) / durations[k]**2)
    return at, knots[-1], points[-1]


def _link_of_joint(model) -> list[int]:
    """Per joint, the active joint whose link its body belongs to (0: the satellite). A link is
    the bodies between two active joints (PHYSICS.md sec. 7): a cylinder's twist and slide act
    inside it."""
    out = [0] * model.njoints
    for j in range(1, model.njoints):
        out[j] = j if model.names[j] in rs.CANONICAL.active else out[model.parents[j]]
    return out


def _run_keeps_margins(scenario: str, res) -> None:
    """Run a planned scenario and check, from its saved q alone, what the plan promised: the
    margins recomputed with a model, Jacobians and coal distances built here from the saved URDF
    (not the run's own clearance and sigma arrays), the path tracked to within its inertial lag,
    and the error after the path decaying at the loop's slow pole."""
    import tomllib

    import pinocchio as pin

    from reconfsim import scenarios

    spec = tomllib.loads(scenarios.resolve(scenario).read_text())
    r = _cli("run", "--scenario", scenario, "--out", str(res), "--no-plots")
    assert r.returncode == 0, r.stderr
    with np.load(res / "trajectory.npz") as d:
        d = {k: d[k] for k in d.files}
    assert "psi" not in d  # q's passive columns are not stored twice
    d = with_psi(d)
    urdf = str(d["model_urdf"])
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    names = [str(n) for n in d["joint_names"]]
    active = [names.index(n) for n in rs.CANONICAL.active]
    passive = [names.index(n) for n in CYLINDER_JOINTS]
    ee = model.getFrameId(str(d["ee_frame"]))
    t, q, psi = d["t"], d["q"], d["psi"]
    assert np.array_equal(psi, q[:, passive])

    # sigma_min of A_theta, A_psi (A = the EE Jacobian in LOCAL, the dock being all six rows)
    # 50 ms apart: the joints move <= 7 mrad (peak 0.14 rad/s) between samples, and a
    # distance near its minimum (quadratic there) is missed by ~1e-5 m at most
    every = np.arange(0, len(t), 10)
    sigma = np.empty((len(every), 2))
    inertia_lag = np.empty(len(every))
    path, t_path, target = _quintic_path(spec)
    kp, kd = spec["control"]["kp"], spec["control"]["kd"]
    lag = np.empty(len(every))
    for row, k in enumerate(every):
        pin.computeJointJacobians(model, data, q[k])
        A = pin.getFrameJacobian(model, data, ee, pin.LOCAL)
        sigma[row] = [np.linalg.svd(A[:, cols], compute_uv=False).min()
                      for cols in (active, passive)]
        # closed-chain inertia in psi: q' = Z psi' with theta' = -A_theta^-1 A_psi psi'
        Z = np.zeros((model.nv, 4))
        Z[active] = -np.linalg.solve(A[:, active], A[:, passive])
        Z[passive] = np.eye(4)
        M = pin.crba(model, data, q[k])
        M = np.triu(M) + np.triu(M, 1).T
        psi_d, acc_d = path(t[k])
        inertia_lag[row] = np.linalg.norm(Z.T @ M @ Z @ acc_d) / kp
        lag[row] = np.linalg.norm(psi[k] - psi_d)
        # the saved setpoint is this path (its knots and quintic, to round-off)
        assert np.abs(d["psi_setpoint"][k] - psi_d).max() < 1e-12
    assert sigma[:, 0].min() >= 0.2 and sigma[:, 1].min() >= 0.3  # planner.Margins
    # the saved arrays are these values (LAPACK's SVD both ways: round-off)
    np.testing.assert_allclose(d["sigma_min_A_theta"][every], sigma[:, 0], rtol=1e-12)
    np.testing.assert_allclose(d["sigma_min_A_psi"][every], sigma[:, 1], rtol=1e-12)

    # tracking: for M e'' + Kd e' + Kp e = -M psi_d'' (e = psi - psi_d, M constant, overdamped)
    # every modal impulse response is positive with integral 1/Kp, so |e| <= max |M psi_d''|/Kp:
    # the error is the inertial lag (measured 0.83 of it). 1.25 allows for M_psi(q) changing
    # along the path and the neglected velocity terms (|psi'| <= 0.1); below half of it the
    # plant would lack its inertia (a law without the setpoint rate would lag 20x more).
    assert 0.5 * inertia_lag.max() <= lag.max() <= 1.25 * inertia_lag.max()

    # after the path the error decays at the closed loop's slow pole, Kp/Kd (plus O(M Kp/Kd^2)
    # for the inertia): at least at 0.9 Kp/Kd (measured 1.00-1.04 Kp/Kd per coordinate)
    i_end = int(np.searchsorted(t, t_path))
    assert t[-1] - t_path > 30.0
    e_end, e_final = np.abs(psi[i_end] - target).max(), np.abs(psi[-1] - target).max()
    assert e_final <= e_end * math.exp(-0.9 * kp / kd * (t[-1] - t_path))
    i20 = int(np.searchsorted(t, t[-1] - 20.0))
    rate = np.log(np.abs(psi[i20] - target) / np.abs(psi[-1] - target)) / (t[-1] - t[i20])
    assert np.all((0.95 * kp / kd <= rate) & (rate <= 1.15 * kp / kd)), rate

    # the telescoping envelope, where the collision geometry is a physical arm (PHYSICS.md sec.
    # 7): L in [1.0, 1.95] m. The start is its lower edge; the coupled motion's lag moves the
    # lengths a fraction of a mm below it, and 1 mm of tube past a joint is 2 % of the margins.
    lengths = psi[:, [0, 2]]
    assert lengths.min() >= 1.0 - 1e-3 and lengths.max() <= 1.95
    # active joints 0.3 rad (planner.Margins.joint) inside the URDF's limits
    lo, hi = model.lowerPositionLimit[active], model.upperPositionLimit[active]
    assert np.minimum(q[:, active] - lo, hi - q[:, active]).min() >= 0.3

    # clearance: every pair of the URDF's collision geometries by coal, rules from PHYSICS.md
    # sec. 7 written here: no pair inside one link; the satellite and every pair of links not
    # joined by one joint keep the 5 cm margin; two links joined by one joint stay clear and
    # not closer than min(their start clearance, 5 cm), unless they touch at the start (they
    # meet at their joint by construction). The shoulder's two drums (th1's and th2's bodies)
    # turn about their own axes 2 cm and 20 cm above the satellite: design dimensions, checked
    # constant.
    gm = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.COLLISION)
    gm.addAllCollisionPairs()
    gd = pin.GeometryData(gm)
    link = _link_of_joint(model)
    objs = gm.geometryObjects
    pairs = [(link[objs[p.first].parentJoint], link[objs[p.second].parentJoint])
             for p in gm.collisionPairs]
    drums = [{model.frames[objs[i].parentFrame].name for i in (p.first, p.second)} & {
        "shoulder_yaw", "link1"} for p in gm.collisionPairs]
    D = np.empty((len(every), len(pairs)))
    for row, k in enumerate(every):
        pin.computeDistances(model, data, gm, gd, q[k])
        D[row] = [x.min_distance for x in gd.distanceResults]
    # coal's GJK/EPA between curved shapes converges to ~1e-6 m: two call sequences (other
    # warm starts) differ by up to 1.3e-6 m here
    GJK = 1e-5
    satellite = []
    for j, (la, lb) in enumerate(pairs):
        if la == lb:
            continue
        if 0 in (la, lb):
            if drums[j]:
                assert np.ptp(D[:, j]) < 1e-5 and D[:, j].min() > 0.0
            else:
                satellite.append(j)
                assert D[:, j].min() >= MARGIN - GJK
        elif link[model.parents[la]] != lb and link[model.parents[lb]] != la:
            assert D[:, j].min() >= MARGIN - GJK
        elif D[0, j] > 0.0:
            # the run lags the quasi-static plan by ~1 cm (above): 1 mm of that on a distance
            assert D[:, j].min() >= min(D[0, j], MARGIN) - 1e-3 and D[:, j].min() > 0.0
    assert len(satellite) == 10  # every arm geometry but the two drums
    # the saved satellite clearance is the minimum over these pairs
    np.testing.assert_allclose(d["clearance_satellite"][every], D[:, satellite].min(axis=1),
                               rtol=0, atol=GJK)
    summary = json.loads((res / "summary.json").read_text())
    assert summary["clearance"]["contacts"] == []


# --- the planner's rules at their boundaries, against references written here ---------------
def _report(minima, self_floor=math.inf):
    from reconfsim.planning import planner

    return planner.PathReport(np.zeros((1, 4)), minima=dict(minima), complete=True,
                              self_floor=self_floor)


def test_a_minimum_equal_to_its_margin_keeps_it_and_one_ulp_below_breaks_it():
    """A margin is kept when the path's minimum is >= it (the planner's "slack >= 0 keeps them
    all"): minima exactly at every margin break none, slack 0; one ulp below any one margin
    breaks that one alone, slack < 0. The lowered self margin (the start's own clearance, when
    below 5 cm) has the same boundary."""
    from reconfsim.planning import planner

    margins = planner.Margins(satellite=0.07, self=0.04, sigma_theta=0.25, sigma_psi=0.35,
                              joint=0.5)
    at = {k: getattr(margins, k) for k in planner.QUANTITIES}
    exact = _report(at)
    assert exact.broken(margins) == [] and exact.slack(margins) == 0.0
    for k in planner.QUANTITIES:
        below = _report({**at, k: math.nextafter(at[k], -math.inf)})
        assert below.broken(margins) == [k], k
        assert below.slack(margins) < 0.0, k
    floor = 0.012  # a stowed start's own self clearance [m]
    lowered = _report({**at, "self": floor}, self_floor=floor)
    assert lowered.broken(margins) == [] and lowered.slack(margins) >= 0.0
    under = _report({**at, "self": math.nextafter(floor, 0.0)}, self_floor=floor)
    assert under.broken(margins) == ["self"] and under.slack(margins) < 0.0


@pytest.fixture(scope="module")
def canonical_continuation():
    from reconfsim.planning import planner

    exp = prepare(rs.load_scenario("unfold"))
    return planner.Continuation(exp.arm, exp.constraint, exp.clearance), exp


def test_a_traced_path_whose_minima_equal_the_margins_keeps_them(canonical_continuation):
    """The same boundary inside ``trace``: margins set to a short path's own minima (theta0's
    dock, 3 continuation steps) keep it complete, unstopped, slack 0; a margin one ulp above its
    minimum stops it there, naming that quantity."""
    from reconfsim.planning import planner

    cont, exp = canonical_continuation
    theta0, psi0 = np.array(exp.scenario.theta0), np.array([1.0, 0.0, 1.0, 0.0])
    path = np.array([[1.05, 0.04, 1.0, -0.03]])
    free = cont.trace(theta0, psi0, path, planner.Margins(0.0, 0.0, 0.0, 0.0, 0.0))
    assert free.complete and all(v > 0 for v in free.minima.values())
    # the self margin also sits at the start's own clearance (its floor): set it above that so
    # the margin itself is the boundary
    minima = dict(free.minima, self=free.self_floor)
    exact = cont.trace(theta0, psi0, path, planner.Margins(**minima))
    assert exact.complete and exact.stopped == "" and exact.slack(planner.Margins(**minima)) == 0
    for k in ("satellite", "sigma_theta", "sigma_psi", "joint"):
        above = planner.Margins(**dict(minima, **{k: math.nextafter(minima[k], math.inf)}))
        report = cont.trace(theta0, psi0, path, above)
        assert not report.complete and report.stopped.startswith(f"{k} below its margin"), k


def test_the_assembly_mode_is_the_sign_of_th3(canonical_continuation):
    """The label "th3 > 0" / "th3 < 0" is the sign of th3 wrapped to (-pi, pi], i.e. of
    sin(th3), computed here: on random angles over the whole joint range, and at the ends of
    paths traced from the canonical dock in both elbow modes (the start and its mirror image,
    th2..th4 negated: the same EE pose), each end closed on the dock (pin.log6 here)."""
    import pinocchio as pin

    from reconfsim.planning import planner

    rng = np.random.default_rng(21)
    for th3 in np.concatenate((rng.uniform(-2 * math.pi, 2 * math.pi, 200), [1.0, -1.0, 4.0,
                                                                             -4.0])):
        theta = rng.normal(size=6)
        theta[2] = th3
        expected = "th3 > 0" if math.sin(th3) > 0 else "th3 < 0"
        assert planner._assembly(theta, "th3") == expected, th3
    cont, exp = canonical_continuation
    arm, c = exp.arm, exp.constraint
    data = arm.model.createData()
    theta0, psi0 = np.array(exp.scenario.theta0), np.array([1.0, 0.0, 1.0, 0.0])
    mirrored = theta0 * np.array([1, -1, -1, -1, 1, 1])
    labels = []
    for start in (theta0, mirrored):
        report = cont.trace(start, psi0, np.array([[1.06, 0.0, 1.04, 0.0]]),
                            planner.Margins(0.0, 0.0, 0.0, 0.0, 0.0), stop_early=False)
        assert report.complete
        q = arm.q_from(report.theta_end, [1.06, 0.0, 1.04, 0.0])
        pin.framesForwardKinematics(arm.model, data, q)
        assert np.abs(pin.log6(c.oM_dock.actInv(data.oMf[arm.ee_frame])).vector).max() < 1e-9
        th3 = report.theta_end[2]
        labels.append(report.assembly)
        assert report.assembly == ("th3 > 0" if math.sin(th3) > 0 else "th3 < 0")
    assert labels == ["th3 > 0", "th3 < 0"]  # the canonical elbow is up (th3 = 2 acos 0.75)


def test_continuation_steps_are_the_documented_straight_line_steps(canonical_continuation):
    """trace follows each segment in the fewest equal steps of at most PSI_STEP (0.02) in any
    psi coordinate, on the straight line, ending on the waypoint; at every step theta closes
    the dock (pin.log6 here, to Gauss-Newton's 1e-10)."""
    import pinocchio as pin

    from reconfsim.planning import planner

    cont, exp = canonical_continuation
    arm, c = exp.arm, exp.constraint
    data = arm.model.createData()
    seen = []
    measure = cont.measure

    def spy(theta, psi):
        seen.append((np.array(theta), np.array(psi)))
        return measure(theta, psi)

    cont.measure = spy
    try:
        psi0 = np.array([1.0, 0.0, 1.0, 0.0])
        waypoints = np.array([[1.09, 0.05, 1.0, 0.0], [1.09, 0.05, 1.03, -0.01]])
        report = cont.trace(np.array(exp.scenario.theta0), psi0, waypoints,
                            planner.Margins(0.0, 0.0, 0.0, 0.0, 0.0))
    finally:
        del cont.measure
    assert report.complete
    # 0.09 / 0.02 = 4.5 -> 5 steps, 0.03 / 0.02 = 1.5 -> 2 steps
    expected = [psi0] + [psi0 + (waypoints[0] - psi0) * i / 5 for i in range(1, 6)] + [
        waypoints[0] + (waypoints[1] - waypoints[0]) * i / 2 for i in range(1, 3)]
    assert len(seen) == len(expected) == 8
    for (theta, psi), ref in zip(seen, expected):
        np.testing.assert_allclose(psi, ref, rtol=0, atol=1e-15)
        pin.framesForwardKinematics(arm.model, data, arm.q_from(theta, psi))
        assert np.linalg.norm(pin.log6(c.oM_dock.actInv(data.oMf[arm.ee_frame])).vector) < 1e-10
    assert np.abs(np.diff([p for _, p in seen], axis=0)).max() <= planner.PSI_STEP
    assert np.array_equal(seen[-1][1], waypoints[-1])


def test_dock_search_region_is_the_inclusive_grid():
    """Region.points: every step from each lower bound up to and including the upper bound (a
    bound that is not a grid point is not added), a single value for a one-point axis; x
    slowest, z fastest. The reference is counted out here."""
    from reconfsim.planning.planner import Region

    def axis(lo, hi, step):
        out, k = [], 0
        while lo + k * step <= hi + 1e-9:
            out.append(lo + k * step)
            k += 1
        return out

    for x, y, z, step in (((1.2, 1.8), (0.2, 0.2), (0.4, 1.2), 0.2),
                          ((0.0, 0.5), (-0.3, 0.3), (1.0, 1.0), 0.2),
                          ((1.6, 1.6), (0.2, 0.2), (1.0, 1.0), 0.05)):
        ref = np.array([(a, b, c) for a in axis(*x, step) for b in axis(*y, step)
                        for c in axis(*z, step)])
        got = Region(x, y, z, step).points()
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert len(Region().points()) == 4 * 1 * 5  # the default: x 1.2..1.8, z 0.4..1.2 by 0.2


@pytest.mark.parametrize("args, key", [
    (["--margin", "satellite=abc"], "--margin: satellite: must be a number"),
    (["--margin", "sigma_psi=-1"], "--margin: sigma_psi: must be in"),
    (["--margin", "nan=1"], "--margin: nan=1: expected NAME=VALUE"),
    (["--dock-region", "x=2:1"], "--dock-region: x: need finite LO <= HI"),
    (["--dock-region", "x=a:b"], "--dock-region: x: bounds must be numbers"),
    (["--dock-step", "0"], "--dock-step: step: must be in"),
    (["--dock-region", "x=4:4.5,y=3:3,z=3:3.5"], "the stowed arm cannot reach any dock"),
])
def test_plan_bad_input_one_line_exit_2_nothing_written(tmp_path, args, key):
    out = tmp_path / "plan.toml"
    r = _cli("plan", "--scenario", "unfold", "--write", str(out), *args)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and key in r.stderr, r.stderr
    assert not out.exists()


def test_scenario_path_keys_bad_input(tmp_path):
    """Waypoints without a speed limit, a limit <= 0, a waypoint outside the joint range."""
    cases = [("waypoints = [{ L1 = 1.5 }]", "target.speed_limit: required"),
             ("speed_limit = 0.0", "target.speed_limit: must be > 0"),
             ("speed_limit = 0.1\nwaypoints = [{ L1 = 2.5 }]", "target.waypoints[0].L1")]
    for extra, key in cases:
        f = tmp_path / "s.toml"
        f.write_text("[target]\npsi = { L1 = 1.5 }\n" + extra + "\n")
        r = _cli("run", "--scenario", str(f), "--out", str(tmp_path / "o"))
        assert r.returncode == 2 and key in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert not (tmp_path / "o").exists()
