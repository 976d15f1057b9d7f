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


def planned_scenario_toml(sc: Scenario, dp: DockPlan, names, name: str | None = None) -> str:
    """A runnable scenario: the chosen dock's start, the path's waypoints, a speed limit;
    ``name`` (default ``<scenario>-planned``) names its result folder: ``plan --write`` gives the
    file's stem, so that ``run --scenario FILE.toml`` writes to ``runs/<stem>``."""
    from ..arm.setpoint import QuinticPath

    psi0 = {n: sc.psi0[n] for n in names}
    wps = dp.best.waypoints
    limits = np.array([SPEED_LIMIT[sc.arm.unit(n)] for n in names])
    path = QuinticPath.through(np.vstack([[psi0[n] for n in names], wps]), limits)
    duration = math.ceil(path.duration + SETTLE_S)

    def table(values):
        return "{ " + ", ".join(f"{n} = {float(v)!r}" for n, v in zip(names, values)) + " }"

    p = dp.dock.translation
    lines = [
        f"name = {json.dumps(name or sc.name + '-planned')}",
        f'description = "planned by reconfsim plan from {sc.name}: dock EE at '
        f'({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, stowed links; path of {len(wps)} segment(s)"',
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
    if len(wps) > 1:
        lines.append("waypoints = [" + ", ".join(table(w) for w in wps[:-1]) + "]")
    lines += [f"speed_limit = {table(limits)}  # [m/s, rad/s]", "",
              "[control]", f"kp = {sc.kp[names[0]]!r}", f"kd = {sc.kd[names[0]]!r}", "",
              "[sim]", f"duration = {float(duration)!r}  # the path ({path.duration:.1f} s) "
              f"and {SETTLE_S:g} s to settle", f'integrator = "{sc.integrator}"',
              f"dt = {sc.dt!r}", "",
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
    return "\n".join(lines)


def _arm_table(sc: Scenario) -> list[str]:
    """The scenario's ``[arm]`` table as lines (none for the canonical arm): its model file by
    absolute path, so that the written file runs from anywhere."""
    arm = sc.arm
    if arm.canonical:
        return []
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
    """

    scenario: Scenario
    margins: Margins
    region: Region
    result: PlanResult
    chosen: DockPlan | None
    written: Path | None
    wall_s: float

    @property
    def feasible(self) -> bool:
        return self.chosen is not None


def plan_scenario(scenario, overrides: Sequence[str] = (), margins=None,
                  dock_region: str | None = None, dock_step: str | float | None = None,
                  search_docks: bool = True, write: Path | str | None = None) -> Planned:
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
    res = plan(sc, chosen_margins, region, search_docks)
    chosen = None
    if res.feasible_here:
        chosen = res.here
    elif search_docks:
        good = [dp for dp, s in res.docks if s >= 0]
        chosen = good[0] if good else None
    written = None
    if chosen is not None and write is not None:
        from ..output.store import write_bytes_atomic

        # the file's stem names the run's folder (a scenario name has at most 100 characters)
        text = planned_scenario_toml(sc, chosen, tuple(sc.unlocked_names), write.stem[:100])
        try:
            write.parent.mkdir(parents=True, exist_ok=True)
            write_bytes_atomic(write, lambda fh: fh.write(text.encode()))
        except OSError as exc:  # the path changed while planning (checked before it)
            raise ReconfsimError.at(str(write), "--write", f"cannot write: "
                                    f"{exc.strerror or exc}") from None
        written = write
    return Planned(sc, chosen_margins, res.region, res, chosen, written,
                   time.perf_counter() - start)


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
    if planned.written is not None:
        lines.append(f"  wrote {planned.written}: python -m reconfsim run --scenario "
                     f"{planned.written}")
    lines.append(f"  planned in {planned.wall_s:.1f} s")
    return "\n".join(lines)


def plan_command(scenario: str, overrides: list[str], margin_items: list[str],
                 region_text: str | None, step_text: str | None, write: Path | None,
                 search_docks: bool = True) -> int:
    """Print the plan; write the chosen scenario to ``write``. Returns 0 when a path keeps the
    margins (from this dock or a proposed one), 1 when none does."""
    planned = plan_scenario(scenario, overrides, margin_items, region_text, step_text,
                            search_docks, write)
    print(format_plan(planned))
    return 0 if planned.feasible else 1
