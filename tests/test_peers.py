"""The peers of ``bench --peers`` (MuJoCo, Drake, Pinocchio's constraintDynamics) are the same
arm as reconfsim's and are driven the same way: the mass matrices and the dock pose agree, each
peer's figures on a short run are what its integrator predicts, and the two formulations that
share an integrator (reconfsim's projection and Pinocchio's Baumgarte, both under RK4) agree.
A short version of the comparison; ``bench --peers`` is the whole one."""

import math

import numpy as np
import pytest

from reconfsim.peers import compare, drake_peer, mujoco_peer, pinocchio_peer, reconfsim_peer
from reconfsim.peers.problem import Measures, build_problems


@pytest.fixture(scope="module")
def problems():
    return build_problems(duration=1.0)


def test_the_peers_models_are_reconfsims(problems):
    """M(q) at 3 random configurations within 1e-9 of Pinocchio's (measured 4e-14, round-off of
    entries ~10 kg m^2), and each peer's EE at the docked start on the dock pose to 1e-12."""
    checks = compare.model_checks(problems["free"], seed=3)
    assert checks["mujoco_mass_matrix"] < compare.MASS_MATRIX_TOL
    assert checks["drake_mass_matrix"] < compare.MASS_MATRIX_TOL
    for key in ("mujoco_ee_at_start_vs_dock", "mujoco_dock_site_vs_dock",
                "drake_ee_at_start_vs_dock", "pinocchio_ee_at_start_vs_dock"):
        assert checks[key] < compare.DOCK_TOL, key


def test_a_permuted_joint_order_is_seen(problems):
    """The check can fail: MuJoCo's mass matrix in its own dof order (not mapped by joint name)
    is not Pinocchio's when the orders differ, here by swapping two joints."""
    p = problems["free"]
    m = Measures(p)
    q = p.q0
    M = mujoco_peer.mass_matrix(p, q)
    swap = np.arange(len(q))
    swap[[2, 3]] = swap[[3, 2]]
    assert np.abs(M[np.ix_(swap, swap)] - m.mass_matrix(q)).max() > 1e-3


def test_free_run_figures_are_each_integrators(problems):
    """tau = 0 for 1 s at 5 and 1 ms: MuJoCo's and Drake's semi-implicit Euler lose energy to
    first order in the step (std K / K0 shrinks 5x, within 30 %, when the step does, and the two
    agree within 30 %: two implementations of the same scheme on the same model); reconfsim's
    RK4 with projection and Pinocchio's DOP853 keep K to round-off (< 1e-12); every peer keeps
    |Phi| small (a stiff weld: < 1e-4 m), reconfsim to Gauss-Newton's 1e-12."""
    p = problems["free"]
    m = Measures(p)
    std = {}
    for h in (5e-3, 1e-3):
        for name, sim in (("mujoco", lambda: mujoco_peer.simulate(p, h, stiff=True)),
                          ("drake", lambda: drake_peer.simulate(p, h))):
            Q, V, _ = sim()
            f = m.of(Q, V)
            assert np.isfinite(Q).all() and f["max_phi_position_m"] < 1e-4
            std[name, h] = f["std_K_over_K0"]
    for name in ("mujoco", "drake"):
        assert std[name, 5e-3] / std[name, 1e-3] == pytest.approx(5.0, rel=0.3)
    assert std["mujoco", 5e-3] == pytest.approx(std["drake", 5e-3], rel=0.3)
    Q, V, _ = reconfsim_peer.simulate(p, "rk4", 5e-3)
    f = m.of(Q, V)
    assert f["std_K_over_K0"] < 1e-12 and f["max_phi_position_m"] < 1e-12
    Q, V, _ = pinocchio_peer.simulate_dop853(p, 1e-9)
    assert m.of(Q, V)["std_K_over_K0"] < 1e-12


def test_the_driven_case_is_the_same_input_for_every_peer(problems):
    """The unfold's torques, open loop, 1 s: reconfsim (projection) and Pinocchio's
    constraintDynamics (Baumgarte) under the same RK4 at 1 ms agree to 1e-8 (measured 2.9e-11);
    MuJoCo's RK4 with a stiff weld within 1e-3 (measured 8.3e-5, its weld's compliance) and
    Drake within 2e-2 (measured 5.9e-3: its scheme is first order, 1.2 % of psi's 0.48 rad move
    in that second). A torque with its sign flipped moves psi by ~1 rad."""
    p = problems["driven"]
    ref, _, _ = reconfsim_peer.simulate(p, "rk4", 1e-3)
    ref = ref[:, p.passive]
    Q, _, _ = pinocchio_peer.simulate_rk4(p, 1e-3)
    assert np.abs(Q[:, p.passive] - ref).max() < 1e-8
    Q, _, _ = mujoco_peer.simulate(p, 1e-3, stiff=True, integrator="RK4")
    assert np.abs(Q[:, p.passive] - ref).max() < 1e-3
    Q, _, _ = drake_peer.simulate(p, 1e-3)
    assert np.abs(Q[:, p.passive] - ref).max() < 2e-2
    assert math.isfinite(float(np.abs(Q).max()))


def test_without_the_peers_the_command_says_what_to_install(monkeypatch, capsys):
    monkeypatch.setattr(compare, "missing_peers", lambda: ["pydrake"])
    from reconfsim import cli

    assert cli.main(["bench", "--peers"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['error: bench --peers needs pydrake: pip install -e ".[peers]"']


def test_a_figure_without_peers_is_refused(capsys, tmp_path):
    from reconfsim import cli

    assert cli.main(["bench", "--figure", str(tmp_path / "f.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--figure" in err[0] and "--peers" in err[0]
    assert not (tmp_path / "f.png").exists()
