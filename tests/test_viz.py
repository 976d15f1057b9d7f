"""Meshcat live view and replay, checked in a real headless Chromium (Playwright).

A short unfold run (2 s) is simulated once; its HTML replay is opened in Chromium and the
page's own meshcat viewer is inspected: the WebGL canvas shows the arm, the animation holds
one keyframe per 1/30 s of sim time, and the keyframed poses of every arm geometry at the
first and last frames equal Pinocchio's forward kinematics of the stored q. Chromium missing
is a failure, not a skip.
"""

from __future__ import annotations

import io
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin
import psutil
import pytest
from PIL import Image
from playwright.sync_api import sync_playwright

import reconfsim as rs

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
DURATION = 2.0      # sim time of the test run [s]
FRAMES = 61         # 30 fps of sim time over 0..2 s: ticks 0, 1/30, ..., 59/30, plus t = 2 s
FK_TOL = 1e-5       # keyframes are float32 in the page [m, rad]


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "reconfsim", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("viz") / "unfold"
    r = _cli("run", "--scenario", "unfold", "--set", f"sim.duration={DURATION:g}",
             "--no-plots", "--out", str(out))
    assert r.returncode == 0, r.stderr
    r = _cli("replay", str(out), "--html", str(out / "replay.html"))
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def browser():
    assert Path(CHROMIUM).is_file(), f"{CHROMIUM} is missing: the viz tests need Chromium"
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True,
            viewport={"width": 800, "height": 600})
        yield ctx
        ctx.close()


@pytest.fixture(scope="module")
def page(browser, run_dir):
    page = browser.new_page()
    page.goto((run_dir / "replay.html").as_uri())
    page.wait_for_function("window.viewer && viewer.animator.actions.length > 0",
                           timeout=30_000)
    yield page
    page.close()


def _npz(run_dir: Path) -> dict:
    with np.load(run_dir / "trajectory.npz") as d:
        return {k: d[k] for k in d.files}


def _canvas_png(page) -> np.ndarray:
    page.evaluate("viewer.set_dirty()")
    page.wait_for_timeout(300)
    shot = page.locator("#meshcat-pane canvas").screenshot()
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"), dtype=int)


def test_html_renders_arm_in_webgl(page, run_dir):
    """The canvas is WebGL, not blank, and hiding the scene changes many pixels."""
    assert (run_dir / "replay.html").stat().st_size < 5_000_000
    assert page.evaluate("!viewer.renderer.getContext().isContextLost()")
    with_arm = _canvas_png(page)
    assert with_arm.std() > 5, "canvas is uniform"
    page.evaluate("viewer.scene_tree.find(['meshcat']).object.visible = false")
    without = _canvas_png(page)
    page.evaluate("viewer.scene_tree.find(['meshcat']).object.visible = true")
    changed = np.any(np.abs(with_arm - without) > 30, axis=2).mean()
    assert changed > 0.01, f"the arm covers only {changed:.2%} of the canvas"


def test_html_animation_frames(page, run_dir):
    """One keyframe per 1/30 s of sim time plus the last sample, on every track."""
    d = _npz(run_dir)
    from reconfsim.output.replay import viewer as viz

    assert len(viz.replay_frames(d["t"])) == FRAMES
    info = page.evaluate("""() => viewer.animator.actions.map(a => ({
        tracks: a._clip.tracks.map(t => [t.name, t.times.length, t.times[0],
                                         t.times[t.times.length - 1]]),
        duration: a._clip.duration}))""")
    geoms = rs.load_arm(urdf=str(d["model_urdf"])).visual_model.ngeoms
    assert len(info) == 2 * geoms + 1  # arm, ghost, ghost visibility
    for action in info:
        assert action["duration"] == pytest.approx(DURATION)
        for name, n, first, last in action["tracks"]:
            assert n == FRAMES, name
            assert (first, last) == pytest.approx((0.0, DURATION))


