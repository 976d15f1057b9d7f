"""``python -m reconfsim plan``'s input and output: margins and the dock region from the command
line (one-line errors), the printed report, and the written scenario
(:mod:`reconfsim.planning.planner`
does the planning). SI units; psi in the arm's order (canonical: L1, alpha1, L2, alpha2).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..core.errors import ReconfsimError
from ..scenarios.arm import Scenario
from .planner import (DOCK_CANDIDATES, QUANTITIES, SETTLE_S, SPEED_LIMIT, DockPlan, Margins,
                      PathReport, PlanResult, Region, plan)

# A written timed path runs with classical RK4 at this step (and sampling period) [s], the same
# on every path: its feedforward steps at every knot (~2 ms apart: the interval's s.. changes
# there), which Radau's error control steps over unevenly (tracking to 0.05 mm on unfold-safe's
# own path, 1.6 mm on its fastest); RK4 at 0.5 ms tracks them to 0.65 and 0.24 mm, second order
# in its step (0.06 mm at 0.25 ms), at 1.7 times real time.
TIMED_DT = 0.0005
TIMED_SETTLE_S = 2.0   # simulated time after a written timed path's end [s]


def planned_scenario_toml(sc: Scenario, dp: DockPlan, names, name: str | None = None,
                          timed=None) -> str:
    """A runnable scenario: the chosen dock's start, the path's waypoints, a speed limit;
    ``name`` (default ``<scenario>-planned``) names its result folder: ``plan --write`` gives the
    file's stem, so that ``run --scenario FILE.toml`` writes to ``runs/<stem>``.

    ``timed``: a :class:`reconfsim.planning.time_optimal.TimedPlan`: the path as its written
    timing instead (``[timed_path]``: the setpoint and the feedforward), sampled every
    ``TIMED_DT`` and run ``TIMED_SETTLE_S`` past its end."""
    from ..arm.setpoint import QuinticPath

    psi0 = {n: sc.psi0[n] for n in names}
    wps = dp.best.waypoints if timed is None else timed.waypoints
    limits = np.array([SPEED_LIMIT[sc.arm.unit(n)] for n in names])
    if timed is None:  # the quintic path at the speed limit, then SETTLE_S to settle
        path = QuinticPath.through(np.vstack([[psi0[n] for n in names], wps]), limits)
        dt, integrator, duration = sc.dt, sc.integrator, math.ceil(path.duration + SETTLE_S)
    else:
        dt, integrator = TIMED_DT, "rk4"
        duration = round(math.ceil((timed.written.duration + TIMED_SETTLE_S) / dt) * dt, 9)

    def table(values):
        return "{ " + ", ".join(f"{n} = {float(v)!r}" for n, v in zip(names, values)) + " }"

    p = dp.dock.translation
    lines = [
        f"name = {json.dumps(name or sc.name + '-planned')}",
        f'description = "planned by reconfsim plan from {sc.name}: dock EE at '
        f'({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, stowed links; path of {len(wps)} segment(s)'
        + ("" if timed is None else f", timed at {100 * (1 - timed.headroom):g} % of the "
           f"motors' efforts ({timed.written.duration:.3f} s; optimal "
           f"{timed.optimal.duration:.3f} s)") + '"',
        f"unlock = {list(sc.unlock)!r}".replace("'", '"'),
        "",
        *_arm_table(sc),
        "[initial]                          # the stowed arm docked at the planned dock",
        f"theta = [{', '.join(repr(float(x)) for x in dp.theta0)}]  # [rad]",
        f"psi = {table([sc.psi0[n] for n in names])}",
        "",
        "[target]",
        f"psi = {table(wps[-1])}",
    ]
    if timed is None and len(wps) > 1:
        lines.append("waypoints = [" + ", ".join(table(w) for w in wps[:-1]) + "]")
    if timed is None:
        lines.append(f"speed_limit = {table(limits)}  # [m/s, rad/s]")
        what = f"the path ({path.duration:.1f} s) and {SETTLE_S:g} s to settle"
    else:
        what = f"the timed path ({timed.written.duration:.3f} s) and {TIMED_SETTLE_S:g} s at rest"
    lines += ["", "[control]", f"kp = {sc.kp[names[0]]!r}", f"kd = {sc.kd[names[0]]!r}", "",
              "[sim]", f"duration = {float(duration)!r}  # {what}",
              f'integrator = "{integrator}"', f"dt = {dt!r}",
              *([f"gravity = {[float(g) for g in sc.gravity]!r}  # [m/s^2]"]
                if any(sc.gravity) else []), "",
              "[dock]", "directions = [" + ", ".join(f'"{d}"' for d in sc.directions) + "]", ""]
    lines += ["[estimator]", f"gain = {sc.estimator_gain!r}", ""]
    for ob in sc.obstacles:  # the surroundings the path was planned in
        lines += ["[[obstacle]]", f"name = {json.dumps(ob.name)}", f'shape = "{ob.shape}"',
                  f"size = {list(map(float, ob.size))!r}",
                  f"position = {list(map(float, ob.position))!r}",
                  f"rpy = {list(map(float, ob.rpy))!r}", ""]
    for c in sc.closures:  # held where they start, as in the planned scenario's source
        lines += ["[[closure]]", f"name = {json.dumps(c['name'])}",
                  f"frame = {json.dumps(c['frame'])}", f'kind = "{c["kind"]}"',
                  "directions = [" + ", ".join(f'"{d}"' for d in c["directions"]) + "]"]
        lines += ([f"to = {json.dumps(c['to'])}"] if c["to"] is not None else []) + [""]
    if timed is not None:
        lines += timed_path_lines(timed.knots, names, sc.arm.active)
    return "\n".join(lines)


def timed_path_lines(knots: dict, names, motors) -> list[str]:
    """``[timed_path]`` of :meth:`reconfsim.planning.time_optimal.Timing.knots` as TOML lines."""
    row = lambda a: "[" + ", ".join(repr(float(x)) for x in a) + "]"  # noqa: E731
    lines = ["[timed_path]  # written by plan --time-optimal: the setpoint and its feedforward",
             f"t = {row(knots['times'])}  # [s]", ""]
    for key, column, labels in (("psi", "points", names), ("rate", "rates", names),
                                ("torque_start", "torque_start", motors),
                                ("torque_end", "torque_end", motors),
                                ("force_start", "force_start", names),
                                ("force_end", "force_end", names)):
        lines.append(f"[timed_path.{key}]")
        lines += [f"{n} = {row(knots[column][:, i])}" for i, n in enumerate(labels)] + [""]
    return lines


def _arm_table(sc: Scenario) -> list[str]:
    """The scenario's ``[arm]`` table as lines: its model file by absolute path, so that the
    written file runs from anywhere; the canonical arm's ``[model]`` arguments, if any."""
    arm = sc.arm
    if arm.canonical:
        if not sc.model_args:
            return []
        return (["[model]"] + [f"{k} = {float(v)!r}" for k, v in sc.model_args.items()]
                + [""])
    quoted = lambda names: "[" + ", ".join(json.dumps(n) for n in names) + "]"  # noqa: E731
    args = ", ".join(f"{k} = {float(v)!r}" for k, v in sc.model_args.items())
    return (["[arm]", f"file = {json.dumps(str(arm.model_path))}", f"args = {{ {args} }}",
             f"active = {quoted(arm.active)}", f"ee = {json.dumps(arm.ee)}", "",
             "[arm.locks]"]
            + [f"{g} = {quoted([j for _, j in pairs])}" for g, pairs in arm.locks.items()]
            + [""])


