"""The items ``python -m reconfsim docs`` computes: each runs the code behind one of README's
figures or tables and returns its numbers (``make(write, docs)``, writing its files when
``write``), with the function that renders README's part from them (:data:`ITEMS`)."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Callable

def short_exponents(text: str) -> str:
    """1e-05 -> 1e-5, 4.5e-06 -> 4.5e-6 (as README writes them)."""
    text = re.sub(r"(\d)e[+-]?00\b", r"\1", text)  # 1.1e+00 -> 1.1
    return re.sub(r"(\d)e([+-]?)0(\d)\b", lambda m: m.group(1) + "e" + m.group(2).replace("+", "")
                  + m.group(3), text)


CHROMIUM = "/usr/bin/chromium"


def _energy(write: bool, docs: Path) -> dict:
    from .. import api

    out = {}
    for name in ("energy", "energy-high"):
        s = api.run(name).summary
        out[name] = {k: s[k] for k in ("duration_s", "samples", "dt_s", "K0_J", "std_K_J",
                                       "std_K_over_K0", "max_abs_K_minus_K0_J", "max_phi")}
    return out


def _render_energy(n: dict) -> str:
    e, h = n["energy"], n["energy-high"]
    return "\n".join([
        "`python -m reconfsim run --scenario energy` (G = 0, τ = 0, q̇(0) ∈ null(A) scaled to",
        f"K0 = {e['K0_J']:.2g} J, {e['dt_s'] * 1e3:g} ms steps, {e['duration_s']:g} s, "
        f"{e['samples']} samples):",
        "",
        "| | paper (MATLAB) | reconfsim (RK4 + projection) |",
        "| --- | --- | --- |",
        f"| std K | 2.4e-5 J (7.5e-4 K0) | {e['std_K_J']:.1e} J ({e['std_K_over_K0']:.1e} K0) |",
        f"| max \\|K − K0\\| | – | {e['max_abs_K_minus_K0_J']:.1e} J |",
        f"| max \\|Φ\\| | – | {e['max_phi']:.1e} |",
        f"| K0 = {h['K0_J']:.2g} J variant (`energy-high`, {h['duration_s']:g} s) | – | std K = "
        f"{h['std_K_J']:.1e} J ({h['std_K_over_K0']:.1e} K0), max \\|Φ\\| {h['max_phi']:.1e} |"])


GAINS_FILES = {"settling_time_s": "gains_settling_time.png",
               "peak_torque_Nm": "gains_peak_torque.png"}


def _gains(write: bool, docs: Path) -> dict:
    from ..studies import figures as sweep_figures
    from ..studies import study as studies
    from ..studies import sweep

    study = studies.load("gains")
    points = sweep.resolve_points(study)
    results = {p.key: sweep.run_point(p.scenario) for p in points}
    cols = sweep.table_columns(study, points, results)
    out = {"keys": list(study.grid), "values": [list(v) for v in study.grid.values()]}
    for metric in ("settling_time_s", "peak_torque_Nm"):
        grid, text = sweep_figures.heatmap_cells(study, cols, metric)
        out[metric] = [[None if not math.isfinite(v) else float(v) for v in row] for row in grid]
        out[metric + "_cells"] = text
        if write:
            sweep_figures.heatmap(study, cols, metric, docs / GAINS_FILES[metric])
    status = cols["status"]
    out["ok"], out["stopped"] = status.count("ok"), len(status) - status.count("ok")
    out["stops"] = sorted({sweep_figures.stop_label(s, m).replace("\n", " ")
                           for s, m in zip(status, cols["message"]) if s != "ok"})
    paper = [i for i, (kp, kd) in enumerate(zip(cols["control.kp"], cols["control.kd"]))
             if (kp, kd) == (5.0, 30.0)][0]
    out["paper"] = {"settling_time_s": cols["settling_time_s"][paper],
                    "peak_torque_Nm": cols["peak_torque_Nm"][paper]}
    unit = [p for kp, p in zip(cols["control.kp"], cols["peak_torque_Nm"]) if kp == 1.0]
    out["peak_per_unit_kp_Nm"] = unit[0]
    out["saturated_kp"] = sorted({kp for kp, p in zip(cols["control.kp"], cols["peak_torque_Nm"])
                                  if p is not None and p >= 50.0 - 1e-9})
    return out


def _render_gains(n: dict) -> str:
    p = n["paper"]
    kps = " and ".join(f"{k:g}" for k in n["saturated_kp"])
    return "\n".join([
        f"The peak torque is at t = 0, where the whole step is error: "
        f"{n['peak_per_unit_kp_Nm']:.2f} N m per unit of Kp",
        f"({p['peak_torque_Nm']:.1f} N m at the paper's gains, as in `docs/PHYSICS.md` §5), until "
        f"the motors' 50 N m limit: every Kp = {kps} cell peaks there.",
        f"Of the {n['ok'] + n['stopped']} points, {n['ok']} run to the end and {n['stopped']} stop "
        f"early ({', '.join(n['stops'])}: the overshoot of a large Kp over a small Kd drives a "
        "length into its end stop, where the run ends, as it should); their cells name the "
        "reason (hatched where the figure has no value; a stopped run's peak torque is its peak "
        "until the stop).",
        "The settling time (1 % band) is about ln 100 ≈ 4.6 time constants of the slow pole "
        f"Kp/Kd, ≈ 4.6 Kd/Kp ({p['settling_time_s']:.1f} s at the paper's gains, where "
        f"ln 100 Kd/Kp = {math.log(100) * 30 / 5:.1f} s), until Kd is too small "
        "to damp (the end stops above) or the run too short for a large Kd over a small Kp "
        "(plain grey, \"not settled\": not within 80 s)."])


ANDREWS_TOLERANCES = ((1e-5, 1e-7), (1e-9, 1e-11), (1e-12, 1e-12))  # (rtol, atol): defaults first


def _andrews(write: bool, docs: Path) -> dict:
    """The Andrews mechanism against the Test Set at three Radau tolerances."""
    from .. import api

    rows = []
    for rtol, atol in ANDREWS_TOLERANCES:
        s = api.run("andrews", [f"sim.rtol={rtol!r}", f"sim.atol={atol!r}"], plots=False).summary
        t = s["testset"]
        rows.append({"rtol": rtol, "atol": atol, "digits": t["digits"],
                     "energy_balance_rel": s["energy_balance_rel"],
                     "qdd0_rel_error": t["qdd0_rel_error"],
                     "lambda0_rel_error": t["lambda0_rel_error"], "steps": s["steps"],
                     "evaluations": s["rhs_evaluations"], "wall_s": s["wall_s"]})
    return {"rows": rows}


def _render_andrews(n: dict) -> str:
    lines = ["| Radau rtol, atol | digits at 0.03 s | energy balance | q̈(0), λ(0) vs reference "
             "| steps | evaluations | wall [s] |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for i, r in enumerate(n["rows"]):
        label = f"{r['rtol']:g}, {r['atol']:g}" + (" (the defaults)" if i == 0 else "")
        lines.append(f"| {label} | {r['digits']:.2f} | {r['energy_balance_rel']:.1e} | "
                     f"{r['qdd0_rel_error']:.1e}, {r['lambda0_rel_error']:.1e} | {r['steps']} | "
                     f"{r['evaluations']} | {r['wall_s']:.2g} |")
    tight = n["rows"][1:]
    lines += ["", f"Beyond {tight[0]['rtol']:g} the digits stay at "
              + " and ".join(sorted({f"{r['digits']:.2f}" for r in tight})) + "."]
    return "\n".join(lines)


def _a02(write: bool, docs: Path) -> dict:
    """The IFToMM benchmark A02 (N = 40) against its exact straight-branch solution."""
    from .. import api

    s = api.run("a02", plots=False).summary
    b = s["branch"]
    return {"max_error_m": b["max_error_m"], "final_error_m": b["final_error_m"],
            "steps": s["steps"], "evaluations": s["rhs_evaluations"],
            "max_residual": s["max_residual"], "rank_min": s["rank_min"],
            "rank_max": s["rank_max"], "nv": s["nv"], "closure_rows": s["closure_rows"],
            "wall_s": s["wall_s"]}


def _render_a02(n: dict) -> str:
    rank = (f"rank {n['rank_min']} at every sample" if n["rank_min"] == n["rank_max"]
            else f"rank {n['rank_min']}–{n['rank_max']}")
    return "\n".join([
        "Measured, `python -m reconfsim run --scenario a02` (Dormand–Prince, rtol 1e-9, atol "
        f"1e-11): B0 within **{n['max_error_m']:.1e} m** of the exact solution "
        f"({n['final_error_m']:.1e} m at 20 s),",
        f"{n['steps']} steps, {n['evaluations']} evaluations, **{n['wall_s']:.2g} s** wall time "
        f"({n['wall_s'] / n['evaluations'] * 1e3:.1f} ms per evaluation, projections included; "
        "most of it the closures' rows stacked in Python),",
        f"max |g| {n['max_residual']:.1e}, {rank}."])


FOUR_BAR_NS = (1, 2)


def _four_bar(write: bool, docs: Path) -> dict:
    """The N-four-bar over ten turns from A02's start (the runs tests/test_singular_passage.py
    asserts on)."""
    from ..mechanism.four_bar import ten_turns

    rows = []
    for n in FOUR_BAR_NS:
        r = ten_turns(n)
        rows.append({"N": n, "passages": len(r.passages), "crank_error_rad": r.crank_error_rad,
                     "spread_rad": max(r.spread_rad, r.tilt_rad), "rate_near": r.rate_near,
                     "rate_away": r.rate_away, "steps": r.trajectory.steps,
                     "evaluations": r.trajectory.evaluations, "wall_s": r.wall_s})
    return {"rows": rows}


def _render_four_bar(n: dict) -> str:
    lines = ["| N | passages | crank vs exact [rad] | cranks' spread, couplers' tilt [rad] | "
             "evaluations / simulated s near passages (±0.05 s) vs away | steps | wall [s] |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in n["rows"]:
        lines.append(f"| {r['N']} | {r['passages']} | {r['crank_error_rad']:.1e} | "
                     f"{r['spread_rad']:.0e} | {r['rate_near']:.0f} vs {r['rate_away']:.0f} | "
                     f"{r['steps']} | {r['wall_s']:.2g} |")
    return "\n".join(lines)


def _mission(write: bool, docs: Path) -> dict:
    """The built-in mission's figures: its events, closure, estimate, last move and
    surroundings."""
    from .. import api

    run = api.run("mission", plots=False)
    s, a = run.summary, run.arrays
    events = {e["kind"]: e for e in s["events"]}
    dock, lock = events["dock"], events["lock"]
    # the lock's impulse on the port (6 components) and on each lock (a joint of psi)
    lock_impulse, largest = max((abs(v), "port" if group == "port" else name)
                                for group, comp in lock["impulse"].items()
                                for name, v in comp.items())
    phases = {p["name"]: p for p in s["phases"]}
    wait = phases["lock"]["t_end_s"] - phases["lock"]["t_start_s"]
    per_phase = {}
    for i, name in enumerate(a["phase_names"]):
        rows = a["phase"] == i
        if rows.any() and str(a["phase_kinds"][i]) in ("move", "reconfigure", "lock"):
            per_phase[str(name)] = float(a["clearance_satellite"][rows].min())
    sat = s["saturation"]
    return {"duration_s": s["duration_s"], "samples": s["samples"],
            "dock_impulse": max(abs(v) for c in dock["impulse"].values() for v in c.values()),
            "dock_energy_lost_J": dock["energy_lost_J"],
            "dock_misalignment_m": dock["misalignment"]["position_m"],
            "lock_wait_s": wait, "lock_impulse": lock_impulse, "lock_impulse_on": largest,
            "lock_energy_lost_J": lock["energy_lost_J"],
            "max_phi_docked": s["max_phi_docked"],
            "max_psi_change_locked": s["max_psi_change_locked"],
            "psi_hat_error_at_lock": max(abs(v) for v in lock["psi_hat_error"].values()),
            "final_ee_error_m": s["final_ee_error_m"],
            "reach_from_shoulder_m": s["moves"][-1]["goal_distance_from_shoulder_m"],
            "clearance_by_phase_m": per_phase,
            "clearance_satellite_m": s["clearance"]["satellite"]["min_m"],
            "clearance_self_m": s["clearance"]["self"]["min_m"],
            "contacts": len(s["clearance"]["contacts"]),
            "saturated_samples": sat["samples"],
            "wall_s": s["wall_s"]}


def _render_mission(n: dict) -> str:
    phases = ", ".join(n["clearance_by_phase_m"])
    values = ", ".join(f"{v:.2f}" for v in n["clearance_by_phase_m"].values())
    return "\n".join([
        f"Measured on the built-in `mission` ({n['duration_s']:.1f} s simulated, "
        f"{n['samples']} samples):",
        "",
        "| | |",
        "| --- | --- |",
        f"| capture: impulse on the port, energy lost, misalignment | {n['dock_impulse']:.1e} N s, "
        f"{n['dock_energy_lost_J']:.1e} J, {n['dock_misalignment_m']:.1e} m (the approach ends "
        "at rest) |",
        f"| lock after {n['lock_wait_s']:.1f} s of waiting (\\|ψ̂ − ψ_d\\| ≤ 1e-3 for 1 s) | "
        f"largest impulse {n['lock_impulse']:.1e} N s (" + (
            "on the port" if n["lock_impulse_on"] == "port" else f"{n['lock_impulse_on']}'s lock")
        + f"), "
        f"{n['lock_energy_lost_J']:.1e} J lost |",
        f"| max \\|Φ\\| while docked; ψ change while locked | {n['max_phi_docked']:.1e}; "
        + ("0 (exactly)" if n["max_psi_change_locked"] == 0 else
           f"{n['max_psi_change_locked']:.1e}") + " |",
        f"| ψ̂ − ψ at the lock (the estimator's accuracy) | ≤ {n['psi_hat_error_at_lock']:.1e} "
        "m, rad |",
        f"| final EE error of the last move (goal {n['reach_from_shoulder_m']:.2f} m from the "
        f"shoulder) | {n['final_ee_error_m']:.1e} m |",
        "| clearance to the satellite (coal, every sample, recomputed from the saved q in "
        "`tests/test_phases.py`, which asserts ≥ 5 cm, σ_min(A_θ) ≥ 0.2, σ_min(A_ψ) ≥ 0.3 docked "
        f"and every joint in range): {phases} | {values} m (minimum "
        f"{n['clearance_satellite_m']:.3f} m) |",
        "| self clearance; contacts; motor saturation (`tests/test_mission_surroundings.py`) | "
        f"{n['clearance_self_m'] * 100:.1f} cm (the elbow's two outer tubes at the stowed start, "
        "see [Clearance](#clearance)); "
        + ("none" if n["contacts"] == 0 else f"{n['contacts']}") + "; "
        + ("never" if n["saturated_samples"] == 0 else f"{n['saturated_samples']} samples")
        + " |",
        f"| simulation wall time of the phases (this run of `python -m reconfsim docs`; `bench` "
        f"measures it too) | {n['wall_s']:.2f} s |"])


def _contacts(write: bool, docs: Path) -> dict:
    """The unfold's clearance lines as its summary prints them, and where ``on_collision =
    "stop"`` ends it."""
    from .. import api

    run = api.run("unfold")
    lines = [line for line in run.format().splitlines()
             if line.lstrip().startswith(("clearance", "CONTACT"))]
    c = run.summary["clearance"]
    stopped = api.run("unfold", ['on_collision="stop"'])
    # The lines are rendered, not compared: they print the instants of the deepest points and of
    # the self-clearance minimum, where the distance is flat and its extremum moves by samples
    # with the CPU's round-off (17.24 or 17.26 s). The figures beside them are compared.
    return {"lines": lines, "satellite_min_m": c["satellite"]["min_m"],
            "self_min_m": c["self"]["min_m"],
            "contacts": [{k: v for k, v in contact.items() if k != "deepest_at_s"}
                         for contact in c["contacts"]],
            "stop_s": float(stopped.arrays["t"][-1]),
            "stop_message": stopped.summary["message"].split(";")[0]}


def _render_contacts(n: dict) -> str:
    return "\n".join(["```", *n["lines"], "```", "",
                      f"and `--set on_collision='\"stop\"'` ends it with exit 3 at "
                      f"{n['stop_s']:g} s, the first sample in contact, which is the last one "
                      f"kept (`{n['stop_message']}`)."])


def _flown(write: bool, docs: Path) -> dict:
    """The digital controller's stable rates (the sampled loop, reconfsim.arm.sampled_loop) at
    the stowed start and unfolded, an 80 Hz run that crosses the bound, and the Coulomb
    friction's static balance (the runs tests/test_as_flown.py checks)."""
    from .. import api, scenarios
    from ..arm.sampled_loop import SampledLoop
    from ..chain.stepping import simulate
    from ..docked.experiment import prepare

    exp = prepare(scenarios.load("unfold", ["sim.duration=40"]))
    traj = simulate(exp.system, exp.x0, 40.0, exp.settings)
    where = {}
    for name, x in (("stowed", exp.x0), ("unfolded", traj.x[-1])):
        loop = SampledLoop(exp.system, x)
        where[name] = {"fast_pole_1_s": float(loop.continuous_poles().real.min()),
                       "zoh_hz": loop.stable_above(), "delay_hz": loop.stable_above(delay=True),
                       "difference_hz": loop.stable_above(rate="difference")}
    crossing = api.run("unfold", ["control.rate=80"]).summary["control_rate_limit"]
    # the first slide and the first twist the arm has (the canonical one's L1 and alpha1)
    unit = exp.arm.description.unit
    slide = next(n for n in exp.arm.passive_names if unit(n) == "m")
    twist = next(n for n in exp.arm.passive_names if unit(n) == "rad")
    forces = {slide: 0.5, twist: 0.3}  # [N], [N m]
    kp = exp.system.law.kp[list(exp.arm.passive_names).index(slide)]
    run = api.run("unfold", ["sim.duration=60", "friction.velocity_scale=1e-5"]
                  + [f"friction.coulomb.{n}={f}" for n, f in forces.items()])
    error = run.summary["final_error"]
    return {**where, "crossing": crossing,
            "coulomb": [{"name": n, "force": f, "error": error[n], "balance": -f / kp}
                        for n, f in forces.items()]}


