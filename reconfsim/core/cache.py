"""Where reconfsim keeps what it can recompute: expanded URDFs and numba's compiled kernels.

numba's own cache (``__pycache__`` beside each module) checks only the file of the function it
loads, not the files of the compiled functions it calls: after an edit or a ``git pull`` of an
editable install that changes ``control.py`` alone, the cached kernels of ``rates.py`` would run
the old law. So the kernels go to a folder named by a hash of the package's modules that compile
kernels (those that use ``njit``; a kernel calls only kernels): a changed kernel source is a new
folder, compiled afresh once (20-30 s); folders unused for :data:`UNUSED_DAYS` are removed. The
folder is the first of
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

PACKAGE = Path(__file__).resolve().parents[1]  # reconfsim/
KEY_VARIABLE = "RECONFSIM_NUMBA_KEY"  # marks a NUMBA_CACHE_DIR as reconfsim's own
UNUSED_DAYS = 14  # a kernel folder not used for this long is removed when another is chosen


def cache_dir() -> Path:
    """``$RECONFSIM_CACHE``, or ``$XDG_CACHE_HOME/reconfsim`` (default ``~/.cache/reconfsim``)."""
    root = os.environ.get("RECONFSIM_CACHE")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "reconfsim"


def source_key(package: Path = PACKAGE, kernels_only: bool = False) -> str:
    """sha256 (16 hex digits) of the names and bytes of the package's modules (with
    ``kernels_only``, of those that compile numba kernels)."""
    h = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        text = path.read_bytes()
        if kernels_only and b"njit" not in text:
            continue
        h.update(path.relative_to(package).as_posix().encode() + b"\0" + text + b"\0")
    return h.hexdigest()[:16]


def _prune(folder: Path, key: str) -> None:
    """Mark ``folder`` (named PREFIX + key) used now; remove the folders PREFIX + another key
    beside it that were not used for UNUSED_DAYS."""
    import re
    import shutil
    import time

    prefix = folder.name[:-len(key)]
    other_key = re.compile(re.escape(prefix) + "[0-9a-f]{16}")
    try:
        os.utime(folder)
        old = time.time() - UNUSED_DAYS * 86400
        for other in folder.parent.iterdir():
            if (other != folder and other_key.fullmatch(other.name) and other.is_dir()
                    and other.stat().st_mtime < old):
                shutil.rmtree(other, ignore_errors=True)
    except OSError:  # another process pruned it first, or the folder is read-only
        pass


def create_error(folder: Path) -> OSError | None:
    """Why no file can be created in the existing ``folder``, or None: an empty file is created
    and removed, since permissions do not tell a file system that takes no new files (/proc,
    /sys, a read-only mount: root may "write" there)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".reconfsim-probe-", dir=folder)
    except OSError as exc:
        return exc
    os.close(fd)
    os.unlink(name)
    return None


def _takes_files(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return create_error(folder) is None


def use_kernel_cache() -> None:
    """Point numba's cache at this source's folder (module docstring), unless the user set
    ``NUMBA_CACHE_DIR``; set on numba's config too if numba is already loaded."""
    if os.environ.get("NUMBA_CACHE_DIR") and KEY_VARIABLE not in os.environ:
        return
    try:
        key = source_key(kernels_only=True)
    except OSError:  # sources not readable: numba's default cache, as before
        return
    if os.environ.get(KEY_VARIABLE) == key and os.environ.get("NUMBA_CACHE_DIR"):
        return
    for folder in (cache_dir() / f"numba-{key}",
                   Path(tempfile.gettempdir()) / f"reconfsim-numba-{key}"):
        if _takes_files(folder):
            _prune(folder, key)
            os.environ["NUMBA_CACHE_DIR"], os.environ[KEY_VARIABLE] = str(folder), key
            numba = sys.modules.get("numba")
            if numba is not None:
                numba.config.CACHE_DIR = str(folder)
            return


# Said on stdout before a kind's first run in a kernel folder: the wait is otherwise silent.
COMPILING = ("compiling numerical kernels, once per version of reconfsim and per kind of run: "
             "~30 s (later runs load them in a fraction of a second)")


def compile_stamp(kind: str) -> Path | None:
    """The file that marks ``kind``'s kernels as compiled into numba's cache folder (a run of
    that kind completed its first pass there), or None without a cache folder. Per checkout:
    numba indexes its cache by each source file's path, so a second checkout of the same
    sources (same folder) compiles again, and says so."""
    folder = os.environ.get("NUMBA_CACHE_DIR")
    if not folder:
        return None
    where = hashlib.sha256(str(PACKAGE).encode()).hexdigest()[:12]
    return Path(folder) / f".compiled-{kind}-{where}"


def announce_compile(kind: str) -> Path | None:
    """Print :data:`COMPILING` if ``kind`` has not compiled in this folder; returns the stamp to
    :func:`mark_compiled` once the run's kernels all ran (None: nothing to mark)."""
    stamp = compile_stamp(kind)
    if stamp is None or stamp.exists():
        return None
    print(COMPILING, flush=True)
    return stamp


def mark_compiled(stamp: Path | None) -> None:
    if stamp is not None:
        try:
            stamp.touch()
        except OSError:  # a read-only folder: the message shows again, nothing else changes
            pass
