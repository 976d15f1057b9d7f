"""The controller as flown (issue "As flown"): friction in the joints, a digital controller with
a zero-order hold, encoders and torque noise, each against a prediction the simulator does not
make itself: the static balance of the law against Coulomb friction, the power friction
dissipates, the sampled loop's stability from the loop's fastest pole, the encoder's resolution
mapped through the closed chain."""

import json
import math
import subprocess
import sys
from functools import lru_cache

import numpy as np
import pytest

from reconfsim import scenarios
from reconfsim.arm.sampled_loop import SampledLoop
from reconfsim.chain.stability import rhs_eigenvalues, tangent_basis
from reconfsim.chain.stepping import simulate
from reconfsim.core.errors import ReconfsimError
from reconfsim.docked.experiment import prepare

KP = 5.0  # the unfold's Kp [N/m, N m/rad]


def run(name, sets, check_rate=True):
    sc = scenarios.load(name, sets)
    exp = prepare(sc, check_rate)
    return exp, simulate(exp.system, exp.x0, sc.duration, exp.settings)


def passive(exp, traj):
    return traj.x[:, :exp.system.nq][:, exp.arm.passive]


def table(names, values):
    return "{" + ", ".join(f"{n} = {float(v)!r}" for n, v in zip(names, values)) + "}"


def test_zero_friction_and_no_rate_are_the_paper_loop_bit_for_bit():
    """All as-flown keys at their 'off' values leave the run exactly today's (the plant gets no
    friction term, the controller stays continuous)."""
    sets = ["sim.duration=4"]
    exp0, plain = run("unfold", sets)
    exp1, off = run("unfold", sets + ["friction.coulomb=0.0", "friction.viscous=0.0",
                                      "actuators.viscous=0.0", "actuators.coulomb=0.0"])
    assert exp1.system.friction is None and exp1.system.digital is None
    assert np.array_equal(plain.x, off.x)


def test_coulomb_friction_on_passive_joints_leaves_the_static_balance_error():
    """At rest the law's PD force balances the joint's Coulomb friction: Kp |e| = F_c on that
    coordinate (psi are the closed chain's own coordinates, so a passive joint's force maps to
    itself); the arm approaches from below, so it stops short: e = -F_c / Kp. The tanh
    regularization creeps at v_s atanh(Kp |e| / F_c) < 1e-5 x 3 m/s: < 2 mm over 60 s, 2 % of
    0.1 m; the bound is 5 %."""
    coulomb = {"L1": 0.5, "alpha1": 0.3}  # [N], [N m]
    exp, traj = run("unfold", ["sim.duration=60", "friction.velocity_scale=1e-5"]
                    + [f"friction.coulomb.{n}={v}" for n, v in coulomb.items()])
    assert not traj.partial, traj.message
    err = passive(exp, traj)[-1] - exp.psi_target
    names = exp.arm.passive_names
    for n, fc in coulomb.items():
        assert err[names.index(n)] == pytest.approx(-fc / KP, rel=0.05), n
    # the frictionless coordinates settle as without friction (the unfold's 60 s error: 2e-4)
    for n in ("L2", "alpha2"):
        assert abs(err[names.index(n)]) < 1e-3


def test_viscous_friction_dissipates_exactly_its_power():
    """Free motion (tau = 0) with viscous friction on two passive joints and one motor: the
    energy lost equals the friction's work, K(0) - K(t) = int sum_i b_i q_i'^2 dt (Eq. 20 and
    the power balance; the dock does no work). The trapezoid rule at 5 ms over the 3 s
    oscillation is exact to ~1e-5 of the loss; the bound is 1e-3."""
    b = {"L1": 0.8, "alpha1": 0.05}
    exp, traj = run("energy", ["sim.duration=3", "actuators.viscous.th2=0.2"]
                    + [f"friction.viscous.{n}={v}" for n, v in b.items()])
    s, arm = exp.system, exp.arm
    v = traj.x[:, s.nq:s.nq + s.nv]
    K = np.array([s.dynamics.kinetic_energy(x[:s.nq], x[s.nq:s.nq + s.nv]) for x in traj.x])
    coeff = np.zeros(s.nv)
    for n, value in b.items():
        coeff[arm.passive[arm.passive_names.index(n)]] = value
    coeff[arm.active[arm.description.active.index("th2")]] = 0.2
    power = (coeff * v ** 2).sum(axis=1)
    work = np.concatenate(([0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(traj.t))))
    loss = K[0] - K
    assert loss[-1] > 0.2 * K[0]  # friction matters here
    assert np.abs(loss - work).max() < 1e-3 * loss[-1]


