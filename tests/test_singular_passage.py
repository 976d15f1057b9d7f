"""Through singular positions: the parallelogram N-four-bar (the IFToMM multibody benchmark's
A02, lim.ii.udc.es/mbsbenchmark/dist/A02/A02_specification.xml) against its exact 1-DOF solution,
not against its energy alone. The mechanism, its branch and the exact equation
J theta'' = -g m L ((N + 1)/2 + N) cos theta are :mod:`reconfsim.mechanism.four_bar`'s
(README's table renders the same runs); ``test_the_exact_equation_is_the_models`` checks that
hand-derived equation against Pinocchio's CRBA and RNEA of the open chain.
"""

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import refused_edit

from reconfsim import cli
from reconfsim.chain.stepping import IntegratorSettings
from reconfsim.mechanism.four_bar import (G, L, MASS, four_bar, on_branch, run_through_passages,
                                          ten_turns)

A02 = Path(str(resources.files("reconfsim.scenario_files") / "a02.toml"))


@pytest.mark.parametrize("n", [1, 2])
def test_crank_follows_the_exact_solution_through_singular_positions(n):
    """20 s from A02's start (>= 10 turns, 20 singular passages), Dormand-Prince at rtol 1e-11:
    - the crank within 1e-6 rad of the exact solution at every sample (measured 5.8e-8 (N = 1),
      6.3e-8 (N = 2); the error grows at the slow passages over the top, where the phase is
      sensitive to the energy: 1e-6 leaves a factor 15 for the integrator, and a Euclidean
      velocity projection's 2.5e-8 J per passage already exceeds it);
    - every crank within 1e-8 rad of the first and every coupler horizontal within 1e-8 rad at
      every sample: the parallelogram branch (measured 9e-13; a branch switch is O(1));
    - right-hand-side evaluations per simulated second within 0.05 s of a passage <= 3x those
      away from the passages (measured 0.92 for both): no stall, the step recovers. 0.05 s is
      ~0.25 rad at the passage speed and ~6 steps away from them (8 ms).
    """
    run = ten_turns(n)
    traj = run.trajectory
    assert not traj.partial, traj.message
    assert run.turns >= 10
    assert run.crank_error_rad < 1e-6
    assert run.spread_rad < 1e-8 and run.tilt_rad < 1e-8
    print(f"N = {n}: {len(run.passages)} passages, {traj.steps} steps, {traj.evaluations} "
          f"evaluations, wall {run.wall_s:.2f} s; evaluations per simulated second "
          f"{run.rate_near:.0f} near the passages, {run.rate_away:.0f} away; crank error "
          f"{run.crank_error_rad:.2e} rad")
    assert len(run.passages) >= 20
    assert run.rate_near <= 3 * run.rate_away


@pytest.mark.parametrize("n", [1, 2])
def test_radau_stays_on_the_branch_too(n):
    """Radau IIA (scipy's, rtol 1e-8), whose error norm counts the directions normal to the
    manifold, so its steps end close to the singular positions (where the soft band and a
    Gauss-Newton converged in q matter): 10 s (5 turns, 10 passages), the crank within 1e-6 rad
    of the exact solution (measured 2.8e-8 (N = 1), 2.5e-8 (N = 2); 1.7e-4 and 2.8e-4 with
    Gauss-Newton stopped on |g| alone), every crank within 1e-8 rad of the first (measured
    1e-12; without the soft band N = 1 ends 23 rad off, on another branch, and N = 2 stalls at
    its first passage). Its passages cost more evaluations than Dormand-Prince's (not
    asserted: reported in README.md)."""
    settings = IntegratorSettings(method="radau", dt=0.01, rtol=1e-8, atol=1e-10)
    run = run_through_passages(n, 10.0, settings, budget=100000)
    traj = run.trajectory
    assert not traj.partial, traj.message
    print(f"N = {n}, Radau: {traj.steps} steps, {traj.evaluations} evaluations, wall "
          f"{run.wall_s:.2f} s; crank error {run.crank_error_rad:.2e} rad")
    assert run.crank_error_rad < 1e-6
    assert run.spread_rad < 1e-8 and run.tilt_rad < 1e-8


