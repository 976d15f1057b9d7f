"""The built-ins run by Radau sample every 20 ms (issue "Speed of a run and of a study"): the
integrator's steps do not depend on the sampling, so a run's figures at 20 ms are those at 5 ms
to 0.1 %, its times within one sample; a speed's peak between samples comes from the cubic
Hermite interpolant of (v, q''), not from the samples alone."""

import numpy as np
import pytest

import reconfsim as rs
from reconfsim.docked.summary import hermite_peak

# figures of the summary compared relatively at 0.1 % (the tolerance)
RELATIVE = ("peak_torque_Nm", "peak_dock_force_N", "peak_dock_moment_Nm",
            "peak_active_speed_rad_s", "min_sigma_A_theta", "min_sigma_A_psi",
            "estimator.decay_rate_1_s", "clearance.satellite.min_m", "clearance.self.min_m")
# instants, read off the sampling grid: within one 20 ms sample (not the instant of a clearance
# minimum: the distance is flat there, its argmin moves by samples with round-off, 6.05 or 6.08 s)
TIMES = ("settling_time_s", "estimator.time_below_1e-6_s")


def _get(summary, key):
    for part in key.split("."):
        summary = summary[part]
    return summary


def test_a_peak_between_samples_is_found_to_fourth_order():
    """sin(w t) sampled every h with w h = pi / 6, its peaks (at 3 h + 6 h k) halfway between
    samples: the samples miss them by 1 - cos(w h / 2) = 3.4 %; the Hermite interpolant's error
    is O((w h)^4)."""
    h = 0.25
    w = np.pi / (6 * h)
    t = (np.arange(60) + 0.5) * h
    y = np.column_stack([np.sin(w * t), 3.0 * np.sin(w * t)])
    dy = np.column_stack([w * np.cos(w * t), 3.0 * w * np.cos(w * t)])
    sampled = np.abs(y).max(axis=0)
    assert np.all(1 - sampled / [1, 3] > 0.03)
    peak = hermite_peak(t, y, dy)
    assert np.allclose(peak, [1.0, 3.0], rtol=3e-4, atol=0)
    # zero slopes: the interpolant is monotone between samples, so only the samples count
    assert np.array_equal(hermite_peak(t, y, np.zeros_like(dy)), sampled)


@pytest.mark.parametrize("name", ["unfold", "unfold-cyl1", "unfold-safe"])
def test_20_ms_gives_the_figures_of_5_ms(name):
    fine, coarse = rs.run(name, ["sim.dt=0.005"]), rs.run(name)
    assert coarse.summary["dt_s"] == 0.02 and not fine.partial and not coarse.partial
    assert len(coarse.arrays["t"]) == (len(fine.arrays["t"]) - 1) // 4 + 1
    a, b = fine.summary, coarse.summary
    for key in RELATIVE:
        x, y = _get(a, key), _get(b, key)
        assert (x is None) == (y is None), key  # None: nothing of that kind (no satellite)
        if x is not None:
            assert y == pytest.approx(x, rel=1e-3), key
    # abs: a coordinate that ends at its target 0 (alpha2) ends at Radau's accuracy there, ~1e-7
    # (its atol): the two runs' values 9.56e-8 and 9.74e-8 differ by round-off of the steps, so
    # they are compared to atol / 10
    for group in ("peak_passive_speed", "final_psi"):
        for joint, value in a[group].items():
            assert b[group][joint] == pytest.approx(value, rel=1e-3, abs=1e-8), (group, joint)
    if name == "unfold":  # the reference plan --time-optimal compares with
        from reconfsim.planning.time_optimal import PD_UNFOLD_SETTLING_S

        assert b["settling_time_s"] == pytest.approx(PD_UNFOLD_SETTLING_S, abs=0.02 + 1e-9)
    for key in TIMES:
        x, y = _get(a, key), _get(b, key)
        assert (x is None) == (y is None), key
        if x is not None:
            assert abs(x - y) <= 0.02 + 1e-9, key
    assert [c["bodies"] for c in a["clearance"]["contacts"]] == [
        c["bodies"] for c in b["clearance"]["contacts"]]