def _render_flown(n: dict) -> str:
    s, u, x = n["stowed"], n["unfolded"], n["crossing"]
    (a, b) = n["coulomb"]
    return "\n".join([
        "| the unfold's loop | fastest pole | stable above: ZOH | ZOH + 1 period delay | rate "
        "by difference |",
        "| --- | --- | --- | --- | --- |",
        *[f"| {name} | {w['fast_pole_1_s']:.1f} 1/s | {w['zoh_hz']:.1f} Hz | "
          f"{w['delay_hz']:.1f} Hz | {w['difference_hz']:.1f} Hz |"
          for name, w in (("stowed start", s), ("unfolded (40 s)", u))],
        "",
        f"`--set control.rate=80` starts stable and stops (exit 3) at t = {x['t_s']:g} s, where "
        f"the unfolding loop needs {x['stable_above_hz']:.1f} Hz (spectral radius "
        f"{x['spectral_radius']:.4f}). Coulomb friction of {a['force']:g} N on {a['name']} and "
        f"{b['force']:g} N m on {b['name']} (v_s = 1e-5) leaves {a['name']} {a['error']:.4f} m "
        f"and {b['name']} {b['error']:.4f} rad from their targets after 60 s, against the static "
        f"balance -F_c / K_p = {a['balance']:g} m and {b['balance']:g} rad."])


