"""The run kinds by a scenario's mode, and the library's one entry for a run of any kind
(:func:`run`, exported as ``reconfsim.run``): load, prepare, simulate, diagnose, summarize and,
with ``out``, write, through the one pipeline (:mod:`reconfsim.runs.pipeline`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .core.errors import ReconfsimError
from .output.store import Staging
from .runs import pipeline
from .runs.kind import RunKind
from .runs.pipeline import RunResult


def kind_for(mode: str) -> RunKind:
    """The run kind of a scenario's ``mode`` ("reconfigure" and "free": the arm's single run;
    "mission"; "mechanism")."""
    # imported on use: a run of one kind does not load the others' modules
    if mode == "mission":
        from .mission.run import MissionRun

        return MissionRun()
    if mode == "mechanism":
        from .mechanism.run import MechanismRun

        return MechanismRun()
    from .docked.run import ArmRun

    return ArmRun()


def kind_of(sc) -> RunKind:
    """The run kind of a loaded scenario."""
    return kind_for(sc.mode)


def format_summary(summary: dict) -> str:
    """The plain-text table of any kind's summary (by its ``mode``)."""
    return kind_for(summary.get("mode", "")).format_summary(summary)


def overrides_list(overrides: Mapping[str, Any] | Sequence[str] | None,
                   keys: Mapping[str, Any]) -> list[str]:
    """``TABLE.KEY=VALUE`` strings (as ``--set``) from a list of them, a mapping
    ``{"sim.duration": 10}`` and keywords ``sim__duration=10`` (``__`` for the dot)."""
    out = []
    if isinstance(overrides, Mapping):
        keys = {**overrides, **keys}
    elif overrides:
        out += [str(item) for item in overrides]
    for key, value in keys.items():
        out.append(f"{key.replace('__', '.')}={_toml_value(value)}")
    return out


def _toml_value(value: Any) -> str:
    """A Python value as a TOML literal (numbers, booleans, strings, lists, tables)."""
    import json

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, np.integer, np.floating)):
        return repr(float(value)) if isinstance(value, (float, np.floating)) else str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ReconfsimError.at("run", "overrides", f"cannot write {value!r} as a TOML value; "
                            "allowed: numbers, booleans, strings, lists and tables of them")


def run(scenario, overrides: Mapping[str, Any] | Sequence[str] | None = None, *,
        out: Path | str | None = None, plots: bool = True, progress=None,
        html: Path | str | None = None, **keys) -> RunResult:
    """Load (a name, a path or a loaded scenario), prepare, simulate, diagnose and summarize a
    run of any kind; with ``out``, write its result folder (and with ``html`` a replay).

    Args:
        scenario: a built-in name, a ``.toml`` path or a loaded scenario.
        overrides: ``"table.key=value"`` strings as ``--set``, or a mapping of them.
        out: the result folder to write (checked before anything runs); None writes nothing.
        plots: draw the figures into ``out``.
        progress: called with (simulated time [s], state x) about every 0.5 % of the run.
        html: a standalone HTML replay to write after the run (needs ``out``).
        **keys: more overrides as keywords, ``__`` for the dot: ``sim__duration=10``.

    Returns:
        The :class:`RunResult` (``.summary``, ``.arrays``, ``.partial``, ``.format()``).

    Raises:
        ReconfsimError: bad input (nothing run, nothing written).
    """
    from . import scenarios
    from .output.paths import check_file, check_out

    items = overrides_list(overrides, keys)
    sc = scenario if not isinstance(scenario, (str, Path)) else scenarios.load(str(scenario),
                                                                               items)
    if items and not isinstance(scenario, (str, Path)):
        raise ReconfsimError.at(sc.source, "overrides", "apply them when loading: "
                                "reconfsim.load_scenario(name, overrides)")
    kind = kind_of(sc)
    target = check_out(Path(out)) if out is not None else None
    replay = check_file(Path(html), "--html") if html is not None else None
    if replay is not None and (target is None or not kind.html_replay):
        raise ReconfsimError.at(sc.source, "--html", "needs a result folder (out) of an arm's "
                                "run or mission" if target is None else
                                "not available for this kind of scenario (the replay shows "
                                "the arm only)")
    # through the module: a caller (a test) may replace a step of the pipeline
    with pipeline.Interrupts() as irq:
        exp = pipeline.prepare(kind, sc, irq)
        staging = Staging(target).create() if target is not None else None
        try:
            result = pipeline.execute(kind, exp, progress, irq)
            if staging is not None:
                pipeline.save(result, staging, plots, irq)
        except BaseException:
            if staging is not None:
                staging.discard()
            raise
    if replay is not None:
        from .output.replay.viewer import write_replay_html

        write_replay_html(result.out, replay)
    return result
