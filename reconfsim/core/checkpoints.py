"""Which phase a run is in (for one-line errors), and a test hook that signals the process there.

The phases of ``python -m reconfsim run``, in order: ``loading`` (the scenario file), ``preparing``
(the model; the first numba compiles start here), ``compiling`` (the remaining kernels),
``integrating``, ``diagnosing``, ``writing`` (trajectory, summary, manifest and the commit of the
result folder), ``figures`` and ``html``.

Test hook: ``RECONFSIM_SIGNAL_AT="POINT[#N]:SIGNAL"`` makes the process send itself ``SIGNAL``
(``INT``, ``KILL``, ``TERM``) the N-th time (default 1) it reaches ``POINT``, so that a test
interrupts or kills a run at a chosen instant without timing anything. Points are the phases above,
``progress`` (the integration loop's ~200 progress reports; in a mission, those of each docked
phase's integration), ``diagnose`` (every 256th diagnosed sample, a mechanism's too), ``clearance``
(every 256th sample of the clearances along a run or a mission), ``phase`` (a mission's phase
starting), the steps of the write protocol in :mod:`reconfsim.output.store` (``staged``,
``wrote-trajectory``, ``wrote-summary``, ``wrote-manifest``, ``committed``) and ``numba-compile``
(the start of each numba compilation: only on a cold cache). Unset, a checkpoint costs one
dictionary look-up.
"""

from __future__ import annotations

import os
import signal

ENV = "RECONFSIM_SIGNAL_AT"
_state = {"phase": "starting", "counts": {}}


def phase() -> str:
    """The phase the process is in."""
    return _state["phase"]


def enter(name: str, checkpoint: bool = True) -> None:
    """Start (or, with ``checkpoint=False``, return to) phase ``name``; pass its checkpoint."""
    _state["phase"] = name
    if checkpoint:
        reached(name)


def reset() -> None:
    """Forget the phase and the counts (``cli.main`` starts every command with it)."""
    _state["phase"] = "starting"
    _state["counts"] = {}
    spec = _spec()
    if spec and spec[0] == "numba-compile":
        _listen_to_numba()


def _spec() -> tuple[str, int, int] | None:
    text = os.environ.get(ENV)
    if not text:
        return None
    point, _, sig = text.rpartition(":")
    point, _, nth = point.partition("#")
    try:
        return point, int(nth or 1), getattr(signal, "SIG" + sig)
    except (ValueError, AttributeError):  # a malformed hook is no hook
        return None


def reached(point: str) -> None:
    """Pass checkpoint ``point``; the test hook may signal the process here."""
    if ENV not in os.environ:
        return
    spec = _spec()
    counts = _state["counts"]
    counts[point] = counts.get(point, 0) + 1
    if spec is not None and spec[0] == point and counts[point] == spec[1]:
        os.kill(os.getpid(), spec[2])


def _listen_to_numba() -> None:
    from numba.core import event

    class _Compile(event.Listener):
        def on_start(self, ev):
            reached("numba-compile")

        def on_end(self, ev):
            pass

    if not _state.get("numba"):
        event.register("numba:compile", _Compile())
        _state["numba"] = True