def test_a_digital_controller_at_1_khz_flies_the_continuous_unfold():
    """At 1 kHz the hold is a fifth of the fast pole's time constant (T |lambda| = 0.21, far
    below the 2 where it goes unstable): the run stays within a millimetre of the continuous one
    (the ZOH's lag T/2 = 0.5 ms against a motion of ~0.1 m/s at most) and ends where it does."""
    sets = ["sim.duration=30"]
    exp, continuous = run("unfold", sets)
    _, digital = run("unfold", sets + ["control.rate=1000"])
    a, b = passive(exp, continuous), passive(exp, digital)
    assert np.abs(a - b).max() < 1e-3
    assert np.abs(a[-1] - b[-1]).max() < 1e-5
    assert digital.extra["control_rate_checks"] >= 60  # checked along the run, every 0.5 s


@lru_cache(maxsize=1)
def unfolded_hold():
    """The overrides of a 5 mm step about the unfolded configuration (where the loop's fast pole
    is fastest, -214 1/s), simulated 3 s at 1 ms output."""
    exp, traj = run("unfold", ["sim.duration=40"])
    x, arm = traj.x[-1], exp.arm
    q = x[:exp.system.nq]
    names = arm.passive_names
    return (f"initial.theta={[float(v) for v in q[arm.active]]}",
            f"initial.psi={table(names, q[arm.passive])}",
            f"target.psi={table(names, q[arm.passive] + 0.005)}",
            "estimator.initial_error={L1=0.0}", "sim.duration=3", "sim.dt=0.001")


@pytest.mark.parametrize("delay, rate, extra", [
    (False, "exact", []), (True, "exact", ["control.delay=true"]),
    (False, "difference", ['sensors.rate="difference"']),
    (False, "filter", ['sensors.rate="filter"', "sensors.bandwidth=50.0"])])
def test_the_sampled_loop_goes_unstable_where_its_fastest_pole_says(delay, rate, extra):
    """Prediction: the sampled loop's spectral radius (expm of the linearized plant, the law and
    the estimator closed at period T) crosses 1 at the rate the fast mode alone gives: a mode
    s' = lambda s (lambda = -Kd / m, the derivative through the mode's inertia) under a ZOH of
    its own rate feedback has z = 1 + lambda T, unstable for T > 2 / |lambda|, so f > |lambda| /
    2; with a period of delay z^2 - z - lambda T = 0, |z| = 1 at T = 1 / |lambda|: f >
    |lambda|. lambda from the RK4 monitor's finite-difference Jacobian of the continuous
    right-hand side (code the sampled analysis does not use). The rate read as a difference of
    two readings adds half a period of lag to the derivative, which the fast mode barely feels
    (+0.1 %); a 50 rad/s low-pass on it adds more lag and needs a faster rate (no closed form
    here: simulation only). Simulation:
    10 % below the predicted rate the run's torques grow to the motors' limits, 10 % above it
    they decay."""
    hold = list(unfolded_hold())
    exp, _ = run("unfold", hold + ["sim.duration=0.001"])  # the continuous loop there
    s, x0 = exp.system, exp.x0
    fast = min(rhs_eigenvalues(s.rhs, x0, tangent_basis(s, x0)).real)
    assert -230 < fast < -200  # PHYSICS.md section 2: -214 1/s unfolded
    loop = SampledLoop(s, x0)
    assert min(loop.continuous_poles().real) == pytest.approx(fast, rel=1e-3)
    how = {"delay": delay, "rate": rate, "bandwidth": 50.0 if rate == "filter" else math.inf}
    predicted = loop.stable_above(**how)
    if rate != "filter":
        assert predicted == pytest.approx(abs(fast) * (1.0 if delay else 0.5), rel=0.03)
    else:
        assert loop.stable_above(rate="difference") < predicted < 1.05 * loop.stable_above(
            rate="difference")

    effort = exp.arm.model.effortLimit[exp.arm.active]
    for factor, unstable in ((0.9, True), (1.1, False)):
        sets = hold + [f"control.rate={factor * predicted!r}"] + extra
        if unstable:  # refused as input: the loop is unstable from the start
            with pytest.raises(ReconfsimError, match="control.rate: .* unstable at the start"):
                prepare(scenarios.load("unfold", sets))
            # without the check, watch it: the hold's torques grow to the limits
            _, traj = run("unfold", sets, check_rate=False)
        else:
            _, traj = run("unfold", sets)
        tau = traj.extra["per_sample"]["tau"][:, exp.arm.active]
        last = np.abs(tau[-500:]).max(axis=0)
        swing = np.abs(np.diff(tau, axis=0))
        growth = swing[-500:].max() / swing[:500].max()
        if unstable:  # to the motors' limits, or (the filter's slower growth) tenfold
            assert np.any(last >= effort * (1 - 1e-12)) or growth > 10, (last, growth)
        else:  # decays (the 50 rad/s filter's own slower mode: to 3 % in 3 s; the others 1e-5)
            assert growth < 0.05, growth
            assert not traj.partial