def _fastest(write: bool, docs: Path) -> dict:
    """``plan --time-optimal`` of unfold-safe: its own path and the fastest of the paths that
    keep the margins, each written and run (the runs tests/test_time_optimal.py checks); the
    figure of the fastest (docs/time_optimal.png)."""
    import tempfile

    import numpy as np

    from .. import api
    from ..planning.report import plan_scenario, planned_scenario_toml
    from ..planning.time_optimal import time_optimal_plan

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label in ("own", "fastest"):
            path = Path(tmp) / f"{label}.toml"
            figure = docs / "time_optimal.png" if write and label == "fastest" else None
            planned = plan_scenario("unfold-safe", time_optimal=True, write=path,
                                    figure=figure)
            timed = planned.timed
            if label == "own":
                timed = time_optimal_plan(planned, search=False)
                path.write_text(planned_scenario_toml(planned.scenario, timed.dock,
                                                      tuple(planned.scenario.unlocked_names),
                                                      label, timed))
            s = api.run(str(path), out=Path(tmp) / f"run-{label}").summary
            out[label] = {
                "waypoints": np.round(timed.waypoints, 3).tolist(),
                "optimal_s": timed.optimal.duration, "bound_s": timed.optimal.lower_bound,
                "written_s": timed.written.duration, "tried": len(timed.tried),
                "reached_s": s["path"]["reached_at_rest_s"],
                "tracking": s["path"]["max_abs_tracking_error"],
                "final": s["max_abs_final_error"], "peak_torque": s["peak_torque_Nm"],
                "satellite_m": s["clearance"]["satellite"]["min_m"],
                "sigma_theta": s["min_sigma_A_theta"], "sigma_psi": s["min_sigma_A_psi"]}
    return out


