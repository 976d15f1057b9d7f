"""Where reconfsim keeps what it can recompute: expanded URDFs and numba's compiled kernels.

numba's own cache (``__pycache__`` beside each module) checks only the file of the function it
loads, not the files of the compiled functions it calls: after an edit or a ``git pull`` of an
editable install that changes ``control.py`` alone, the cached kernels of ``rates.py`` would run
the old law. So the kernels go to a folder named by a hash of every module of the package: a
changed source is a new folder, compiled afresh once (20-30 s). ``NUMBA_CACHE_DIR``, when set,
is left as it is.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def cache_dir() -> Path:
    """``$RECONFSIM_CACHE``, or ``$XDG_CACHE_HOME/reconfsim`` (default ``~/.cache/reconfsim``)."""
    root = os.environ.get("RECONFSIM_CACHE")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "reconfsim"


def source_key(package: Path = PACKAGE) -> str:
    """sha256 (16 hex digits) of the names and bytes of the package's modules."""
    h = hashlib.sha256()
    for path in sorted(package.glob("*.py")):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def use_kernel_cache() -> None:
    """Point numba's cache at ``cache_dir()/numba-KEY`` unless ``NUMBA_CACHE_DIR`` is set (read
    when numba is imported; set on its config too if numba is already loaded)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    try:
        folder = str(cache_dir() / f"numba-{source_key()}")
    except OSError:  # sources not readable: numba's default cache, as before
        return
    os.environ["NUMBA_CACHE_DIR"] = folder
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.config.CACHE_DIR = folder
