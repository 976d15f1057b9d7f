"""Malformed scenarios and ``--set`` overrides of a single run, refused in one line naming the
file (or ``--set``), the key and what is allowed, exit 2, before anything is simulated and with
nothing written; values at the edges of what is allowed run to strict JSON."""

from __future__ import annotations

import shutil
from importlib import resources

import numpy as np
import pytest
from helpers import check_contract, energy, listing, run_main, toml, unfold

DEEP = "[model]\ntube_density = " + "[" * 3000 + "]" * 3000 + "\n"
REFUSED = [
    ("unhashable_unlock", {**unfold(), "unlock": [["cyl1"]]}, [], "unlock"),
    ("huge_integer", unfold(duration=10**400), [], "sim.duration"),
    ("nested_3000_deep", DEEP, [], "toml"),
    ("atol_1e-320", unfold(atol=1e-320), [], "sim.atol"),
    ("duration_dt_1e-320", unfold(duration=1e-320, dt=1e-320), [], "sim.d"),
    ("unlock_empty", {**unfold(), "unlock": [], "target": {"psi": {}}}, [], "unlock"),
    ("kp_1e308", unfold(), ["control.kp=1e308"], "control.kp"),
    ("estimator_gain_1e308", unfold(), ["estimator.gain=1e308"], "estimator.gain"),
    ("gravity_1e308", unfold(gravity=[0.0, 0.0, 1e308]), [], "sim.gravity"),
    ("kinetic_energy_1e308", energy(kinetic_energy=1e308), [], "free.kinetic_energy"),
    ("tiny_mass", unfold(), ["model.joint_mass=1e-300"], "model.joint_mass"),
    ("name_with_nul", {**unfold(), "name": "a\0b"}, [], "name"),
    ("name_300_chars", {**unfold(), "name": "n" * 300}, [], "name"),
    ("set_nested_3000_deep", unfold(), ["model.tube_density=" + "[" * 3000 + "]" * 3000],
     "model.tube_density"),
    ("set_5000_digits", unfold(), ["sim.dt=" + "1" * 5000], "sim.dt"),
]


@pytest.mark.parametrize("label, scenario, overrides, key", REFUSED, ids=[c[0] for c in REFUSED])
def test_malformed_values_are_refused_in_one_line(work, capsys, label, scenario, overrides, key):
    path = work.parent / f"{label}.toml"
    path.write_text(scenario if isinstance(scenario, str) else toml(scenario), encoding="utf-8")
    out = work.parent / "out"
    args = ["run", "--scenario", str(path), "--out", str(out), "--no-plots"]
    rc, stdout, err = run_main(args + [a for o in overrides for a in ("--set", o)], capsys)
    check_contract(rc, stdout, err, out, work, [])
    assert rc == 2 and key in err and not out.exists(), err
    assert (path.name in err) != err.startswith("error: --set"), err  # the culprit is named


def test_tiny_psi_rate_is_a_direction(work, capsys):
    """psi_rate = {L1 = 1e-320} crashed with ZeroDivisionError: it is a direction, so it is
    scaled; the run starts with K(0) = K0 exactly (Eq. 20) and conserves it."""
    path = work.parent / "tiny.toml"
    path.write_text(toml({**energy(kinetic_energy=0.032, psi_rate={"L1": 1e-320})}))
    out = work.parent / "out"
    rc, stdout, err = run_main(["run", "--scenario", str(path), "--out", str(out),
                                "--no-plots"], capsys)
    res = check_contract(rc, stdout, err, out, work, [])
    assert rc == 0
    K = res.arrays["kinetic_energy"]
    assert abs(K[0] - 0.032) < 1e-15  # scaled to K0 (round-off of one sqrt)
    assert np.abs(K - K[0]).max() < 1e-9 * K[0]  # RK4 at 5 ms over 0.1 s: far below this


def test_light_arms_at_the_mass_bounds_give_strict_json(work, capsys):
    """1e-300 kg joints wrote NaN into summary.json; at the bounds (1e-3 kg, 1e-3 kg/m,
    1e-9 kg m^2) the run is finite and every figure in the summary a number."""
    out = work.parent / "out"
    rc, stdout, err = run_main(
        ["run", "--scenario", "unfold", "--out", str(out), "--no-plots", "--set",
         "sim.duration=0.1", "--set", "model.joint_mass=1e-3", "--set",
         "model.tube_density=1e-3", "--set", "model.joint_inertia=1e-9"], capsys)
    res = check_contract(rc, stdout, err, out, work, [])
    assert rc == 0 and "non_finite" not in res.summary
    assert np.isfinite(res.arrays["kinetic_energy"]).all()