def reconfsim_cli(*args):
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, timeout=600)


def test_a_rate_that_goes_unstable_on_the_way_stops_the_run_with_exit_3(tmp_path):
    """80 Hz is stable at the stowed start (it needs 44 Hz) and not unfolded (107 Hz): the
    monitor stops the run where the loop crosses, one line, partial result, exit 3."""
    out = tmp_path / "r80"
    r = reconfsim_cli("run", "--scenario", "unfold", "--set", "control.rate=80", "--no-plots",
                      "--out", str(out))
    assert r.returncode == 3, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "control rate: the sampled loop is unstable at t = " in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    limit = summary["control_rate_limit"]
    assert summary["partial"] and 80 < limit["stable_above_hz"] < 107
    assert 1.0 < limit["t_s"] < 20.0 and limit["spectral_radius"] > 1.0
    assert summary["as_flown"]["control_rate_hz"] == 80


def test_a_rate_unstable_at_the_start_is_refused_in_one_line():
    r = reconfsim_cli("run", "--scenario", "unfold", "--set", "control.rate=40", "--no-plots",
                      "--out", "/nonexistent/never-written")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0
    assert "control.rate: 40 Hz makes the sampled loop unstable at the start" in r.stderr
    assert "allowed: control.rate > 44" in r.stderr


def test_encoder_quantization_leaves_its_resolution_mapped_through_the_closed_chain():
    """With encoders of q = 2 pi / 16384 rad, the estimator closes the chain on readings up to
    q / 2 off per motor, so psi_hat settles off psi by ~A_psi^+ A_theta (theta_s - theta), and
    the law drives psi_hat, not psi, to the target: the steady error is of the order of
    ||A_psi^+ A_theta|| q (within a factor 2). A 1 cm step about the stowed configuration,
    settled by 40 s (without the encoders its error there is 4e-5, at 50 s 5e-6)."""
    counts = 16384
    base = ["target.psi={L1 = 1.01, alpha1 = 0.01, L2 = 1.0, alpha2 = 0.0}",
            "estimator.initial_error={L1 = 0.0}", "sim.duration=50", "control.rate=200"]
    exp, traj = run("unfold", base + [f"sensors.resolution={counts}"])
    _, exact = run("unfold", base)
    s, arm = exp.system, exp.arm
    A = s.velocity_jacobian(traj.x[-1, :s.nq])
    mapped = np.linalg.norm(np.linalg.pinv(A[:, arm.passive]) @ A[:, arm.active], 2)
    expected = mapped * 2 * math.pi / counts
    steady = np.linalg.norm(passive(exp, traj) - exp.psi_target, axis=1)[traj.t >= 45]
    assert 0.5 * expected < steady.max() < 2 * expected, (steady.max(), expected)
    without = np.linalg.norm(passive(exp, exact)[-1] - exp.psi_target)
    assert without < 0.05 * expected
    sensed = traj.extra["per_sample"]["theta_sensed"]
    assert np.allclose(sensed / (2 * math.pi / counts), np.round(sensed / (2 * math.pi / counts)),
                       atol=1e-9)


