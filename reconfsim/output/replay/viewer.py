"""Meshcat views of the arm: a live view during a run, a replay of a result folder, and a
standalone HTML replay.

Frames: B is the world (the satellite, Pinocchio's universe), D the dock, ``ee`` the
end-effector frame. Every pose sent to meshcat is a 4x4 homogeneous transform expressed in B
[m]. The scene, under ``/meshcat``:

* ``arm/visuals/<geometry>``: the arm and the satellite box (Pinocchio's
  :class:`~pinocchio.visualize.MeshcatVisualizer`, geometry from the URDF);
* ``estimate/visuals/<geometry>``: the estimated arm (q with psi replaced by psi_hat), a
  semi-transparent ghost, visible only while ``max |psi_hat - psi| > GHOST_THRESHOLD``;
* ``B``, ``dock``: triads of B and of the dock pose D.

The meshcat server only ever listens on 127.0.0.1. This module imports meshcat, so
``reconfsim`` imports it lazily (only for ``--viz``, ``--html`` and ``replay``).
"""

from __future__ import annotations

import atexit
import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import meshcat
import numpy as np
import pinocchio as pin

from ...arm.description import CANONICAL, from_json
from ...arm.obstacles import from_dicts
from ...arm.model import Arm, load_arm
from ...core.errors import ReconfsimError
from ..store import TRAJECTORY, read_result
from .scene import CAMERA_OFFSET, CONTACT_RGBA, GHOST_RGBA, VIEW_CENTER, Run, Scene  # noqa: F401

HOST = "127.0.0.1"
HTML_FPS = 30.0          # frames per second of sim time kept in an HTML replay / a replay [1/s]
MAX_FRAMES = 1200        # fewer keyframes per second of sim time beyond this (file size)
LIVE_FPS = 30.0          # at most this many live updates per wall-clock second [1/s]
GHOST_THRESHOLD = 1e-3   # show the estimate while max |psi_hat - psi| exceeds this [m, rad]

# Run meshcat's own server, but with its HTTP port bound to 127.0.0.1: meshcat 0.3.2 binds
# ZMQ to its ``host`` (127.0.0.1) yet calls ``app.listen(port)``, i.e. on every interface.
# The server also exits when its parent dies (even by SIGKILL), so no server is orphaned.
_SERVER_CODE = """
import os, threading, time
_parent = os.getppid()
def _watch_parent():
    while os.getppid() == _parent:
        time.sleep(0.5)
    os._exit(0)
threading.Thread(target=_watch_parent, daemon=True).start()
import tornado.web
_listen = tornado.web.Application.listen
def _listen_local(self, port, address=None, **kwargs):
    return _listen(self, port, %r, **kwargs)
tornado.web.Application.listen = _listen_local
from meshcat.servers.zmqserver import main
main()
""" % HOST


class MeshcatServer:
    """A meshcat server subprocess listening on 127.0.0.1 only, and a client connected to it.

    Attributes:
        vis: the :class:`meshcat.Visualizer` at ``/meshcat``.
        web_url: the page to open, e.g. ``http://127.0.0.1:7000/static/``.
        proc: the server process.
    """

    def __init__(self, timeout: float = 20.0):
        self._stderr = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, "-u", "-c", _SERVER_CODE],
                                     stdout=subprocess.PIPE, stderr=self._stderr,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        atexit.register(self.close)
        urls: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        while "web_url" not in urls:
            line = self.proc.stdout.readline().decode("utf-8", "replace").strip()
            if not line and (self.proc.poll() is not None or time.monotonic() > deadline):
                self._stderr.seek(0)
                err = self._stderr.read().decode("utf-8", "replace").strip().splitlines()
                self.close()
                raise ReconfsimError.at("meshcat", "server", "did not start: "
                                        + (err[-1] if err else "no output"))
            key, _, value = line.partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
        self.web_url = urls["web_url"]
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL its own way
            self.vis = meshcat.Visualizer(zmq_url=urls["zmq_url"])

    @property
    def port(self) -> int:
        """The HTTP port of the server."""
        return int(self.web_url.rsplit(":", 1)[1].split("/", 1)[0])

    def close(self) -> None:
        """Stop the server (idempotent)."""
        vis = getattr(self, "vis", None)
        if vis is not None:
            vis.window.zmq_socket.close(linger=0)
            self.vis = None
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        self._stderr.close()
        atexit.unregister(self.close)


