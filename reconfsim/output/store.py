"""Result folders that are complete or absent, and the one reader that checks them.

Write protocol: a run writes into a hidden sibling staging folder ``.OUT.staging-PID``
(``trajectory.npz``, ``figures/``, ``summary.json``, and last ``manifest.json``, which lists every
file with its size and SHA-256), flushes it to disk and then swaps it with ``OUT`` in one atomic
step (Linux ``renameat2(RENAME_EXCHANGE)``; where that is missing, two renames between which
``OUT`` is briefly absent) and deletes the old result. A kill at any instant therefore leaves the
old complete result, the new complete result, or (before the first result) no folder; what a
killed run leaves behind is a hidden sibling that the next run into the same ``OUT`` removes.
A new run replaces ``OUT`` whole: no figure of an older run survives.

:func:`read_result` is the one reader of result folders (``replay``, the viewer, notebooks,
sweeps): it refuses, in one line naming the bad file, a folder without a valid manifest, a file
whose size or checksum differs from it, a summary that is not strict JSON and a trajectory whose
arrays do not fit together.
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import json
import math
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core import checkpoints
from ..core.errors import ReconfsimError

TRAJECTORY, SUMMARY, MANIFEST = "trajectory.npz", "summary.json", "manifest.json"
FIGURES = "figures"
FORMAT = "reconfsim-result/1"
_SIBLING = re.compile(r"^\.(?P<name>.+)\.(?:staging|old)-(?P<pid>\d+)$")
# per-sample arrays of trajectory.npz: their first dimension is the sample count
_PER_SAMPLE = ("q", "v", "tau", "psi", "psi_hat", "phi", "dock_wrench", "sigma_min_A_theta",
               "sigma_min_A_psi", "kinetic_energy", "closure_residual", "closure_wrench")
# psi is checked after with_psi derives it (the file leaves it out)
_REQUIRED = ("t", "q", "v", "joint_names", "passive_names", "psi", "dock_pose", "model_urdf",
             "locked_joints", "locked_values")
# a mechanism's result (mode = "mechanism") has no arm: no passive joints, dock or locks
_REQUIRED_MECHANISM = ("t", "q", "v", "joint_names", "model_urdf")


def passive_columns(arrays: dict[str, np.ndarray]) -> np.ndarray | None:
    """psi (N, k): q's columns of the passive joints, labelled by ``passive_names`` (the
    canonical arm's L1 alpha1 L2 alpha2, another arm's joint names) and named through
    ``arm_description``; None when the arrays do not say (a mechanism's, an older file's)."""
    if not {"q", "joint_names", "passive_names", "arm_description"} <= set(arrays):
        return None
    from ..arm.description import from_json

    try:
        desc = from_json(str(arrays["arm_description"]))
        joint_of = dict(zip(desc.labels, desc.passive_joints))
        names = [str(n) for n in arrays["joint_names"]]
        index = [names.index(joint_of[str(n)]) for n in arrays["passive_names"]]
    except (ValueError, KeyError, TypeError):
        return None
    q = np.asarray(arrays["q"])
    return q[:, index] if q.ndim == 2 and q.shape[1] == len(names) else None


def with_psi(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays with ``psi`` (derived from q when the file does not store it: it is q's passive
    columns, so ``trajectory.npz`` leaves it out)."""
    if "psi" not in arrays:
        psi = passive_columns(arrays)
        if psi is not None:
            arrays = {**arrays, "psi": psi}
    return arrays


# --- atomic files -----------------------------------------------------------------------------
def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def write_bytes_atomic(path: Path, write) -> None:
    """Call ``write(file)`` on a temporary file next to ``path``, then rename it to ``path``."""
    tmp = _tmp(path)
    try:
        with open(tmp, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_json(path: Path, obj: Any) -> None:
    """Atomic, strict JSON (non-finite numbers as null, listed under ``"non_finite"``)."""
    text = strict_json(obj)
    write_bytes_atomic(path, lambda fh: fh.write(text.encode()))


# --- strict JSON ----------------------------------------------------------------------------------
def strict_json(obj: Any) -> str:
    """JSON text with every non-finite float written as null; if ``obj`` is a table, the keys so
    nulled are listed under ``"non_finite"`` with their value (``"nan"``, ``"inf"``)."""
    reasons: dict[str, str] = {}

    def clean(x: Any, where: str) -> Any:
        if isinstance(x, dict):
            return {k: clean(v, f"{where}.{k}" if where else str(k)) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v, f"{where}[{i}]") for i, v in enumerate(x)]
        if isinstance(x, np.ndarray):
            return clean(x.tolist(), where)
        if isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float) and not math.isfinite(x):
            reasons[where] = str(x)
            return None
        return x

    cleaned = clean(obj, "")
    if reasons and isinstance(cleaned, dict):
        cleaned["non_finite"] = {**cleaned.get("non_finite", {}), **reasons}
    return json.dumps(cleaned, indent=2, allow_nan=False) + "\n"