def _render_fastest(n: dict) -> str:
    from ..planning.time_optimal import PD_UNFOLD_SETTLING_S

    rows = []
    for label, what in (("own", "unfold-safe's own path (twist, then lengths)"),
                        ("fastest", "the fastest found (all at once)")):
        r = n[label]
        path = " → ".join("[" + ", ".join(f"{v:g}" for v in w) + "]" for w in r["waypoints"])
        rows.append(f"| {what}: {path} | {r['optimal_s']:.3f} s | {r['bound_s']:.3f} s "
                    f"({r['optimal_s'] / r['bound_s']:.2f}) | {133 / r['optimal_s']:.0f}× / "
                    f"{PD_UNFOLD_SETTLING_S / r['optimal_s']:.1f}× | {r['written_s']:.3f} s | "
                    f"{r['reached_s']:.3f} s ({r['reached_s'] / r['optimal_s']:.3f}) | "
                    f"{r['tracking'] * 1e3:.2f} mm | {r['peak_torque']:.2f} N m | "
                    f"{r['satellite_m'] * 100:.1f} cm | {r['sigma_theta']:.3f} / "
                    f"{r['sigma_psi']:.3f} |")
    return "\n".join([
        "| path | optimal time | lower bound (optimum / bound) | speed-up over unfold-safe "
        "(133 s) / the PD unfold (27.1 s) | written (95 % effort) | run: at the target at rest "
        "from (/ optimum) | largest tracking error | peak torque | satellite clearance | "
        "σ_min(A_θ) / σ_min(A_ψ) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |", *rows])


