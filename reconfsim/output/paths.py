"""Where a result may go: output paths resolved and checked before anything is simulated, and
scenario names made safe as folder names (see :mod:`reconfsim.output.store` for how it is
written)."""

from __future__ import annotations

import os
import re
from pathlib import Path

from ..core.cache import create_error
from ..core.errors import ReconfsimError
from .store import FIGURES, MANIFEST, SUMMARY, TRAJECTORY

# What a result folder may hold; a run refuses to replace a folder holding anything else.
RESULT_ENTRIES = {TRAJECTORY, SUMMARY, MANIFEST, FIGURES, "replay.html"}
# Path lengths [bytes]: POSIX NAME_MAX is 255 and Linux PATH_MAX 4096; keep room for the staging
# suffix and for the files inside the folder.
MAX_COMPONENT = 200
MAX_PATH = 3800
_TEMPORARY = re.compile(r"^\..+\.tmp\d+$")  # per-file temporaries of older versions


def folder_name(name: str) -> str:
    """A scenario name made safe as one folder name: no separators, NUL or leading dots
    (so no ``..``), at most 100 characters; other characters become ``_``."""
    safe = re.sub(r"[^\w.+-]", "_", name)[:100].lstrip(".")
    return safe or "scenario"


def _first_existing(path: Path) -> Path:
    while not os.path.lexists(path):
        path = path.parent
    return path


def _shown(path) -> str:
    """A path for a message: long ones shortened in the middle."""
    text = str(path)
    return text if len(text) <= 160 else f"{text[:100]}...{text[-40:]}"


def _check_path(path: Path, flag: str) -> Path:
    text = str(path)
    if "\0" in text:
        raise ReconfsimError.at(_shown(repr(text)), flag, "must not contain a NUL byte")
    if not text.strip():
        raise ReconfsimError.at(_shown(repr(text)), flag, "must not be empty")
    resolved = Path(os.path.abspath(path))
    try:
        resolved = resolved.resolve()  # follow symlinks: the staging folder is the target's sibling
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise ReconfsimError.at(_shown(text), flag, f"cannot be resolved: {exc}") from None
    if len(os.fsencode(resolved)) > MAX_PATH:
        raise ReconfsimError.at(_shown(text), flag, f"longer than {MAX_PATH} bytes")
    for part in resolved.parts:
        if len(os.fsencode(part)) > MAX_COMPONENT:
            raise ReconfsimError.at(_shown(text), flag, f"has a component longer than "
                                    f"{MAX_COMPONENT} bytes: {part[:40]}...")
    anchor = _first_existing(resolved.parent)
    if not anchor.is_dir():
        raise ReconfsimError.at(_shown(text), flag, f"{anchor} is a file, not a folder")
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise ReconfsimError.at(_shown(text), flag, f"no permission to write in {anchor}")
    error = create_error(anchor)
    if error is not None:
        raise ReconfsimError.at(_shown(text), flag, f"cannot create files in {anchor} "
                                f"({error.strerror or error})")
    return resolved


def check_out(out: Path, flag: str = "--out") -> Path:
    """The result folder ``out``, resolved and checked before anything is simulated.

    It must be creatable (its first existing ancestor a writable folder), of sane length, and
    absent, empty or a result folder (a run replaces it whole); never the working folder or one
    that holds it.

    Raises:
        ReconfsimError: naming the problem, e.g. ``"FILE is a file, not a folder"``.
    """
    resolved = _check_path(out, flag)
    if resolved == Path.cwd().resolve() or resolved in Path.cwd().resolve().parents:
        raise ReconfsimError.at(_shown(out), flag, "is the working folder or holds it; name a "
                                "folder for this result, e.g. runs/NAME")
    if os.path.lexists(resolved):
        if not resolved.is_dir():
            raise ReconfsimError.at(_shown(out), flag, "exists and is not a folder")
        foreign = sorted(e for e in os.listdir(resolved) if e not in RESULT_ENTRIES
                         and not _TEMPORARY.match(e))
        if foreign:
            raise ReconfsimError.at(_shown(out), flag, f"holds {foreign[0]!r}, which is not part "
                                    "of a result: a run replaces its folder whole; choose "
                                    "another --out or empty it")
        if not os.access(resolved, os.W_OK | os.X_OK):
            raise ReconfsimError.at(_shown(out), flag, "no permission to write in it")
    return resolved


def check_file(path: Path, flag: str) -> Path:
    """A file to write later (``--html``): creatable, of sane length, not a folder (missing
    folders on its path are created when it is written)."""
    resolved = _check_path(path, flag)
    if resolved.is_dir():
        raise ReconfsimError.at(_shown(path), flag, "is a folder; name a file")
    return resolved


def check_folder(path: Path, flag: str) -> Path:
    """A folder to write into later and keep (a sweep's ``--out``: its points, tables and
    figures beside whatever else it holds): creatable, of sane length, a folder if it exists,
    and writable.

    Raises:
        ReconfsimError: naming the problem, e.g. ``"FILE is a file, not a folder"``.
    """
    resolved = _check_path(path, flag)
    if os.path.lexists(resolved):
        if not resolved.is_dir():
            raise ReconfsimError.at(_shown(path), flag, "exists and is not a folder")
        if not os.access(resolved, os.W_OK | os.X_OK):
            raise ReconfsimError.at(_shown(path), flag, "no permission to write in it")
    return resolved
