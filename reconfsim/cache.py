"""Where reconfsim keeps what it can recompute: expanded URDFs and numba's compiled kernels.

numba's own cache (``__pycache__`` beside each module) checks only the file of the function it
loads, not the files of the compiled functions it calls: after an edit or a ``git pull`` of an
editable install that changes ``control.py`` alone, the cached kernels of ``rates.py`` would run
the old law. So the kernels go to a folder named by a hash of every module of the package: a
changed source is a new folder, compiled afresh once (20-30 s). The folder is the first of
``cache_dir()/numba-KEY`` and ``$TMPDIR/reconfsim-numba-KEY`` that takes files (numba would
fall back to ``__pycache__`` from one that does not). A ``NUMBA_CACHE_DIR`` the user set is
left as it is; one that reconfsim set (``RECONFSIM_NUMBA_KEY`` beside it, inherited by a
subprocess or a Dask worker started after the sources changed) is recomputed.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
KEY_VARIABLE = "RECONFSIM_NUMBA_KEY"  # marks a NUMBA_CACHE_DIR as reconfsim's own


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


def _takes_files(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".probe-", dir=folder)
        os.close(fd)
        os.unlink(name)
        return True
    except OSError:
        return False


def use_kernel_cache() -> None:
    """Point numba's cache at this source's folder (module docstring), unless the user set
    ``NUMBA_CACHE_DIR``; set on numba's config too if numba is already loaded."""
    if os.environ.get("NUMBA_CACHE_DIR") and KEY_VARIABLE not in os.environ:
        return
    try:
        key = source_key()
    except OSError:  # sources not readable: numba's default cache, as before
        return
    if os.environ.get(KEY_VARIABLE) == key and os.environ.get("NUMBA_CACHE_DIR"):
        return
    for folder in (cache_dir() / f"numba-{key}",
                   Path(tempfile.gettempdir()) / f"reconfsim-numba-{key}"):
        if _takes_files(folder):
            os.environ["NUMBA_CACHE_DIR"], os.environ[KEY_VARIABLE] = str(folder), key
            numba = sys.modules.get("numba")
            if numba is not None:
                numba.config.CACHE_DIR = str(folder)
            return