def test_noise_is_reproducible_bit_for_bit_and_the_seed_changes_it():
    noisy = ["sim.duration=2", "control.rate=500", "sensors.noise=1e-5",
             "actuators.torque_noise=0.05"]
    exp, a = run("unfold", noisy)
    _, b = run("unfold", noisy)
    _, c = run("unfold", noisy + ["control.seed=7"])
    assert np.array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)
    again = simulate(exp.system, exp.x0, 2.0, exp.settings)  # the same system: a fresh start
    assert np.array_equal(a.x, again.x)
    # what the controller sees is not what the summary reports: the true angles
    theta = a.x[:, :exp.system.nq][:, exp.arm.active]
    off = a.extra["per_sample"]["theta_sensed"] - theta
    assert 3e-6 < off.std() < 3e-5


@pytest.mark.parametrize("sets, key", [
    (["sensors.noise=1e-5"], "sensors"),
    (["actuators.torque_noise=0.1"], "actuators.torque_noise"),
    (["control.delay=true"], "control.delay"),
    (["control.rate=100", 'sensors.rate="filter"'], "sensors.bandwidth"),
    (["control.rate=100", "sensors.bandwidth=10.0"], "sensors.bandwidth"),
    (["control.rate=100", "sensors.resolution.th9=100"], "sensors.resolution.th9"),
    (["friction.coulomb.L9=0.1"], "friction.coulomb.L9"),
    (["friction.viscous=-1.0"], "friction.viscous"),
    (["control.rate=0"], "control.rate"),
    (["control.seed=-1", "control.rate=100"], "control.seed"),
])
def test_as_flown_keys_are_checked_in_one_line(sets, key):
    with pytest.raises(ReconfsimError) as info:
        scenarios.load("unfold", sets)
    message = str(info.value)
    assert message.startswith(f"unfold.toml: {key}") and "\n" not in message, message


def test_integer_draws_are_uniform_over_low_to_high_inclusive(tmp_path):
    """The documented draw: u from default_rng(seed), k = low + floor(u (high - low + 1));
    every integer of a small range comes up, each about equally often."""
    from reconfsim.studies import study as studies

    path = tmp_path / "s.toml"
    path.write_text('scenario = "unfold"\nset = ["control.rate=200"]\n[random]\ncount = 3000\n'
                    'seed = 5\n"control.seed" = { low = 3, high = 7, scale = "integer" }\n')
    draws = np.array([p["control.seed"] for p in studies.points(studies.load(str(path)))])
    u = np.random.default_rng(5).random((3000, 1))[:, 0]
    assert np.array_equal(draws, 3 + np.floor(u * 5).astype(int))
    assert all(isinstance(p, int) for p in draws.tolist())
    counts = np.bincount(draws - 3, minlength=5)
    assert counts.min() > 3000 / 5 - 4 * math.sqrt(3000 * 0.2 * 0.8)  # 4 sigma of a binomial
    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "unfold"\n[random]\ncount = 3\n'
                   '"control.kp" = { low = 1, high = 7, scale = "integer" }\n')
    with pytest.raises(ReconfsimError, match="random.control.kp: draws integers"):
        studies.load(str(bad))


def test_the_monte_carlo_study_draws_seeds_and_friction_and_writes_its_spread(tmp_path, capsys):
    """The built-in study, fewer and shorter draws, on a 2-worker LocalCluster: every point a
    different seed and friction, their spread in the summary (printed) and the histograms."""
    from reconfsim.studies import study as studies
    from reconfsim.studies import sweep

    text = studies.resolve("montecarlo").read_text()
    assert "count = 100" in text and "sim.duration=60" in text
    path = tmp_path / "mc.toml"
    path.write_text(text.replace("count = 100", "count = 6").replace("sim.duration=60",
                                                                   "sim.duration=4"))
    summary = sweep.sweep(str(path), out=tmp_path / "out", workers=2, progress=True)
    assert "dashboard: http://127.0.0.1:" in capsys.readouterr().out
    assert summary["ok"] == summary["points"] == 6, summary
    spread = summary["spread"]
    for metric in ("peak_torque_Nm", "max_abs_final_error"):
        st = spread[metric]
        assert st["n"] == 6 and st["min"] <= st["p5"] <= st["median"] <= st["p95"] <= st["max"]
        assert st["std"] > 0  # the draws differ
        assert f"spread      {metric}: mean {st['mean']:.4g}" in sweep.format_summary(summary)
    assert (tmp_path / "out" / "figures" / "histograms.png").stat().st_size > 10_000
    points = studies.points(studies.load(str(path)))
    assert len({p["control.seed"] for p in points}) == 6
    assert all(0.01 <= p["friction.coulomb.L1"] <= 0.03 for p in points)


