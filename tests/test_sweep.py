"""Sweeps: a real Dask scheduler and workers, a LocalCluster, SIGKILL and resume, bit-identical
points against ``run``, and every class of bad spec."""

import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib

import numpy as np
import pyarrow.parquet as pq
import pytest

from reconfsim import ReconfsimError, cli, scenarios
from reconfsim.output import figures as plots
from reconfsim.studies import figures as sweep_figures
from reconfsim.studies import study as studies
from reconfsim.studies import sweep

# ok points, two that diverge (Eq. (12) as printed: partial) and two that do not load (kd < 0)
SMALL = """
scenario = "unfold"
set = ["sim.duration=2.0", "sim.dt=0.01"]
[grid]
"control.printed_sign" = [false, true]
"control.kd" = [20.0, 30.0, -1.0]
"""
# 12 points of 3 s for the kill test: long enough to be killed midway on a 2-worker cluster
KILL = """
scenario = "unfold"
set = ["sim.duration=3.0"]
[grid]
"control.kp" = [2.0, 5.0, 10.0]
[random]
count = 4
seed = 7
"model.tube_density" = { low = 0.5, high = 2.0, scale = "log" }
"""


def reconfsim(*args, cwd=None, timeout=300, **kw):
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout, **kw)


def table(out):
    """results.parquet as {column: list}, the timing columns left out (they measure the machine)."""
    cols = pq.read_table(out / "results.parquet").to_pydict()
    return {k: v for k, v in cols.items() if k not in sweep.TIMING_METRICS}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def drawn(monkeypatch, method: str) -> list[list[np.ndarray]]:
    """The data every ``matplotlib.axes.Axes.<method>`` call receives (imshow's array, scatter's
    x and y), as float arrays: what a figure shows, for a check against the table."""
    import matplotlib.axes

    calls = []
    original = getattr(matplotlib.axes.Axes, method)

    def spy(self, *args, **kw):
        calls.append([np.array(a, dtype=float) for a in args])
        return original(self, *args, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, method, spy)
    return calls


def as_floats(values) -> np.ndarray:
    """A table column as floats, None (not settled, failed) as NaN."""
    return np.array([np.nan if v is None else float(v) for v in values])


def step_torque_at_rest(kp: float) -> np.ndarray:
    """The corrected Eq. (12) at t = 0 of the unfold, in numpy (PHYSICS.md sec. 1): the arm at
    rest at theta0 with the estimator's belief psi_hat = psi0 + its initial error, so the law's
    rate term is zero (theta' = 0) and tau = pinv(P_aa) P_ap u, u = -Kp (psi_hat - psi_d), with
    P = I - A^+ A of the EE's LOCAL Jacobian at (theta0, psi_hat) (G = 0: no gravity term)."""
    import pinocchio as pin

    from reconfsim.arm.model import expand_urdf

    sc = scenarios.load("unfold")
    model = pin.buildModelFromXML(expand_urdf(sc.model_args))  # the xacro's canonical arm
    data = model.createData()
    names = [model.names[j] for j in range(1, model.njoints)]
    theta = [names.index(n) for n in ("th1", "th2", "th3", "th4", "th5", "th6")]
    psi = [names.index(n) for n in ("cyl1_length", "cyl1_twist", "cyl2_length", "cyl2_twist")]
    order = ("L1", "alpha1", "L2", "alpha2")
    psi_hat = np.array([sc.psi0[n] + sc.initial_error[n] for n in order])
    q = np.zeros(model.nq)
    q[theta], q[psi] = sc.theta0, psi_hat
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    A = pin.getFrameJacobian(model, data, model.getFrameId("ee"), pin.ReferenceFrame.LOCAL)
    P = np.eye(model.nv) - np.linalg.pinv(A) @ A
    u = -kp * (psi_hat - np.array([sc.target[n] for n in order]))
    return np.linalg.pinv(P[np.ix_(theta, theta)], rcond=1e-8) @ P[np.ix_(theta, psi)] @ u


