"""Mechanism scenarios from a user's own files (a URDF next to the TOML), force elements through
the scenario (a spring-damper, a sinusoidal torque: the clock state), the energy balance with
work and dissipation, the figures, and bad input (one line, exit 2, nothing written)."""

import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from reconfsim import cli
from reconfsim.chain.forces import ForceSet, Spring
from reconfsim.scenarios.load import load
from reconfsim.scenarios.mechanism import prepare

sys.path.insert(0, str(Path(__file__).parent))
from test_closures import parallelogram_urdf  # noqa: E402

SCENARIO = """\
mode = "mechanism"
description = "double parallelogram, spring-damper to the ground, sinusoidal torque"
[model]
file = "parallelogram.urdf"
[[closure]]
frame = "end"
to = "tip2"
directions = ["x", "y"]
[[closure]]
frame = "mid"
to = "tip1"
directions = ["x", "y"]
[[spring]]
a = "mid"
b = "ground"
stiffness = 20.0
rest_length = 0.5
damping = 0.5
[[torque]]
joint = "c0"
value = 0.5
amplitude = 2.0
frequency = 0.7
phase = 0.3
[initial]
q = { c0 = -1.2, c1 = -1.2, c2 = -1.2, cp = 1.2 }
v = { c0 = 2.0, c1 = 2.0, c2 = 2.0, cp = -2.0 }
[sim]
duration = 2.0
dt = 0.001
integrator = "rk4"
gravity = [0.0, -9.81, 0.0]
"""


@pytest.fixture()
def user_files(tmp_path):
    (tmp_path / "parallelogram.urdf").write_text(parallelogram_urdf())
    path = tmp_path / "swing.toml"
    path.write_text(SCENARIO)
    return path


def test_user_mechanism_runs_with_forces_and_balances_energy(user_files, tmp_path, capsys):
    """Gravity, a spring-damper and tau(t) = 0.5 + 2 sin(2 pi 0.7 t + 0.3) on a redundant
    closure (rank 3 of 4): K + U + D - W stays constant to 1e-6 of the energy that flows
    (the trapezoidal rule on 1 ms samples for the sinusoidal work and the damper's loss: O(dt^2)
    ~ 1e-7; measured 2.1e-7). Figures and result arrays are written."""
    out = tmp_path / "out"
    assert cli.main(["run", "--scenario", str(user_files), "--out", str(out)]) == 0
    assert "energy balance" in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    assert s["rank_min"] == s["rank_max"] == 3 and s["dof_min"] == 1
    assert s["energy_balance_rel"] < 1e-6
    assert s["energy_balance_J"] == pytest.approx(s["energy_balance_rel"] * s["energy_scale_J"])
    run = np.load(out / "trajectory.npz")
    assert run["dissipated"][-1] > 0.05 * s["energy_scale_J"]  # the damper does take energy
    assert np.abs(run["work"] - run["work"][0]).max() > 0.05 * s["energy_scale_J"]
    assert run["q"].shape == (2001, 4) and "testset_q" not in run
    assert {p.name for p in (out / "figures").iterdir()} == {"coordinates.png", "energy.png",
                                                             "closures.png"}


