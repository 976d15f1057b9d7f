"""The acceptance-size reliability probe (too slow for the suite): prints what it counted.

1. the seeded fuzz of tests/test_fuzz.py with CASES mutations for each of SEEDS;
2. SIGKILL at eleven instants of the full 80 s unfold (the kill test of tests/test_interrupts.py,
   sized up);
3. SIGINT at five instants of the full unfold (compile, integration, diagnostics, writing,
   figures) and inside a cold-cache numba compile of the warm-up, each checked here: exit 3,
   one line on stderr, no traceback, and a result folder that read_result accepts.

Usage: python scripts/reliability_probe.py [CASES] [SEEDS...]   (default 120 11 12)
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import reconfsim as rs

KILLS = ("staged,progress#1,progress#100,progress#199,diagnosing,diagnose#30,wrote-trajectory,"
         "figures,wrote-summary,wrote-manifest,committed")
INTERRUPTS = ["compiling", "progress#100", "diagnose#30", "writing", "figures"]


def pytest(path: str, k: str, env: dict) -> int:
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", path, "-k", k],
                       env={**os.environ, **env}, capture_output=True, text=True)
    lines = [ln for ln in r.stdout.splitlines() if "outcomes" in ln or "after each" in ln
             or "passed" in ln or "failed" in ln]
    print("\n".join("    " + ln for ln in lines))
    return r.returncode


def sigint(point: str, folder: Path, env: dict | None = None) -> bool:
    out = folder / point.replace("#", "-")
    r = subprocess.run([sys.executable, "-m", "reconfsim", "run", "--scenario", "unfold",
                        "--out", str(out)], capture_output=True, text=True,
                       env={**os.environ, "RECONFSIM_SIGNAL_AT": f"{point}:INT", **(env or {})})
    lines = r.stderr.strip().splitlines()
    try:
        res = rs.read_result(out)
        kept = f"{len(res.arrays['t'])} samples, partial={res.partial}"
    except rs.ReconfsimError as exc:
        kept = f"unreadable: {exc}"
    ok = r.returncode == 3 and len(lines) == 1 and "Traceback" not in r.stderr \
        and not kept.startswith("unreadable")
    print(f"    SIGINT at {point:<16} exit {r.returncode}: {kept}; {lines[-1] if lines else ''}")
    return ok


def main() -> int:
    cases = sys.argv[1] if len(sys.argv) > 1 else "120"
    seeds = sys.argv[2:] or ["11", "12"]
    failures = 0
    for seed in seeds:
        print(f"fuzz: {cases} mutations, seed {seed}")
        failures += pytest("tests/test_fuzz.py", "fuzz_in_process",
                           {"RECONFSIM_FUZZ_CASES": cases, "RECONFSIM_FUZZ_SEED": seed}) != 0
    print(f"SIGKILL at {len(KILLS.split(','))} instants of the 80 s unfold")
    failures += pytest("tests/test_interrupts.py", "sigkill",
                       {"RECONFSIM_KILL_POINTS": KILLS, "RECONFSIM_KILL_DURATION": "80"}) != 0
    print("SIGINT in each phase of the 80 s unfold")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        ok = [sigint(p, folder) for p in INTERRUPTS]
        ok.append(sigint("numba-compile#60", folder, {"NUMBA_CACHE_DIR": str(folder / "cache")}))
    failures += ok.count(False)
    print(f"SIGINT: {ok.count(True)} of {len(ok)} as required")
    print("probe:", "all as required" if not failures else f"{failures} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
