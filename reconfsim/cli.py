"""reconfsim: simulate the reconfiguration of a docked 6-DOF arm with lockable cylindrical joints.

Commands:
  run --scenario NAME|FILE [--out DIR] [--set TABLE.KEY=VALUE ...] [--no-plots]
      Simulate a scenario; write OUT/trajectory.npz, OUT/summary.json and OUT/figures/*.png.
      [--viz] [--html FILE]   show the run live in meshcat / write a standalone HTML replay
  scenarios
      List the built-in scenarios.
  replay OUT_DIR [--speed X] [--html FILE]
      Animate a result folder in meshcat (127.0.0.1 only), or write a standalone HTML replay.
  sweep SPEC.toml|NAME [--out DIR] [--scheduler ADDRESS] [--workers N] [--resume]
      Run a study (a scenario over a grid and/or random draws of its keys) on Dask; write
      OUT/results.parquet, OUT/results.csv, OUT/figures/ and OUT/summary.json.
  bench [--json FILE] [--check]
      Time the dynamics against Pinocchio's own solvers and the unfold with each integrator.
  bench --peers [--json FILE] [--figure PNG]
      reconfsim beside MuJoCo, Drake and Pinocchio's constraintDynamics: accuracy and cost.
  docs [--check] [--measure]
      In a checkout: regenerate (or check) README's and docs/' generated figures and tables.
  plan --scenario NAME|FILE [--write FILE.toml] [--margin NAME=VALUE ...] [--time-optimal]
       [--dock-region x=LO:HI,y=LO:HI,z=LO:HI] [--dock-step M] [--no-dock-search]
       [--figure FILE.png] [--max-speed JOINT=VALUE ...]
      Margins along the scenario's path before moving; a path or a dock that keeps them
      (exit 1 if none does); with --time-optimal, the fastest timing of those paths at the
      motors' limits (--write then writes it, timed, with its feedforward).

Exit codes: 0 done; 1 an internal error (one line naming the phase; --debug prints the
traceback); 2 bad input, checked before anything is simulated (nothing written); 3 the run
stopped early (Ctrl-C, a non-finite state or a singularity: what was computed is written,
marked partial in summary.json).

A result folder is complete or absent: it is written beside OUT and swapped into place whole
(manifest.json, written last, lists every file with its size and SHA-256); replay refuses a
damaged or incomplete one.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

from .core import checkpoints
from .core.errors import ReconfsimError

EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_PARTIAL = 3
# the reader of standard output went away (`... | head`): the status of a process that SIGPIPE
# ends (128 + 13), as the shell's own tools give; Python ignores SIGPIPE and raises instead
EXIT_BROKEN_PIPE = 141


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors in one line, like every other error."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see --help)\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m reconfsim", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true",
                   help="print the traceback of an internal error")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="print the traceback of an internal error")
    run = sub.add_parser("run", help="simulate a scenario", parents=[common])
    run.add_argument("--scenario", required=True, help="built-in name or path to a .toml file")
    run.add_argument("--out", type=Path, help="result folder (default: runs/<scenario name>)")
    run.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                     help="override a scenario value, e.g. --set sim.duration=120")
    run.add_argument("--no-plots", action="store_true", help="do not write figures")
    run.add_argument("--viz", action="store_true", help="show the run live in meshcat")
    run.add_argument("--html", type=Path, metavar="FILE",
                     help="write a standalone HTML replay when the run ends")
    sub.add_parser("scenarios", help="list the built-in scenarios", parents=[common])
    replay = sub.add_parser("replay", help="replay a result folder in meshcat", parents=[common])
    replay.add_argument("run_dir", type=Path, metavar="OUT_DIR")
    replay.add_argument("--speed", type=float, default=1.0, help="playback speed (1 = real time)")
    replay.add_argument("--html", type=Path, metavar="FILE",
                        help="write a standalone HTML replay and exit (no server kept)")
    sweep = sub.add_parser("sweep", help="run a parameter study on Dask", parents=[common])
    sweep.add_argument("spec", metavar="SPEC", help="built-in study name or path to a .toml spec")
    sweep.add_argument("--out", type=Path, help="result folder (default: runs/sweep-<name>)")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: a "
                       "LocalCluster)")
    sweep.add_argument("--workers", type=int, metavar="N",
                       help="LocalCluster worker processes (default: one per core)")
    sweep.add_argument("--resume", action="store_true",
                       help="continue a sweep in OUT (re-running into OUT also does)")
    bench = sub.add_parser("bench", help="time the dynamics and the unfold", parents=[common])
    bench.add_argument("--json", type=Path, metavar="FILE", help="also write the numbers as JSON")
    bench.add_argument("--check", action="store_true",
                       help="exit with code 1 if a speed target is missed (bench.TARGETS)")
    bench.add_argument("--peers", action="store_true",
                       help="instead: reconfsim beside MuJoCo, Drake and Pinocchio's "
                       "constraintDynamics on the same arm (pip install -e \".[peers]\")")
    bench.add_argument("--figure", type=Path, metavar="PNG",
                       help="with --peers: also write the accuracy-against-cost figure")
    docs = sub.add_parser("docs", help="regenerate README's and docs/' figures and tables "
                          "from the code (a checkout)", parents=[common])
    docs.add_argument("--check", action="store_true",
                      help="write nothing; exit 1 if a committed figure or table is stale")
    docs.add_argument("--measure", action="store_true",
                      help="first run bench and bench --peers into docs/ (~5 min, a quiet "
                      "machine), then render them")
    plan = sub.add_parser("plan", help="check and plan a reconfiguration's path and dock",
                          parents=[common])
    plan.add_argument("--scenario", required=True, help="built-in name or path to a .toml file")
    plan.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE")
    plan.add_argument("--write", type=Path, metavar="FILE.toml",
                      help="write the planned scenario (dock, start, path) here")
    plan.add_argument("--margin", action="append", default=[], metavar="NAME=VALUE",
                      help="satellite, self [m], sigma_theta, sigma_psi, joint [rad]")
    plan.add_argument("--dock-region", metavar="x=LO:HI,...", help="dock positions searched [m]")
    plan.add_argument("--dock-step", metavar="M", help="grid step of the dock search [m]")
    plan.add_argument("--no-dock-search", action="store_true")
    plan.add_argument("--time-optimal", action="store_true",
                      help="time the paths at the motors' limits (TOPP-RA); --write writes the "
                           "fastest with its feedforward")
    plan.add_argument("--figure", type=Path, metavar="FILE.png",
                      help="with --time-optimal: draw the timing (s(t), s'(s), the torques)")
    plan.add_argument("--max-speed", action="append", default=[], metavar="JOINT=VALUE",
                      help="with --time-optimal: a joint's speed limit below its URDF velocity "
                           "[rad/s, m/s]")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code. Every error is one line on stderr."""
    checkpoints.reset()
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help, or a usage error already printed in one line
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    try:
        if args.command == "scenarios":
            return _scenarios()
        if args.command == "replay":
            from .output.replay import viewer as viz

            return viz.replay_command(args.run_dir, speed=args.speed, html=args.html)
        if args.command == "docs":
            from . import docs as docs_output

            return docs_output.docs_command(args.check, measure_first=args.measure)
        if args.command == "bench":
            if args.peers:
                from .peers import compare

                return compare.main(json_path=args.json, figure=args.figure)
            if args.figure is not None:
                raise ReconfsimError.at("bench", "--figure", "only with --peers")
            from . import bench

            return bench.bench_command(json_path=args.json, check=args.check)
        if args.command == "plan":
            from .planning import report as plan_report

            return plan_report.plan_command(args.scenario, args.set, args.margin, args.dock_region,
                                        args.dock_step, args.write, not args.no_dock_search,
                                        args.time_optimal, args.figure, args.max_speed)
        if args.command == "sweep":
            from .studies import sweep

            try:
                summary = sweep.sweep(args.spec, out=args.out, scheduler=args.scheduler,
                                      workers=args.workers, resume=args.resume)
            except KeyboardInterrupt:
                print("error: sweep interrupted; finished points are stored in their folder: "
                      "run the same command again to resume", file=sys.stderr)
                return EXIT_PARTIAL
            print(sweep.format_summary(summary))
            print(f"results: {summary['out']}/")
            if summary["points"] and summary["error"] == summary["points"]:
                # not a silent table of failures: the first says why (its row has them all)
                print(f"error: {summary['spec_source']}: every point failed; the first: "
                      f"{_one_line(summary['first_error'])}", file=sys.stderr)
                return EXIT_PARTIAL
            return 0
        return _run(args)
    except BrokenPipeError:
        _drop_stdout()
        return EXIT_BROKEN_PIPE
    except ReconfsimError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return _interrupted()
    except Exception as exc:  # the last resort: a bug, said in one line
        if _caused_by_interrupt(exc):  # a Ctrl-C inside an extension module's init
            return _interrupted()
        if args.debug:
            traceback.print_exc()
        hint = "" if args.debug else " (run with --debug for the traceback)"
        print(f"error: internal error while {checkpoints.phase()}: {type(exc).__name__}: "
              f"{_one_line(exc)}{hint}", file=sys.stderr)
        return EXIT_INTERNAL


