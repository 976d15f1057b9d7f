"""The fastest safe reconfiguration (reconfsim.planning.path_dynamics, .time_optimal): the docked
chain's inverse dynamics along a path against Pinocchio's own constrained forward dynamics, the
torque zonotope against a linear program, the timing's optimality and limits, and the timed
path simulated in the closed-chain model with the estimator in the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog

import reconfsim as rs
from reconfsim import scenarios
from reconfsim.chain.oracles import kkt_acceleration
from reconfsim.core.errors import ReconfsimError
from reconfsim.docked.experiment import prepare
from reconfsim.planning.path_dynamics import (force_zonotope, internal_forces, minimax_split,
                                              split_torque)
from reconfsim.planning.planner import Continuation
from reconfsim.planning.time_optimal import AT_LIMIT, TRACKING_HEADROOM, time_path

from helpers import run_main


@pytest.fixture(scope="module")
def safe():
    """unfold-safe's own path (twists first, then lengths), timed at full effort, split."""
    sc = scenarios.load("unfold-safe", [])
    exp = prepare(sc)
    names = exp.arm.passive_names
    cont = Continuation(exp.arm, exp.constraint, exp.clearance)
    points = np.array([[sc.psi0[n] for n in names]] + [[w[n] for n in names]
                                                        for w in sc.waypoints]
                      + [[sc.target[n] for n in names]])
    timing = time_path(cont, np.array(sc.theta0), points)
    timing.split()
    return sc, exp, timing


def test_inverse_dynamics_reproduces_pinocchio_constrained_forward_dynamics(safe):
    """At grid points of the timing, the motors' torques (and the same with 10 N m of internal
    forces added) fed to pin.forwardDynamics with the dock's weld Jacobian (the KKT system,
    which nobody here wrote) give q.. = q' s.. + q'' s.^2: the path's acceleration, to the KKT
    solve's round-off (~1e-12 relative)."""
    sc, exp, timing = safe
    arm = exp.arm
    model, data = arm.model, arm.model.createData()
    for seg in timing.segments:
        p = seg.points
        for i in range(0, len(p.s) - 1, 17):
            for j, tau_a in ((i, seg.torque_start[i]), (i + 1, seg.torque_end[i])):
                N = internal_forces(p.Q[j])
                for extra in (np.zeros(N.shape[1]), np.array([10.0, -10.0])):
                    tau = np.zeros(model.nv)
                    tau[arm.active] = tau_a + N @ extra
                    v = p.dq[j] * seg.sd[j]
                    qdd, _ = kkt_acceleration(model, data, p.q[j], v, tau, arm.ee_frame)
                    want = p.dq[j] * seg.sdd[i] + p.ddq[j] * seg.sd[j] ** 2
                    assert np.abs(qdd - want).max() <= 1e-9 * (1 + np.abs(want).max())


@pytest.mark.parametrize("k", [4, 3, 2])
def test_torque_zonotope_and_splits_against_a_linear_program(k):
    """For random Q (six motors, k coordinates: 6 - k internal forces; the canonical arm's 4,
    one cylinder's 2) and forces: the smallest largest effort fraction of the vertex
    enumeration equals HiGHS's linear program over (tau, t) with Q^T tau = f (1e-9), a force is
    inside the zonotope F f <= g exactly when that fraction is <= 1, and the least-effort split
    gives f within the limits, no costlier than HiGHS's own feasible point."""
    rng = np.random.default_rng(3 + k)
    effort = np.array([50, 50, 50, 20, 20, 20.0])
    for _ in range(40):
        Q = rng.normal(size=(6, k))
        f = rng.normal(size=k) * rng.uniform(10, 200)
        res = linprog(np.r_[np.zeros(6), 1.0],
                      A_ub=np.block([[np.eye(6), -effort[:, None]],
                                     [-np.eye(6), -effort[:, None]]]),
                      b_ub=np.zeros(12), A_eq=np.c_[Q.T, np.zeros(k)], b_eq=f,
                      bounds=[(None, None)] * 6 + [(0, None)], method="highs")
        tau, frac = minimax_split(Q, f, effort)
        assert frac == pytest.approx(res.x[-1], rel=1e-9, abs=1e-12)
        assert Q.T @ tau == pytest.approx(f, rel=1e-10, abs=1e-9)
        F, g = force_zonotope(Q, effort)
        assert bool((F @ f <= g + 1e-9 * g).all()) == (frac <= 1 + 1e-9)
        if frac <= 1:
            t2, frac2 = split_torque(Q, f, effort)
            assert Q.T @ t2 == pytest.approx(f, rel=1e-10, abs=1e-9)
            assert frac2 <= 1 + 1e-9
            cost = lambda tau: float(np.sum((tau / effort) ** 2))  # noqa: E731
            assert cost(t2) <= cost(res.x[:6]) + 1e-9


