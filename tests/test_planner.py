"""Setpoint paths and their tracking (reconfsim.setpoint, the tracking law), and the planner
(reconfsim.planner): a refused plan, a found plan simulated within its margins."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import reconfsim as rs
from reconfsim.experiment import prepare
from reconfsim.scenarios import from_dict
from reconfsim.setpoint import QuinticPath
from reconfsim.simulate import IntegratorSettings, simulate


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
    from reconfsim import planner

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
    _run_keeps_margins(str(out), tmp_path / "run")


def test_builtin_unfold_safe_keeps_its_margins(tmp_path):
    """The issue's acceptance on `run --scenario unfold-safe`, recomputed from its files."""
    _run_keeps_margins("unfold-safe", tmp_path / "run")


def _run_keeps_margins(scenario: str, res) -> None:
    r = _cli("run", "--scenario", scenario, "--out", str(res), "--no-plots")
    assert r.returncode == 0, r.stderr
    with np.load(res / "trajectory.npz") as d:
        d = {k: d[k] for k in d.files}
    names = [str(n) for n in d["joint_names"]]
    active = [names.index(n) for n in rs.ACTIVE_JOINTS]
    psi, target = d["psi"], np.array([1.9, math.pi, 1.9, 0.0])
    assert np.abs(psi[-1] - target).max() < 1e-3
    assert d["clearance_satellite"].min() >= 0.05
    assert d["clearance_self"].min() >= d["clearance_self"][0] - 1e-3  # never closer than docked
    assert d["sigma_min_A_theta"].min() >= 0.2 and d["sigma_min_A_psi"].min() >= 0.3
    lengths = psi[:, [0, 2]]
    assert lengths.min() >= 0.9 and lengths.max() <= 2.0
    assert (2 * math.pi - np.abs(d["q"][:, active])).min() >= 0.3
    assert np.abs(psi - d["psi_setpoint"]).max() <= 0.05
    summary = json.loads((res / "summary.json").read_text())
    assert summary["clearance"]["contacts"] == []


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