def load_run(run_dir: Path) -> Run:
    """Read a result folder (checked by :func:`reconfsim.output.store.read_result`) and rebuild
    the arm.

    Raises:
        ReconfsimError: the folder is missing, incomplete or damaged (one line naming the file).
    """
    run_dir = Path(run_dir)
    result = read_result(run_dir, "replay")
    if result.summary.get("mode") == "mechanism":
        raise ReconfsimError.at(str(run_dir), "replay", "replay shows the arm only (its runs "
                                "and missions); this is the result of a mechanism scenario "
                                f"({result.summary.get('source', 'mode = mechanism')}): see "
                                "its figures/ or read its trajectory.npz")
    d, path = result.arrays, run_dir / TRAJECTORY
    try:
        joint_names = [str(n) for n in d["joint_names"]]
        t, q = np.asarray(d["t"], float), np.asarray(d["q"], float)
        passive_names = [str(n) for n in d["passive_names"]]
        psi = np.asarray(d["psi"], float)
        psi_hat = d.get("psi_hat")
        dock = np.asarray(d["dock_pose"], float)
        urdf = str(d["model_urdf"])
        locked = dict(zip((str(j) for j in d["locked_joints"]),
                          (float(v) for v in d["locked_values"])))
        # the roles stored with the run (results written before they were: the canonical arm)
        desc = (from_json(str(d["arm_description"])) if "arm_description" in d else CANONICAL)
        obstacles = from_dicts(json.loads(str(d["obstacles"]))) if "obstacles" in d else ()
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ReconfsimError.at(str(path), "replay", f"unreadable trajectory: {exc}") from None
    unlocked = [g for g, pairs in desc.locks.items() if pairs[0][1] in joint_names]
    label_of = dict(zip(desc.passive_joints, desc.labels))
    arm = load_arm(urdf=urdf, unlocked=unlocked, description=desc, obstacles=obstacles,
                   locked_psi={label_of[j]: v for j, v in locked.items() if j in label_of})
    if list(arm.joint_names) != joint_names:
        raise ReconfsimError.at(str(path), "replay", "joint_names do not match the stored URDF")

    q_hat, ghost = None, np.zeros(len(t), bool)
    if psi_hat is not None and len(passive_names):
        psi_hat = np.asarray(psi_hat, float)
        cols = [passive_names.index(n) for n in arm.passive_names]
        q_hat = q.copy()
        q_hat[:, arm.passive] = psi_hat[:, cols]
        ghost = np.max(np.abs(psi_hat - psi), axis=1) > GHOST_THRESHOLD
    s = result.summary
    return Run(arm, t, q, q_hat, ghost, dock, bool(s["partial"]), str(s.get("message", "")))


def replay_frames(t: np.ndarray, fps: float = HTML_FPS) -> np.ndarray:
    """Indices of the samples shown: the first sample at or after each 1/fps tick of sim time,
    plus the last sample (fps is lowered so that there are at most about MAX_FRAMES).

    Args:
        t: sample times (N,), increasing [s].
        fps: frames per second of sim time [1/s].
    """
    if t[-1] > 0:
        fps = min(fps, MAX_FRAMES / t[-1])
    ticks = np.arange(0.0, t[-1], 1.0 / fps)
    idx = np.searchsorted(t, ticks - 1e-12)
    return np.unique(np.concatenate([idx[idx < len(t)], [len(t) - 1]]))


def _scene_for(vis: meshcat.Visualizer, run: Run, run_dir: Path) -> Scene:
    """The scene of a result folder; a mission's also shows the dock only while
    docked and the cylinders coloured by lock state."""
    from .mission import MissionScene, is_mission

    if is_mission(run_dir):
        return MissionScene(vis, run, run_dir)
    return Scene(vis, run.arm, run.dock, run.q_hat is not None)