def test_the_timing_is_feasible_and_at_a_limit_everywhere(safe):
    """Within the limits: every interval's torques at both ends within each motor's effort
    (1e-9) and every joint within its URDF speed; time-optimal: on every interval a motor is at
    its effort or a joint at its speed (no slack: the bang-bang structure); the lower bound is
    below the optimum; the joints' speeds reach the URDF's somewhere (5 rad/s, 1 m/s)."""
    sc, exp, timing = safe
    assert timing.lower_bound < timing.duration
    reached = 0.0
    for seg in timing.segments:
        p = seg.points
        frac = np.maximum(np.abs(seg.torque_start), np.abs(seg.torque_end)) / timing.effort
        assert frac.max() <= 1 + 1e-9
        speed = np.abs(p.dq) * seg.sd[:, None] / timing.speed
        assert speed.max() <= 1 + 1e-6
        reached = max(reached, speed.max())
        fast = (speed[:-1] >= AT_LIMIT) | (speed[1:] >= AT_LIMIT)
        busy = (frac >= AT_LIMIT).any(axis=1) | fast.any(axis=1)
        assert busy.all(), np.nonzero(~busy)[0]
    assert reached == pytest.approx(1.0, abs=1e-6)


def test_a_weaker_motor_slows_the_timing(safe):
    """Scaling every effort by 0.5 on a torque-limited path lengthens it (never shortens), and
    a timing at 95 % sits between: the constraint is the efforts', not a constant."""
    sc, exp, timing = safe
    cont = Continuation(exp.arm, exp.constraint, exp.clearance)
    names = exp.arm.passive_names
    points = np.array([[sc.psi0[n] for n in names], [sc.target[n] for n in names]])
    full = time_path(cont, np.array(sc.theta0), points).duration
    some = time_path(cont, np.array(sc.theta0), points, effort_scale=0.95).duration
    half = time_path(cont, np.array(sc.theta0), points, effort_scale=0.5).duration
    assert full < some < half


@pytest.fixture(scope="module")
def planned_runs(tmp_path_factory):
    """plan --time-optimal of unfold-safe, its own path and the fastest found, each written and
    run."""
    out = {}
    folder = tmp_path_factory.mktemp("timed")
    for label, search in (("own", False), ("fastest", True)):
        path = folder / f"{label}.toml"
        planned = rs.plan("unfold-safe", time_optimal=True, write=path)
        if not search:
            from reconfsim.planning.report import planned_scenario_toml
            from reconfsim.planning.time_optimal import time_optimal_plan

            planned.timed = time_optimal_plan(planned, search=False)
            path.write_text(planned_scenario_toml(planned.scenario, planned.timed.dock,
                                                  tuple(planned.scenario.unlocked_names),
                                                  label, planned.timed))
        out[label] = (planned, rs.run(str(path), out=folder / f"run-{label}"))
    return out


@pytest.mark.parametrize("label", ["own", "fastest"])
def test_the_timed_path_reaches_its_target_at_the_limits(planned_runs, label):
    """Issue 25's acceptance, simulated in the exact closed-chain model (RK4 at 0.5 ms, the
    estimator in the loop, the paper's PD on the estimated psi plus the feedforward): at the target at
    rest (|psi - psi_T| and |psi'| <= 1e-3) within 10 % of the optimal time; every motor within
    its effort at every sample, never saturated; the satellite >= 5 cm away; sigma_min(A_theta)
    >= 0.2 and sigma_min(A_psi) >= 0.3 throughout."""
    planned, res = planned_runs[label]
    s, T = res.summary, planned.timed.optimal.duration
    assert not res.partial
    assert s["path"]["timed"] and s["path"]["reached_at_rest_s"] is not None
    assert s["path"]["reached_at_rest_s"] <= 1.1 * T
    effort = np.array([50, 50, 50, 20, 20, 20.0])
    tau = res.arrays["tau"][:, planned.timed.optimal.active]
    assert (np.abs(tau) <= effort).all()
    assert (np.abs(tau) < effort * (1 - 1e-6)).all()  # the law clipped nothing
    assert s["clearance"]["satellite"]["min_m"] >= 0.05
    assert s["min_sigma_A_theta"] >= 0.2 and s["min_sigma_A_psi"] >= 0.3
    # the feedforward does the work: the PD alone (its slowest pole ~0.17 1/s) would leave tens
    # of cm behind a 1.4 s motion; what is left is the grid's O(h^2) and RK4's first-order error
    # across the feedforward's steps at its knots (0.65 mm on the own path at 0.5 ms)
    assert s["path"]["max_abs_tracking_error"] < 2e-3
    assert s["max_abs_final_error"] < 1e-3


