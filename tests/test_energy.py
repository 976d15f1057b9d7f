"""Sec. 3.1: with G = 0 and tau = 0 the closed chain conserves K (Eq. 20); drift compensation
(Eqs. 15-19) keeps Phi at round-off; RK4's energy error shrinks at fourth order."""

import numpy as np
import pytest

import reconfsim as rs


@pytest.fixture(scope="module")
def energy_run():
    return rs.run_scenario("energy")


def test_energy_scenario_is_the_papers_experiment(energy_run):
    s, t = energy_run.summary, energy_run.trajectory.t
    assert len(t) == 2001 and t[-1] == pytest.approx(10.0) and t[1] == pytest.approx(0.005)
    assert s["K0_J"] == pytest.approx(3.2e-2, rel=1e-12)
    assert np.all(energy_run.diagnostics["tau"] == 0.0)
    # v(0) in null(A)
    exp = energy_run.experiment
    q0, v0, _ = exp.system.split(exp.x0)
    assert np.abs(exp.constraint.velocity_jacobian(q0) @ v0).max() < 1e-14


def test_energy_is_conserved_and_constraint_holds(energy_run):
    s = energy_run.summary
    # paper: 7.5e-4 with its scheme; RK4 at 5 ms leaves only round-off plus O(h^4) ~ 1e-15
    assert s["std_K_over_K0"] <= 1e-10
    assert s["max_phi"] <= 1e-10


def test_energy_at_100x_the_energy():
    s = rs.run_scenario("energy-high").summary
    assert s["K0_J"] == pytest.approx(3.2, rel=1e-12)
    assert s["std_K_over_K0"] <= 1e-7
    assert s["max_phi"] <= 1e-10


def test_rk4_energy_error_shrinks_16x_when_the_step_halves():
    errors = [rs.run_scenario("energy-high", [f"sim.dt={dt}", "sim.duration=4"])
              .summary["max_abs_K_minus_K0_J"] for dt in (0.02, 0.01)]
    ratio = errors[0] / errors[1]
    # global error O(h^4): 2^4 = 16; the band allows for the pre-asymptotic part
    assert 12 < ratio < 21, ratio


def test_drift_compensation_matters():
    runs = {dc: rs.run_scenario("energy-high", [f"sim.drift_compensation={dc}"])
            for dc in ("true", "false")}
    with_dc = runs["true"].diagnostics["phi_norm"]
    without = runs["false"].diagnostics["phi_norm"]
    assert with_dc.max() <= 1e-10
    # without it the residual integrates up: it grows over the run and ends far above
    assert without[-1] > 10 * without[len(without) // 10]
    assert without[-1] > 100 * with_dc.max()


def test_adaptive_integrator_conserves_energy_too():
    s = rs.run_scenario("energy", ["sim.integrator=\"adaptive\""]).summary
    assert s["std_K_over_K0"] <= 1e-9
    assert s["max_phi"] <= 1e-10
