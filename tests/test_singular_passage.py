"""Through singular positions: the parallelogram N-four-bar (the IFToMM multibody benchmark's
A02, lim.ii.udc.es/mbsbenchmark/dist/A02/A02_specification.xml) against its exact 1-DOF solution,
not against its energy alone.

N four-bar windows: N + 1 cranks pinned to the ground 1 m apart, N couplers joining their tips;
2N + 1 uniform thin rods of L = 1 m and m = 1 kg; gravity -y (reconfsim/models/
n_four_bar.urdf.xacro). At every horizontal passage (crank angle 0 or pi) each window's closure
loses one row of rank: the mechanism has N + 1 instantaneous DOF, and the anti-parallelogram
(and, at 0, the folded) branch crosses the parallelogram one. With no impulse the motion stays
on the parallelogram branch: every crank at the same angle theta, every coupler translating.
There the mechanism has one DOF. Cranks turn about their pivots (kinetic energy 1/2 m L^2 / 3
theta'^2 each, centre of mass at height L/2 sin theta); couplers translate with the crank tips
(1/2 m L^2 theta'^2 each, centre at height L sin theta). So
    J theta'' = -g m L ((N + 1)/2 + N) cos theta,   J = (N + 1) m L^2 / 3 + N m L^2,
which the tests integrate tightly (DOP853, rtol 1e-12) as the reference.
"""

import json
import math
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import refused_edit
from scipy.integrate import solve_ivp

from reconfsim import cli
from reconfsim.arm.model import expand_urdf
from reconfsim.chain.closures import Closure
from reconfsim.chain.mechanism import Mechanism, MechanismSystem, initial_state
from reconfsim.chain.stepping import IntegratorSettings, simulate
from reconfsim.core.errors import SingularConfigurationError

G, L, MASS = 9.81, 1.0, 1.0
XACRO = Path(str(resources.files("reconfsim.models") / "n_four_bar.urdf.xacro"))
A02 = Path(str(resources.files("reconfsim.scenario_files") / "a02.toml"))
THETA0, OMEGA0 = math.pi / 2, -1.0  # A02's start: cranks vertical, B0's x velocity 1 m/s


def four_bar(n):
    """(system, crank indices, coupler indices) of the N-four-bar with N = n."""
    model = pin.buildModelFromXML(expand_urdf({"N": n}, XACRO))
    model.gravity = pin.Motion(np.array([0.0, -G, 0.0]), np.zeros(3))
    closures = tuple(Closure(f"coupler{i}_end", f"B{i + 1}", "point", ("x", "y"),
                             name=f"window{i}") for i in range(n))
    system = MechanismSystem(Mechanism(model, closures))

    def index(name):
        return model.joints[model.getJointId(name)].idx_q

    return (system, np.array([index(f"theta{i}") for i in range(n + 1)]),
            np.array([index(f"phi{i}") for i in range(n)]))


def on_branch(system, cranks, couplers, theta, omega):
    """(q, v) on the parallelogram branch: cranks at theta, couplers horizontal."""
    q, v = np.zeros(system.nv), np.zeros(system.nv)
    q[cranks], q[couplers] = theta, -theta
    v[cranks], v[couplers] = omega, -omega
    return q, v


def exact_crank(n, t):
    """theta(t) on the parallelogram branch (module docstring), DOP853 at rtol = atol = 1e-12."""
    J = (n + 1) * MASS * L**2 / 3 + n * MASS * L**2
    c = G * MASS * L * ((n + 1) / 2 + n)
    sol = solve_ivp(lambda _, y: [y[1], -c * math.cos(y[0]) / J], (0.0, t[-1]),
                    [THETA0, OMEGA0], method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    return sol.sol


def run_counted(system, x0, duration, settings, budget):
    """simulate, recording the crank-0 angle of every right-hand-side evaluation; stopped (as
    partial) after ``budget`` evaluations, so a stalling bug fails instead of hanging."""
    rhs, angles = system.rhs, []

    def counted(x):
        if system.evaluations >= budget:
            raise SingularConfigurationError(f"evaluation budget {budget} spent")
        angles.append(x[0])  # theta0 is Pinocchio's first joint
        return rhs(x)

    system.rhs = counted
    start = time.perf_counter()
    traj = simulate(system, x0, duration, settings)
    return traj, np.array(angles), time.perf_counter() - start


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
    system, cranks, couplers = four_bar(n)
    assert cranks[0] == 0
    x0 = initial_state(system, *on_branch(system, cranks, couplers, THETA0, OMEGA0))
    settings = IntegratorSettings(method="adaptive", dt=0.01, rtol=1e-11, atol=1e-13)
    traj, angles, wall = run_counted(system, x0, 20.0, settings, budget=60000)
    assert not traj.partial, traj.message
    nv = system.nv
    q = traj.x[:, :nv]
    exact = exact_crank(n, traj.t)
    theta = exact(traj.t)[0]
    assert (theta[0] - theta[-1]) / (2 * math.pi) >= 10  # turns

    assert np.abs(q[:, cranks[0]] - theta).max() < 1e-6
    assert np.abs(q[:, cranks] - q[:, cranks[:1]]).max() < 1e-8
    assert np.abs(q[:, couplers] + q[:, cranks[:-1]]).max() < 1e-8

    # evaluations against time: theta(t) decreases monotonically (the cranks never stop)
    fine = np.linspace(0.0, traj.t[-1], 200001)
    th = exact(fine)[0]
    assert np.all(np.diff(th) < 0)
    when = np.interp(-angles, -th, fine)
    k = np.arange(math.ceil(th[-1] / math.pi), math.floor(th[0] / math.pi) + 1)
    passages = np.interp(-k * math.pi, -th, fine)
    near = np.zeros(len(when), dtype=bool)
    for t_k in passages:
        near |= np.abs(when - t_k) < 0.05
    t_near = 2 * 0.05 * len(passages)
    rate_near = near.sum() / t_near
    rate_away = (~near).sum() / (traj.t[-1] - t_near)
    print(f"N = {n}: {len(passages)} passages, {traj.steps} steps, {traj.evaluations} "
          f"evaluations, wall {wall:.2f} s (integration {traj.wall_s:.2f} s); evaluations per "
          f"simulated second {rate_near:.0f} near the passages, {rate_away:.0f} away; crank "
          f"error {np.abs(q[:, cranks[0]] - theta).max():.2e} rad")
    assert len(passages) >= 20
    assert rate_near <= 3 * rate_away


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
    system, cranks, couplers = four_bar(n)
    x0 = initial_state(system, *on_branch(system, cranks, couplers, THETA0, OMEGA0))
    settings = IntegratorSettings(method="radau", dt=0.01, rtol=1e-8, atol=1e-10)
    traj, _, wall = run_counted(system, x0, 10.0, settings, budget=100000)
    assert not traj.partial, traj.message
    q = traj.x[:, :system.nv]
    theta = exact_crank(n, traj.t)(traj.t)[0]
    print(f"N = {n}, Radau: {traj.steps} steps, {traj.evaluations} evaluations, wall "
          f"{wall:.2f} s; crank error {np.abs(q[:, cranks[0]] - theta).max():.2e} rad")
    assert np.abs(q[:, cranks[0]] - theta).max() < 1e-6
    assert np.abs(q[:, cranks] - q[:, cranks[:1]]).max() < 1e-8
    assert np.abs(q[:, couplers] + q[:, cranks[:-1]]).max() < 1e-8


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