def test_the_feedforward_alone_reproduces_the_path(planned_runs, tmp_path):
    """The written torques fed open loop (K_p = K_d = 0: the law applies the feedforward alone,
    with its force kept at the estimate) to the closed-chain simulation follow the path: within
    0.3 mm over its first 0.8 s (measured 0.13 mm; the feedforward's grid error, O(h^2)). Past
    0.9 s the open chain is unstable along this path (the error grows e-fold in ~0.04 s), which
    the feedback is there for."""
    planned, _ = planned_runs["fastest"]
    res = rs.run(str(planned.written), ["control.kp=0", "control.kd=0", "sim.duration=0.8"],
                 out=tmp_path / "open")
    error = np.abs(res.arrays["psi"] - res.arrays["psi_setpoint"]).max()
    assert error < 3e-4


def test_under_gravity_with_a_heavier_arm_the_written_file_carries_both(tmp_path):
    """plan --write keeps [model] and sim.gravity (a written file is the scenario planned); the
    feedforward then holds gravity's share, which the law takes in place of its own G while the
    path lasts: the run reaches its target at rest at the path's end, within every effort."""
    path = tmp_path / "grav.toml"
    planned = rs.plan("unfold-safe", ["sim.gravity=[0.0, 0.0, -0.5]", "model.tube_density=2.5"],
                      time_optimal=True, write=path)
    text = path.read_text()
    assert "tube_density = 2.5" in text and "gravity = [0.0, 0.0, -0.5]" in text
    s = rs.run(str(path), out=tmp_path / "run").summary
    assert s["path"]["reached_at_rest_s"] <= 1.1 * planned.timed.optimal.duration
    assert s["peak_torque_Nm"] < 50.0 and s["max_abs_final_error"] < 1e-3


def test_one_cylinder_four_internal_forces(tmp_path):
    """unfold-cyl1 (L1 and alpha1 only: six motors, two coordinates, four internal forces):
    timed, written and run, it reaches its target at rest within 10 % of its optimum."""
    path = tmp_path / "cyl1.toml"
    planned = rs.plan("unfold-cyl1", time_optimal=True, write=path)
    T = planned.timed.optimal.duration
    assert planned.timed.optimal.lower_bound < T
    s = rs.run(str(path), out=tmp_path / "run").summary
    assert s["path"]["reached_at_rest_s"] <= 1.1 * T
    assert s["peak_torque_Nm"] < 50.0


def test_a_lowered_speed_limit_slows_the_timing(tmp_path, capsys):
    """--max-speed th6=2 (below its URDF 5 rad/s): the timing is slower and says so; a bad value
    is one line."""
    rc, out, err = run_main(["plan", "--scenario", "unfold-safe", "--time-optimal",
                             "--max-speed", "th6=2.0"], capsys)
    assert rc == 0, err
    assert "but th6 2" in out
    slow = float(out.split("optimal time ")[1].split(" s")[0])
    assert slow > 1.5  # 1.385 s at the URDF's
    for bad in ("th6=9", "th9=1", "th6", "th6=x"):
        rc, out, err = run_main(["plan", "--scenario", "unfold-safe", "--time-optimal",
                                 "--max-speed", bad], capsys)
        assert rc == 2 and "--max-speed" in err and len(err.strip().splitlines()) == 1, err


def test_the_search_finds_a_path_no_slower_than_the_scenarios_own(planned_runs):
    own, fastest = (planned_runs[k][0].timed for k in ("own", "fastest"))
    assert fastest.optimal.duration <= own.optimal.duration * (1 + 1e-9)
    assert len(fastest.tried) >= 2
    durations = [c.duration for c in fastest.tried]
    assert durations == sorted(durations)
    # the written timing keeps the headroom: slower than the optimum, by at most its 1/sqrt
    ratio = fastest.written.duration / fastest.optimal.duration
    assert 1.0 < ratio <= 1.0 / math.sqrt(1.0 - TRACKING_HEADROOM) + 1e-9
    # at full effort the torques step at a knot by the s.. step's minimum-norm torque, not by a
    # change of internal forces (each knot's are those of its more demanding side): 0.0226 of
    # the efforts a knot on average, 0.0350 with the leaving side's always
    for seg in fastest.optimal.segments:
        jumps = np.abs(seg.torque_end[:-1] - seg.torque_start[1:]) / fastest.optimal.limit
        assert jumps.mean() < 0.028