def format_report(r: PathReport, margins: Margins) -> str:
    parts = []
    for k in QUANTITIES:
        v = r.minima.get(k, math.nan)
        flag = "" if v >= r.margin(margins, k) else " (!)"
        if k == "self" and r.margin(margins, k) < margins.self:
            flag += f" (start {r.self_floor + 1e-5:.3f})"
        unit = " m" if k in ("satellite", "self") else (" rad" if k == "joint" else "")
        parts.append(f"{k} {v:.3f}{unit}{flag}")
    return ", ".join(parts)


def _path_text(r: PathReport, names) -> str:
    return " -> ".join("[" + ", ".join(f"{v:.3f}" for v in w) + "]" for w in r.waypoints)


def parse_margins(items: list[str]) -> Margins:
    """``["satellite=0.05", "joint=0.3", ...]`` -> Margins; one-line errors otherwise."""
    values = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or key not in QUANTITIES:
            raise ReconfsimError.at("--margin", item, "expected NAME=VALUE with NAME one of "
                                    + ", ".join(QUANTITIES))
        try:
            value = float(text)
        except ValueError:
            raise ReconfsimError.at("--margin", key, f"must be a number, got {text!r}") from None
        lo, hi = Margins.BOUNDS[key]
        if not (math.isfinite(value) and lo <= value <= hi):
            raise ReconfsimError.at("--margin", key, f"must be in [{lo:g}, {hi:g}], got {text}")
        values[key] = value
    return Margins(**values)


