"""Screenshot an HTML replay in headless Chromium: writes docs/replay.png.

Usage:
    python scripts/replay_screenshot.py [RUN_DIR] [--out docs/replay.png] [--at SECONDS]

Without RUN_DIR, simulates the full ``unfold`` scenario into a temporary folder first. The page
is seeked to ``--at`` seconds of sim time (default: the end of the run) before the shot.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ROOT = Path(__file__).resolve().parents[1]


def screenshot(html: Path, png: Path, at: float | None = None,
               size: tuple[int, int] = (1200, 800)) -> None:
    """Open ``html`` in headless Chromium, seek its animation to ``at`` [s] (None: the end)
    and save the canvas as ``png``."""
    png.parent.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True,
            viewport={"width": size[0], "height": size[1]})
        page = ctx.new_page()
        page.goto(html.resolve().as_uri())
        page.wait_for_function("window.viewer && viewer.animator.actions.length > 0",
                               timeout=60_000)
        page.evaluate("""(at) => {
            const a = viewer.animator;
            a.pause();
            a.seek(at === null ? a.duration : at);
            viewer.set_dirty();
        }""", at)
        page.wait_for_timeout(500)
        page.locator("#meshcat-pane canvas").screenshot(path=str(png))
        ctx.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", nargs="?", type=Path, help="result folder (default: run unfold)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "replay.png")
    ap.add_argument("--at", type=float, default=None, help="sim time to show [s]")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.run_dir
        if run_dir is None:
            run_dir = Path(tmp) / "unfold"
            subprocess.run([sys.executable, "-m", "reconfsim", "run", "--scenario", "unfold",
                            "--no-plots", "--out", str(run_dir)], check=True)
        html = Path(tmp) / "replay.html"
        subprocess.run([sys.executable, "-m", "reconfsim", "replay", str(run_dir),
                        "--html", str(html)], check=True)
        screenshot(html, args.out, args.at)
    print(f"screenshot: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
