"""The corrected reconfiguration law (12), the estimator (13)-(14) and the paper's unfold
(Sec. 3.2), against analytic predictions: the slow pole, the linearized tail, the estimator's
decay rate, Lyapunov's V; gravity compensation, torque limits and the passive end stops."""

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg

import reconfsim as rs
from reconfsim.docked.summary import format_summary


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
    return rs.run("unfold")


def test_unfold_reaches_the_papers_targets(unfold):
    check_converged(unfold, tol_final=1e-5)
    s = unfold.summary
    assert s["min_sigma_A_theta"] >= 0.5  # no singularity crossed (PHYSICS.md section 2)
    assert s["limit_excursions"] == {} and s["end_stop"] is None


def test_settling_time_matches_the_slow_pole(unfold):
    """Overdamped, slow pole p = Kp/Kd = 1/6 1/s (PHYSICS.md section 5): the error is within
    1 % of the step after ln(100) / p = 27.6 s. The pole is Kp/Kd only to first order in
    m Kp / Kd^2 (a few % for the arm's effective inertia m ~ 10 kg), hence 5 %."""
    law = unfold.experiment.system.law
    predicted = np.log(100.0) * law.kd[0] / law.kp[0]
    assert unfold.summary["settling_time_s"] == pytest.approx(predicted, rel=0.05)


def _reduced_inertia(exp, q):
    """M_psi = N^T M N [kg, kg m^2]: the inertia the passive coordinates see through the closed
    chain, N = d q' / d psi' = [T; I] with T = -A_theta^-1 A_psi (crba and the LOCAL frame
    Jacobian from Pinocchio, not the simulator's kernels)."""
    model, arm = exp.arm.model, exp.arm
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    pin.framesForwardKinematics(model, data, q)
    A = pin.computeFrameJacobian(model, data, q, exp.constraint.frame, pin.LOCAL)
    N = np.zeros((model.nv, len(arm.passive)))
    N[arm.passive] = np.eye(len(arm.passive))
    N[arm.active] = -np.linalg.solve(A[:, arm.active], A[:, arm.passive])
    return N.T @ M @ N


def test_final_error_follows_the_linearized_tail(unfold):
    """Near the target the passive coordinates obey M_psi e'' + Kd e' + Kp e = 0 (the projected
    law is N^T tau = u; Coriolis terms are second order). Propagating the simulated (e, e') at
    40 s with expm of that linear system predicts the error at 80 s. Nonlinear remainder
    O(|e(40)|) ~ 1e-3 relative, Radau's error 7e-9 on ~4e-6: 1 %."""
    exp, traj = unfold.experiment, unfold.trajectory
    law, arm, nq = exp.system.law, exp.arm, exp.system.nq
    M_psi = _reduced_inertia(exp, traj.x[-1, :nq])
    k = len(arm.passive)
    Minv = np.linalg.inv(M_psi)
    linear = np.block([[np.zeros((k, k)), np.eye(k)],
                       [-Minv @ np.diag(law.kp), -Minv @ np.diag(law.kd)]])
    i40 = int(np.searchsorted(traj.t, 40.0))
    z40 = np.concatenate((traj.x[i40, arm.passive] - law.psi_d, traj.x[i40, nq + arm.passive]))
    predicted = (scipy.linalg.expm(linear * (traj.t[-1] - traj.t[i40])) @ z40)[:k]
    final = traj.x[-1, arm.passive] - law.psi_d
    assert np.abs(final).max() > 1e-6  # the tail is far above the integrator's error
    assert np.abs(final - predicted).max() <= 0.01 * np.abs(final).max()


def test_estimator_decay_rate_is_gain_times_lambda_min():
    """With Kp = Kd = 0 and G = 0 the motors apply nothing and the arm stays at rest; the
    estimate then obeys e' = -A_psi^T K_omega Phi(theta, psi_hat) ~ -gain A_psi^T A_psi e, whose
    slowest mode decays at gain * lambda_min(A_psi^T A_psi) (7.8 1/s here). Fitted where that
    mode dominates (|e| from 1e-5 to 1e-9; O(|e|) nonlinearity, RK4 error 1e-12): 0.2 %."""
    r = rs.run("unfold", ["control.kp=0.0", "control.kd=0.0", "sim.duration=3",
                                   'sim.integrator="rk4"', "estimator.initial_error="
                                   "{L1 = 1e-3, alpha1 = 1e-3, L2 = -1e-3, alpha2 = -1e-3}"])
    exp, traj = r.experiment, r.trajectory
    assert not traj.partial, traj.message
    assert np.abs(traj.x[:, exp.system.nq:exp.system.nq + exp.system.nv]).max() == 0.0
    q0 = exp.x0[:exp.system.nq]
    model = exp.arm.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    A_psi = pin.computeFrameJacobian(model, data, q0, exp.constraint.frame,
                                     pin.LOCAL)[:, exp.arm.passive]
    predicted = exp.scenario.estimator_gain * np.linalg.eigvalsh(A_psi.T @ A_psi).min()
    e = np.linalg.norm(r.diagnostics["psi_hat"] - r.diagnostics["psi"], axis=1)
    window = (e < 1e-5) & (e > 1e-9)
    rate = -np.polyfit(traj.t[window], np.log(e[window]), 1)[0]
    assert rate == pytest.approx(predicted, rel=2e-3)  # measured 1e-5


def test_estimator_converges_during_the_unfold(unfold):
    est = unfold.summary["estimator"]
    assert est["time_below_1e-6_s"] <= 2.5  # 0.16 -> 1e-6 at ~8 1/s: about 1.5 s
    assert est["final_error"] <= 1e-9