# The box the dock search may look in: the stowed arm reaches about 2.25 m from its shoulder.
REGION_LIMIT = 5.0  # [m] per coordinate of B
MAX_DOCKS = 2000    # dock positions a search may try (each costs an IK and a clearance check)


def parse_region(text: str | None, step: str | None) -> Region:
    """``"x=1.2:1.8,y=0.2:0.2,z=0.4:1.2"`` (any subset) and a step [m] -> Region."""
    region = Region()
    if text is not None:
        seen = set()
        for part in text.split(","):
            axis, sep, rng = part.partition("=")
            axis = axis.strip()
            lo_s, colon, hi_s = rng.partition(":")
            if axis not in ("x", "y", "z") or not sep or not colon:
                raise ReconfsimError.at("--dock-region", part.strip() or repr(part),
                                        "expected AXIS=LO:HI[,AXIS=LO:HI ...] with AXIS x, y "
                                        "or z [m], e.g. z=0.4:1.2")
            if axis in seen:
                raise ReconfsimError.at("--dock-region", axis, "given twice; allowed: each of "
                                        "x, y, z at most once")
            seen.add(axis)
            try:
                lo, hi = float(lo_s), float(hi_s)
            except ValueError:
                raise ReconfsimError.at("--dock-region", axis, f"bounds must be numbers, got "
                                        f"{rng!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi
                    and max(abs(lo), abs(hi)) <= REGION_LIMIT):
                raise ReconfsimError.at("--dock-region", axis, f"need finite LO <= HI within "
                                        f"+-{REGION_LIMIT:g} m, got {rng!r}")
            region = replace(region, **{axis: (lo, hi)})
    if step is not None:
        try:
            value = float(step)
        except ValueError:
            raise ReconfsimError.at("--dock-step", "step", f"must be a number, got {step!r}") \
                from None
        if not (math.isfinite(value) and 0.01 <= value <= 2.0):
            raise ReconfsimError.at("--dock-step", "step", f"must be in [0.01, 2] m, got {step}")
        region = replace(region, step=value)
    # counted before the grid is built (Region.points' np.arange per axis): a 1 cm step over
    # the whole box would be 1e9 points
    count = math.prod(math.ceil((hi + 1e-9 - lo) / region.step) if hi > lo else 1
                      for lo, hi in (region.x, region.y, region.z))
    if count > MAX_DOCKS:
        raise ReconfsimError.at("--dock-region", "step", f"{count} dock positions; allowed: "
                                f"at most {MAX_DOCKS} (a coarser --dock-step)")
    return region


@dataclass
class Planned:
    """What ``plan`` found for a scenario.

    Attributes:
        scenario: the scenario planned; margins, region: what it planned for.
        result: the planner's :class:`reconfsim.planning.planner.PlanResult` (the commanded
            path, the
            best from this dock, the docks searched).
        chosen: the dock and path that keep the margins (this dock's, else the best searched),
            or None; written: the scenario file written for it, or None.
        wall_s: the planning's wall time [s].
        timed: the time-optimal timing
            (:class:`reconfsim.planning.time_optimal.TimedPlan`), or None; figure: its
            figure's file, or None.
    """

    scenario: Scenario
    margins: Margins
    region: Region
    result: PlanResult
    chosen: DockPlan | None
    written: Path | None
    wall_s: float
    timed: object = None
    figure: Path | None = None

    @property
    def feasible(self) -> bool:
        return self.chosen is not None