def test_the_exact_equation_is_the_models():
    """The hand-derived J and c against the xacro's rods (N = 3): on the parallelogram branch,
    2 K / theta'^2 = J and the gravity torque along the branch is -c cos theta (to round-off:
    Pinocchio's CRBA and RNEA of the open chain, no closure involved)."""
    n = 3
    system, cranks, couplers = four_bar(n)
    model, data = system.model, system.model.createData()
    J = (n + 1) * MASS * L**2 / 3 + n * MASS * L**2
    c = G * MASS * L * ((n + 1) / 2 + n)
    for theta in (0.3, 1.9, -2.4):
        q, u = on_branch(system, cranks, couplers, theta, 1.0)
        assert 2 * pin.computeKineticEnergy(model, data, q, u) == pytest.approx(J, rel=1e-14)
        gravity = pin.computeGeneralizedGravity(model, data, q)
        assert -(u @ gravity) == pytest.approx(-c * math.cos(theta), rel=1e-13, abs=1e-13)
        assert np.abs(system.residual(q)).max() < 1e-14  # the branch is on the closures


def test_a02_reproduces_the_exact_solution_over_20_s(tmp_path, capsys):
    """``run --scenario a02``: the benchmark's 20 s with N = 40 (81 joints, 80 closure rows),
    B0 within the high-precision bar 1e-3 m of the exact solution at its 400 output steps
    (measured 4.5e-6 m), printed with the wall time (measured 8 s)."""
    out = tmp_path / "a02"
    assert cli.main(["run", "--scenario", "a02", "--out", str(out), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    branch = summary["branch"]
    print(f"a02: B0 max error {branch['max_error_m']:.2e} m, wall {summary['wall_s']:.2f} s, "
          f"{summary['steps']} steps, {summary['rhs_evaluations']} evaluations")
    assert not summary["partial"] and summary["duration_s"] == 20.0
    assert summary["nv"] == 81 and summary["closure_rows"] == 80 and summary["samples"] == 401
    assert branch["point"] == "B0" and branch["samples"] == 401
    assert branch["max_error_m"] <= 1e-3
    line = next(ln for ln in printed.splitlines() if "B0 vs exact" in ln)
    assert f"{branch['max_error_m']:.2e} m" in line
    assert f"{summary['wall_s']:.2f} s" in printed
    run = np.load(out / "trajectory.npz")
    error = np.linalg.norm(run["branch_point"] - run["branch_point_reference"], axis=1)
    assert error.max() == pytest.approx(branch["max_error_m"], rel=1e-12)
    # B0 is the first crank's tip: at 1 m from the origin, on the reference too
    assert np.abs(np.linalg.norm(run["branch_point_reference"][:, :2], axis=1) - L).max() < 1e-12


@pytest.mark.parametrize("edit, message", [
    (('point = "B0"', 'point = "B99"'), "branch.point: no frame 'B99' in the model"),
    (('point = "B0"', 'pont = "B0"'), "branch.pont: unknown key"),
    (('point = "B0"', 'point = 3'), "branch.point: must be"),
    (('args = { N = 40 }', 'args = { N = 2.5 }'), "N: must be an integer from 1 to 1000"),
    (('args = { N = 40 }', 'args = { N = 0 }'), "N: must be an integer from 1 to 1000"),
    (('args = { N = 40 }', 'args = { N = 40, mass = -1.0 }'), "mass: must be > 0"),
])
def test_bad_branch_input_is_one_line(tmp_path, capsys, edit, message):
    err = refused_edit(tmp_path, capsys, A02.read_text(), edit)
    assert message in err and err.startswith("error: "), err


@pytest.mark.parametrize("initial, message", [
    ("", "branch: needs a non-zero initial velocity"),
    ("[initial.v]\nbeta = 10.0\n", "branch: the closures do not hold along the line"),
])
def test_a_branch_that_is_not_straight_is_refused(tmp_path, capsys, initial, message):
    """Andrews' mechanism has no straight branch; at rest it has no line at all."""
    andrews = Path(str(resources.files("reconfsim.scenario_files") / "andrews.toml"))
    text = andrews.read_text().replace("[sim]", initial + '[branch]\npoint = "rod_E"\n[sim]', 1)
    path = tmp_path / "bent.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["run", "--scenario", str(path), "--out", str(out)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {path.name}: {message}") and "\n" not in err
    assert not out.exists()
