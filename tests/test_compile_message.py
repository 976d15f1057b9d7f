"""The wait for numba's first compile is announced (issue \"What a newcomer meets\")."""

import os
import subprocess
import sys


def test_the_first_run_of_a_kind_says_that_kernels_compile(tmp_path):
    """An empty kernel folder means a silent ~30 s wait: the first run of a kind says so on
    stdout (stderr stays empty on success), the next runs of that kind do not; another kind
    (a mechanism) says it again for its own kernels. The compiled kernels are copied, so the
    test does not wait for numba."""
    import shutil

    from reconfsim.core import cache

    folder = tmp_path / "kernels"
    shutil.copytree(os.environ["NUMBA_CACHE_DIR"], folder,
                    ignore=shutil.ignore_patterns(".compiled-*"))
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
