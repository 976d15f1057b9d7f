"""Every integrator (RK4, Dormand-Prince, Radau) reaches the same end of the unfold, keeps the
closure, and stops cleanly (keeping its samples) when the state goes bad."""

import numpy as np
import pytest

import reconfsim as rs
from reconfsim.simulate import INTEGRATORS, METHOD_DEFAULTS, IntegratorSettings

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


def test_unbounded_max_step_is_accepted_from_a_scenario():
    sc = rs.load_scenario("unfold", ["sim.max_step=inf", "sim.duration=1"])
    assert sc.max_step == float("inf")
