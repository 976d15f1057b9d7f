"""``python -m reconfsim bench``: per-call cost against Pinocchio's own solvers, measured in one
process on the same random consistent states; the unfold's wall time per integrator; and how the
per-call cost grows with the chain's length (extra modules through the xacro argument)."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pinocchio as pin

from .arm.dock import DockConstraint
from .arm.description import CANONICAL
from .arm.model import Arm, expand_urdf
from .chain.dynamics import ClosedChainDynamics
from .chain.oracles import ProximalWeld, kkt_acceleration
from .chain.stepping import INTEGRATORS, IntegratorSettings, simulate
from .core.blas import single_thread_blas
from .docked.experiment import diagnose, prepare
from .docked.summary import summarize
from .scenarios.load import load

N_STATES = 50
REPEATS = 40
SCALING_MODULES = (0, 1, 2, 4, 8)
UNFOLD_S = 80.0
UNFOLD_REPEATS = 3
# The speed targets: ratios to (c) and the unfold's wall time and accuracy.
TARGETS = {"a/c": 2.0, "b/c": 3.0, "unfold_wall_s": 1.0, "max_phi": 1e-10,
           "final_state_diff": 1e-6, "mission_wall_s": 5.0, "clearance_us": 50.0,
           "clearance_run_fraction": 0.3}
MISSION_REPEATS = 3
# Sweeps: the unfold over a 4 x 4 grid of gains on a 2-worker LocalCluster against
# the same points one after another here; `run --scenario unfold` end to end, figures included.
SWEEP_GRID = {"control.kp": [2.0, 5.0, 10.0, 20.0], "control.kd": [20.0, 30.0, 50.0, 80.0]}
SWEEP_SET: list[str] = []  # the built-in unfold as it is: 80 s, samples every 20 ms
SWEEP_WORKERS = 2
RUN_REPEATS = 3
SWEEP_TARGETS = {"sweep_speedup": 1.8, "sweep_overhead_s": 0.25, "run_unfold_s": 2.0,
                 "run_unfold_no_plots_s": 1.2, "post_processing_us": 20.0}
# A study at scale: a random sweep of the unfold, short runs, its memory and its table.
LARGE_POINTS = 1000
LARGE_SET = ["sim.duration=0.5"]
# What every run's process pays before reconfsim's own work: the interpreter, the libraries'
# imports and numba's first (cached) dispatch, which initializes its compiler once per process.
START_FLOOR = ("import time; t = time.perf_counter(); import numpy, scipy.integrate, pinocchio, "
               "coal, numba; import numpy as np; from reconfsim.chain.stepping import "
               "outside_range; i = time.perf_counter(); "
               "outside_range(np.zeros(3), np.zeros(1, np.intp), np.zeros(1), np.ones(1)); "
               "print(i - t, time.perf_counter() - i)")


def _median_us(fns: dict, states) -> dict[str, float]:
    """Median over states of the mean time of REPEATS calls [us], per function.

    The functions take turns on each state, so slow spells of the machine hit them alike and
    the ratios between them stay meaningful.
    """
    times: dict[str, list[float]] = {name: [] for name in fns}
    for args in states:
        for name, fn in fns.items():
            fn(*args)  # warm (JIT, caches)
            start = time.perf_counter()
            for _ in range(REPEATS):
                fn(*args)
            times[name].append((time.perf_counter() - start) / REPEATS)
    return {name: float(np.median(t) * 1e6) for name, t in times.items()}


def _states(constraint: DockConstraint, q_center: np.ndarray, rng, spread: float = 0.2):
    """N_STATES random (q, v, tau): q on the manifold near q_center, v in null(A)."""
    nv = constraint.model.nv
    out = []
    while len(out) < N_STATES:
        q, v, _ = constraint.project(q_center + spread * rng.normal(size=nv), rng.normal(size=nv))
        out.append((q, v, rng.normal(size=nv)))
    return out


def _solver_functions(dynamics: ClosedChainDynamics) -> dict:
    """(a) Eq. (9), (c) KKT, (d) proximal, (e) aba, each called as f(q, v, tau, *_)."""
    c = dynamics.constraint
    model = c.model
    kkt_data, aba_data = model.createData(), model.createData()
    prox = ProximalWeld(model, c.frame, c.oM_dock)
    evaluate = dynamics.evaluate
    return {
        "closed_chain": lambda q, v, tau, *_: evaluate(q, v, tau),
        "kkt_forward_dynamics":
            lambda q, v, tau, *_: kkt_acceleration(model, kkt_data, q, v, tau, c.frame),
        "constraint_dynamics": lambda q, v, tau, *_: prox.acceleration(q, v, tau),
        "aba": lambda q, v, tau, *_: pin.aba(model, aba_data, q, v, tau),
    }


def per_call(seed: int = 0, scenario: str = "unfold") -> dict[str, float]:
    """Median us per call of (a) Eq. (9), (b) the closed-loop rhs, (c) KKT, (d) proximal, (e) aba,
    on the scenario's arm (default the canonical one) at states around its start (psi_hat 1 cm
    / 10 mrad off)."""
    exp = prepare(load(scenario))
    system, arm = exp.system, exp.arm
    states = [(q, v, tau, np.concatenate((q, v, q[arm.passive] + 0.01))) for q, v, tau in
              _states(exp.constraint, exp.x0[:arm.model.nq], np.random.default_rng(seed))]
    rhs = system.rhs
    return _median_us({**_solver_functions(system.dynamics),
                       "closed_loop": lambda q, v, tau, x: rhs(x)}, states)


# The shipped arms, each at the start of its reconfiguration
ARM_SCENARIOS = ("unfold", "boom7-extend")


def per_arm(canonical: dict[str, float], seed: int = 0) -> list[dict]:
    """:func:`per_call` on each shipped arm (``canonical``: the unfold's, measured already),
    with its motors n_a, passive joints m and nv."""
    rows = []
    for name in ARM_SCENARIOS:
        sc = load(name)
        costs = canonical if name == "unfold" else per_call(seed, name)
        rows.append({"scenario": name, "n_a": len(sc.arm.active),
                     "m": len(sc.unlocked_names), "nv": len(sc.arm.active)
                     + len(sc.unlocked_names), **costs})
    return rows


def scaling(seed: int = 1) -> list[dict[str, float]]:
    """Per-call cost against nv: the arm with k extra modules (nv = 10 + 3k), EE welded in 6-D."""
    rows = []
    for k in SCALING_MODULES:
        model = pin.buildModelFromXML(expand_urdf({"extra_modules": k}))
        model.gravity = pin.Motion.Zero()
        frame = model.getFrameId(CANONICAL.ee)
        rng = np.random.default_rng(seed)
        q_dock = np.clip(pin.neutral(model) + 0.4 * rng.normal(size=model.nq),
                         model.lowerPositionLimit, model.upperPositionLimit)
        data = model.createData()
        pin.framesForwardKinematics(model, data, q_dock)
        # only the model and the EE frame matter to the constraint and the dynamics
        arm = Arm(urdf="", model=model, visual_model=pin.GeometryModel(),
                  collision_model=pin.GeometryModel(), unlocked=(), ee_frame=frame)
        constraint = DockConstraint(arm, data.oMf[frame])
        costs = _median_us(_solver_functions(ClosedChainDynamics(constraint)),
                           _states(constraint, q_dock, rng))
        rows.append({"extra_modules": k, "nv": model.nv, **costs})
    return rows


def unfold_runs() -> dict[str, dict[str, float]]:
    """The built-in unfold with each integrator (median wall time of UNFOLD_REPEATS runs);
    final-state difference to RK4 at 5 ms and the worst |Phi| over the 5 ms samples."""
    exp = prepare(load("unfold"))
    c, nq = exp.constraint, exp.system.nq
    out, reference = {}, None
    for method in ("rk4",) + tuple(m for m in INTEGRATORS if m != "rk4"):
        settings = IntegratorSettings(method=method, dt=0.005)
        trajs = [simulate(exp.system, exp.x0, UNFOLD_S, settings) for _ in range(UNFOLD_REPEATS)]
        traj = trajs[0]
        if method == "rk4":
            reference = traj.x[-1]
        wall = float(np.median([tr.wall_s for tr in trajs]))
        out[method] = {"wall_s": wall, "rhs_evals": traj.evaluations,
                       "steps": traj.steps, "realtime_factor": UNFOLD_S / wall,
                       "final_state_diff": float(np.abs(traj.x[-1] - reference).max()),
                       "max_phi": max(float(np.linalg.norm(c.residual(x[:nq])))
                                      for x in traj.x),  # |Phi|, as run's summary
                       "complete": not traj.partial}
    return out


def clearance_cost(seed: int = 2) -> dict[str, float]:
    """Clearance (reconfsim.arm.collision) per sample on the canonical pair set [us, median over
    consistent states], and what it adds to the unfold run (Radau, 16 001 samples): its time over
    the run's own (integration plus diagnostics without clearance)."""
    from .docked.experiment import diagnose

    exp = prepare(load("unfold"))
    clearance, exp.clearance = exp.clearance, None
    states = [(q,) for q, _, _ in _states(exp.constraint, exp.x0[:exp.system.nq],
                                          np.random.default_rng(seed))]
    per_sample = _median_us({"clearance": clearance.distances}, states)["clearance"]
    traj = simulate(exp.system, exp.x0, UNFOLD_S, exp.settings)
    # untimed first, on two samples: on a fresh cache the first calls compile their kernels
    diagnose(exp, dataclasses.replace(traj, t=traj.t[:2], x=traj.x[:2]))
    clearance.along(traj.x[:2, :exp.system.nq])
    start = time.perf_counter()
    diagnose(exp, traj)
    diagnose_s = time.perf_counter() - start
    run_s = traj.wall_s + diagnose_s
    Q = traj.x[:, :exp.system.nq]
    start = time.perf_counter()
    found = clearance.along(Q)
    added = time.perf_counter() - start
    # what the integrator does to each dense-output sample, Eqs. (15)-(19): Radau's collocation
    # polynomial leaves it off the manifold by about its error tolerance, here 1e-8 in q
    off = traj.x.copy()
    off[:, :exp.system.nq] += 1e-8 * np.random.default_rng(seed).standard_normal(Q.shape)
    start = time.perf_counter()
    for x in off:
        exp.system.project(x)
    project_s = time.perf_counter() - start
    n = len(traj.t)
    floor = _library_floor(exp, clearance, traj.x, found.distances)
    return {"per_sample_us": per_sample, "pairs": len(clearance.pairs), "run_s": run_s,
            "added_s": added, "run_fraction": added / run_s, "samples": n,
            # the per-sample post-processing (Phi, sigma_min, the wrench, K, the estimate)
            "diagnose_us_per_sample": diagnose_s / n * 1e6,
            "clearance_us_per_sample": added / n * 1e6,
            "projection_us_per_sample": project_s / n * 1e6,
            "post_processing_us_per_sample": (diagnose_s + added + project_s) / n * 1e6,
            "distances_per_sample": float(np.isfinite(found.distances[1:]).sum() / n),
            **floor}


def _library_floor(exp, clearance, X: np.ndarray, distances: np.ndarray) -> dict[str, float]:
    """Per sample [us], the libraries' own calls that the post-processing cannot do without,
    timed bare (no Python work of reconfsim's): Pinocchio's terms at q and the joint Jacobians
    at q_hat (diagnostics), two forward-kinematics passes (a projection's Gauss-Newton step and
    its check), and coal's distances for the pairs the clearance's bound must recompute."""
    import pinocchio as pin

    model, nq, nv = exp.arm.model, exp.system.nq, exp.system.nv
    data = model.createData()
    gm, gd = clearance.geom_model, clearance.geom_data
    computed = [np.flatnonzero(np.isfinite(row)).tolist() for row in distances]
    start = time.perf_counter()
    for x in X:
        pin.computeAllTerms(model, data, x[:nq], x[nq:nq + nv])
        pin.computeJointJacobians(model, data, x[:nq])
    diag = time.perf_counter() - start
    start = time.perf_counter()
    for x in X:
        pin.computeJointJacobians(model, data, x[:nq])
        pin.computeJointJacobians(model, data, x[:nq])
    proj = time.perf_counter() - start
    start = time.perf_counter()
    for x, pairs in zip(X, computed):
        pin.updateGeometryPlacements(model, data, gm, gd, x[:nq])
        for k in pairs:
            pin.computeDistance(gm, gd, k)
    coal = time.perf_counter() - start
    n = len(X)
    return {"floor_diagnose_us": diag / n * 1e6, "floor_projection_us": proj / n * 1e6,
            "floor_clearance_us": coal / n * 1e6}
def sweep_speed() -> dict[str, float]:
    """A SWEEP_GRID study of the unfold: serial in this process (warm: imports, kernels and the
    model loaded first) against ``sweep`` on a SWEEP_WORKERS LocalCluster (its workers warmed the
    same way before the clock); per-point overhead = sweep wall x workers / points - mean
    simulation wall. And ``run --scenario unfold`` end to end in a fresh process (median of
    RUN_REPEATS), figures included and with ``--no-plots``."""
    import subprocess
    import sys
    import tempfile

    from .studies import study, sweep

    load = os.getloadavg()[0]  # the others' work, before this section's own workers run
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "bench-gains.toml"
        # JSON arrays of strings and numbers are TOML arrays
        spec.write_text(f'scenario = "unfold"\nset = {json.dumps(SWEEP_SET)}\n[grid]\n'
                        + "".join(f'"{k}" = {json.dumps(v)}\n' for k, v in SWEEP_GRID.items()))
        points = sweep.resolve_points(study.load(str(spec)))
        single_thread_blas()  # as in the workers
        sweep.warm_worker(points[0].scenario)
        start = time.perf_counter()
        serial = [sweep.run_point(p.scenario) for p in points]
        serial_s = time.perf_counter() - start
        # CPU time of a point's parts (run_scenario's steps): what a loaded machine cannot hide
        cpu = []
        for p in points[:4]:
            c0 = time.process_time()
            exp = prepare(p.scenario)
            c1 = time.process_time()
            traj = simulate(exp.system, exp.x0, p.scenario.duration, exp.settings)
            c2 = time.process_time()
            summarize(exp, traj, diagnose(exp, traj))
            cpu.append((c2 - c1, (c1 - c0) + (time.process_time() - c2)))
        summary = sweep.sweep(str(spec), out=Path(tmp) / "out", workers=SWEEP_WORKERS,
                              progress=False)
        walls, cpus, bare = [], [], []
        for _ in range(RUN_REPEATS):
            for flags, into in (([], walls), (["--no-plots"], bare)):
                start, used = time.perf_counter(), _children_cpu_s()
                subprocess.run([sys.executable, "-m", "reconfsim", "run", "--scenario", "unfold",
                                "--out", str(Path(tmp) / "run"), *flags], check=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                into.append(time.perf_counter() - start)
                if not flags:
                    cpus.append(_children_cpu_s() - used)
        floor = subprocess.run([sys.executable, "-c", START_FLOOR], check=True,
                               capture_output=True, text=True).stdout.split()
        large = _large_study(Path(tmp))
    n, parallel_s = len(points), summary["compute_wall_s"]
    simulation_s = summary["mean_simulation_wall_s"]
    return {"points": n, "workers": SWEEP_WORKERS, "serial_s": serial_s,
            "serial_point_s": serial_s / n,
            "serial_simulation_s": float(np.mean([r["metrics"]["wall_s"] for r in serial])),
            "sweep_s": parallel_s, "sweep_startup_s": summary["startup_s"],
            "speedup": serial_s / parallel_s, "mean_simulation_s": simulation_s,
            "overhead_s": parallel_s * SWEEP_WORKERS / n - simulation_s,
            "failed": summary["error"] + summary["partial"],
            "cpu_simulation_s": float(np.mean([c[0] for c in cpu])),
            "cpu_rest_s": float(np.mean([c[1] for c in cpu])),
            "run_unfold_s": float(np.median(walls)), "run_unfold_cpu_s": float(np.median(cpus)),
            "run_unfold_no_plots_s": float(np.median(bare)),
            "start_imports_s": float(floor[0]), "start_numba_s": float(floor[1]),
            "large": large, "load_average": load}


def _large_study(tmp: Path) -> dict[str, float]:
    """LARGE_POINTS random points of the unfold (kp, kd drawn) on SWEEP_WORKERS workers: the
    wall, the peak memory of both sides and the table's completeness."""
    import pyarrow.parquet as pq

    from .studies import sweep

    spec = tmp / "bench-large.toml"
    spec.write_text(f'scenario = "unfold"\nset = {json.dumps(LARGE_SET)}\n[random]\n'
                    f'count = {LARGE_POINTS}\nseed = 3\n'
                    '"control.kp" = { low = 1.0, high = 20.0, scale = "log" }\n'
                    '"control.kd" = { low = 5.0, high = 60.0 }\n')
    s = sweep.sweep(str(spec), out=tmp / "large", workers=SWEEP_WORKERS, progress=False)
    rows = pq.read_table(tmp / "large" / "results.parquet").num_rows
    return {"points": s["points"], "rows": rows, "ok": s["ok"], "partial": s["partial"],
            "error": s["error"], "wall_s": s["wall_s"], "compute_s": s["compute_wall_s"],
            "client_rss_mb": s["client_peak_rss_mb"], "worker_rss_mb": s["worker_peak_rss_mb"]}


def _children_cpu_s() -> float:
    """User + system CPU time of this process's finished children [s]: on a loaded machine the
    run's own cost, where its wall time also counts the others' (the run is single-threaded)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def machine() -> dict[str, object]:
    """What the numbers were measured on."""
    from .output.report import machine as this_machine

    return {**this_machine(), **{pkg: version(pkg) for pkg in ("pin", "numpy", "scipy", "numba")}}


def _targets(calls, ratios, runs, clear=None) -> dict[str, dict]:
    ok = {m: r for m, r in runs.items() if r["complete"] and r["max_phi"] <= TARGETS["max_phi"]
          and r["final_state_diff"] <= TARGETS["final_state_diff"]}
    best = min(ok, key=lambda m: ok[m]["wall_s"]) if ok else None
    extra = {} if clear is None else {
        "clearance_us": {"value": clear["per_sample_us"], "limit": TARGETS["clearance_us"]},
        "clearance_run_fraction": {"value": clear["run_fraction"],
                                   "limit": TARGETS["clearance_run_fraction"]}}
    return extra | {
        "a/c": {"value": ratios["a/c"], "limit": TARGETS["a/c"]},
        "b/c": {"value": ratios["b/c"], "limit": TARGETS["b/c"]},
        "unfold_wall_s": {"value": runs[best]["wall_s"] if best else float("inf"),
                          "limit": TARGETS["unfold_wall_s"], "integrator": best},
    }


def bench_command(json_path: Path | None = None, check: bool = False) -> int:
    """Print the table; optionally write it as JSON (atomically).

    Returns:
        0, or 1 when ``check`` is set and a target is missed.
    """
    from .output.store import write_json

    start = time.perf_counter()
    result = measure()
    print_dynamics(result)
    print_runs(result)
    print_targets(result)
    m = result["machine"]
    print(f"machine: {m['cpu']}, {m['cpus']} CPUs, Python {m['python']}, pin {m['pin']}; "
          f"bench took {time.perf_counter() - start:.1f} s")
    if json_path is not None:
        write_json(Path(json_path), result)
    missed = [key for key, t in result["targets"].items() if not met(t)]
    return 1 if check and missed else 0


def print_targets(result: dict) -> None:
    print("targets")
    for key, t in result["targets"].items():
        extra = f" ({t['integrator']})" if "integrator" in t else ""
        print(f"  {key:<16} {t['value']:8.3f} {'>=' if t.get('at_least') else '<='} "
              f"{t['limit']:g}{extra}: {'met' if met(t) else 'MISSED'}")


def met(target: dict) -> bool:
    """Whether a target's value is within its limit (at or above it for an ``at_least``)."""
    if target.get("at_least", False):
        return target["value"] >= target["limit"]
    return target["value"] <= target["limit"]


def measure() -> dict:
    """Every measurement of the bench and its targets, as written to ``--json``."""
    calls = per_call()
    ratios = {"a/c": calls["closed_chain"] / calls["kkt_forward_dynamics"],
              "a/d": calls["closed_chain"] / calls["constraint_dynamics"],
              "b/c": calls["closed_loop"] / calls["kkt_forward_dynamics"]}
    runs = unfold_runs()
    sizes = scaling()
    arms = per_arm(calls)
    clear = clearance_cost()
    studies = sweep_speed()
    targets = _targets(calls, ratios, runs, clear)
    from .mission.run import bench_mission  # the whole cycle of Fig. 1

    mission = bench_mission(repeats=MISSION_REPEATS)
    targets["mission_wall_s"] = {"value": mission["wall_s"], "limit": TARGETS["mission_wall_s"]}
    targets.update({
        "sweep_speedup": {"value": studies["speedup"], "limit": SWEEP_TARGETS["sweep_speedup"],
                          "at_least": True},
        "sweep_overhead_s": {"value": studies["overhead_s"],
                             "limit": SWEEP_TARGETS["sweep_overhead_s"]},
        "run_unfold_s": {"value": studies["run_unfold_s"],
                         "limit": SWEEP_TARGETS["run_unfold_s"]},
        "run_unfold_no_plots_s": {"value": studies["run_unfold_no_plots_s"],
                                  "limit": SWEEP_TARGETS["run_unfold_no_plots_s"]},
        "post_processing_us": {"value": clear["post_processing_us_per_sample"],
                               "limit": SWEEP_TARGETS["post_processing_us"]}})
    return {"per_call_us": calls, "ratios": ratios, "unfold": runs, "scaling": sizes, "arms": arms,
            "clearance": clear, "mission": mission, "sweep": studies, "targets": targets,
            "machine": machine()}


def print_dynamics(result: dict) -> None:
    """The dynamics' cost per call, the unfold per integrator and the cost against the size."""
    calls = result["per_call_us"]
    labels = {"closed_chain": "(a) closed-chain q'', Eq. (9)",
              "closed_loop": "(b) closed-loop rhs (dynamics, controller, estimator)",
              "kkt_forward_dynamics": "(c) KKT, pin.forwardDynamics from Python",
              "constraint_dynamics": "(d) pin.constraintDynamics", "aba": "(e) pin.aba"}
    print(f"per call [us, median of {N_STATES} consistent states x {REPEATS} calls]")
    for key, label in labels.items():
        print(f"  {label:<56} {calls[key]:8.1f}")
    for key, value in result["ratios"].items():
        print(f"  ratio {key:<50} {value:8.2f}")
    print(f"unfold, {UNFOLD_S:g} s simulated, samples every 5 ms; wall: median of "
          f"{UNFOLD_REPEATS} runs")
    print(f"  {'integrator':<10} {'wall [s]':>9} {'evals':>8} {'steps':>7} {'x real time':>12} "
          f"{'|x - x_rk4|':>12} {'max |Phi|':>10}")
    for method, r in result["unfold"].items():
        print(f"  {method:<10} {r['wall_s']:9.3f} {r['rhs_evals']:8d} {r['steps']:7d} "
              f"{r['realtime_factor']:12.1f} {r['final_state_diff']:12.2e} {r['max_phi']:10.1e}"
              + ("" if r["complete"] else "  (stopped early)"))
    print("model size: the arm with k extra modules, EE welded in 6-D [us per call]")
    print(f"  {'k':>3} {'nv':>4} {'(a) Eq. 9':>10} {'(c) KKT':>9} {'(d) prox':>9} {'(e) aba':>8} "
          f"{'a/c':>6}")
    for row in result["scaling"]:
        print(f"  {row['extra_modules']:3d} {row['nv']:4d} {row['closed_chain']:10.1f} "
              f"{row['kkt_forward_dynamics']:9.1f} {row['constraint_dynamics']:9.1f} "
              f"{row['aba']:8.1f} {row['closed_chain'] / row['kkt_forward_dynamics']:6.2f}")
    print("per arm: each shipped arm docked at its reconfiguration's start [us per call]")
    print(f"  {'scenario':<14} {'n_a':>3} {'m':>3} {'nv':>4} {'(a) Eq. 9':>10} {'(b) rhs':>8} "
          f"{'(c) KKT':>8} {'a/c':>6} {'b/c':>6}")
    for row in result["arms"]:
        kkt = row["kkt_forward_dynamics"]
        print(f"  {row['scenario']:<14} {row['n_a']:3d} {row['m']:3d} {row['nv']:4d} "
              f"{row['closed_chain']:10.1f} {row['closed_loop']:8.1f} {kkt:8.1f} "
              f"{row['closed_chain'] / kkt:6.2f} {row['closed_loop'] / kkt:6.2f}")


def print_runs(result: dict) -> None:
    """The whole runs: the mission, the clearance's share of the unfold, the sweeps."""
    mission, clear, w = result["mission"], result["clearance"], result["sweep"]
    print(f"mission: {mission['simulated_s']:.1f} s simulated, {mission['samples']} samples, "
          f"wall {mission['wall_s']:.2f} s (median of {MISSION_REPEATS}), final EE error "
          f"{mission['final_ee_error_m']:.1e} m")
    print(f"clearance (coal, {clear['pairs']} pairs): {clear['per_sample_us']:.1f} us per sample; "
          f"on the unfold's {clear['samples']} samples {clear['added_s']:.2f} s added to a run "
          f"of {clear['run_s']:.2f} s ({100 * clear['run_fraction']:.0f} %)")
    print(f"per-sample post-processing of the unfold ({clear['samples']} samples) [us per sample]"
          f": {clear['post_processing_us_per_sample']:.1f} (target <= 20)")
    print(f"  {'':<28} {'reconfsim':>9} {'libraries alone':>16}")
    for label, key, floor in (
            ("diagnostics", "diagnose_us_per_sample", "floor_diagnose_us"),
            ("projection of the samples", "projection_us_per_sample", "floor_projection_us"),
            ("clearance along the run", "clearance_us_per_sample", "floor_clearance_us")):
        print(f"  {label:<28} {clear[key]:9.1f} {clear[floor]:16.1f}")
    print(f"  (libraries alone: Pinocchio's terms at q and Jacobians at q_hat; two kinematics "
          f"passes; coal for the {clear['distances_per_sample']:.1f} pairs a sample's bound "
          "recomputes)")
    print(f"sweep: the unfold over a {' x '.join(str(len(v)) for v in SWEEP_GRID.values())} "
          f"grid of {', '.join(SWEEP_GRID)} ({w['points']} points, {w['failed']} failed)")
    print(f"  one after another, one process   {w['serial_s']:8.2f} s ({w['serial_point_s']:.3f} "
          f"s per point, simulation {w['serial_simulation_s']:.3f} s)")
    print(f"  LocalCluster, {w['workers']} workers          {w['sweep_s']:8.2f} s (+ "
          f"{w['sweep_startup_s']:.1f} s start-up); speed-up {w['speedup']:.2f}x")
    print(f"  per-point overhead                {w['overhead_s']:8.3f} s (sweep wall x workers / "
          f"points - mean simulation wall {w['mean_simulation_s']:.3f} s)")
    print(f"  per point, CPU time (mean of 4)   {w['cpu_simulation_s']:8.3f} s simulation, "
          f"{w['cpu_rest_s']:.3f} s the rest (model, diagnostics, summary)")
    print(f"  run --scenario unfold, end to end {w['run_unfold_s']:8.2f} s (median of "
          f"{RUN_REPEATS}, figures included; CPU {w['run_unfold_cpu_s']:.2f} s); "
          f"{w['run_unfold_no_plots_s']:.2f} s with --no-plots")
    print(f"  of which any run's process pays  {w['start_imports_s'] + w['start_numba_s']:8.2f} s "
          f"before reconfsim works: imports {w['start_imports_s']:.2f} s (numpy, scipy."
          f"integrate, pinocchio, coal, numba), numba's first dispatch {w['start_numba_s']:.2f} s")
    big = w["large"]
    print(f"  {big['points']}-point random sweep ({', '.join(LARGE_SET)}): {big['wall_s']:.1f} s "
          f"({big['compute_s']:.1f} s of points), {big['rows']} rows ({big['ok']} ok, "
          f"{big['partial']} partial, {big['error']} failed); peak RSS {big['client_rss_mb']:.0f}"
          f" MiB client, {big['worker_rss_mb']:.0f} MiB largest worker")
    print(f"  load average before the sweep bench: {w['load_average']:.2f} on {os.cpu_count()} "
          "CPUs (above 0 the others' work shares the cores: walls grow, ratios shrink)")