def _track_poses(page, path: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(position (F, 3), quaternion xyzw (F, 4)) keyframes of the node at ``path``."""
    vals = page.evaluate("""(path) => {
        const obj = viewer.scene_tree.find(path).object;
        const action = viewer.animator.actions.find(a => a.getRoot() === obj);
        const get = (n) => Array.from(action._clip.tracks.find(t => t.name === n).values);
        return [get('.position'), get('.quaternion')];
    }""", path)
    return (np.reshape(np.asarray(vals[0], float), (-1, 3)),
            np.reshape(np.asarray(vals[1], float), (-1, 4)))


def test_html_keyframes_match_forward_kinematics(page, run_dir):
    """Every arm geometry's keyframed pose at the first and last frames equals oMg(q)."""
    _check_keyframes(page, run_dir)


@pytest.fixture(scope="module")
def boom7_dir(tmp_path_factory) -> Path:
    """The second shipped arm's reconfiguration, 2 s, and its HTML replay."""
    out = tmp_path_factory.mktemp("viz") / "boom7"
    r = _cli("run", "--scenario", "boom7-extend", "--set", f"sim.duration={DURATION:g}",
             "--no-plots", "--out", str(out), "--html", str(out / "replay.html"))
    assert r.returncode == 0, r.stderr
    return out


def test_html_replays_any_arm(browser, boom7_dir):
    """boom7 (7 motors, its own names and geometry): its replay draws its own bodies where
    Pinocchio's forward kinematics of the stored q puts them."""
    page = browser.new_page()
    try:
        page.goto((boom7_dir / "replay.html").as_uri())
        page.wait_for_function("window.viewer && viewer.animator.actions.length > 0",
                               timeout=30_000)
        names = _check_keyframes(page, boom7_dir)
        assert any(n.startswith("boom1_outer_tube") for n in names), names
    finally:
        page.close()


def _check_keyframes(page, run_dir: Path) -> list[str]:
    """Assert the keyframed poses of every visual geometry at the first and last frames equal
    oMg(q) of the stored q, on the arm the result describes; returns the geometries' names."""
    from reconfsim.arm.description import from_json

    d = _npz(run_dir)
    arm = rs.load_arm(urdf=str(d["model_urdf"]), description=from_json(str(d["arm_description"])))
    assert list(arm.joint_names) == [str(n) for n in d["joint_names"]]
    data, gdata = arm.model.createData(), arm.visual_model.createData()
    worst, moved = 0.0, 0.0
    for k, q in ((0, d["q"][0]), (-1, d["q"][-1])):
        pin.framesForwardKinematics(arm.model, data, q)
        pin.updateGeometryPlacements(arm.model, data, arm.visual_model, gdata)
        for i, g in enumerate(arm.visual_model.geometryObjects):
            pos, quat = _track_poses(page, ["meshcat", "arm", "visuals", g.name])
            x, y, z, w = quat[k]
            R = pin.Quaternion(w, x, y, z).toRotationMatrix()
            M = gdata.oMg[i]
            worst = max(worst, np.abs(pos[k] - M.translation).max(),
                        np.abs(R - M.rotation).max())
            moved = max(moved, np.linalg.norm(pos[-1] - pos[0]))
    print(f"FK vs keyframes: worst {worst:.2e}; largest link motion {moved:.3f} m")
    assert worst < FK_TOL, worst
    assert moved > 1e-2  # links moved during the run, so the check is not vacuous
    # the dock triad sits at the dock pose D
    dock = page.evaluate("viewer.scene_tree.find(['meshcat', 'dock']).object.matrix.elements")
    np.testing.assert_allclose(np.reshape(dock, (4, 4)).T, d["dock_pose"], atol=1e-6)
    return [g.name for g in arm.visual_model.geometryObjects]


def test_html_page_pose_after_seek(page, run_dir):
    """Seeking the page's animation to the end puts a link where FK of q[-1] puts it."""
    d = _npz(run_dir)
    arm = rs.load_arm(urdf=str(d["model_urdf"]))
    data, gdata = arm.model.createData(), arm.visual_model.createData()
    pin.framesForwardKinematics(arm.model, data, d["q"][-1])
    pin.updateGeometryPlacements(arm.model, data, arm.visual_model, gdata)
    name = "link2_outer_tube_0"
    rel = page.evaluate("""([name, t]) => {
        viewer.animator.pause();
        viewer.animator.seek(t);
        viewer.scene.updateMatrixWorld(true);
        const root = viewer.scene_tree.find(['meshcat']).object.matrixWorld.elements;
        const obj = viewer.scene_tree.find(['meshcat', 'arm', 'visuals', name]).object;
        return [Array.from(root), Array.from(obj.matrixWorld.elements)];
    }""", [name, DURATION])
    root, obj = (np.reshape(m, (4, 4)).T for m in rel)
    np.testing.assert_allclose(np.linalg.solve(root, obj),
                               gdata.oMg[arm.visual_model.getGeometryId(name)].homogeneous,
                               atol=FK_TOL)


@pytest.mark.parametrize("make", ["missing", "empty"])
def test_replay_bad_folder(tmp_path, make):
    folder = tmp_path / "run"
    if make == "empty":
        folder.mkdir()
    r = _cli("replay", str(folder), timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {folder}: replay: "), r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


def _listening(pid: int) -> list[tuple[str, int]]:
    return [c.laddr[:2] for c in psutil.Process(pid).net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN]


def test_live_view_listens_on_localhost_only(capsys, monkeypatch):
    from reconfsim.output.replay import viewer as viz

    arm = rs.load_arm()
    live = viz.LiveView(arm, pin.SE3.Identity())
    try:
        assert live.web_url.startswith("http://127.0.0.1:")
        assert live.web_url in capsys.readouterr().out
        socks = _listening(live.server.proc.pid)
        assert (viz.HOST, live.server.port) in socks
        assert len(socks) >= 2 and all(ip == "127.0.0.1" for ip, _ in socks), socks
        q = arm.q_from(rs.canonical_theta0(), [1.0, 0.0, 1.0, 0.0])
        x = np.concatenate([q, np.zeros(arm.model.nv)])
        # throttled by a clock we drive: 200 calls 1 ms apart span 0.2 s, so at most
        # 0.2 s * max_fps + 1 of them reach the scene (no wall-clock assertion)
        clock = {"t": 1000.0}
        monkeypatch.setattr(viz.time, "monotonic", lambda: clock["t"])
        shown = []
        monkeypatch.setattr(live.scene, "show", lambda q: shown.append(q.copy()))
        for i in range(200):
            live.show(0.01 * i, x)
            clock["t"] += 1e-3
        assert 1 <= len(shown) <= int(0.2 / live.period) + 1
        assert np.array_equal(shown[0], q)
    finally:
        live.close()
    assert live.server.proc.poll() is not None


def test_replay_server_plays_in_browser(run_dir, browser):
    """``replay OUT --speed 4`` serves on 127.0.0.1 only, a page that connects gets the arm and
    an animation lasting 2 s / 4, and Ctrl-C exits 0, taking the server down."""
    proc = subprocess.Popen([sys.executable, "-u", "-m", "reconfsim", "replay", str(run_dir),
                             "--speed", "4"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("meshcat: http://127.0.0.1:"), line + proc.stderr.read()
        url = line.split()[1]
        server = psutil.Process(proc.pid).children()[0]
        socks = _listening(server.pid)
        assert all(ip == "127.0.0.1" for ip, _ in socks) and len(socks) >= 2, socks
        assert proc.stdout.readline().startswith("replay: 2 s at 4x (61 frames)")
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("window.viewer && viewer.animator.actions.length > 0 && "
                               "Object.keys(viewer.scene_tree.find(['meshcat', 'arm', 'visuals']).children).length > 10",
                               timeout=20_000)
        assert page.evaluate("viewer.animator.duration") == pytest.approx(DURATION / 4)
        page.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
        assert not psutil.pid_exists(server.pid) or server.status() == psutil.STATUS_ZOMBIE
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
