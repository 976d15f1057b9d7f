"""A scenario's ``[timed_path]``: a timed setpoint and its feedforward, as ``plan --time-optimal
--write`` writes it (:mod:`reconfsim.planning.time_optimal`), read and checked once at load. The
torques' limits need the model: ``docked.experiment.timed_path`` checks them.

Keys: t = [knot times, s] from 0, increasing; psi, rate = {label = [one per knot]} [m, rad],
[m/s, rad/s], from ``[initial]`` at rest to ``[target]`` at rest; torque_start, torque_end =
{motor = [one per interval]} [N m]; force_start, force_end = {label = [one per interval]} [N,
N m] (the generalized force on psi the torques give).
"""

from __future__ import annotations

from ..arm.description import ArmDescription
from ..core.errors import ReconfsimError
from ..core.validation import ArrayTable, Fields, Number, Numbers, Table

TIMED_PATH = Table({"t": Numbers(Number((0.0, 1e7)), what="times [s]"),
                    "psi": ArrayTable(Number((-100.0, 100.0)), "unknown coordinate"),
                    "rate": ArrayTable(Number((-1e3, 1e3)), "unknown coordinate"),
                    "torque_start": ArrayTable(Number((-1e6, 1e6)), "unknown motor"),
                    "torque_end": ArrayTable(Number((-1e6, 1e6)), "unknown motor"),
                    "force_start": ArrayTable(Number((-1e6, 1e6)), "unknown coordinate"),
                    "force_end": ArrayTable(Number((-1e6, 1e6)), "unknown coordinate")})
MAX_KNOTS = 100_000     # of a timed path (each takes ~0.2 kB in the file)
KNOT_TOL = 1e-9         # a timed path's ends against [initial] and [target] [m, rad]; at rest


def read_timed_path(top: Fields, mode: str, psi0: dict, target: dict, unlocked: tuple[str, ...],
                arm: ArmDescription) -> dict | None:
    """``[timed_path]``: knots from 0, increasing, at most MAX_KNOTS; from psi0 at rest to the
    target at rest (to KNOT_TOL); exclusive with a speed limit (the quintic path)."""
    if "timed_path" not in top:
        return None
    src, table = top.src, top.table("timed_path")
    if mode != "reconfigure":
        raise ReconfsimError.at(src, "timed_path", f"only with mode = \"reconfigure\", got "
                                f"mode = {mode!r}")
    if "speed_limit" in top.table("target"):
        raise ReconfsimError.at(src, "timed_path", "not with target.speed_limit (two setpoint "
                                "paths); allowed: one of them")
    keys = ("t", "psi", "rate", "torque_start", "torque_end", "force_start", "force_end")
    missing = [k for k in keys if k not in table]
    if missing:
        raise ReconfsimError.at(src, "timed_path", "needs " + ", ".join(keys) + "; missing "
                                + ", ".join(missing))
    t = table.read("t")
    if not 2 <= len(t) <= MAX_KNOTS:
        raise ReconfsimError.at(src, "timed_path.t", f"must hold 2 to {MAX_KNOTS} times, got "
                                f"{len(t)}")
    if t[0] != 0.0:
        raise ReconfsimError.at(src, "timed_path.t[0]", f"must be 0, got {t[0]:g}")
    for i in range(1, len(t)):
        if not t[i] > t[i - 1]:
            raise ReconfsimError.at(src, f"timed_path.t[{i}]", f"must be > t[{i - 1}] = "
                                    f"{t[i - 1]:g} s (increasing), got {t[i]:g}")
    n = len(t)
    out = {"t": t}
    for key, names, count in (("psi", unlocked, n), ("rate", unlocked, n),
                              ("torque_start", arm.active, n - 1),
                              ("torque_end", arm.active, n - 1),
                              ("force_start", unlocked, n - 1), ("force_end", unlocked, n - 1)):
        out[key] = table.read(key, None, names, count)
    for name in unlocked:
        for i, want, what in ((0, psi0[name], "initial.psi"), (n - 1, target[name],
                                                               "target.psi")):
            got = out["psi"][name][i]
            if abs(got - want) > KNOT_TOL:
                raise ReconfsimError.at(src, f"timed_path.psi.{name}[{i}]", f"must equal "
                                        f"{what}.{name} = {want!r}, got {got!r}")
            if abs(out["rate"][name][i]) > KNOT_TOL:
                raise ReconfsimError.at(src, f"timed_path.rate.{name}[{i}]", "must be 0 (the "
                                        f"path starts and ends at rest), got "
                                        f"{out['rate'][name][i]!r}")
    return out