def plan_scenario(scenario, overrides: Sequence[str] = (), margins=None,
                  dock_region: str | None = None, dock_step: str | float | None = None,
                  search_docks: bool = True, write: Path | str | None = None,
                  time_optimal: bool = False, figure: Path | str | None = None,
                  max_speed: Mapping[str, float] | Sequence[str] | None = None) -> Planned:
    """Margins along a scenario's reconfiguration path, a path or a dock that keeps them, and,
    with ``write``, a runnable scenario for it (the library's ``reconfsim.plan``).

    Args:
        scenario: a built-in name or a ``.toml`` path; overrides: ``"table.key=value"``.
        margins: a :class:`reconfsim.planning.planner.Margins`, a mapping
            ``{"satellite": 0.05, ...}``
            or ``NAME=VALUE`` strings (as ``--margin``); default the planner's.
        dock_region, dock_step: the dock search's box ``"x=LO:HI,..."`` [m] and grid step [m].
        search_docks: search docks when none from this one keeps the margins.
        write: a ``.toml`` file to write the chosen scenario to (checked before planning).
        time_optimal: time the paths that keep the margins at the motors' limits
            (:func:`reconfsim.planning.time_optimal.time_optimal_plan`); ``write`` then writes
            the fastest, timed, with its feedforward.
        figure: a ``.png`` file for the timing's figure (with ``time_optimal``).
        max_speed: joints' speed limits for the timing below their URDF ``velocity``, by joint
            name (a motor or a passive joint) [rad/s, m/s]: a mapping or ``NAME=VALUE``
            strings (as ``--max-speed``).

    Raises:
        ReconfsimError: bad input, checked before any planning.
    """
    import time

    from .. import scenarios
    from ..output.paths import check_file

    start = time.perf_counter()
    if isinstance(margins, Margins):
        chosen_margins = margins
    else:
        items = ([f"{k}={v}" for k, v in margins.items()] if isinstance(margins, Mapping)
                 else list(margins or []))
        chosen_margins = parse_margins(items)
    region = parse_region(dock_region, None if dock_step is None else str(dock_step))
    write = Path(write) if write is not None else None
    if write is not None:  # checked before planning: a path that cannot be written is refused
        if write.suffix != ".toml":
            raise ReconfsimError.at(str(write), "--write", "must name a .toml file")
        check_file(write, "--write")
    figure = Path(figure) if figure is not None else None
    if figure is not None:
        if not time_optimal:
            raise ReconfsimError.at(str(figure), "--figure", "draws the time-optimal timing: "
                                    "needs --time-optimal")
        if figure.suffix != ".png":
            raise ReconfsimError.at(str(figure), "--figure", "must name a .png file")
        check_file(figure, "--figure")
    sc = scenarios.load(str(scenario), list(overrides))
    if sc.mode != "reconfigure":
        kind = {"free": "a free-motion scenario (mode = \"free\")", "mission": "a mission (a "
                "[[phase]] list)", "mechanism": "a mechanism scenario"}.get(sc.mode, sc.mode)
        raise ReconfsimError.at(sc.source, "mode", f"plan needs a reconfiguration scenario, "
                                f"got {kind}; allowed: mode = \"reconfigure\" (e.g. unfold)")
    if not sc.arm.canonical and dock_region is None:  # its own reach: about its dock
        region = None if dock_step is None else region.step
    if sc.closures and search_docks:  # they are held where the arm starts, at this dock
        raise ReconfsimError.at(sc.source, "closure", "the dock search moves the arm's start, "
                                "and the [[closure]] tables hold their frames where it starts: "
                                "plan this dock alone with --no-dock-search")
    speed = None
    if max_speed and not time_optimal:
        raise ReconfsimError.at(str(scenario), "--max-speed", "limits the time-optimal "
                                "timing: needs --time-optimal")
    if time_optimal:  # what cannot be timed is refused before planning
        from ..docked.experiment import prepare
        from .path_dynamics import check_timeable

        exp = prepare(sc)
        check_timeable(exp)
        speed = parse_max_speed(max_speed, exp.arm)
    res = plan(sc, chosen_margins, region, search_docks)
    chosen = None
    if res.feasible_here:
        chosen = res.here
    elif search_docks:
        good = [dp for dp, s in res.docks if s >= 0]
        chosen = good[0] if good else None
    timed = None
    if time_optimal and chosen is not None:
        from .time_optimal import time_optimal_plan

        timed = time_optimal_plan(Planned(sc, chosen_margins, res.region, res, chosen, None,
                                          0.0), speed_limit=speed)
        chosen = timed.dock
        if figure is not None:
            from .timing_figure import timing_figure

            timing_figure(timed, sc, figure)
    written = None
    if chosen is not None and write is not None:
        from ..output.store import write_bytes_atomic

        # the file's stem names the run's folder (a scenario name has at most 100 characters)
        text = planned_scenario_toml(sc, chosen, tuple(sc.unlocked_names), write.stem[:100],
                                     timed)
        try:
            write.parent.mkdir(parents=True, exist_ok=True)
            write_bytes_atomic(write, lambda fh: fh.write(text.encode()))
        except OSError as exc:  # the path changed while planning (checked before it)
            raise ReconfsimError.at(str(write), "--write", f"cannot write: "
                                    f"{exc.strerror or exc}") from None
        written = write
    return Planned(sc, chosen_margins, res.region, res, chosen, written,
                   time.perf_counter() - start, timed, figure if timed is not None else None)