@pytest.fixture
def dask_cluster(tmp_path):
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1; stopped afterwards."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                      "--no-dashboard"], cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                dask + ["worker", address, "--nworkers", "1", "--nthreads", "1",
                        "--no-dashboard", "--host", "127.0.0.1", "--local-directory",
                        str(tmp_path / f"worker{i}")], cwd=tmp_path,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_scheduler_and_local_cluster_give_the_same_table_and_run_the_same_points(
        tmp_path, dask_cluster, monkeypatch):
    """The same table from a LocalCluster and a `dask scheduler`, bit for bit, and two of its
    points bit for bit equal to `run` (the documented "bit-identical points"); the ok rows'
    peak torque is the corrected Eq. (12) at t = 0 computed here in numpy (the whole step is
    error there, the arm at rest); the heatmaps show each row's value in its (kd, sign) cell."""
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL)
    local, remote = tmp_path / "local", tmp_path / "remote"
    r = reconfsim("sweep", str(spec), "--out", str(local), "--workers", "2")
    assert r.returncode == 0, r.stderr
    r = reconfsim("sweep", str(spec), "--out", str(remote), "--scheduler", dask_cluster)
    assert r.returncode == 0, r.stderr
    a, b = table(local), table(remote)
    assert a == b  # every parameter, metric, status and message, bit for bit
    assert a["status"] == ["ok", "ok", "error", "partial", "partial", "error"]
    assert a["control.kd"] == [20.0, 30.0, -1.0] * 2
    # kd = -1 is outside control.kd's bounds [0, 1e6] (scenarios.arm.SCHEMA)
    assert all("control.kd" in m and "must be in [0, 1e+06]" in m for m, s in
               zip(a["message"], a["status"]) if s == "error")
    # Eq. (12) as printed diverges (PHYSICS.md section 1): partial, well before 2 s
    assert all(d < 2.0 for d, s in zip(a["duration_s"], a["status"]) if s == "partial")
    summary = json.loads((remote / "summary.json").read_text())
    assert summary["workers"] == 2 and summary["scheduler"] == dask_cluster
    assert summary["points"] == 6 and summary["computed"] == 4 and summary["error"] == 2
    assert {"dask", "distributed", "pyarrow", "reconfsim"} <= set(summary["versions"])
    # the same table as CSV, floats by repr (they read back exactly)
    header, *rows = (local / "results.csv").read_text().splitlines()
    assert header.split(",")[:3] == ["point", "control.printed_sign", "control.kd"]
    csv_kd = [float(r.split(",")[header.split(",").index("control.kd")]) for r in rows]
    assert csv_kd == a["control.kd"]
    # the peak torque is at t = 0 (overdamped: the PD force only falls from the step), where
    # the law is computed here; two SVD-based pseudo-inverses agree to ~1e-15 relative
    tau0 = step_torque_at_rest(kp=5.0)
    ok = [i for i, st in enumerate(a["status"]) if st == "ok"]
    assert len(ok) == 2
    for i in ok:
        assert a["peak_torque_Nm"][i] == pytest.approx(np.abs(tau0).max(), rel=1e-12)
    # each heatmap cell (row: printed_sign, column: kd) holds its row's value, failed empty
    images = drawn(monkeypatch, "imshow")
    cols = pq.read_table(local / "results.parquet").to_pydict()
    study = studies.load(str(spec))
    sweep_figures.sweep_figures(study, cols, tmp_path / "figures")
    signs, kds = [False, True], [20.0, 30.0, -1.0]
    expected = []
    for m in sweep_figures.SWEEP_METRICS:
        values = as_floats(cols[m]) if m in cols else np.full(1, np.nan)  # a mission's, ...
        if np.isfinite(values).any():
            grid = np.full((2, 3), np.nan)
            for sign, kd, v in zip(cols["control.printed_sign"], cols["control.kd"], values):
                grid[signs.index(sign), kds.index(kd)] = v
            expected.append(grid)
    assert len(images) == len(expected) >= 3
    for grid, (shown,) in zip(expected, images):
        np.testing.assert_array_equal(shown, grid)

    # two points of the table equal `run --set` of their parameters, bit for bit
    raw = pq.read_table(local / "results.parquet").to_pydict()
    for i in (0, 4):
        out = tmp_path / f"run{i}"
        sets = ["sim.duration=2.0", "sim.dt=0.01",
                f"control.printed_sign={'true' if raw['control.printed_sign'][i] else 'false'}",
                f"control.kd={raw['control.kd'][i]!r}"]
        r = reconfsim("run", "--scenario", "unfold", "--no-plots", "--out", str(out),
                      *[x for s in sets for x in ("--set", s)])
        assert r.returncode == (0 if raw["status"][i] == "ok" else 3), r.stderr
        metrics = sweep.metrics(json.loads((out / "summary.json").read_text()))
        compared = [k for k in metrics if k not in sweep.TIMING_METRICS]
        assert len(compared) > 20
        for k in compared:
            assert metrics[k] == raw[k][i], (i, k, metrics[k], raw[k][i])


