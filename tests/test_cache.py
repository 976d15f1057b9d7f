"""The compiled kernels' cache (reconfsim/core/cache.py): a folder per hash of the modules that
compile kernels, chosen when reconfsim.core loads."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

def test_compiled_kernels_are_cached_by_the_package_sources(tmp_path):
    """numba checks only a cached function's own file: a kernel of rates.py calling an edited
    control.py would load the old law. The cache folder is named by a hash of the modules that
    compile kernels, so an edit of one is a new folder (an edit elsewhere is not; sweep keys
    hash every module); NUMBA_CACHE_DIR, when set, is kept."""
    from reconfsim.core import cache

    copy = tmp_path / "pkg"
    shutil.copytree(cache.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    key, whole = cache.source_key(copy, kernels_only=True), cache.source_key(copy)
    assert key == cache.source_key(cache.PACKAGE, kernels_only=True)
    cli_py = copy / "cli.py"  # no kernel in it
    cli_py.write_text(cli_py.read_text() + "\n# an edit\n")
    assert cache.source_key(copy, kernels_only=True) == key != whole
    assert cache.source_key(copy) != whole
    control = copy / "arm" / "control.py"  # its kernel is called by arm/rates.py's
    control.write_text(control.read_text().replace("SELF_MOTION_DAMPING = 3.0",
                                                   "SELF_MOTION_DAMPING = 3.5"))
    assert cache.source_key(copy, kernels_only=True) != key
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", cache.KEY_VARIABLE, "RECONFSIM_CACHE")}
    # the folder is chosen when reconfsim.core loads: before any module with kernels
    probe = [sys.executable, "-c", "import os, reconfsim.core, numba; "
             "print(os.environ['NUMBA_CACHE_DIR'], numba.config.CACHE_DIR)"]

    def folder(**extra):
        return subprocess.run(probe, env={**env, **extra}, capture_output=True, text=True,
                              check=True).stdout.split()
    ours = str(tmp_path / "c" / f"numba-{key}")
    assert folder(RECONFSIM_CACHE=str(tmp_path / "c")) == [ours] * 2
    # the user's own folder is kept; one a reconfsim parent set for older sources is not
    assert folder(NUMBA_CACHE_DIR=str(tmp_path / "mine")) == [str(tmp_path / "mine")] * 2
    assert folder(RECONFSIM_CACHE=str(tmp_path / "c"), NUMBA_CACHE_DIR=str(tmp_path / "old"),
                  **{cache.KEY_VARIABLE: "0123456789abcdef"}) == [ours] * 2
    # a cache root that takes no files: the temporary folder, never numba's per-file default
    tmp = str(Path(tempfile.gettempdir()) / f"reconfsim-numba-{key}")
    assert folder(RECONFSIM_CACHE="/proc/no-cache") == [tmp] * 2
    # a folder of other kernels unused for two weeks is removed; a recent one, or one that is
    # not a kernel folder, stays
    stale, recent, other = (tmp_path / "c" / n for n in ("numba-0123456789abcdef",
                                                         "numba-fedcba9876543210", "urdf"))
    for f in (stale, recent, other):
        f.mkdir()
    os.utime(stale, (time.time() - 15 * 86400,) * 2)
    folder(RECONFSIM_CACHE=str(tmp_path / "c"))
    assert not stale.exists() and recent.exists() and other.exists()