def _strict_loads(text: str) -> Any:
    def refuse(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


# --- writing --------------------------------------------------------------------------------------
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_tree(path: Path) -> None:
    """Delete a folder, its manifest first, so a kill midway leaves it recognisably incomplete."""
    try:
        (path / MANIFEST).unlink()
    except (FileNotFoundError, NotADirectoryError):
        pass
    shutil.rmtree(path, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class Staging:
    """The staging folder of one result: write into :attr:`path`, then :meth:`commit`.

    Args:
        out: the result folder, as returned by :func:`reconfsim.output.paths.check_out`.
    """

    def __init__(self, out: Path):
        self.out = Path(out)
        self.path = self.out.parent / f".{self.out.name}.staging-{os.getpid()}"
        self._created: list[Path] = []

    def create(self) -> "Staging":
        """Make the (empty) staging folder and any missing parents; remove stale siblings that
        runs killed earlier left for the same ``out``."""
        missing = []
        parent = self.out.parent
        while not parent.exists():
            missing.append(parent)
            parent = parent.parent
        for folder in reversed(missing):
            try:
                folder.mkdir()
            except FileExistsError:
                continue
            self._created.append(folder)
        self.clean_stale()
        self.path.mkdir()
        checkpoints.reached("staged")
        return self

    def clean_stale(self) -> list[Path]:
        """Delete ``.OUT.staging-PID`` and ``.OUT.old-PID`` folders whose process has ended."""
        removed = []
        for entry in os.scandir(self.out.parent):
            match = _SIBLING.match(entry.name)
            if match and match["name"] == self.out.name and int(match["pid"]) != os.getpid() \
                    and not _alive(int(match["pid"])):
                _remove_tree(Path(entry.path))
                removed.append(Path(entry.path))
        return removed

    def write_trajectory(self, arrays: dict[str, np.ndarray]) -> None:
        """``trajectory.npz``, deflated at zlib's level 1: lossless, 28 % smaller (the unfold's
        1.93 MB to 1.40 MB, 1.29 MB without psi) for 0.04 s; level 6, np.savez_compressed's, gains 1 % more in twice
        the time. np.load reads it as any .npz. ``psi``, q's passive columns, is not stored
        (:func:`with_psi` gives it back; :func:`read_result` does)."""
        import zipfile

        from numpy.lib import format as npy

        psi = passive_columns(arrays)
        if psi is not None and "psi" in arrays and np.array_equal(psi, arrays["psi"]):
            arrays = {k: v for k, v in arrays.items() if k != "psi"}  # not stored twice
        with zipfile.ZipFile(self.path / TRAJECTORY, "w", zipfile.ZIP_DEFLATED,
                             compresslevel=1) as archive:
            for name, value in arrays.items():
                with archive.open(f"{name}.npy", "w", force_zip64=True) as fh:
                    npy.write_array(fh, np.asanyarray(value), allow_pickle=False)
        checkpoints.reached("wrote-trajectory")

    def write_summary(self, summary: dict[str, Any]) -> None:
        (self.path / SUMMARY).write_text(strict_json(summary), encoding="utf-8")
        checkpoints.reached("wrote-summary")

    def commit(self) -> Path:
        """Write the manifest (the completeness marker), flush, and swap the folder into place.

        Returns:
            ``out``, now holding the new result.
        """
        files = {}
        for path in sorted(p for p in self.path.rglob("*") if p.is_file()):
            rel = path.relative_to(self.path).as_posix()
            if path.name.startswith("."):  # an interrupted figure's temporary file
                path.unlink()
                continue
            files[rel] = {"bytes": path.stat().st_size, "sha256": _sha256(path)}
            _fsync(path)
        manifest = {"format": FORMAT, "complete": True, "files": files}
        (self.path / MANIFEST).write_text(json.dumps(manifest, indent=2, allow_nan=False) + "\n",
                                          encoding="utf-8")
        _fsync(self.path / MANIFEST)
        _fsync(self.path)
        checkpoints.reached("wrote-manifest")
        if not os.path.lexists(self.out):
            os.rename(self.path, self.out)
        elif _exchange(self.path, self.out):
            _remove_tree(self.path)  # the old result, now at the staging path
        else:
            old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
            os.rename(self.out, old)
            os.rename(self.path, self.out)
            _remove_tree(old)
        _fsync(self.out.parent)
        checkpoints.reached("committed")
        return self.out

    def discard(self) -> None:
        """Remove the staging folder and the parents :meth:`create` made (if still empty)."""
        _remove_tree(self.path)
        for folder in reversed(self._created):
            try:
                folder.rmdir()
            except OSError:
                break


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# --- reading --------------------------------------------------------------------------------------
@dataclass
class Result:
    """A checked result folder.

    Attributes:
        path: the folder.
        arrays: every array of ``trajectory.npz`` (see README.md, "Result files").
        summary: ``summary.json``.
        manifest: ``manifest.json``: the files with their sizes and SHA-256.
    """

    path: Path
    arrays: dict[str, np.ndarray]
    summary: dict[str, Any]
    manifest: dict[str, Any]

    @property
    def partial(self) -> bool:
        return bool(self.summary.get("partial", False))


def read_result(folder: Path, key: str = "result") -> Result:
    """Read a result folder after checking it against its manifest.

    Args:
        folder: the result folder.
        key: what the caller is doing, for the message (e.g. ``"replay"``).

    Raises:
        ReconfsimError: one line naming the folder or the bad file: missing, incomplete (no
            manifest: a run stopped while writing it, or an older reconfsim wrote it), truncated,
            changed, not strict JSON, or with arrays that do not fit together.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ReconfsimError.at(str(folder), key, "no such result folder")
    manifest_path = folder / MANIFEST
    if not manifest_path.is_file():
        what = ("incomplete: it has no manifest.json (a run stopped while writing it, or a "
                "reconfsim before 0.2 wrote it); run it again" if (folder / TRAJECTORY).exists()
                else "not a result folder: no manifest.json (write one with: python -m "
                "reconfsim run --out DIR)")
        raise ReconfsimError.at(str(folder), key, what)
    try:
        manifest = _strict_loads(manifest_path.read_text(encoding="utf-8"))
        files = manifest["files"]
        if manifest.get("format") != FORMAT or not isinstance(files, dict) or \
                manifest.get("complete") is not True:
            raise ValueError(f"not a {FORMAT} manifest")
        expected = {name: (int(f["bytes"]), str(f["sha256"])) for name, f in files.items()}
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise ReconfsimError.at(str(manifest_path), key, f"damaged manifest: {exc}") from None
    for name in (TRAJECTORY, SUMMARY):
        if name not in expected:
            raise ReconfsimError.at(str(manifest_path), key, f"does not list {name}")
    for name, (size, digest) in expected.items():
        path = folder / name
        if not path.is_file():
            raise ReconfsimError.at(str(path), key, "missing (the manifest lists it)")
        actual = path.stat().st_size
        if actual != size:
            raise ReconfsimError.at(str(path), key, f"damaged: {actual} bytes, the manifest "
                                    f"says {size} (truncated or overwritten)")
        if _sha256(path) != digest:
            raise ReconfsimError.at(str(path), key, "damaged: its SHA-256 differs from the "
                                    "manifest's (the file changed after the run wrote it)")
    summary_path = folder / SUMMARY
    try:
        summary = _strict_loads(summary_path.read_text(encoding="utf-8"))
        if not isinstance(summary, dict) or not isinstance(summary.get("partial"), bool):
            raise ValueError("not a run summary (no boolean 'partial')")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ReconfsimError.at(str(summary_path), key, f"unreadable summary: {exc}") from None
    arrays = _read_npz(folder / TRAJECTORY, key, summary.get("mode") == "mechanism")
    n = len(arrays["t"])
    if summary.get("samples") not in (None, n):
        raise ReconfsimError.at(str(summary_path), key, f"says {summary['samples']} samples, "
                                f"{TRAJECTORY} holds {n}")
    return Result(folder, arrays, summary, manifest)


def _read_npz(path: Path, key: str, mechanism: bool = False) -> dict[str, np.ndarray]:
    import zipfile
    import zlib

    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise ReconfsimError.at(str(path), key, f"unreadable trajectory: {exc}") from None
    if not mechanism:
        arrays = with_psi(arrays)
    missing = [k for k in (_REQUIRED_MECHANISM if mechanism else _REQUIRED) if k not in arrays]
    if missing:
        raise ReconfsimError.at(str(path), key, f"lacks the arrays {', '.join(missing)}")
    t = arrays["t"]
    n = len(t) if t.ndim == 1 else 0
    if n == 0:
        raise ReconfsimError.at(str(path), key, f"t must be a non-empty 1-D array, got shape "
                                f"{t.shape}")
    nq = len(arrays["joint_names"])
    for name in _PER_SAMPLE:
        if name in arrays and (arrays[name].ndim == 0 or len(arrays[name]) != n):
            raise ReconfsimError.at(str(path), key, f"{name} has shape {arrays[name].shape}, "
                                    f"not {n} samples as t")
    dock = arrays.get("dock_pose", np.eye(4))
    if arrays["q"].shape[:1] != (n,) or (not mechanism and arrays["q"].shape != (n, nq)) \
            or dock.shape != (4, 4):
        raise ReconfsimError.at(str(path), key, f"inconsistent arrays: q {arrays['q'].shape} "
                                f"for {nq} joints, dock_pose {dock.shape}")
    return arrays