def _interrupted() -> int:
    """The one line and the exit code of a Ctrl-C outside a run's own handling."""
    _handled_interrupt()
    phase = checkpoints.phase()
    kept = " (the previous result, if any, is unchanged)" if phase == "writing" else ""
    print(f"error: interrupted while {phase}: nothing was written{kept}", file=sys.stderr)
    return EXIT_PARTIAL


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in the exception's chain: one that lands while a pybind11
    extension initializes (matplotlib's, scipy's, imported on first use) comes out as
    ``ImportError: initialization failed`` raised from it."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _drop_stdout() -> None:
    """Point standard output at /dev/null: what is still buffered for the closed pipe would
    raise again when Python flushes it at exit (the recipe of the ``signal`` module's docs)."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor (a test's captured stdout)
        pass


def _handled_interrupt() -> None:
    """Tell CPython that the KeyboardInterrupt was handled. One that lands while an extension
    module runs code through ``PyRun_String`` at import (boost.python's exec, in Pinocchio's
    init) sets the interpreter's "unhandled Ctrl-C" flag, and the process would then exit by
    SIGINT instead of with our exit code; a successful ``PyRun_SimpleString`` clears it."""
    try:
        import ctypes

        ctypes.pythonapi.PyRun_SimpleString(b"pass")
    except (ImportError, AttributeError, OSError):  # not CPython: nothing to clear
        pass


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 2000 else text[:2000] + " ..."


def _scenarios() -> int:
    from . import scenarios

    for name in scenarios.builtin_names():
        sc = scenarios.load(name)
        print(f"{name:<16} {sc.description}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from . import api as kinds
    from . import scenarios
    from .output import paths as outpaths
    from .output import store
    from .runs import pipeline
    checkpoints.enter("loading")
    sc = scenarios.load(args.scenario, args.set)
    kind = kinds.kind_of(sc)
    # every input check, the output paths included, happens before anything is simulated
    if args.viz and not kind.live_view:
        raise ReconfsimError.at(sc.source, "--viz", "no live view of this kind of scenario; "
                                "allowed: a single run of the arm (reconfigure or free); write "
                                "a replay with --html FILE or run: python -m reconfsim replay DIR"
                                if kind.html_replay else "no live view of this kind of scenario "
                                "(the viewer shows the arm only); see its figures/")
    if args.html is not None and not kind.html_replay:
        raise ReconfsimError.at(sc.source, "--html", "no replay of this kind of scenario (the "
                                "replay shows the arm only: its runs and missions); see its "
                                "figures/ or read its trajectory.npz")
    out = outpaths.check_out(args.out if args.out is not None
                             else Path("runs") / outpaths.folder_name(sc.name))
    html = outpaths.check_file(args.html, "--html") if args.html is not None else None
    with pipeline.Interrupts() as irq:
        exp = pipeline.prepare(kind, sc, irq)
        try:
            staging = store.Staging(out).create()
        except OSError as exc:
            raise ReconfsimError.at(str(args.out or out), "--out", "cannot create the result "
                                    f"folder: {exc.strerror or exc}") from None
        print(kind.header(sc), flush=True)
        try:
            live = None
            if args.viz:
                from .output.replay import viewer as viz

                live = viz.LiveView(exp.arm, exp.constraint.oM_dock)  # prints its URL
            with _progress(getattr(sc, "duration", None), live) as progress:
                result = pipeline.execute(kind, exp, progress, irq)
                pipeline.save(result, staging, plots=not args.no_plots, interrupts=irq)
        except BaseException:
            staging.discard()
            raise
        stopped = pipeline.stopped_message(result)
        if html is not None:
            from .output.replay import viewer as viz

            try:
                irq.arm()
                checkpoints.enter("html")
                viz.write_replay_html(out, html)
                irq.hold()
                print(f"replay: {html}")
            except KeyboardInterrupt:
                stopped = stopped or (f"{sc.source}: interrupted while writing {html}: the "
                                      f"result is complete in {out}/, the HTML replay was not "
                                      "written")
    print(result.format())
    print(f"results: {out}/")
    if stopped:
        print(f"error: {_one_line(stopped)}", file=sys.stderr)
        return EXIT_PARTIAL
    return 0


class _progress:
    """A tqdm bar on a terminal (for a run of known duration) and/or a live meshcat view;
    called with (t [s], state x)."""

    def __init__(self, total: float | None, live=None):
        self.total, self.bar, self.last, self.live = total, None, 0.0, live

    def __enter__(self):
        if sys.stderr.isatty() and self.total is not None:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, unit="s", unit_scale=True, leave=False,
                            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<"
                            "{remaining}]")
        return self if (self.bar is not None or self.live is not None) else None

    def __call__(self, t: float, x) -> None:
        if self.bar is not None:
            self.bar.update(t - self.last)
        if self.live is not None:
            self.live.show(t, x)
        self.last = t

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        return False