SET_CASES = ["sim", "sim.", ".dt=1", "sim..dt=1", "=1", "sim.dt", "sim.dt=", "sim.dt=[",
             "model.x.y.z=1", "sim.dt.x=1", "control.kp.L1.x=1", "unlock.0=1", 'name="\\u0000"',
             "sim.gravity=[1,2]", "dock=1", "target.psi.L1={a=1}", "target=1", "target.psi=1",
             "initial.theta.x=1", "sim.duration=1e7", "name=" + "x" * 200, "sim.rtol=nan",
             "sim.max_step=-inf", "sim.max_step=inf", "control.kp={}", "model={}",
             "model.extra_modules=1.5", "model.angle_limit=0.01", 'description="a\\nb"',
             "unlock=[]", 'unlock=["cyl1", "cyl1"]', 'dock.directions=[1]', "free={}",
             'mode="free"', "sim.dt=0.1", "sim.integrator=rk4", "estimator={gain=1e6}"]


def test_hostile_overrides(work, capsys):
    """--set strings that are not TABLE.KEY=VALUE, reach into values, or carry hostile values:
    each refused in one line (exit 2, nothing written) or run to a readable result."""
    base = work.parent
    for item in SET_CASES:
        out = base / "o"
        before = listing(base)
        rc, stdout, err = run_main(["run", "--scenario", "unfold", "--set", "sim.duration=0.05",
                                    "--no-plots", "--out", str(out), "--set", item], capsys)
        try:
            check_contract(rc, stdout, err, out, base, before)
        except AssertionError as exc:
            raise AssertionError(f"--set {item!r}: {exc}") from None
        if out.exists():
            shutil.rmtree(out)


def test_a_mode_of_no_kind_is_refused_at_mode(work, capsys):
    """mode = "Mechanism" (a case variant) was read as an arm scenario and refused at an
    unrelated key (the mechanism's [[spring]]); --set mode=mechanism on an arm scenario said
    "must be one of reconfigure, free, mechanism; got 'mechanism'"."""
    andrews = (resources.files("reconfsim.scenario_files") / "andrews.toml").read_text()
    path = work.parent / "m.toml"
    path.write_text(andrews.replace('mode = "mechanism"', 'mode = "Mechanism"'))
    out = work.parent / "out"
    for args, line in [
            (["--scenario", str(path)], "error: m.toml: mode: must be one of reconfigure, free, "
             "mechanism, got 'Mechanism'"),
            (["--scenario", "unfold", "--set", "mode=mechanism"], "error: unfold.toml: mode: "
             "must be one of reconfigure, free, got 'mechanism' (an arm scenario's modes; a "
             "mechanism is a file of its own, with mode = \"mechanism\")")]:
        rc, stdout, err = run_main(["run", *args, "--out", str(out), "--no-plots"], capsys)
        check_contract(rc, stdout, err, out, work, [])
        assert rc == 2 and err.strip() == line, err


@pytest.mark.parametrize("scenario, item, key", [
    ("unfold", "closure[0].frame=link2", "closure[0]"),
    ("andrews", "closure[0].frame=k3_E", "closure[0]"),
    ("unfold", "initial.theta[0]=0.1", "initial.theta[0]")])
def test_an_entry_of_an_array_is_no_key_of_set(work, capsys, scenario, item, key):
    """--set closure[0].frame=... listed closure among the allowed keys: the array is allowed
    as a whole, said as such."""
    out = work.parent / "out"
    rc, stdout, err = run_main(["run", "--scenario", scenario, "--out", str(out), "--set",
                                item], capsys)
    check_contract(rc, stdout, err, out, work, [])
    array = key.rsplit(".", 1)[-1].split("[")[0]
    assert rc == 2 and err.startswith(f"error: --set: {key}: unknown key; allowed: "), err
    keys, _, whole = err.partition("allowed: ")[2].partition(", or ")
    assert array not in keys.split(", "), err
    assert whole.startswith(f"{array} as a whole ({array} = ["), err