def format_plan(planned: Planned) -> str:
    """The report ``python -m reconfsim plan`` prints."""
    sc, margins, region, res = planned.scenario, planned.margins, planned.region, planned.result
    names = tuple(n for n in sc.unlocked_names)
    lines = [f"reconfsim plan: {sc.name} ({sc.source}); margins: satellite >= "
             f"{margins.satellite:g} m, self >= {margins.self:g} m, sigma(A_theta) >= "
             f"{margins.sigma_theta:g}, sigma(A_psi) >= {margins.sigma_psi:g}, joints >= "
             f"{margins.joint:g} rad from limits"]
    given = res.here.tried[0]
    lines.append(f"  commanded path {_path_text(given, names)}: "
                 + ("keeps the margins" if given.complete and given.slack(margins) >= 0 else
                    f"breaks them ({given.stopped or 'at the target'})"))
    lines.append(f"    minima: {format_report(given, margins)}; assembly at the end: "
                 f"{given.assembly or 'not reached'}")
    if res.feasible_here:
        lines.append(f"  path from this dock: {_path_text(res.here.best, names)}")
        lines.append(f"    minima: {format_report(res.here.best, margins)}")
    else:
        lines.append(f"  no path from this dock: {res.reason}")
        if res.docks or res.reachable:
            good = [(dp, s) for dp, s in res.docks if s >= 0]
            box = ", ".join(f"{axis} ({lo:g}, {hi:g})" for axis, (lo, hi) in
                            zip("xyz", (region.x, region.y, region.z)))
            lines.append(f"  dock search: {len(region.points())} EE positions in {box} m; "
                         f"{res.reachable} reached "
                         f"by the stowed arm clear of the satellite and itself; {len(good)} "
                         f"with a path keeping the margins")
            for dp, s in (good or res.docks)[:DOCK_CANDIDATES]:
                p = dp.dock.translation
                lines.append(f"    dock EE at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m: path "
                             f"{_path_text(dp.best, names)}; slack {s:+.2f}")
                lines.append(f"      minima: {format_report(dp.best, margins)}")
    if planned.timed is not None:
        lines += format_timing(planned)
    if planned.written is not None:
        lines.append(f"  wrote {planned.written}: python -m reconfsim run --scenario "
                     f"{planned.written}")
    lines.append(f"  planned in {planned.wall_s:.1f} s")
    return "\n".join(lines)


def parse_max_speed(items, arm) -> "np.ndarray | None":
    """``{"th6": 2.0}`` or ``["th6=2.0", ...]`` -> every joint's speed limit (nv,) [rad/s, m/s]:
    the URDF ``velocity`` with these lowered (one-line errors otherwise); None if none given."""
    if not items:
        return None
    pairs = list(items.items()) if isinstance(items, Mapping) else []
    for item in ([] if isinstance(items, Mapping) else items):
        name, sep, text = str(item).partition("=")
        if not sep:
            raise ReconfsimError.at("--max-speed", str(item), "expected JOINT=VALUE [rad/s or "
                                    "m/s]: a joint's name and its speed limit")
        pairs.append((name.strip(), text))
    names = arm.joint_names
    speed = arm.model.velocityLimit.copy()
    for name, text in pairs:
        if name not in names:
            raise ReconfsimError.at("--max-speed", name, "unknown joint; allowed: "
                                    + ", ".join(names))
        try:
            value = float(text)
        except (TypeError, ValueError):
            raise ReconfsimError.at("--max-speed", name, f"must be a number, got "
                                    f"{text!r}") from None
        j = names.index(name)
        if not (math.isfinite(value) and 0.0 < value <= speed[j]):
            raise ReconfsimError.at("--max-speed", name, f"must be in (0, {speed[j]:g}] (its "
                                    f"URDF velocity), got {text}")
        speed[j] = value
    return speed


