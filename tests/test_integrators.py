"""Every integrator (RK4, Dormand-Prince, Radau) reaches the same end of the unfold, keeps the
closure, and stops cleanly (keeping its samples) when the state goes bad."""

import numpy as np
import pytest

import reconfsim as rs
from reconfsim.chain.stability import (StepSizeMonitor, rhs_eigenvalues, rk4_amplification,
                                       stable_step, step_bound)
from reconfsim.chain.stepping import INTEGRATORS, METHOD_DEFAULTS, IntegratorSettings

# The criterion: final state within 1e-6 of RK4 at 5 ms. The final state is the
# equilibrium the controller converges to, so integration errors made early decay with it.
FINAL_TOL = 1e-6
# Drift compensation leaves |Phi| < 1e-12 after each step; 1e-10 is the acceptance bound.
PHI_TOL = 1e-10


@pytest.fixture(scope="module")
def runs():
    exp = rs.prepare(rs.load_scenario("unfold"))
    out = {m: rs.simulate(exp.system, exp.x0, 80.0, IntegratorSettings(method=m, dt=0.005))
           for m in INTEGRATORS}
    return exp, out


def test_every_integrator_reaches_the_same_final_state(runs):
    exp, out = runs
    reference = out["rk4"].x[-1]
    for method, traj in out.items():
        assert not traj.partial, (method, traj.message)
        assert traj.t[-1] == pytest.approx(80.0)
        assert np.abs(traj.x[-1] - reference).max() <= FINAL_TOL, method
        # ... and it is the target: psi within 1e-5 of psi_d after 80 s (slow pole 1/6 1/s)
        psi = traj.x[-1][exp.arm.passive]
        assert np.abs(psi - exp.psi_target).max() <= 1e-5, method


def test_error_controlled_integrators_agree_along_the_whole_run(runs):
    """Dormand-Prince at rtol 1e-9 and Radau at its default rtol agree on every 5 ms sample to
    that rtol (measured 1.5e-6 at 1e-5). RK4 at 5 ms is 2.5e-4 off during the first 20 ms: its
    step is 0.45 / |lambda_fast| there."""
    _, out = runs
    rtol = METHOD_DEFAULTS["radau"]["rtol"]
    assert np.abs(out["adaptive"].x - out["radau"].x).max() <= rtol


def test_every_integrator_keeps_the_closure(runs):
    exp, out = runs
    c = exp.constraint
    for method, traj in out.items():
        worst = max(np.abs(c.residual(x[:exp.system.nq])).max() for x in traj.x)
        assert worst <= PHI_TOL, method


def test_radau_needs_far_fewer_evaluations(runs):
    """The closed loop is stiff (fast pole near -214 1/s): the L-stable method's step is not bound
    by it. Counts, not times, so this cannot flake."""
    _, out = runs
    assert out["radau"].evaluations * 5 < out["rk4"].evaluations
    assert out["radau"].steps * 20 < out["adaptive"].steps


@pytest.mark.parametrize("method", INTEGRATORS)
def test_a_non_finite_state_stops_the_run_and_keeps_the_samples(method):
    exp = rs.prepare(rs.load_scenario("unfold"))
    system = exp.system
    rhs = system.rhs
    calls = {"n": 0}

    def poisoned(x):
        calls["n"] += 1
        out = rhs(x)
        return out * np.nan if calls["n"] > 400 else out

    system.rhs = poisoned
    traj = rs.simulate(system, exp.x0, 80.0, IntegratorSettings(method=method))
    assert traj.partial and "non-finite" in traj.message and " t = " in traj.message
    assert 0 < traj.t[-1] < 80.0 and len(traj.t) == len(traj.x) > 1
    assert np.all(np.isfinite(traj.x))


@pytest.mark.parametrize("rtol, atol", [(1e-4, 1e-6), (3e-4, 1e-6)])
def test_radau_at_loose_tolerances_completes(rtol, atol):
    """Regression: with f left at the unprojected end point, the error estimate f + Z E was off
    by the projection and the step size collapsed (t = 4.2 s and 4.9 s for these two)."""
    exp = rs.prepare(rs.load_scenario("unfold"))
    traj = rs.simulate(exp.system, exp.x0, 80.0,
                       IntegratorSettings(method="radau", rtol=rtol, atol=atol))
    assert not traj.partial, traj.message
    assert np.abs(traj.x[-1][exp.arm.passive] - exp.psi_target).max() <= 1e-4


def test_unbounded_max_step_runs():
    r = rs.run("unfold", ["sim.max_step=inf", "sim.duration=1"])
    assert r.experiment.settings.resolved("max_step") == float("inf")
    assert not r.trajectory.partial and r.summary["max_phi"] <= PHI_TOL