def test_peak_torque_is_not_set_by_the_estimator_offset(unfold):
    """The derivative acts on the measured Q theta', not on psi_hat' (which holds the
    estimator's correction): the 5 cm / 0.1 rad start error no longer kicks th1 (80 N m before)."""
    exact = rs.run("unfold", ["estimator.initial_error={}", "sim.duration=40"])
    peak, peak_exact = unfold.summary["peak_torque_Nm"], exact.summary["peak_torque_Nm"]
    assert peak <= 2.0 * peak_exact
    # PHYSICS.md section 5: about 15 N m (th1) and 0.5 rad/s without the offset
    assert exact.summary["peak_torque_joint"] == "th1" and 10.0 <= peak_exact <= 20.0
    assert 0.3 <= exact.summary["peak_active_speed_rad_s"] <= 0.7
    sat = unfold.summary["saturation"]
    assert sat["enabled"] and not sat["active"]
    assert "never reached" in format_summary(unfold.summary)


def test_saturation_clips_at_the_urdf_effort_and_is_reported():
    """Kp = 20 would ask 56 N m of th1 at t = 0; th1..th3 are limited to 50 N m, th4..th6 to
    20 N m (models/reconf6.urdf.xacro). Clipped for 10 ms, the unfold still converges."""
    gains = ["control.kp=20.0", "control.kd=60.0"]
    free = rs.run("unfold", gains + ["control.saturate=false", "sim.duration=1"])
    assert free.summary["peak_torque_Nm"] > 50.0 and not free.summary["saturation"]["enabled"]
    r = rs.run("unfold", gains)
    check_converged(r)
    sat = r.summary["saturation"]
    effort = np.array(list(sat["effort_Nm"].values()))
    assert list(effort) == [50.0, 50.0, 50.0, 20.0, 20.0, 20.0]
    tau = np.abs(r.diagnostics["tau"][:, r.experiment.arm.active])
    assert np.all(tau <= effort) and tau[:, 0].max() == 50.0
    assert sat["active"] and sat["first_s"] == 0.0 and "th1" in sat["joints"]
    assert "ACTIVE" in format_summary(r.summary)


def test_a_run_that_has_not_settled_says_so():
    s = rs.run("unfold", ["sim.duration=10"]).summary
    assert s["settling_time_s"] is None
    assert "not settled" in format_summary(s)


def test_a_length_driven_into_its_stop_stops_the_run():
    """Stiff, underdamped gains overshoot a 2.0 m target: the run stops at the first sample
    past L = 2.0 m, names the joint, value, limit and time, and keeps what it computed."""
    r = rs.run("unfold", ["target.psi={L1 = 2.0, alpha1 = 0.0, L2 = 2.0, alpha2 = 0.0}",
                                   "control.kp=50", "control.kd=2", "sim.duration=10"])
    traj, s = r.trajectory, r.summary
    assert traj.partial and s["partial"]
    L = r.diagnostics["psi"][:, r.experiment.arm.passive_names.index("L1")]
    assert L[-1] > 2.0 and np.all(L[:-1] <= 2.0)  # nothing run on through the stop
    assert s["end_stop"] == {"joint": "cyl1_length", "value": pytest.approx(L[-1]),
                             "limit": 2.0, "t_s": pytest.approx(traj.t[-1])}
    assert s["message"].startswith(f"end stop: cyl1_length reached its upper limit 2 m at "
                                   f"t = {traj.t[-1]:g} s")
    assert "PARTIAL" in format_summary(s)


def test_the_free_run_meets_the_length_stop_too():
    """energy-high run for 10 s instead of 1 s: L2 reaches 2.0 m after about 1.1 s."""
    r = rs.run("energy-high", ["sim.duration=10"])
    assert r.trajectory.partial and 1.0 < r.trajectory.t[-1] < 1.2
    assert r.summary["end_stop"]["joint"] == "cyl2_length"


def test_twist_stops_are_named_in_radians():
    exp = rs.prepare(rs.load_scenario("unfold"))
    x = exp.x0.copy()
    x[exp.arm.passive[exp.arm.passive_names.index("alpha2")]] = -6.3
    err = exp.system.end_stop(x, 1.5)
    assert str(err).startswith("end stop: cyl2_twist reached its lower limit -6.28319 rad at "
                               "t = 1.5 s (cyl2_twist = -6.3 rad)")


def lyapunov(result: rs.RunResult) -> np.ndarray:
    """V = K + 1/2 Kp |psi - psi_d|^2 [J]."""
    law = result.experiment.system.law
    e = result.diagnostics["psi"] - law.psi_d
    return result.diagnostics["kinetic_energy"] + 0.5 * np.sum(law.kp * e * e, axis=1)


def test_printed_sign_diverges_and_corrected_law_converges():
    """With an exact estimate, V' = -psi'^T Kd psi' <= 0 for the corrected law (PHYSICS.md
    section 1); the printed sign is positive feedback."""
    exact = ["estimator.initial_error={}", "sim.duration=5"]
    printed = rs.run("unfold", exact + ["control.printed_sign=true"])
    corrected = rs.run("unfold", exact)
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
    check_converged(rs.run(name, overrides))


def test_target_is_reached_under_gravity():
    """G = 1 m/s^2 along -z (the arm's weight needs ~14 N m of th2): with the compensation g_theta,
    g_psi of Eq. (12) the steady state is the target; without it the P term alone would hold
    the weight with an offset G_psi / Kp of order 1 m or rad."""
    r = rs.run("unfold", ["sim.gravity=[0.0, 0.0, -1.0]"])
    check_converged(r, tol_final=1e-4)
    assert r.summary["peak_torque_Nm"] > 10.0 and not r.summary["saturation"]["active"]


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