def test_a_digital_run_writes_the_torque_it_held_the_readings_and_the_friction(tmp_path):
    """With a delay the held torque is not the law at the sample's state: the result must carry
    the one the plant felt (bit for bit the simulation's), the encoder readings and the friction
    force f = -b v - F_c tanh(v / v_s) at the written rates, and draw them."""
    from reconfsim import api

    sets = ["sim.duration=2", "sim.dt=0.004", "control.rate=250", "control.delay=true",
            "sensors.resolution=65536", "friction.coulomb.L1=0.2", "friction.viscous.L2=0.5",
            "friction.velocity_scale=1e-3"]
    result = api.run("unfold", sets, out=tmp_path / "r")
    npz = np.load(tmp_path / "r" / "trajectory.npz")
    exp, traj = run("unfold", sets)
    assert np.array_equal(npz["tau"], traj.extra["per_sample"]["tau"])
    sensed = npz["theta_sensed"]
    assert np.array_equal(sensed, traj.extra["per_sample"]["theta_sensed"])
    # a sample per instant (dt = T): the torque held from instant i is the law at the reading of
    # instant i - 1 (the rate: the difference of readings i - 1 and i - 2), 0 over the first
    s, active, T = exp.system, exp.arm.active, 0.004
    assert np.all(npz["tau"][0] == 0.0)
    for i in (2, 10, 250, 499):
        seen = traj.x[i - 1].copy()
        seen[active] = sensed[i - 1]
        seen[s.nq + active] = (sensed[i - 1] - sensed[i - 2]) / T
        np.testing.assert_allclose(npz["tau"][i], s.control(seen, traj.t[i - 1])[0],
                                   rtol=1e-12, atol=1e-12)
    names = list(npz["joint_names"])
    v = npz["v"]
    i, j = names.index("cyl1_length"), names.index("cyl2_length")
    np.testing.assert_allclose(npz["friction_force"][:, i], -0.2 * np.tanh(v[:, i] / 1e-3),
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(npz["friction_force"][:, j], -0.5 * v[:, j], rtol=1e-12,
                               atol=1e-15)
    assert result.summary["as_flown"]["friction"]["coulomb"] == {"cyl1_length": 0.2}
    for figure in ("friction.png", "estimator_error.png"):
        assert (tmp_path / "r" / "figures" / figure).stat().st_size > 10_000


def test_the_peak_torque_and_the_saturation_see_every_hold_not_only_the_samples():
    """At 200 Hz with a one-period delay the step's torque is held from 5 ms on, between two
    20 ms samples: the summary's peak torque and saturation must be those of the same run
    sampled at every instant (dt = T: each hold is a sample; the steps end on the same instants,
    so the physics is the same to round-off). Sampled alone, 20 ms saw 9.8 N m of 14.1."""
    from reconfsim import api

    base = ["sim.duration=1", "control.rate=200", "control.delay=true"]
    for effort, saturated in ((50.0, False), (12.0, True)):
        sets = base + [f"model.shoulder_effort={effort}"]
        every = api.run("unfold", sets + ["sim.dt=0.005"]).summary
        coarse = api.run("unfold", sets + ["sim.dt=0.02"]).summary
        assert every["saturation"]["active"] is saturated
        assert coarse["peak_torque_Nm"] == pytest.approx(every["peak_torque_Nm"], rel=1e-12)
        assert coarse["peak_torque_joint"] == every["peak_torque_joint"] == "th1"
        assert (coarse["saturation"]["active"], coarse["saturation"]["joints"]) == \
            (saturated, every["saturation"]["joints"])
        if saturated:  # clipped at the effort; its first hold inside the first 20 ms sample
            assert every["peak_torque_Nm"] == effort
            assert 0.0 < every["saturation"]["first_s"] <= coarse["saturation"]["first_s"] \
                <= every["saturation"]["first_s"] + 0.02
        else:
            assert every["peak_torque_Nm"] > 14.0