def test_a_mechanism_at_rest_reports_its_balance_absolute(tmp_path, capsys):
    """No force, no gravity and a velocity of 1e-17 rad/s: K ~ 1e-34 J, and a ratio of
    |E - E0| to the energy that flows would be a ratio of round-off (the issue's 9.2e-03 of
    1.3e-34 J); the summary gives the absolute figure, energy_balance_rel is null."""
    (tmp_path / "parallelogram.urdf").write_text(parallelogram_urdf())
    text = SCENARIO.split("[[spring]]")[0] + SCENARIO[SCENARIO.index("[initial]"):]
    text = text.replace("v = { c0 = 2.0, c1 = 2.0, c2 = 2.0, cp = -2.0 }",
                        "v = { c0 = 1e-17, c1 = 1e-17, c2 = 1e-17, cp = -1e-17 }")
    path = tmp_path / "rest.toml"
    path.write_text(text.replace("gravity = [0.0, -9.81, 0.0]", "gravity = [0.0, 0.0, 0.0]"))
    out = tmp_path / "out"
    assert cli.main(["run", "--scenario", str(path), "--out", str(out), "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert 0 < s["energy_scale_J"] < 1e-20 and s["energy_balance_rel"] is None
    assert s["energy_balance_J"] < 1e-20
    assert "no energy flows" in capsys.readouterr().out


def test_time_dependent_torque_is_carried_by_a_clock(user_files):
    """With tau(t), x = [q, v, t] and t' = 1; the torque is applied at the state's own time."""
    exp = prepare(load(str(user_files)))
    system = exp.system
    assert system.clock and system.nx == 2 * system.nv + 1
    x = exp.x0.copy()
    x[-1] = 0.4
    tau = system.evaluate(0.4, x[:4], x[4:8])[3].copy()
    spring_only = system.forces.generalized(system.data, 0.4, x[4:8], np.zeros(4)).copy()
    assert system.rhs(x)[-1] == 1.0
    joint = system.model.joints[system.model.getJointId("c0")].idx_v
    expected = 0.5 + 2.0 * np.sin(2 * np.pi * 0.7 * 0.4 + 0.3)
    assert tau[joint] == pytest.approx(spring_only[joint], abs=1e-15)
    assert tau[joint] - system.forces.generalized(system.data, 0.0, x[4:8], np.zeros(4))[
        joint] == pytest.approx(expected - (0.5 + 2.0 * np.sin(0.3)), rel=1e-12)


def test_spring_force_is_minus_the_gradient_of_its_energy():
    """The spring's generalized force at rest (no damping term) against central differences of
    U = 1/2 k (L - L0)^2 on Andrews' model: FD truncation O(h^2) with h = 1e-6."""
    exp = prepare(load("andrews"))
    model = exp.system.model
    data = model.createData()
    forces = ForceSet(model, [Spring("k3_D", "C", 4530.0, 0.07785, damping=3.0)])
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, model.nq)

        def U(q):
            pin.forwardKinematics(model, data, q)
            return forces.spring_energy(data)

        grad = np.array([(U(q + h * e) - U(q - h * e)) / (2 * h) for e in np.eye(model.nq)])
        pin.computeJointJacobians(model, data, q)
        tau = forces.generalized(data, 0.0, np.zeros(model.nv), np.zeros(model.nv))
        assert np.abs(tau + grad).max() < 1e-6 * np.abs(grad).max()


def test_andrews_is_listed(capsys):
    assert cli.main(["scenarios"]) == 0
    assert any(line.startswith("andrews ") for line in capsys.readouterr().out.splitlines())


@pytest.mark.parametrize("edit, overrides, message", [
    (("frame = \"end\"", "frme = \"end\""), [], "swing.toml: closure[0].frme: unknown key"),
    (("frame = \"end\"", "frame = \"nope\""), [], "swing.toml: closure[0].frame: no frame"),
    (("directions = [\"x\", \"y\"]\n[[closure]]", "kind = \"weld\"\ndirections = [\"x\", "
      "\"rz\"]\n[[closure]]"), [], "swing.toml: closure[0].directions: x rz is not a lower pair"),
    (("stiffness = 20.0", "stiffness = -1.0"), [], "swing.toml: spring[0].stiffness: must be"),
    (("joint = \"c0\"", "joint = \"c9\""), [], "swing.toml: torque[0].joint: required, one of"),
    (("file = \"parallelogram.urdf\"", "file = \"missing.urdf\""), [],
     "swing.toml: model.file: no such file"),
    (("c1 = -1.2,", "c7 = -1.2,"), [], "swing.toml: initial.q.c7: unknown joint"),
    (None, ["sim.rtol=2.0"], "swing.toml: sim.rtol: must be in"),
    (None, ["mechanism.gravity=1"], "--set: mechanism: unknown key"),
    (("[sim]", "[testset]\nnames = [\"a\"]\njoints = [\"c0\"]\noffsets = [0.0]\nt = 0.0005\n"
      "q = [1.0]\n[sim]"), [], "swing.toml: testset.t: 0.0005 s must be a sample time"),
])
def test_bad_input_is_one_line_and_writes_nothing(user_files, tmp_path, capsys, edit,
                                                  overrides, message):
    if edit is not None:
        text = user_files.read_text()
        assert edit[0] in text
        user_files.write_text(text.replace(edit[0], edit[1], 1))
    out = tmp_path / "out"
    argv = ["run", "--scenario", str(user_files), "--out", str(out), "--no-plots"]
    for item in overrides:
        argv += ["--set", item]
    assert cli.main(argv) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: " + message) and "\n" not in err
    assert not out.exists()
