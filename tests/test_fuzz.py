"""The fuzz of a single run: seeded mutations of a short unfold or energy scenario, in the file
or as ``--set``, through the command line in this process and in fresh ones; every case keeps
the contract (tests/helpers.py, :func:`check_contract`).

``RECONFSIM_FUZZ_CASES`` (default 40) and ``RECONFSIM_FUZZ_SEED`` (11) set the fuzz; the acceptance
probe runs it with more cases and seeds."""

from __future__ import annotations

import os
import random
import shutil

import pytest
from helpers import check_contract, energy, listing, run_cli, run_main, toml, toml_value, unfold

FUZZ_CASES = int(os.environ.get("RECONFSIM_FUZZ_CASES", "40"))
FUZZ_SEED = int(os.environ.get("RECONFSIM_FUZZ_SEED", "11"))


HOSTILE = [1e-320, -1e-320, 1e308, -1e308, 10**400, -(10**30), 0, -1, 0.5, 3, float("nan"),
           float("inf"), float("-inf"), True, "", "x", "\u0000", [], [["cyl1"]], [1.0] * 7,
           ["x", "y"], {}, {"L1": 1.0}, {"L9": 1.0}, {"L1": [1.0]}, {"a": {"b": 1}}]
KEYS = [("name",), ("mode",), ("unlock",), ("description",), ("model", "tube_density"),
        ("model", "joint_mass"), ("model", "length_max"), ("model", "bogus"),
        ("initial", "theta"), ("initial", "psi"), ("target", "psi"), ("control", "kp"),
        ("control", "kd"), ("control", "printed_sign"), ("estimator", "gain"),
        ("estimator", "initial_error"), ("free", "kinetic_energy"), ("free", "psi_rate"),
        ("sim", "duration"), ("sim", "dt"), ("sim", "rtol"), ("sim", "atol"),
        ("sim", "max_step"), ("sim", "integrator"), ("sim", "gravity"),
        ("sim", "drift_compensation"), ("dock", "directions"), ("target",), ("sim",),
        ("control", "rate"), ("control", "delay"), ("control", "seed"),
        ("sensors", "resolution"), ("sensors", "noise"), ("sensors", "rate"),
        ("sensors", "bandwidth"), ("actuators", "torque_noise"), ("actuators", "coulomb"),
        ("friction", "coulomb"), ("friction", "viscous"), ("friction", "velocity_scale"),
        ("sensors",), ("friction",)]


# plausible values of the numeric keys, scaled by the fuzz across the float range
PLAUSIBLE = {("model", "tube_density"): 1.0, ("model", "joint_mass"): 2.0,
             ("model", "length_max"): 2.0, ("initial", "theta"): [0.0, -0.72, 1.45, -0.72, 0.0,
                                                                    0.0],
             ("target", "psi"): {"L1": 1.5}, ("control", "kp"): 5.0, ("control", "kd"): 30.0,
             ("estimator", "gain"): 10.0, ("estimator", "initial_error"): {"L1": 0.05},
             ("free", "kinetic_energy"): 0.032, ("free", "psi_rate"): {"L1": 1.0},
             ("sim", "duration"): 0.1, ("sim", "dt"): 0.005, ("sim", "rtol"): 1e-5,
             ("sim", "atol"): 1e-7, ("sim", "max_step"): 0.1,
             ("sim", "gravity"): [0.0, 0.0, -9.81], ("control", "rate"): 200.0,
             ("sensors", "resolution"): 16384.0, ("sensors", "noise"): 1e-5,
             ("sensors", "bandwidth"): 100.0, ("actuators", "torque_noise"): 0.05,
             ("actuators", "coulomb"): 0.1, ("friction", "coulomb"): 0.1,
             ("friction", "viscous"): 0.1, ("friction", "velocity_scale"): 1e-4}
SCALES = (1e-320, 1e-30, 1e-6, 0.1, 1.0, 3.0, 1e6, 1e30, 1e300, -1.0)


def _scaled(value, factor):
    if isinstance(value, list):
        return [x * factor for x in value]
    if isinstance(value, dict):
        return {k: x * factor for k, x in value.items()}
    return value * factor


def mutations(seed: int, n: int):
    """n seeded mutations: (label, scenario dict, --set overrides). Each changes one to three
    values of a short unfold or energy scenario, in the file or as --set: to a hostile value
    (wrong type, NaN, 1e-320, a 400-digit integer, nested or unhashable arrays, ...) or to a
    plausible value scaled by 1e-320 ... 1e300."""
    rng = random.Random(seed)
    for i in range(n):
        sc = unfold() if rng.random() < 0.7 else energy(kinetic_energy=0.032)
        overrides, parts = [], []
        for _ in range(rng.choice((1, 1, 2, 3))):
            key = rng.choice(KEYS)
            if key in PLAUSIBLE and rng.random() < 0.5:
                value = _scaled(PLAUSIBLE[key], rng.choice(SCALES))
            else:
                value = rng.choice(HOSTILE)
            parts.append(f"{'.'.join(key)}={value!r}"[:40])
            if rng.random() < 0.3 and not isinstance(value, dict) and len(key) == 2:
                text = toml_value(value) if not (isinstance(value, str) and value == "x") else "x"
                overrides.append(f"{'.'.join(key)}={text}")
                continue
            node = sc
            for k in key[:-1]:
                node = node.setdefault(k, {})
                if not isinstance(node, dict):
                    break
            else:
                node[key[-1]] = value
        yield f"{i}:" + ",".join(parts), sc, overrides


def test_fuzz_in_process(work, capsys):
    """FUZZ_CASES seeded mutations through cli.main: no traceback, no exit 1, no output on
    refusal, only strict JSON, every written folder readable."""
    base, outcomes = work.parent, {}
    for label, sc, overrides in mutations(seed=FUZZ_SEED, n=FUZZ_CASES):
        path = base / "fuzz.toml"
        path.write_text(toml(sc), encoding="utf-8")
        out = base / "fuzz-out"
        before = listing(base)
        rc, stdout, err = run_main(["run", "--scenario", str(path), "--out", str(out),
                                    "--no-plots", *[a for o in overrides for a in ("--set", o)]],
                                   capsys)
        try:
            check_contract(rc, stdout, err, out, base, before)
        except AssertionError as exc:
            raise AssertionError(f"case {label} --set {overrides}: {exc}") from None
        outcomes[rc] = outcomes.get(rc, 0) + 1
        if out.exists():
            shutil.rmtree(out)
    assert outcomes.get(2) and outcomes.get(0), outcomes  # both refusals and runs were met
    print("fuzz outcomes (exit code: count):", outcomes)


@pytest.mark.parametrize("index", [0, 1, 2])
def test_fuzz_through_subprocesses(tmp_path, index):
    """A few mutations as a user runs them (a fresh process each): the same contract."""
    label, sc, overrides = list(mutations(seed=23, n=3))[index]
    path = tmp_path / "fuzz.toml"
    path.write_text(toml(sc), encoding="utf-8")
    out = tmp_path / "o"
    r = run_cli("run", "--scenario", str(path), "--out", str(out), "--no-plots",
             *[a for o in overrides for a in ("--set", o)])
    check_contract(r.returncode, r.stdout, r.stderr, out, tmp_path,
                   listing(tmp_path) if r.returncode == 2 else [])