def _replay(write: bool, docs: Path) -> dict:
    """The unfold's last sample, shown by the browser replay: the picture's numbers are its
    configuration (the pixels are the browser's)."""
    import tempfile

    from .. import api

    with tempfile.TemporaryDirectory() as tmp:
        run = api.run("unfold", out=Path(tmp) / "unfold", plots=False)
        q = run.arrays["q"][-1]
        out = {"t_s": float(run.arrays["t"][-1]), "q_end": [float(v) for v in q]}
        out["picture"] = "written" if write else "not checked"
        if write:
            out["picture"] = _screenshot(Path(tmp) / "unfold", docs / "replay.png")
    return out


def _screenshot(run_dir: Path, png: Path) -> str:
    """docs/replay.png from the run's HTML replay at its last frame, or why not."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return "left as it is: playwright is not installed (pip install -e \".[test]\")"
    if not Path(CHROMIUM).is_file():
        return f"left as it is: no {CHROMIUM} (apt-get install -y chromium)"
    import tempfile

    from ..output.replay.viewer import write_replay_html

    html = run_dir / "replay.html"
    write_replay_html(run_dir, html)
    args = ["--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader"]
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=args,
                                                   headless=True,
                                                   viewport={"width": 1200, "height": 800})
        page = ctx.new_page()
        page.goto(html.as_uri())
        page.wait_for_function("window.viewer && viewer.animator.actions.length > 0",
                               timeout=60_000)
        page.evaluate("viewer.animator.pause(); viewer.animator.seek(1e9); viewer.set_dirty()")
        page.wait_for_timeout(500)
        shot = page.locator("#meshcat-pane canvas").screenshot()
        ctx.close()
    tmp = png.with_suffix(".png.tmp")
    tmp.write_bytes(shot)
    tmp.replace(png)
    return "written"


ITEMS: dict[str, tuple[Callable[[bool, Path], dict], Callable[[dict], str] | None]] = {
    "energy": (_energy, _render_energy),
    "gains": (_gains, _render_gains),
    "contacts": (_contacts, _render_contacts),
    "andrews": (_andrews, _render_andrews),
    "a02": (_a02, _render_a02),
    "four_bar": (_four_bar, _render_four_bar),
    "mission": (_mission, _render_mission),
    "flown": (_flown, _render_flown),
    "fastest": (_fastest, _render_fastest),
    "replay": (_replay, None),
}


