"""Andrews' squeezing mechanism against the published Test Set (Mazzia and Iavernaro, "Test Set
for IVP Solvers", problem ANDREWS; Hairer and Wanner II, Sec. VII.7). The formulas and numbers
below are the Test Set's (rforge/bvpsolve pkg/deTestSet/src/Ex_andrews.f and
pkg/deTestSet/R/ex_andrews.R), written out here independently of the model: M(q), f(q, q') and
g(q) in the Test Set's coordinates (beta, Theta, gamma, Phi, delta, Omega, epsilon)."""

import json
from math import cos, sin

import numpy as np
import pytest

from reconfsim import cli
from reconfsim.chain.stepping import simulate
from reconfsim.mechanism.run import diagnose, summarize
from reconfsim.scenarios.load import load
from reconfsim.scenarios.mechanism import prepare

m1, m2, m3, m4, m5, m6, m7 = .04325, .00365, .02373, .00706, .07050, .00706, .05498
xa, ya, xb, yb, xc, yc, c0 = -.06934, -.00227, -.03635, .03273, .014, .072, 4530.0
i1, i2, i3, i4, i5, i6, i7 = 2.194e-6, 4.410e-7, 5.255e-6, 5.667e-7, 1.169e-5, 5.667e-7, 1.912e-5
d, da, e, ea, rr, ra, l0 = 28e-3, 115e-4, 2e-2, 1421e-5, 7e-3, 92e-5, 7785e-5
ss, sa, sb, sc, sd, ta, tb = 35e-3, 1874e-5, 1043e-5, 18e-3, 2e-2, 2308e-5, 916e-5
u, ua, ub, zf, zt, fa, mom = 4e-2, 1228e-5, 449e-5, 2e-2, 4e-2, 1421e-5, 33e-3
QDD0 = np.array([14222.4439199541138705911625887, -10666.8329399655854029433719415, 0, 0, 0, 0,
                 0])
LAMBDA0 = np.array([98.5668703962410896057654982170, -6.12268834425566265503114393122, 0, 0,
                    0, 0])


def ref_M(q):
    be, th, ga, ph, de, om, ep = q
    M = np.zeros((7, 7))
    M[0, 0] = m1 * ra**2 + m2 * (rr**2 - 2 * da * rr * cos(th) + da**2) + i1 + i2
    M[1, 0] = M[0, 1] = m2 * (da**2 - da * rr * cos(th)) + i2
    M[1, 1] = m2 * da**2 + i2
    M[2, 2] = m3 * (sa**2 + sb**2) + i3
    M[3, 3] = m4 * (e - ea)**2 + i4
    M[4, 3] = M[3, 4] = m4 * ((e - ea)**2 + zt * (e - ea) * sin(ph)) + i4
    M[4, 4] = (m4 * (zt**2 + 2 * zt * (e - ea) * sin(ph) + (e - ea)**2) + m5 * (ta**2 + tb**2)
               + i4 + i5)
    M[5, 5] = m6 * (zf - fa)**2 + i6
    M[6, 5] = M[5, 6] = m6 * ((zf - fa)**2 - u * (zf - fa) * sin(om)) + i6
    M[6, 6] = (m6 * ((zf - fa)**2 - 2 * u * (zf - fa) * sin(om) + u**2) + m7 * (ua**2 + ub**2)
               + i6 + i7)
    return M


def ref_f(q, v):
    be, th, ga, ph, de, om, ep = q
    bep, thp, gap, php, dep, omp, epp = v
    xd = sd * cos(ga) + sc * sin(ga) + xb
    yd = sd * sin(ga) - sc * cos(ga) + yb
    L = np.hypot(xd - xc, yd - yc)
    force = -c0 * (L - l0) / L
    fx, fy = force * (xd - xc), force * (yd - yc)
    return np.array([
        mom - m2 * da * rr * thp * (thp + 2 * bep) * sin(th),
        m2 * da * rr * bep**2 * sin(th),
        fx * (sc * cos(ga) - sd * sin(ga)) + fy * (sd * cos(ga) + sc * sin(ga)),
        m4 * zt * (e - ea) * dep**2 * cos(ph),
        -m4 * zt * (e - ea) * php * (php + 2 * dep) * cos(ph),
        -m6 * u * (zf - fa) * epp**2 * cos(om),
        m6 * u * (zf - fa) * omp * (omp + 2 * epp) * cos(om)])


def ref_g(q):
    be, th, ga, ph, de, om, ep = q
    E = (rr * np.cos(be) - d * np.cos(be + th), rr * np.sin(be) - d * np.sin(be + th))
    return np.array([
        E[0] - ss * np.sin(ga) - xb, E[1] + ss * np.cos(ga) - yb,
        E[0] - e * np.sin(ph + de) - zt * np.cos(de) - xa,
        E[1] + e * np.cos(ph + de) - zt * np.sin(de) - ya,
        E[0] - zf * np.cos(om + ep) - u * np.sin(ep) - xa,
        E[1] - zf * np.sin(om + ep) + u * np.cos(ep) - ya])