def test_plan_time_optimal_prints_the_figures(tmp_path, capsys):
    """The report: the optimal time, the speed-ups over unfold-safe's 133 s and the PD unfold's
    settling, the lower bound with the ratio, what limits where; the figure written."""
    png = tmp_path / "timing.png"
    rc, out, err = run_main(["plan", "--scenario", "unfold-safe", "--time-optimal",
                             "--figure", str(png)], capsys)
    assert rc == 0, err
    assert "optimal time" in out and "lower bound" in out and "optimum / bound" in out
    assert "over unfold-safe (133 s" in out and "over the PD unfold's settling (27.1 s)" in out
    assert "accelerating at the effort of" in out and "braking at the effort of" in out
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("args, key", [
    (["--figure", "x.png"], "--figure"),
    (["--time-optimal", "--figure", "x.txt"], "--figure"),
    (["--time-optimal", "--set", "friction.viscous=1.0"], "--time-optimal"),
    (["--time-optimal", "--set", 'dock.directions=["x","y","z","rx","ry"]',
      "--no-dock-search"], "--time-optimal"),
])
def test_plan_time_optimal_refuses_what_it_cannot_time(tmp_path, capsys, monkeypatch, args,
                                                       key):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_main(["plan", "--scenario", "unfold-safe", *args], capsys)
    assert rc == 2 and key in err and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and not list(tmp_path.iterdir())


def _timed_file(tmp_path, edit) -> str:
    """A written timed scenario (small: unfold-safe's direct path timed) with ``edit`` applied
    to its text."""
    path = tmp_path / "t.toml"
    if not hasattr(_timed_file, "text"):
        rs.plan("unfold-safe", time_optimal=True, write=path)
        _timed_file.text = path.read_text()
    path.write_text(edit(_timed_file.text))
    return str(path)


def _replace_first(key: str, new: str):
    def edit(text: str) -> str:
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if line.startswith(key + " = "):
                lines[i] = new
                break
        return "\n".join(lines) + "\n"
    return edit


@pytest.mark.parametrize("edit, key", [
    (_replace_first("t", "t = [0.0, 0.0]"), "timed_path"),
    (_replace_first("t", "t = [0.1, 0.2]"), "timed_path.t[0]"),
    (_replace_first("L1", "L1 = [1.0]"), "timed_path.psi.L1"),
    (_replace_first("th1", "th1 = [\"a\"]"), "timed_path.torque_start"),
    (lambda text: text.replace("[timed_path.force_end]", "[timed_path.ignored]"),
     "timed_path"),
    (lambda text: text.replace("[target]", "[target]\nspeed_limit = 0.1"), "timed_path"),
    (_replace_first("t", "t = [0.0, nan]"), "timed_path.t[1]"),
    (lambda text: text.replace("[timed_path.rate]\nL1 = [0.0, ", "[timed_path.rate]\nL1 = [0.5, "),
     "timed_path.rate.L1[0]"),
    (lambda text: text.replace("[timed_path.psi]\nL1 = [1.0, ", "[timed_path.psi]\nL1 = [1.2, "),
     "timed_path.psi.L1[0]"),
])
def test_a_damaged_timed_path_is_refused_in_one_line(tmp_path, capsys, edit, key):
    path = _timed_file(tmp_path, edit)
    rc, out, err = run_main(["run", "--scenario", path, "--out", str(tmp_path / "r")], capsys)
    assert rc == 2 and key in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


def test_a_timed_torque_beyond_the_effort_is_refused(tmp_path, capsys):
    def edit(text):
        lines = text.splitlines()
        at = lines.index("[timed_path.torque_start]") + 1
        name, values = lines[at].split(" = [", 1)
        lines[at] = f"{name} = [60.0, " + values.split(", ", 1)[1]
        return "\n".join(lines) + "\n"
    path = _timed_file(tmp_path, edit)
    with pytest.raises(ReconfsimError, match=r"timed_path.torque_start.th1\[0\].*effort"):
        rs.run(path, out=tmp_path / "r")
