"""``python -m reconfsim bench --peers``: every peer on the same two cases at several step sizes
or tolerances, in one process, printed as one table (and written as JSON and a figure).

Cases (:func:`reconfsim.peers.problem.build_problems`, gravity off, 10 s):

- free: tau = 0 from the energy test's start (K0 = 3.2e-2 J): std K / K0 and max |Phi|;
- driven: the unfold's own torques tau(t) (its 20 ms samples, linear between them), open
  loop: max |psi - psi_ref| over the samples. psi_ref is reconfsim's RK4 at 0.2 ms, whose steps
  meet every knot of tau (so each step integrates a polynomial); it is checked against
  Pinocchio's constraintDynamics under the same RK4 (another formulation: Baumgarte instead of
  projection), printed as ``reference_vs_pinocchio``. The error-controlled integrators step
  across tau's kinks, which their error estimates do not see (Dormand-Prince at rtol 1e-11 ends
  4e-6 from the reference with 1 ms knots, and 4e-12 with a smooth tau).

Cost: wall time of the stepping per simulated second, as a ratio to reconfsim's Radau at its
default rtol 1e-5 on the same case (models built and kernels compiled before the clock).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from . import drake_peer, mujoco_peer, pinocchio_peer, reconfsim_peer
from .problem import Measures, Problem, build_problems

FIXED_STEPS = (5e-3, 1e-3, 2e-4)  # [s]
RADAU_RTOLS = (1e-5, 1e-8, 1e-11)
DOP853_RTOLS = (1e-6, 1e-9, 1e-12)
REFERENCE = ("rk4", 2e-4)  # reconfsim's RK4 at 0.2 ms: psi_ref of the driven case
MASS_MATRIX_TOL = 1e-9
DOCK_TOL = 1e-12

# (peer, setting's name, its values, simulate(problem, value) -> (Q, V, wall))
PEERS = (
    ("reconfsim Radau", "rtol", RADAU_RTOLS, lambda p, x: reconfsim_peer.simulate(p, "radau", x)),
    ("reconfsim RK4", "step", FIXED_STEPS, lambda p, x: reconfsim_peer.simulate(p, "rk4", x)),
    ("MuJoCo (default weld)", "step", FIXED_STEPS, lambda p, x: mujoco_peer.simulate(p, x)),
    ("MuJoCo (stiff weld)", "step", FIXED_STEPS,
     lambda p, x: mujoco_peer.simulate(p, x, stiff=True)),
    ("MuJoCo RK4 (stiff weld)", "step", FIXED_STEPS,
     lambda p, x: mujoco_peer.simulate(p, x, stiff=True, integrator="RK4")),
    ("Drake SAP", "step", FIXED_STEPS, drake_peer.simulate),
    ("Pinocchio proximal + DOP853", "rtol", DOP853_RTOLS, pinocchio_peer.simulate_dop853),
    ("Pinocchio proximal + RK4", "step", FIXED_STEPS, pinocchio_peer.simulate_rk4),
)


def missing_peers() -> list[str]:
    """The peer packages not installed (``pip install -e ".[peers]"``)."""
    out = []
    for module in ("mujoco", "pydrake"):
        try:
            __import__(module)
        except ImportError:
            out.append(module)
    return out


def _random_configurations(measures: Measures, count: int, seed: int) -> list[np.ndarray]:
    """Configurations inside the joint ranges (revolute joints without one: [-pi, pi])."""
    rng = np.random.default_rng(seed)
    model = measures.model
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -math.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, math.pi)
    return [rng.uniform(lo, hi) for _ in range(count)]


def model_checks(problem: Problem, seed: int = 0) -> dict:
    """Each peer's mass matrix against Pinocchio's at 3 random configurations, and its EE pose
    at the docked start against the dock pose (max abs differences)."""
    import mujoco
    import pinocchio as pin

    measures = Measures(problem)
    qs = _random_configurations(measures, 3, seed)
    out = {"mujoco_mass_matrix": max(float(np.abs(mujoco_peer.mass_matrix(problem, q)
                                                  - measures.mass_matrix(q)).max()) for q in qs),
           "drake_mass_matrix": max(float(np.abs(drake_peer.mass_matrix(problem, q)
                                                 - measures.mass_matrix(q)).max()) for q in qs)}
    model, data, qi, _ = mujoco_peer.build(problem, 1e-3)
    data.qpos[qi] = problem.q0
    mujoco.mj_forward(model, data)
    dock = problem.dock.homogeneous
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "reconfsim_ee")
    dock_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "reconfsim_dock")
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
    dpose = np.eye(4)
    dpose[:3, :3] = data.site_xmat[dock_site].reshape(3, 3)
    dpose[:3, 3] = data.site_xpos[dock_site]
    out["mujoco_ee_at_start_vs_dock"] = float(np.abs(pose - dock).max())
    out["mujoco_dock_site_vs_dock"] = float(np.abs(dpose - dock).max())
    out["drake_ee_at_start_vs_dock"] = float(np.abs(drake_peer.ee_pose(problem, problem.q0)
                                                    - dock).max())
    out["pinocchio_ee_at_start_vs_dock"] = float(np.abs(pin.exp6(measures.phi(problem.q0))
                                                        .homogeneous - np.eye(4)).max())
    return out


def run_case(problem: Problem, peers=PEERS, progress=print) -> dict:
    """Every (peer, value) on one case: the figures and the wall per simulated second."""
    measures = Measures(problem)
    rows, reference, base = [], None, None
    if problem.tau is not None:
        Q, _, _ = reconfsim_peer.simulate(problem, *REFERENCE)
        reference = Q[:, problem.passive]
        Qi, _, _ = pinocchio_peer.simulate_rk4(problem, REFERENCE[1])
        independent = float(np.abs(Qi[:, problem.passive] - reference).max())
        progress(f"  driven reference: reconfsim {REFERENCE[0]} {REFERENCE[1]:g} s; Pinocchio's "
                 f"constraintDynamics under the same RK4 is {independent:.1e} from it")
    for peer, setting, values, simulate in peers:
        for value in values:
            try:
                Q, V, wall = simulate(problem, value)
            except Exception as exc:  # a peer that fails at a setting is a row saying so
                rows.append({"peer": peer, "setting": setting, "value": value,
                             "error": " ".join(f"{type(exc).__name__}: {exc}".split())[:160]})
                progress(f"  {problem.name:<6} {peer:<28} {setting} {value:g}: failed ({exc})")
                continue
            row = {"peer": peer, "setting": setting, "value": value,
                   "wall_per_simulated_s": wall / problem.duration, **measures.of(Q, V)}
            finite = bool(np.isfinite(Q).all() and np.isfinite(V).all())
            row["finite"] = finite
            if reference is not None:
                row["max_psi_error"] = (float(np.abs(Q[:, problem.passive] - reference).max())
                                        if finite else math.nan)
            rows.append(row)
            if peer == "reconfsim Radau" and value == RADAU_RTOLS[0]:  # the first row: the base
                base = row["wall_per_simulated_s"]
            if base is None:
                raise RuntimeError("the cost base, reconfsim's Radau at rtol 1e-5, must run first "
                                   "and succeed")
            row["cost_ratio"] = row["wall_per_simulated_s"] / base
            progress(_line(problem.name, row))
    out = {"rows": rows, "reconfsim_radau_wall_per_simulated_s": base}
    if reference is not None:
        out["reference"] = f"reconfsim {REFERENCE[0]} step {REFERENCE[1]:g} s"
        out["reference_vs_pinocchio"] = independent
    return out


def _is_reference(case: str, r: dict) -> bool:
    return (case == "driven" and r["peer"] == "reconfsim RK4" and r["value"] == REFERENCE[1])


def _line(case: str, r: dict) -> str:
    acc = (f"max|psi-ref| {r['max_psi_error']:.1e}" if "max_psi_error" in r
           else f"std K/K0 {r['std_K_over_K0']:.1e}")
    return (f"  {case:<6} {r['peer']:<28} {r['setting']} {r['value']:<7g} {acc}  "
            f"max|Phi| {r['max_phi_position_m']:.1e} m {r['max_phi_orientation_rad']:.1e} rad  "
            f"{r['wall_per_simulated_s'] * 1e3:8.2f} ms/s = {r['cost_ratio']:6.2f} x reconfsim "
            "Radau 1e-5")


def bench_peers(duration: float = 10.0, progress=print) -> dict:
    """Both cases, every peer; the model checks first. Returns what ``--json`` writes: the
    model checks, per case its rows (peer, setting, value, the figures, wall per simulated
    second and cost_ratio), the machine, the versions and ``not_dominated``."""
    problems = build_problems(duration)
    checks = model_checks(problems["free"])
    progress("model checks (max abs difference): " + ", ".join(f"{k} {v:.1e}"
                                                              for k, v in checks.items()))
    from ..output.report import machine, package_versions

    result = {"duration_s": duration, "model_checks": checks,
              "versions": package_versions(extra=("mujoco", "drake")), "machine": machine()}
    for name, problem in problems.items():
        result[name] = run_case(problem, progress=progress)
    result["not_dominated"] = pareto_notes(result)
    return result


def pareto_notes(result: dict) -> list[str]:
    """For each case: the peers' points that no reconfsim point beats, i.e. where some peer is
    at least as accurate at a lower or equal cost (the README says where reconfsim is not
    ahead)."""
    notes = []
    for case, key in (("free", "std_K_over_K0"), ("driven", "max_psi_error")):
        rows = [r for r in result[case]["rows"] if "cost_ratio" in r and math.isfinite(r[key])
                and not _is_reference(case, r)]
        ours = [r for r in rows if r["peer"].startswith("reconfsim")]
        for r in rows:
            if r["peer"].startswith("reconfsim"):
                continue
            if not any(o["cost_ratio"] <= r["cost_ratio"] and o[key] <= r[key] for o in ours):
                notes.append(f"{case}: {r['peer']} at {r['setting']} {r['value']:g} "
                             f"({key} {r[key]:.1e} at cost {r['cost_ratio']:.2g}) is not "
                             "dominated by a reconfsim point")
    return notes


def main(json_path=None, figure=None) -> int:
    """The CLI: print the table (and write the JSON and the figure)."""
    missing = missing_peers()
    if missing:
        print(f"error: bench --peers needs {' and '.join(missing)}: pip install -e \".[peers]\"",
              file=sys.stderr)
        return 2
    result = bench_peers()
    print(f"points of a peer no reconfsim point beats: {len(result['not_dominated'])}")
    for line in result["not_dominated"]:
        print("  " + line)
    if json_path is not None:
        from ..output.store import write_json

        write_json(json_path, result)
    if figure is not None:
        from .figure import accuracy_against_cost

        accuracy_against_cost(result, figure)
    return 0
