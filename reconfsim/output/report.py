"""What every kind's summary shares: the package versions that decide a run's numbers, the
motors' saturation (every motor is clipped at its URDF effort [N m]) and the clearance lines of
the printed table."""

from __future__ import annotations

import platform
from importlib import metadata
from typing import Any

import numpy as np

from ..arm.model import Arm


def package_versions(extra: tuple[str, ...] = ()) -> dict[str, str]:
    """Versions of the packages that decide a run's numbers (and of ``extra`` distributions)."""
    out = {"python": platform.python_version()}
    for name in ("reconfsim", "pin", "numpy", "scipy", "numba") + tuple(extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def machine() -> dict[str, object]:
    """What a measurement ran on: the CPU's model name (Linux), its count and the system."""
    import os

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cpus": os.cpu_count(), "system": platform.platform(),
            "python": platform.python_version()}


def motor_saturation(arm: Arm, t: np.ndarray, tau: np.ndarray,
                     effort: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
    """(the figures of :func:`saturation`, the indices of the samples at a limit) for torques
    ``tau`` (N, nv) clipped at ``effort`` (per active joint) [N m]: a clipped torque equals its
    limit exactly (min/max in the kernel, np.clip in a move)."""
    at_limit = np.abs(tau[:, arm.active]) >= effort
    hit = np.flatnonzero(at_limit.any(axis=1))
    names = [arm.joint_names[j] for j in arm.active]
    return {"enabled": True, "active": bool(len(hit)),
            "first_s": float(t[hit[0]]) if len(hit) else None,
            "last_s": float(t[hit[-1]]) if len(hit) else None,
            "samples": int(len(hit)),
            "joints": [n for n, a in zip(names, at_limit.any(axis=0)) if a],
            "effort_Nm": dict(zip(names, effort.tolist()))}, hit


def saturation_text(sat: dict[str, Any]) -> str:
    if not sat["enabled"]:
        return "off (control.saturate = false)"
    if not sat["active"]:
        return "never reached (limits " + ", ".join(
            f"{k} {v:g}" for k, v in sat["effort_Nm"].items()) + " N m)"
    return (f"ACTIVE {sat['first_s']:g}-{sat['last_s']:g} s on {', '.join(sat['joints'])} "
            f"({sat['samples']} samples)")


# Contact intervals listed one per line in the printed summary; the rest are counted.
PRINTED_CONTACTS = 4


def clearance_rows(c: dict | None) -> list[tuple[str, str]]:
    """Clearance minima with their pairs, and a warning line per contact interval."""
    if not c:
        return []

    def cm(entry):
        if entry["min_m"] is None:
            return "none checked"
        return (f"{entry['min_m'] * 100:.1f} cm ({' / '.join(entry['pair'])}, "
                f"t = {entry['at_s']:.2f} s)")

    rows = [("clearance", f"satellite {cm(c['satellite'])}; self {cm(c['self'])}")]
    for contact in c["contacts"][:PRINTED_CONTACTS]:
        rows.append(("CONTACT", f"{' / '.join(contact['bodies'])} from {contact['start_s']:.2f} "
                     f"s to {contact['end_s']:.2f} s, {contact['max_depth_m'] * 100:.1f} cm deep "
                     f"at {contact['deepest_at_s']:.2f} s"))
    if len(c["contacts"]) > PRINTED_CONTACTS:
        rows.append(("CONTACT", f"and {len(c['contacts']) - PRINTED_CONTACTS} more intervals "
                     "(summary.json: clearance.contacts)"))
    return rows