def test_rk4_stability_region_matches_the_published_bounds():
    """|R(z)| = 1 at z = -2.7853 on the real axis and at z = +-2 sqrt(2) i on the imaginary axis
    (Hairer and Wanner, Solving ODEs II, Sec. IV.2); eigenvalues of a linear rhs are found."""
    assert stable_step(-1.0 + 0j) == pytest.approx(2.785293563, rel=1e-9)
    assert stable_step(-1e-12 + 1j) == pytest.approx(2 * np.sqrt(2), rel=1e-6)
    assert stable_step(0.5 + 0j) == float("inf")  # a growing mode is not a step-size matter
    assert rk4_amplification(-2.0) < 1 < rk4_amplification(-2.8)
    A = np.array([[0.0, 1.0], [-400.0, -50.0]])  # poles -10 and -40 [1/s]
    eig = np.sort(rhs_eigenvalues(lambda x: A @ x, np.array([0.3, -1.0])).real)
    assert eig == pytest.approx([-40.0, -10.0], rel=1e-6)
    assert step_bound(eig)[0] == pytest.approx(2.785293563 / 40.0, rel=1e-6)


def test_the_fast_pole_is_the_published_one():
    """PHYSICS.md section 2: the closed loop's fastest pole is about -90 1/s at the canonical
    start (README: -89 1/s); the unfolded arm (refold's start) about -214 1/s."""
    for name, pole in (("unfold", -89.0), ("refold", -214.0)):
        exp = rs.prepare(rs.load_scenario(name))
        h_max, lam = step_bound(rhs_eigenvalues(exp.system.rhs, exp.x0))
        assert lam.real == pytest.approx(pole, rel=0.03) and abs(lam.imag) < 1e-6
        assert h_max == pytest.approx(2.785293563 / abs(lam), rel=1e-9)


def test_rk4_beyond_its_stability_limit_stops_with_a_step_size_message():
    """dt = 20 ms is stable at the start (bound 31 ms) but not once the fast pole passes
    -139 1/s (about 2 s into the unfold): the run stops there and says why, not 'singular'."""
    exp = rs.prepare(rs.load_scenario("unfold"))
    traj = rs.simulate(exp.system, exp.x0, 80.0, IntegratorSettings(method="rk4", dt=0.02))
    assert traj.partial and traj.message.startswith("step size:")
    assert "sim.dt = 0.02 s" in traj.message and "singular" not in traj.message
    info = traj.extra["step_size"]
    assert info["stable_bound_s"] < 0.02 and info["pole_re_1_s"] * 0.02 < -2.7853
    assert 0.5 < traj.t[-1] < 10.0 and np.all(np.isfinite(traj.x))
    # the stop came before the state went bad: the closure still holds at the last sample
    assert np.abs(exp.constraint.residual(traj.x[-1, :exp.system.nq])).max() <= PHI_TOL


@pytest.mark.parametrize("failure", [np.linalg.LinAlgError, rs.SingularConfigurationError])
def test_a_failing_rk4_run_at_an_unstable_step_is_reported_as_a_step_size_problem(failure):
    """With the periodic check pushed past the end, a failure at 10 s (injected: the 2000th
    evaluation raises, as for a diverged state) at dt = 20 ms is explained by the step, not
    blamed on a singularity: the fast pole is past -139 1/s there."""
    exp = rs.prepare(rs.load_scenario("unfold", ["sim.duration=20"]))
    system, rhs = exp.system, exp.system.rhs
    calls = {"n": 0}

    def failing(x):
        calls["n"] += 1
        if calls["n"] == 2000:  # once: the post-mortem check may evaluate at the last state
            raise failure("injected")
        return rhs(x)

    system.rhs = failing
    original = StepSizeMonitor.check

    def check_once(self, x, t):
        original(self, x, t)
        self.next_t = float("inf")

    StepSizeMonitor.check = check_once
    try:
        traj = rs.simulate(system, exp.x0, 20.0, IntegratorSettings(method="rk4", dt=0.02))
    finally:
        StepSizeMonitor.check = original
    assert traj.partial and traj.message.startswith("step size: the state diverged"), traj.message
    assert traj.extra["step_size"]["stable_bound_s"] < 0.02


def test_duration_must_be_a_multiple_of_dt():
    with pytest.raises(rs.ReconfsimError, match="sim.duration: 10.003 s is not a multiple of "
                       "sim.dt = 0.02 s; nearest allowed: 10 s or 10.02 s"):
        rs.load_scenario("unfold", ["sim.duration=10.003"])
    assert rs.load_scenario("unfold", ["sim.duration=0.3", "sim.dt=0.1"]).duration == 0.3
