"""The corrected reconfiguration law (12), the estimator (13)-(14) and the paper's unfold (Sec. 3.2)."""

import numpy as np
import pytest

import reconfsim as rs
from reconfsim.results import format_summary


def check_converged(result: rs.RunResult, tol_final: float = 1e-3):
    """The checks every reconfiguration must pass: targets reached, chain closed, passive
    torques exactly zero, estimator converged."""
    exp, traj, diag, s = result.experiment, result.trajectory, result.diagnostics, result.summary
    assert not traj.partial, traj.message
    assert s["max_abs_final_error"] <= tol_final
    # |Phi| recomputed from the saved q, independently of the loop's own check
    q = traj.x[:, :exp.system.nq]
    phi = max(np.linalg.norm(exp.constraint.residual(qi)) for qi in q[::50])
    assert phi <= 1e-8
    assert np.all(diag["tau"][:, exp.arm.passive] == 0.0)
    assert s["estimator"]["final_error"] <= 1e-5


@pytest.fixture(scope="module")
def unfold():
    return rs.run_scenario("unfold")


def test_unfold_reaches_the_papers_targets(unfold):
    check_converged(unfold)
    s = unfold.summary
    assert s["targets"] == pytest.approx({"L1": 1.9, "alpha1": np.pi, "L2": 1.9, "alpha2": 0.0})
    # slow pole Kp/Kd = 1/6 1/s: 1 % band after about 27 s (PHYSICS.md section 5)
    assert 20.0 <= s["settling_time_s"] <= 40.0
    # the estimator starts off by (0.05, 0.1, -0.05, -0.1) and converges
    assert s["estimator"]["initial_error"] == pytest.approx(np.linalg.norm([0.05, 0.1, 0.05, 0.1]))
    assert s["min_sigma_A_theta"] >= 0.5  # no singularity crossed
    assert s["limit_excursions"] == {}  # L stays in [0.9, 2.0] m, angles in [-2 pi, 2 pi]


def test_a_run_that_has_not_settled_says_so():
    s = rs.run_scenario("unfold", ["sim.duration=10"]).summary
    assert s["settling_time_s"] is None
    assert "not settled" in format_summary(s)


def test_passing_a_joint_limit_is_reported():
    """No end stops are modelled: stiff, underdamped gains drive L past 2.0 m, and the summary
    names the joints and by how much."""
    r = rs.run_scenario("unfold", ["target.psi={L1 = 2.0, alpha1 = 0.0, L2 = 2.0, alpha2 = 0.0}",
                                   "control.kp=50", "control.kd=2", "sim.duration=10"])
    over = r.summary["limit_excursions"]
    assert over["cyl1_length"] == pytest.approx(r.diagnostics["psi"][:, 0].max() - 2.0)
    assert over["cyl1_length"] > 0.1
    assert "JOINT LIMITS" in format_summary(r.summary)


def test_unfold_with_a_perfect_estimate_matches_the_reference_figures():
    """PHYSICS.md section 5: peak torque about 15 N m on th1, peak joint speed about 0.5 rad/s,
    alpha2 moves by a few mrad."""
    r = rs.run_scenario("unfold", ["estimator.initial_error={}", "sim.duration=40"])
    s = r.summary
    assert s["peak_torque_joint"] == "th1"
    assert 10.0 <= s["peak_torque_Nm"] <= 20.0
    assert 0.3 <= s["peak_active_speed_rad_s"] <= 0.7
    alpha2 = r.diagnostics["psi"][:, r.experiment.arm.passive_names.index("alpha2")]
    assert 1e-4 < np.abs(alpha2).max() < 2e-2


def lyapunov(result: rs.RunResult) -> np.ndarray:
    """V = K + 1/2 Kp |psi - psi_d|^2 [J]."""
    law = result.experiment.system.law
    e = result.diagnostics["psi"] - law.psi_d
    return result.diagnostics["kinetic_energy"] + 0.5 * np.sum(law.kp * e * e, axis=1)


def test_printed_sign_diverges_and_corrected_law_converges():
    exact = ["estimator.initial_error={}", "sim.duration=5"]
    printed = rs.run_scenario("unfold", exact + ["control.printed_sign=true"])
    corrected = rs.run_scenario("unfold", exact)
    V_printed, V = lyapunov(printed), lyapunov(corrected)
    # positive feedback: V grows and the run blows up or leaves the reachable set within 1 s
    assert printed.trajectory.partial or V_printed[-1] > 10 * V_printed[0]
    t_p = printed.trajectory.t
    assert V_printed[np.searchsorted(t_p, min(0.2, t_p[-1]))] > V_printed[0]
    # corrected: V non-increasing up to the integration's round-off
    assert not corrected.trajectory.partial
    assert np.all(np.diff(V) <= 1e-9 * V[0])
    assert V[-1] < 0.9 * V[0]


@pytest.mark.parametrize("name, overrides", [
    ("refold", []),
    ("unfold-cyl1", []),
    ("unfold", ["target.psi={L1 = 1.5, alpha1 = 1.0, L2 = 1.2, alpha2 = 0.5}",
                "control.kp=8.0", "control.kd={L1 = 25.0, alpha1 = 30.0, L2 = 35.0, alpha2 = 30.0}"]),
    ("unfold", ["sim.integrator=\"adaptive\""]),
])
def test_other_reconfigurations_converge(name, overrides):
    check_converged(rs.run_scenario(name, overrides))


def test_estimator_error_decays_exponentially(unfold):
    est = unfold.summary["estimator"]
    # K_omega = 10 I: about 8 1/s (PHYSICS.md section 5); below 1e-6 within ~1.5 s
    assert 5.0 <= est["decay_rate_1_s"] <= 12.0
    assert est["time_below_1e-6_s"] <= 2.5


def test_passive_torques_are_exactly_zero_under_gravity():
    r = rs.run_scenario("unfold", ["sim.gravity=[0.0, 0.0, -1.0]", "sim.duration=5"])
    assert np.all(r.diagnostics["tau"][:, r.experiment.arm.passive] == 0.0)
    assert not r.trajectory.partial


@pytest.mark.parametrize("method", ["rk4", "adaptive", "radau"])
def test_singularity_midway_stops_and_keeps_the_samples(method):
    """A chain that becomes singular once L1 passes 1.3 m (as if the workspace ended there): the
    run stops there, keeps every sample before it and says why."""
    exp = rs.prepare(rs.load_scenario("unfold"))
    system = exp.system
    L1 = exp.arm.passive[exp.arm.passive_names.index("L1")]
    sigma_min = system.sigma_min
    system.sigma_min = lambda x: (1e-4, 1.0) if x[L1] > 1.3 else sigma_min(x)
    traj = rs.simulate(system, exp.x0, 30.0, rs.IntegratorSettings(method=method))
    assert traj.partial and "singular configuration" in traj.message
    assert 1.0 < traj.t[-1] < 30.0 and len(traj.t) == len(traj.x)
    assert np.all(np.isfinite(traj.x))
    # checked every 0.1 s (and at every Radau step): stopped within ~0.1 s (< 2 cm) of the crossing
    assert 1.3 < traj.x[-1, L1] == traj.x[:, L1].max() < 1.32