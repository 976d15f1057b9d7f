"""The wait for numba's first compile is announced (issue \"What a newcomer meets\")."""

import os
import shutil
import subprocess
import sys
from pathlib import Path


def _copy_kernels(source: Path, folder: Path) -> None:
    """numba's cache as it is now, without reconfsim's compile stamps (.compiled-*). The other
    test worker may be writing it (numba writes NAME.tmp.ID, then renames it): a file that
    vanishes while it is copied is left out, as is an unfinished one (numba compiles what its
    index then lacks)."""
    folder.mkdir()
    for path in source.rglob("*"):
        if path.is_dir() or ".tmp." in path.name or path.name.startswith(".compiled-"):
            continue
        target = folder / path.relative_to(source)
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            shutil.copy2(path, target)
        except FileNotFoundError:
            pass


def test_the_first_run_of_a_kind_says_that_kernels_compile(tmp_path):
    """An empty kernel folder means a silent ~30 s wait: the first run of a kind says so on
    stdout (stderr stays empty on success), the next runs of that kind do not; another kind
    (a mechanism) says it again for its own kernels. The compiled kernels are copied, so the
    test does not wait for numba."""
    from reconfsim.core import cache

    folder = tmp_path / "kernels"
    _copy_kernels(Path(os.environ["NUMBA_CACHE_DIR"]), folder)
    env = {"NUMBA_CACHE_DIR": str(folder), "RECONFSIM_NUMBA_KEY": ""}
    env = {k: v for k, v in {**os.environ, **env}.items() if k != "RECONFSIM_NUMBA_KEY"}

    def run(*args):
        r = subprocess.run([sys.executable, "-m", "reconfsim", "run", *args, "--no-plots",
                            "--out", str(tmp_path / "out")], capture_output=True, text=True,
                           env=env, timeout=300)
        assert r.returncode == 0 and r.stderr == "", r.stderr
        return r.stdout.splitlines()

    first = run("--scenario", "unfold", "--set", "sim.duration=0.2")
    assert first[1] == cache.COMPILING and len(list(folder.glob(".compiled-ArmRun-*"))) == 1
    assert cache.COMPILING not in run("--scenario", "unfold", "--set", "sim.duration=0.2")
    assert cache.COMPILING in run("--scenario", "andrews")
