"""Sec. 3.1: with G = 0 and tau = 0 the closed chain conserves K (Eq. 20) for every accepted
direction set; drift compensation (Eqs. 15-19) keeps Phi at round-off; RK4's energy error
shrinks at fourth order; the free motion's path does not depend on its speed."""

import numpy as np
import pytest
from conftest import LOWER_PAIRS, consistent_states

import reconfsim as rs
from reconfsim.arm.closed_loop import ClosedLoop

# RK4 at 5 ms on this loop: round-off plus O(h^4), measured 1e-15 (K0 = 3.2e-2 J) to 4e-11
# (K0 = 3.2 J) relative; the acceptance bound is 1e-10.
STD_K_REL = 1e-10
PHI_TOL = 1e-10  # Gauss-Newton stops below 1e-12


@pytest.mark.parametrize("name", ["energy", "energy-high"])
def test_energy_is_conserved_and_constraint_holds(name):
    r = rs.run(name)
    s = r.summary
    assert not r.trajectory.partial, s["message"]  # no end stop met: L stays in [0.9, 2.0] m
    assert s["limit_excursions"] == {}
    # paper: 7.5e-4 with its scheme
    assert s["std_K_over_K0"] <= STD_K_REL
    assert s["max_phi"] <= PHI_TOL


def test_free_motion_path_does_not_depend_on_its_speed():
    """With tau = 0 and G = 0, q(t) at 100x the energy is q(10 t) (Eq. 9 is invariant under
    t -> c t, q' -> q'/c): energy-high's 1 s retraces energy's 10 s, sample by sample.
    RK4's error at 5 ms (resp. 0.5 ms equivalent) is ~1e-11 here, hence 1e-8."""
    low, high = rs.run("energy"), rs.run("energy-high", ["sim.dt=0.0005"])
    q_low, q_high = low.trajectory.x[:, :10], high.trajectory.x[:, :10]
    assert len(q_low) == len(q_high) == 2001
    assert np.abs(q_low - q_high).max() <= 1e-8
    assert np.abs(10 * low.trajectory.x[:, 10:] - high.trajectory.x[:, 10:]).max() <= 1e-7


@pytest.mark.parametrize("directions", LOWER_PAIRS, ids=[" ".join(d) for d in LOWER_PAIRS])
def test_every_accepted_direction_set_conserves_energy(directions):
    """K0 = 3.2 J, 0.5 s (no end stop is met), RK4 at 5 ms: std K / K0 <= 1e-10 for each of the
    21 accepted sets; r < 4 needs m = 1 by Eq. (3)."""
    unlock = '["cyl1", "cyl2"]' if len(directions) >= 4 else '["cyl1"]'
    rate = [] if len(directions) >= 4 else ["free.psi_rate={L1 = 1.0, alpha1 = 0.1}"]
    sets = "[" + ", ".join(f'"{d}"' for d in directions) + "]"
    r = rs.run("energy-high", [f"dock.directions={sets}", f"unlock={unlock}",
                                        "sim.duration=0.5", *rate])
    s = r.summary
    assert not r.trajectory.partial, s["message"]
    assert s["K0_J"] == pytest.approx(3.2, rel=1e-12)
    assert s["std_K_over_K0"] <= STD_K_REL
    assert s["max_phi"] <= PHI_TOL


def test_a_refused_set_would_lose_energy(arm, constraint, q0, monkeypatch):
    """Why x y z rx is refused: forced past the check, A = S J_local is not the tangent of
    S log6 = 0, and the projection after each step removes energy (7.7 % in 10 s)."""
    from reconfsim.arm import dock
    from reconfsim.chain import closures

    with pytest.raises(rs.ReconfsimError, match="not a lower pair"):
        rs.load_scenario("energy-high", ['dock.directions=["x", "y", "z", "rx"]'])
    for module in (closures, dock):  # forced past the check
        monkeypatch.setattr(module, "is_lower_pair", lambda rows: True)
    c = rs.DockConstraint(arm, constraint.oM_dock, ("x", "y", "z", "rx"))
    system = ClosedLoop(arm, c)
    (q, v, _), = consistent_states(c, q0, 1, seed=30, spread=0.0)
    v *= np.sqrt(3.2 / system.dynamics.kinetic_energy(q, v))
    traj = rs.simulate(system, np.concatenate((q, v)), 0.5, rs.IntegratorSettings("rk4"))
    K = np.array([system.dynamics.kinetic_energy(x[:10], x[10:]) for x in traj.x])
    assert not traj.partial and K.std() / K[0] > 1e-5


def test_rk4_energy_error_shrinks_16x_when_the_step_halves():
    errors = [rs.run("energy-high", [f"sim.dt={dt}"]).summary["max_abs_K_minus_K0_J"]
              for dt in (0.02, 0.01)]
    ratio = errors[0] / errors[1]
    # global error O(h^4): 2^4 = 16 (measured 16.02); the band allows for higher-order terms
    assert 14 < ratio < 18, ratio


def test_drift_compensation_matters():
    """Without the projection the residual integrates up from RK4's local errors (measured
    1.6e-7 at 2 s, 1.6e-6 at 20 s on the unfold); with it it stays below the Gauss-Newton
    tolerance."""
    runs = {dc: rs.run("unfold", ['sim.integrator="rk4"', "sim.duration=20",
                                           f"sim.drift_compensation={dc}"])
            for dc in ("true", "false")}
    with_dc = runs["true"].diagnostics["phi_norm"]
    without = runs["false"].diagnostics["phi_norm"]
    assert with_dc.max() <= PHI_TOL
    assert without[-1] > 5 * without[len(without) // 10]
    assert without[-1] > 1e4 * with_dc.max()


def test_adaptive_integrator_conserves_energy_too():
    s = rs.run("energy", ["sim.integrator=\"adaptive\""]).summary
    assert s["std_K_over_K0"] <= 1e-9
    assert s["max_phi"] <= PHI_TOL