def ref_G(q):
    """dg/dq by the complex step: exact to round-off, no truncation error."""
    h = 1e-30
    return np.array([ref_g(q + 1j * h * np.eye(7)[k]).imag / h for k in range(7)]).T


@pytest.fixture(scope="module")
def andrews():
    return prepare(load("andrews"))


def joint_q(exp, q_ts):
    """Joint coordinates of Test Set coordinates, through the scenario's documented map."""
    q = np.zeros(exp.system.nv)
    q[exp.testset_index] = q_ts + np.asarray(exp.scenario.testset.offsets)
    return q


def joint_v(exp, v_ts):
    v = np.zeros(exp.system.nv)
    v[exp.testset_index] = v_ts
    return v


def random_testset_states(n, seed):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, 7), rng.normal(scale=50.0, size=7)) for _ in range(n)]


def test_mass_matrix_and_forces_are_the_test_sets(andrews):
    """Pinocchio's M(q) of the URDF and tau - V (the spring, the torque, the Coriolis terms)
    equal the Test Set's M(q) and f(q, q') at random states (not only on the manifold).
    Tolerance: round-off of two evaluations of the same sums (M ~ 1e-5, f ~ 1e-1)."""
    system, idx = andrews.system, andrews.testset_index
    for q_ts, v in random_testset_states(20, seed=1):
        _, _, _, tau = system.evaluate(0.0, joint_q(andrews, q_ts), joint_v(andrews, v))
        M = system.data.M[np.ix_(idx, idx)]
        f = (tau - system.data.nle)[idx]
        M_ref, f_ref = ref_M(q_ts), ref_f(q_ts, v)
        assert np.abs(M - M_ref).max() < 1e-12 * np.abs(M_ref).max()
        assert np.abs(f - f_ref).max() < 1e-11 * np.abs(f_ref).max()


def test_closures_are_the_test_sets_constraints(andrews):
    """g(q) and G = dg/dq of the three 2-D point closures equal the Test Set's six rows, in its
    order, at random configurations (off the manifold: g is a position difference)."""
    system, idx = andrews.system, andrews.testset_index
    for q_ts, _ in random_testset_states(20, seed=2):
        q = joint_q(andrews, q_ts)
        assert np.abs(system.residual(q) - ref_g(q_ts)).max() < 1e-16
        assert np.abs(system.jacobian(q)[:, idx] - ref_G(q_ts)).max() < 1e-16


def test_initial_accelerations_and_multipliers(andrews):
    """q''(0) and lambda(0) = -(our lambda) (M q'' = f - G^T lambda there) to 1e-8 relative, the
    acceptance figure; measured 5e-14."""
    x0 = andrews.x0
    nv = andrews.system.nv
    qdd, lam, rank, _ = andrews.system.evaluate(0.0, x0[:nv], x0[nv:])
    assert rank == 6
    assert np.abs(qdd[andrews.testset_index] - QDD0).max() < 1e-8 * np.abs(QDD0).max()
    assert np.abs(-lam - LAMBDA0).max() < 1e-8 * np.abs(LAMBDA0).max()


def test_run_at_default_tolerances(tmp_path, capsys):
    """The shipped scenario (Radau, rtol 1e-5): >= 6 significant digits (measured 7.4) in the
    Test Set's mixed error; the summary prints them; trajectory.npz holds testset_q."""
    out = tmp_path / "andrews"
    assert cli.main(["run", "--scenario", "andrews", "--out", str(out), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    line = next(ln for ln in printed.splitlines() if "reference digits" in ln)
    summary = json.loads((out / "summary.json").read_text())
    digits = summary["testset"]["digits"]
    assert digits >= 6 and f"{digits:.2f}" in line
    # the summary's own comparison at t = 0, through lambda_sign (measured 5e-14, 1e-15)
    assert summary["testset"]["qdd0_rel_error"] < 1e-8
    assert summary["testset"]["lambda0_rel_error"] < 1e-8
    run = np.load(out / "trajectory.npz")
    assert run["testset_q"].shape == (301, 7)
    ref = np.array(load("andrews").testset.q)
    err = np.abs(run["testset_q"][-1] - ref) / (1 + np.abs(ref))
    assert -np.log10(err.max()) == pytest.approx(digits, abs=1e-9)


def test_run_at_tight_tolerances_reaches_nine_digits_and_balances_energy():
    """Radau at rtol 1e-9: >= 9 digits at t = 0.03 s (measured 10.07; the same at rtol 1e-12,
    where our own runs agree to 13 digits: the rest is the reference's), and
    K + U - W = const to 1e-8 of the energy that flows (measured 1.6e-10; 2e-13 at 1e-12)."""
    sc = load("andrews", ["sim.rtol=1e-9", "sim.atol=1e-11"])
    exp = prepare(sc)
    traj = simulate(exp.system, exp.x0, sc.duration, exp.settings)
    diag = diagnose(exp, traj)
    s = summarize(exp, traj, diag)
    assert not traj.partial
    assert s["testset"]["digits"] >= 9
    assert s["energy_balance_rel"] < 1e-8
    assert s["energy_scale_J"] > 1.0  # K reaches 1.5 J: the balance is not trivially small
    assert s["rank_min"] == s["rank_max"] == 6