def test_a_sweep_killed_midway_resumes_with_only_the_missing_points(tmp_path, monkeypatch):
    spec = tmp_path / "kill.toml"
    spec.write_text(KILL)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "reconfsim", "sweep", str(spec), "--out",
                             str(out), "--workers", "2"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "points").glob("*.json"))) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client, its cluster and workers: a crash
        proc.wait()
    stored = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "points").iterdir()
              if p.suffix == ".json"}
    assert 3 <= len(stored) < 12
    assert not (out / "results.parquet").exists()

    r = reconfsim("sweep", str(spec), "--out", str(out), "--workers", "2", "--resume")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reused"] == len(stored) and summary["computed"] == 12 - len(stored)
    files = {p.name: p for p in (out / "points").iterdir() if p.suffix == ".json"}
    assert len(files) == 12
    for name, (mtime, data) in stored.items():  # never recomputed, never rewritten
        assert files[name].stat().st_mtime_ns == mtime and files[name].read_bytes() == data
    # the same table as an uninterrupted run, which (a fresh folder) computes every point
    fresh = tmp_path / "fresh"
    r = reconfsim("sweep", str(spec), "--out", str(fresh), "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert json.loads((fresh / "summary.json").read_text())["computed"] == 12
    assert table(out) == table(fresh)
    assert table(out)["status"] == ["ok"] * 12
    # grid x random: a scatter matrix, each panel a metric against a varied key, row by row
    scatters = drawn(monkeypatch, "scatter")
    cols = pq.read_table(out / "results.parquet").to_pydict()
    sweep_figures.sweep_figures(studies.load(str(spec)), cols, tmp_path / "figures")
    panels = [(as_floats(cols[k]), as_floats(cols[m])) for m in sweep_figures.SWEEP_METRICS
              if m in cols and np.isfinite(as_floats(cols[m])).any()
              for k in ("control.kp", "model.tube_density")]
    assert len(scatters) == len(panels) >= 6  # every row ok: one scatter per panel
    for (x, y), (sx, sy) in zip(panels, scatters):
        np.testing.assert_array_equal(sx, x)
        np.testing.assert_array_equal(sy, y)
    # rerunning into a complete folder computes nothing
    summary = sweep.sweep(str(spec), out=fresh, progress=False)
    assert summary["computed"] == 0 and summary["workers"] == 0 and summary["reused"] == 12


BAD = [
    ("unknown_key", 'scenario = "unfold"\nsweep = 1\n[grid]\n"control.kp" = [1.0]\n', "sweep"),
    ("unknown_scenario_key", 'scenario = "unfold"\n[grid]\n"control.kq" = [1.0]\n',
     "grid.control.kq"),
    ("unknown_table", 'scenario = "unfold"\n[grid]\n"plant.x" = [1.0]\n', "grid.plant.x"),
    ("unknown_model_arg", 'scenario = "unfold"\n[grid]\n"model.wheels" = [1.0]\n',
     "grid.model.wheels"),
    ("unknown_psi", 'scenario = "unfold"\n[grid]\n"target.psi.L3" = [1.0]\n',
     "grid.target.psi.L3"),
    ("empty_grid", 'scenario = "unfold"\n[grid]\n"control.kp" = []\n', "grid.control.kp"),
    ("no_grid", 'scenario = "unfold"\n', "grid"),
    ("not_a_list", 'scenario = "unfold"\n[grid]\n"control.kp" = 2.0\n', "grid.control.kp"),
    ("non_numeric", 'scenario = "unfold"\n[grid]\n"control.kp" = [1.0, "fast"]\n',
     "grid.control.kp[1]"),
    ("boolean_for_number", 'scenario = "unfold"\n[grid]\n"sim.duration" = [true]\n',
     "grid.sim.duration[0]"),
    ("nan", 'scenario = "unfold"\n[grid]\n"sim.duration" = [nan]\n', "grid.sim.duration[0]"),
    ("lo_above_hi", 'scenario = "unfold"\n[random]\ncount = 3\n'
     '"control.kp" = { low = 5.0, high = 1.0 }\n', "random.control.kp"),
    ("log_of_zero", 'scenario = "unfold"\n[random]\ncount = 3\n'
     '"control.kp" = { low = 0.0, high = 1.0, scale = "log" }\n', "random.control.kp.low"),
    ("unknown_scale", 'scenario = "unfold"\n[random]\ncount = 3\n'
     '"control.kp" = { low = 1.0, high = 2.0, scale = "cubic" }\n', "random.control.kp.scale"),
    ("unknown_range_key", 'scenario = "unfold"\n[random]\ncount = 3\n'
     '"control.kp" = { low = 1.0, high = 2.0, step = 1 }\n', "random.control.kp.step"),
    ("bad_count", 'scenario = "unfold"\n[random]\ncount = 2.5\n'
     '"control.kp" = { low = 1.0, high = 2.0 }\n', "random.count"),
    ("random_string_key", 'scenario = "unfold"\n[random]\ncount = 2\n'
     '"sim.integrator" = { low = 1.0, high = 2.0 }\n', "random.sim.integrator"),
    ("missing_scenario", '[grid]\n"control.kp" = [1.0]\n', "scenario"),
    ("unknown_base", 'scenario = "no-such"\n[grid]\n"control.kp" = [1.0]\n', "scenario"),
    ("bad_fixed", 'scenario = "unfold"\nset = ["sim.dt=0"]\n[grid]\n"control.kp" = [1.0]\n',
     "sim.dt"),
    ("fixed_and_varied", 'scenario = "unfold"\nset = ["control.kp=2"]\n[grid]\n'
     '"control.kp" = [1.0]\n', "control.kp"),
    ("mark_not_varied", 'scenario = "unfold"\n[grid]\n"control.kp" = [1.0]\n[mark]\n'
     '"control.kd" = 30.0\n', "mark.control.kd"),
    ("malformed", 'scenario = "unfold"\n[grid\n', "toml"),
    # a mission's and a mechanism's keys, checked by their loaders
    ("mission_no_phase", 'scenario = "mission"\n[grid]\n"phase[9].duration" = [1.0]\n',
     "grid.phase[9].duration[0]"),
    ("mission_bad_value", 'scenario = "mission"\n[grid]\n"phase[3].duration" = ["x"]\n',
     "grid.phase[3].duration[0]"),
    ("mechanism_string_drawn", 'scenario = "andrews"\n[random]\ncount = 2\n'
     '"name" = { low = 1.0, high = 2.0 }\n', "random.name.low"),
]


@pytest.mark.parametrize("label, text, key", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_gives_one_line_error_exit_2_and_writes_nothing(tmp_path, capsys, label, text,
                                                                  key):
    path = tmp_path / f"{label}.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert path.name in lines[0] and key in lines[0], lines[0]
    assert not out.exists()


def test_an_unreachable_scheduler_is_one_line_and_writes_nothing(tmp_path):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL)
    out = tmp_path / "out"
    start = time.monotonic()
    r = reconfsim("sweep", str(spec), "--out", str(out), "--scheduler",
                  f"tcp://127.0.0.1:{free_port()}")
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "--scheduler" in r.stderr
    assert "cannot reach" in r.stderr and not out.exists()
    assert time.monotonic() - start < 60  # the connect timeout bounds it (5 s)


def test_grid_product_and_random_draws_are_the_documented_ones(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('scenario = "unfold"\n[grid]\n"control.kp" = [1.0, 2.0]\n'
                    '"control.kd" = [10.0, 20.0, 30.0]\n[random]\ncount = 50\nseed = 3\n'
                    '"model.tube_density" = { low = 0.5, high = 2.0, scale = "log" }\n'
                    '"estimator.gain" = { low = 5.0, high = 20.0 }\n')
    study = studies.load(str(path))
    points = studies.points(study)
    assert len(points) == 2 * 3 * 50
    assert [(p["control.kp"], p["control.kd"]) for p in points[::50]] == [
        (1.0, 10.0), (1.0, 20.0), (1.0, 30.0), (2.0, 10.0), (2.0, 20.0), (2.0, 30.0)]
    u = np.random.default_rng(3).random((50, 2))  # the documented draw, independently
    density = np.array([p["model.tube_density"] for p in points[:50]])
    gain = np.array([p["estimator.gain"] for p in points[:50]])
    np.testing.assert_allclose(np.log(density), np.log(0.5) + u[:, 0] * np.log(4.0), rtol=1e-14)
    np.testing.assert_allclose(gain, 5.0 + 15.0 * u[:, 1], rtol=1e-14)
    assert points[:50] == [{k: p[k] for k in p if not k.startswith("control")}
                           | {"control.kp": 1.0, "control.kd": 10.0} for p in points[:50]]


@pytest.mark.parametrize("seed", [0, 1])
def test_point_overrides_read_back_exactly_and_key_the_resolved_scenario(seed):
    rng = np.random.default_rng(seed)
    for x in rng.normal(size=50) * 10.0 ** rng.integers(-12, 12, size=50):
        assert tomllib.loads(f"v = {studies.toml_value(float(x))}")["v"] == x
    base = scenarios.load("unfold", ["control.kp=5.0"])
    assert sweep.point_key(base) == sweep.point_key(scenarios.load("unfold", ["control.kp=5"]))
    # any resolved field changes the key: a gain, a model argument, a sample period
    for item in ("control.kp=5.000000000000001", "model.tube_density=1.5", "sim.dt=0.01",
                 "control.kd={ L1 = 30.0, alpha1 = 30.0, L2 = 30.0, alpha2 = 29.0 }"):
        assert sweep.point_key(scenarios.load("unfold", [item])) != sweep.point_key(base), item


def _perturbed(value, rng):
    """A value of the same kind that differs from ``value`` by as little as the kind allows:
    one ulp of a float (up or down), a flipped bool, one more character of a string, one
    element of a sequence or one entry of a table changed so, an entry added to an empty one,
    a number for a None (a method default)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, float):
        return math.nextafter(value, math.inf if rng.random() < 0.5 else -math.inf)
    if isinstance(value, int):
        return value + int(rng.choice([-1, 1]))
    if isinstance(value, str):
        return value + "abcdefgh"[int(rng.integers(8))]
    if value is None:
        return float(10.0 ** rng.uniform(-9, -3))
    if isinstance(value, dict):
        if not value:
            return {"L1": float(rng.uniform(0.9, 2.0))}
        key = list(value)[int(rng.integers(len(value)))]
        return {**value, key: _perturbed(value[key], rng)}
    if isinstance(value, (tuple, list)):
        if not value:
            return type(value)([{"L1": float(rng.uniform(0.9, 2.0))}])
        i = int(rng.integers(len(value)))
        return type(value)([_perturbed(v, rng) if j == i else v for j, v in enumerate(value)])
    if isinstance(value, frozenset):
        return value | {"abcdefgh"[int(rng.integers(8))] * 3}
    if dataclasses.is_dataclass(value):  # the arm's description: one of its fields
        name = [f.name for f in dataclasses.fields(value)][int(rng.integers(5))]
        return dataclasses.replace(value, **{name: _perturbed(getattr(value, name), rng)})
    raise TypeError(f"no perturbation for {value!r}")


@pytest.mark.parametrize("base", ["unfold", "unfold-safe"])
def test_a_change_of_any_resolved_field_changes_the_point_key(base):
    """Property: a point's key is a function of every field of its resolved scenario, so
    ``--resume`` never reuses a point computed with another value. Every dataclass field of
    Scenario (also those added later), perturbed 5 times each (seeded; the smallest change its
    kind allows), gives a key that neither the base nor another field's change gave (a
    repeated value of the same field, e.g. a bool flipped twice, repeats its key); the base's
    own fields put back give the base's key (the key depends on the values only)."""
    import dataclasses

    sc = scenarios.load(base)
    fields = [f.name for f in dataclasses.fields(sc)]
    assert len(fields) == len(dataclasses.fields(scenarios.Scenario)) > 30
    rng = np.random.default_rng(27)
    keys = {sweep.point_key(sc): "base"}
    for name in fields:
        value = getattr(sc, name)
        for _ in range(5):
            changed = _perturbed(value, rng)
            assert changed != value
            key = sweep.point_key(dataclasses.replace(sc, **{name: changed}))
            assert keys.setdefault(key, name) == name, (name, changed, keys[key])
    assert sweep.point_key(dataclasses.replace(sc, **{n: getattr(sc, n) for n in fields})) == \
        sweep.point_key(sc)


def test_resume_reuses_only_a_complete_file_of_its_own_key(tmp_path):
    """read_point, the resume rule: a stored point is reused only if its file parses and names
    the same key with a status; a file of another key (renamed or copied), a file cut short, or
    one without a status is computed again (None)."""
    key, other = "a" * 32, "b" * 32
    folder = tmp_path / "points"
    folder.mkdir()
    good = {"key": key, "params": {"control.kp": 1.0}, "status": "ok", "message": "",
            "metrics": {"peak_torque_Nm": 3.0}}
    path = folder / f"{key}.json"
    path.write_text(json.dumps(good))
    assert sweep.read_point(tmp_path, key) == good
    assert sweep.read_point(tmp_path, other) is None  # no such file
    for text in (json.dumps({**good, "key": other}), json.dumps(good)[:40],
                 json.dumps({k: v for k, v in good.items() if k != "status"}), ""):
        path.write_text(text)
        assert sweep.read_point(tmp_path, key) is None, text


def test_the_builtin_gains_study_is_the_papers_unfold_over_kp_and_kd():
    study = studies.load("gains")
    points = sweep.resolve_points(study)
    assert len(points) == 36 and all(p.scenario is not None for p in points)
    assert len({p.key for p in points}) == 36
    assert study.mark == {"control.kp": 5.0, "control.kd": 30.0}
    paper = [p for p in points if p.params == study.mark]
    assert len(paper) == 1
    sc = paper[0].scenario
    assert set(sc.kp.values()) == {5.0} and set(sc.kd.values()) == {30.0}
    assert set(sc.initial_error.values()) == {0.0}  # the paper has no estimator error
    assert sc.target == scenarios.load("unfold").target


def test_decimated_lines_keep_every_extreme_and_the_end_points():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 80.0, 16001)
    y = np.cumsum(rng.normal(size=t.size))
    y[1234] = 1e3  # a one-sample spike, as the torque at t = 0
    td, yd = plots.decimate(t, y)
    assert len(td) <= plots.MAX_POINTS + 2 and np.all(np.diff(td) > 0)
    assert td[0] == t[0] and td[-1] == t[-1] and yd.max() == 1e3 and yd.min() == y.min()
    # every vertex is a sample, and each bucket's extremes are kept
    idx = np.searchsorted(t, td)
    np.testing.assert_array_equal(y[idx], yd)
    width = math.ceil(len(t) / (plots.MAX_POINTS // 2))
    for a in range(0, len(t) - width, width):
        seg = (td >= t[a]) & (td <= t[a + width - 1])
        assert yd[seg].max() == y[a:a + width].max() and yd[seg].min() == y[a:a + width].min()


def test_diagnostics_equal_the_per_sample_evaluation_and_pinocchio_energy():
    """The chunked diagnose against the single-sample path (controller, Eq. (9) with its wrench)
    and Pinocchio's own kinetic energy (20), on a short unfold with the estimator off."""
    import pinocchio as pin

    import reconfsim as rs
    from reconfsim.arm.dock import singular_values

    run = rs.run("unfold", ["sim.duration=0.5", "sim.dt=0.01"])
    exp, traj, diag = run.experiment, run.trajectory, run.diagnostics
    system, arm = exp.system, exp.arm
    nq, nv = system.nq, system.nv
    data = arm.model.createData()
    for i in (0, 1, 17, len(traj.t) - 1):
        x = traj.x[i]
        tau = system.control(x)[0]
        _, lam = system.dynamics.evaluate(x[:nq], x[nq:nq + nv], tau)
        # same kernels, compiled in another function: equal to round-off (1e-12 of ~100 N)
        np.testing.assert_allclose(diag["tau"][i], tau, rtol=0, atol=1e-12)
        np.testing.assert_allclose(diag["wrench"][i], lam, rtol=0, atol=1e-11)
        K = pin.computeKineticEnergy(arm.model, data, x[:nq], x[nq:nq + nv])
        assert diag["kinetic_energy"][i] == pytest.approx(K, rel=1e-13, abs=1e-16)
        s = singular_values(exp.constraint.velocity_jacobian(x[:nq]), arm)
        np.testing.assert_allclose([diag["sigma_min_A_theta"][i], diag["sigma_min_A_psi"][i]],
                                   s, rtol=1e-13)


def test_expanded_models_are_cached_by_arguments_and_file(tmp_path, monkeypatch):
    import xacro

    from reconfsim.arm import model

    monkeypatch.setenv("RECONFSIM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(model, "_EXPANDED", {})
    path = tmp_path / "arm.urdf.xacro"
    path.write_text(model.default_model_path().read_text())
    urdf = model.expand_urdf({"tube_density": 1.5}, path)
    assert len(list((tmp_path / "cache" / "urdf").glob("*.urdf"))) == 1

    def no_xacro(*a, **k):
        raise RuntimeError("xacro ran for a cached expansion")

    monkeypatch.setattr(xacro, "process_file", no_xacro)
    monkeypatch.setattr(model, "_EXPANDED", {})  # a new process: only the disk cache is left
    assert model.expand_urdf({"tube_density": 1.5}, path) == urdf
    with pytest.raises(ReconfsimError, match="xacro ran"):  # expand_urdf names xacro's errors
        model.expand_urdf({"tube_density": 1.6}, path)  # other arguments: expanded again
    # the file changed (not its arguments): expanded again
    path.write_text(path.read_text().replace("</robot>", "<!-- edited --></robot>"))
    with pytest.raises(ReconfsimError, match="xacro ran"):
        model.expand_urdf({"tube_density": 1.5}, path)


MISSION = """
scenario = "mission"
[grid]
"phase[3].duration" = [20.0, 30.0]
"""
MECHANISM = """
scenario = "andrews"
[random]
count = 2
seed = 2
"sim.rtol" = { low = 1e-8, high = 1e-6, scale = "log" }
"""


@pytest.mark.parametrize("spec, metric", [(MISSION, "final_ee_error_m"),
                                          (MECHANISM, "max_residual")], ids=["mission",
                                                                             "mechanism"])
def test_a_sweep_varies_a_mission_or_a_mechanism_as_run_does(tmp_path, capsys, spec, metric):
    """Any kind of scenario is swept: each row's figures are the bits `run --set` gives; the
    dashboard's address is printed, and the summary holds the peak memory of both sides."""
    from reconfsim import api

    path = tmp_path / "study.toml"
    path.write_text(spec)
    summary = sweep.sweep(str(path), out=tmp_path / "out", workers=2, progress=True)
    printed = capsys.readouterr().out
    assert summary["ok"] == summary["points"] == 2, summary
    assert f"dashboard: {summary['dashboard']}" in printed
    assert summary["dashboard"].startswith("http://127.0.0.1:")
    assert 50 < summary["client_peak_rss_mb"] < 4096 and 50 < summary["worker_peak_rss_mb"] < 4096
    cols = table(tmp_path / "out")
    study = studies.load(str(path))
    key = study.keys[0]
    for value, got in zip(cols[key], cols[metric]):
        sc = scenarios.load(study.scenario, [f"{key}={studies.toml_value(value)}"])
        assert api.run(sc).summary[metric] == got