def write_replay_html(run_dir: Path, html_path: Path, speed: float = 1.0,
                      fps: float = HTML_FPS) -> None:
    """Write a standalone HTML replay of a result folder (atomically; no server kept).

    Args:
        run_dir: the result folder (holds trajectory.npz).
        html_path: the file to write.
        speed: playback speed (1 = real time).
        fps: keyframes per second of sim time [1/s].
    """
    run = load_run(run_dir)
    html_path = Path(html_path)
    _check_speed(speed, html_path)
    server = MeshcatServer()
    try:
        scene = _scene_for(server.vis, run, run_dir)
        scene.show(run.q[0], None if run.q_hat is None else run.q_hat[0], bool(run.ghost[0]))
        idx = replay_frames(run.t, fps)
        server.vis.set_animation(scene.animation(run, idx, speed), play=True, repetitions=1)
        html = server.vis.static_html()
    finally:
        server.close()
    html_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + html_path.name, suffix=".tmp", dir=html_path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(html)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give it a normal file's mode
        os.replace(tmp, html_path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _check_speed(speed: float, source: Path) -> None:
    if not (np.isfinite(speed) and speed > 0):
        raise ReconfsimError.at(str(source), "--speed", f"must be > 0, got {speed:g}")


def replay_command(run_dir: Path, speed: float = 1.0, html: Path | None = None) -> int:
    """``python -m reconfsim replay``: animate a result folder in meshcat, or write HTML.

    Without ``html``, serves on 127.0.0.1 and prints the URL; each page that opens it plays the
    run at ``speed`` times real time (meshcat's Animations panel replays it), until Ctrl-C
    or SIGTERM.

    Returns:
        The exit code (0).
    """
    from ..paths import check_file

    if html is not None:  # before the replay is built
        html = check_file(html, "--html")
    run = load_run(run_dir)
    _check_speed(speed, Path(run_dir))
    n = len(run.t)
    if run.partial:
        print(f"replay: {run_dir} is a partial run ({run.message}); replaying the "
              f"{n} samples computed, t = 0 .. {run.t[-1]:g} s")
    if html is not None:
        write_replay_html(run_dir, html, speed=speed)
        print(f"replay: {html}")
        return 0
    idx = replay_frames(run.t, HTML_FPS)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    server = MeshcatServer()
    try:
        scene = _scene_for(server.vis, run, run_dir)
        scene.show(run.q[0], None if run.q_hat is None else run.q_hat[0], bool(run.ghost[0]))
        # The server sends the scene and its animation to each page that connects; the page
        # plays it at `speed` (and replays it from meshcat's Animations panel).
        server.vis.set_animation(scene.animation(run, idx, speed), play=True, repetitions=1)
        print(f"meshcat: {server.web_url} (listening on {HOST} only)", flush=True)
        print(f"replay: {run.t[-1]:g} s at {speed:g}x ({len(idx)} frames) plays when the page "
              "opens; Ctrl-C to quit", flush=True)
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return 0
    finally:
        server.close()
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


class LiveView:
    """A live meshcat view of a running simulation (127.0.0.1 only); prints its URL.

    Args:
        arm: the simulated arm.
        oM_dock: dock pose D in B (pin.SE3 or 4x4).
        max_fps: at most this many updates per wall-clock second; calls in between are dropped
            so the view does not slow the simulation down [1/s].
    """

    def __init__(self, arm: Arm, oM_dock, max_fps: float = LIVE_FPS):
        self.arm, self.period, self.last = arm, 1.0 / max_fps, -np.inf
        self.server = MeshcatServer()
        dock = oM_dock.homogeneous if isinstance(oM_dock, pin.SE3) else np.asarray(oM_dock)
        self.scene = Scene(self.server.vis, arm, dock, with_ghost=False)
        print(f"meshcat: {self.server.web_url} (live view, listening on {HOST} only)",
              flush=True)

    @property
    def web_url(self) -> str:
        """The page showing the view."""
        return self.server.web_url

    def show(self, t: float, x: np.ndarray) -> None:
        """Show state x (x[:nq] = q [rad, m]) at sim time t [s], unless the last update was
        less than 1 / max_fps of wall-clock time ago."""
        now = time.monotonic()
        if now - self.last < self.period:
            return
        self.last = now
        self.scene.show(np.asarray(x[:self.arm.model.nq], float))

    def close(self) -> None:
        """Stop the server (also done at interpreter exit)."""
        self.server.close()