def plan_command(scenario: str, overrides: list[str], margin_items: list[str],
                 region_text: str | None, step_text: str | None, write: Path | None,
                 search_docks: bool = True, time_optimal: bool = False,
                 figure: Path | None = None, max_speed: list[str] | None = None) -> int:
    """Print the plan (and its time-optimal timing); write the chosen scenario to ``write``.
    Returns 0 when a path keeps the margins (from this dock or a proposed one), 1 when none
    does."""
    planned = plan_scenario(scenario, overrides, margin_items, region_text, step_text,
                            search_docks, write, time_optimal, figure, max_speed)
    print(format_plan(planned))
    return 0 if planned.feasible else 1


def _the_papers_unfold(sc: Scenario) -> bool:
    """The canonical arm's reconfiguration to the built-in unfold's target (twists to 2 pi):
    the one the unfold-safe and PD-unfold references time."""
    from .. import scenarios

    if not sc.arm.canonical:
        return False
    target = scenarios.load("unfold", []).target
    if set(target) != set(sc.target):
        return False
    return all(abs(math.remainder(sc.target[n] - v, 2 * math.pi)) < 1e-9
               if sc.arm.unit(n) == "rad" else abs(sc.target[n] - v) < 1e-9
               for n, v in target.items())


def format_timing(planned: Planned) -> list[str]:
    """The time-optimal timing's lines of the plan's report."""
    from .. import scenarios
    from .time_optimal import PD_UNFOLD_SETTLING_S, limiting

    sc, tp = planned.scenario, planned.timed
    names, motors = tuple(sc.unlocked_names), sc.arm.active
    opt, T = tp.optimal, tp.optimal.duration
    joint_names = tp.joint_names
    p = tp.dock.dock.translation
    lowered = [f"{n} {v:g}" for n, v, urdf in zip(joint_names, opt.speed, tp.urdf_speed)
               if v < urdf]
    lines = ["  time-optimal timing (TOPP-RA by toppra; the motors' URDF effort, every joint's "
             "URDF speed" + (" but " + ", ".join(lowered) if lowered else "") + "; rest to "
             f"rest at each waypoint): {len(tp.tried)} path(s) timed"]
    for c in tp.tried:
        q = c.dock.dock.translation
        when = f"{c.duration:.3f} s" if math.isfinite(c.duration) else f"none ({c.why})"
        lines.append(f"    dock ({q[0]:.2f}, {q[1]:.2f}, {q[2]:.2f}) m, path "
                     + " -> ".join("[" + ", ".join(f"{v:.3f}" for v in w) + "]"
                                   for w in c.waypoints) + f": {when}")
    lines.append(f"  fastest: dock ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, optimal time "
                 f"{T:.3f} s (segments " + " + ".join(f"{s.duration:.3f}" for s in opt.segments)
                 + " s)")
    lb = opt.lower_bound
    lines.append(f"    lower bound {lb:.3f} s (each segment rest to rest at the largest "
                 f"acceleration and speed any of its points allows): optimum / bound = "
                 f"{T / lb:.2f}")
    if _the_papers_unfold(sc):
        safe = scenarios.load("unfold-safe", []).duration
        pd = PD_UNFOLD_SETTLING_S
        lines.append(f"    speed-up: {safe / T:.1f}x over unfold-safe ({safe:g} s: its path "
                     f"tracked at 0.05 m/s and 0.1 rad/s, then settled), {pd / T:.1f}x "
                     f"over the PD unfold's settling ({pd:g} s)")
    elif sc.speed_limit:
        lines.append(f"    speed-up: {sc.duration / T:.1f}x over this scenario's own run "
                     f"({sc.duration:g} s)")
    for k, seg in enumerate(opt.segments):
        d = seg.points.psi[-1] - seg.points.psi[0]
        moved = ", ".join(n for n, x in zip(names, d) if abs(x) > 1e-12)
        lines.append(f"    what limits segment {k + 1} ({moved}), by s:")
        for a, b, phase, who in limiting(opt, seg, joint_names, motors):
            what = {"accelerating": "accelerating at the effort of",
                    "braking": "braking at the effort of", "speed": "at the speed limit of",
                    "free": "nothing (between limits)"}[phase]
            lines.append(f"      {a:.2f}-{b:.2f} {what} " + ", ".join(
                f"{n} ({100 * share:.0f} %)" for n, share in who[:4]))
    lines.append(f"  written timing: {100 * (1 - tp.headroom):g} % of each motor's effort "
                 f"(the rest for the feedback): {tp.written.duration:.3f} s "
                 f"({len(tp.knots['times'])} knots); timed in {tp.wall_s:.1f} s")
    return lines

