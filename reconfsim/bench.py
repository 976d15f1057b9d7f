"""``python -m reconfsim bench``: per-call cost against Pinocchio's own solvers, measured in one
process on the same random consistent states, and the unfold's wall time per integrator."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from .experiment import prepare
from .oracles import ProximalWeld, kkt_acceleration
from .scenarios import load
from .simulate import IntegratorSettings, simulate

N_STATES = 50
REPEATS = 40


def _median_us(fn, states) -> float:
    """Median over states of the mean time of REPEATS calls [us]."""
    times = []
    for args in states:
        fn(*args)  # warm (JIT, caches)
        start = time.perf_counter()
        for _ in range(REPEATS):
            fn(*args)
        times.append((time.perf_counter() - start) / REPEATS)
    return float(np.median(times) * 1e6)


def per_call(seed: int = 0) -> dict[str, float]:
    """Median us per call of (a) Eq. (9), (b) the closed-loop rhs, (c) KKT, (d) proximal, (e) aba."""
    exp = prepare(load("unfold"))
    system, c, arm = exp.system, exp.constraint, exp.arm
    model = arm.model
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(N_STATES):
        q, v, _ = c.project(exp.x0[:model.nq] + 0.2 * rng.normal(size=model.nv),
                            rng.normal(size=model.nv))
        states.append((q, v, rng.normal(size=model.nv)))
    kkt_data, aba_data = model.createData(), model.createData()
    prox = ProximalWeld(model, c.frame, c.oM_dock)
    xs = [(np.concatenate((q, v, q[arm.passive] + 0.01)),) for q, v, _ in states]
    return {
        "closed_chain": _median_us(system.dynamics.evaluate, states),
        "closed_loop": _median_us(system.rhs, xs),
        "kkt_forward_dynamics": _median_us(
            lambda q, v, tau: kkt_acceleration(model, kkt_data, q, v, tau, c.frame), states),
        "constraint_dynamics": _median_us(prox.acceleration, states),
        "aba": _median_us(lambda q, v, tau: pin.aba(model, aba_data, q, v, tau), states),
    }


def unfold_runs() -> dict[str, dict[str, float]]:
    """The built-in unfold with each integrator; final-state difference to RK4 at 5 ms."""
    exp = prepare(load("unfold"))
    out, reference = {}, None
    for method in ("rk4", "adaptive"):
        settings = IntegratorSettings(method=method, dt=0.005, rtol=1e-9, atol=1e-11)
        traj = simulate(exp.system, exp.x0, 80.0, settings)
        if method == "rk4":
            reference = traj.x[-1]
        out[method] = {"wall_s": traj.wall_s, "rhs_evals": traj.evaluations,
                       "steps": traj.steps, "realtime_factor": 80.0 / traj.wall_s,
                       "final_state_diff": float(np.abs(traj.x[-1] - reference).max())}
    return out


def bench_command(json_path: Path | None = None) -> int:
    """Print the table; optionally write it as JSON."""
    from .results import write_json

    calls = per_call()
    runs = unfold_runs()
    result = {"per_call_us": calls, "unfold": runs,
              "ratios": {"a/c": calls["closed_chain"] / calls["kkt_forward_dynamics"],
                         "a/d": calls["closed_chain"] / calls["constraint_dynamics"],
                         "b/c": calls["closed_loop"] / calls["kkt_forward_dynamics"]},
              "machine": {"cpus": os.cpu_count(), "processor": platform.processor(),
                          "python": platform.python_version(), "pinocchio": pin.__version__}}
    labels = {"closed_chain": "(a) closed-chain q'', Eq. (9)",
              "closed_loop": "(b) closed-loop rhs (dyn + control + estimator)",
              "kkt_forward_dynamics": "(c) KKT, pin.forwardDynamics from Python",
              "constraint_dynamics": "(d) pin.constraintDynamics", "aba": "(e) pin.aba"}
    print("per call [us, median]")
    for key, label in labels.items():
        print(f"  {label:<50} {calls[key]:8.1f}")
    for key, value in result["ratios"].items():
        print(f"  ratio {key:<44} {value:8.2f}")
    print("unfold, 80 s simulated")
    print(f"  {'integrator':<10} {'wall [s]':>9} {'evals':>8} {'steps':>7} {'x real time':>12} "
          f"{'|x - x_rk4|':>12}")
    for method, r in runs.items():
        print(f"  {method:<10} {r['wall_s']:9.2f} {r['rhs_evals']:8d} {r['steps']:7d} "
              f"{r['realtime_factor']:12.1f} {r['final_state_diff']:12.2e}")
    if json_path is not None:
        write_json(Path(json_path), result)
    return 0
