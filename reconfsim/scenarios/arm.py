"""Scenario files: TOML -> a frozen :class:`Scenario`, validated once at load.

Every table and key is optional unless noted; unknown keys are errors. SI units, radians.
``--scenario`` takes a built-in name (a ``.toml`` shipped in ``reconfsim/scenario_files``) or a path.
Schema (see README.md for the full example)::

    name, description, mode = "reconfigure" | "free", unlock = ["cyl1", "cyl2"],
    on_collision = "warn" | "stop"
    [model]      xacro argument overrides, e.g. tube_density = 2.0
    [initial]    theta = [6 x rad], psi = {L1, alpha1, L2, alpha2}
    [target]     psi = {...}  (reconfigure: required, the unlocked coordinates only),
                 waypoints = [{...}, ...] (passed in order before psi), speed_limit = number or
                 {...} [m/s, rad/s] (a quintic setpoint path; without it: a step to psi)
    [control]    kp, kd: a number or a table per coordinate; printed_sign = false;
                 saturate = true (clip each motor at its URDF effort),
                 self_motion_damping = 3.0 [N m s/rad] (when the dock and closures leave the
                 arm a self-motion, r < n: the joint damping of the motions that keep psi still)
    [estimator]  gain [1/s] (K_omega = gain I_r), initial_error = {...}
    [free]       kinetic_energy [J], psi_rate = {...} (the direction of the initial rates)
    [sim]        duration [s], integrator = "rk4" | "adaptive" | "radau", dt [s], rtol, atol,
                 max_step [s],
                 gravity = [3 x m/s^2], drift_compensation = true
    [dock]       directions = subset of ["x", "y", "z", "rx", "ry", "rz"]
    [[closure]]  further loop closures after the dock, each held where it is at the initial
                 configuration: frame (a frame of the arm), to (a frame, or none: the world),
                 kind = "point" | "weld", directions, name (see reconfsim.chain.closures)

Every value is checked here, once: its structure (a number, an array of strings, a table of
numbers, ...), finiteness, and the physical bounds of :data:`BOUNDS` and :data:`MODEL_BOUNDS`, so
that any malformed value becomes one :class:`ReconfsimError` naming the file, the key and what is
allowed. The joint ranges and the initial singularity test need the model: ``experiment.prepare``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ..arm.control import SELF_MOTION_DAMPING
from ..arm.dock import DIRECTIONS, check_counts, direction_rows
from ..arm.model import (CANONICAL_PSI0, CYLINDERS, canonical_theta0, default_model_path,
                         xacro_defaults)
from ..chain.stepping import INTEGRATORS
from ..core.errors import ReconfsimError
from ..core.validation import (  # noqa: F401
    BOOLEAN,
    BOUNDS,
    MODEL_BOUNDS,
    NUMBER,
    NUMBER_OR_TABLE,
    NUMBER_TABLE,
    NUMBERS,
    ON_COLLISION,
    RTOL_RANGE,
    SIM_SCHEMA,
    STRING,
    STRINGS,
    TABLES,
    TABLES_OF_NUMBERS,
    check_keys,
    is_number,
    number,
    parse_override,
    parse_toml,
    show,
    text,
)

PSI_NAMES = tuple(name for pairs in CYLINDERS.values() for name, _ in pairs)  # L1 alpha1 L2 alpha2
MODES = ("reconfigure", "free")


SCHEMA: dict[str, Any] = {
    "name": STRING, "description": STRING, "mode": STRING, "unlock": STRINGS,
    "on_collision": STRING,
    "model": NUMBER_TABLE,
    "initial": {"theta": NUMBERS, "psi": NUMBER_TABLE},
    "target": {"psi": NUMBER_TABLE, "waypoints": TABLES_OF_NUMBERS,
               "speed_limit": NUMBER_OR_TABLE},
    "control": {"kp": NUMBER_OR_TABLE, "kd": NUMBER_OR_TABLE, "printed_sign": BOOLEAN,
                "saturate": BOOLEAN, "self_motion_damping": NUMBER},
    "estimator": {"gain": NUMBER, "initial_error": NUMBER_TABLE},
    "free": {"kinetic_energy": NUMBER, "psi_rate": NUMBER_TABLE},
    "sim": SIM_SCHEMA,
    "dock": {"directions": STRINGS},
    "closure": TABLES,
}
CLOSURE_KEYS = {"name": STRING, "frame": STRING, "to": STRING, "kind": STRING,
                "directions": STRINGS}

MAX_NAME = 100          # characters of a scenario name (it names the result folder)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. psi-valued fields map psi names (``L1`` ...) to values.

    Attributes:
        source: the file it came from (named in every error message).
        theta0: initial active angles th1..th6 [rad].
        psi0: initial passive coordinates, all four [m, rad] (locked ones stay there).
        target: targets of the unlocked coordinates [m, rad].
        kp, kd: PD gains per unlocked coordinate [N/m, N m/rad], [N s/m, N m s/rad].
        saturate: clip each motor torque at its URDF ``effort`` [N m].
        self_motion_damping: d of the law's -d N_theta theta' when r < n [N m s/rad].
        estimator_gain: K_omega = gain * I_r [1/s].
        initial_error: psi_hat(0) - psi(0) per unlocked coordinate [m, rad].
        kinetic_energy: free mode: K0 [J]; psi_rate: the direction of psi'(0) (scaled to K0).
        duration, dt [s]; integrator in :data:`INTEGRATORS`; rtol, atol, max_step [s] (None:
            the method's default, :data:`METHOD_DEFAULTS`).
        gravity: [m/s^2] in B; directions: the constrained EE directions.
        closures: further closures after the dock, each a dict (name, frame, to, kind,
            directions), held where they are at the initial configuration.
        on_collision: "warn" (contacts are reported) or "stop" (the run also stops, partial).
        waypoints: intermediate setpoints, each a full psi dict of the unlocked coordinates
            (a coordinate left out holds its previous value); speed_limit: per unlocked
            coordinate [m/s, rad/s]; empty: a step to ``target``.
    """

    name: str
    source: str
    description: str = ""
    mode: str = "reconfigure"
    unlock: tuple[str, ...] = ("cyl1", "cyl2")
    model_args: dict = field(default_factory=dict)
    theta0: tuple[float, ...] = tuple(canonical_theta0())
    psi0: dict = field(default_factory=lambda: dict(CANONICAL_PSI0))
    target: dict = field(default_factory=dict)
    kp: dict = field(default_factory=dict)
    kd: dict = field(default_factory=dict)
    printed_sign: bool = False
    saturate: bool = True
    self_motion_damping: float = SELF_MOTION_DAMPING
    estimator_gain: float = 10.0
    initial_error: dict = field(default_factory=dict)
    kinetic_energy: float = 0.032
    psi_rate: dict = field(default_factory=dict)
    duration: float = 80.0
    integrator: str = "radau"
    dt: float = 0.005
    rtol: float | None = None
    atol: float | None = None
    max_step: float | None = None
    drift_compensation: bool = True
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    directions: tuple[str, ...] = DIRECTIONS
    on_collision: str = "warn"
    waypoints: tuple = ()
    speed_limit: dict = field(default_factory=dict)
    closures: tuple = ()

    @property
    def unlocked_names(self) -> tuple[str, ...]:
        """The psi names of the unlocked cylinders, in psi order."""
        return tuple(n for c in CYLINDERS if c in self.unlock for n, _ in CYLINDERS[c])


# Bounds that keep a run finite in memory and time: samples held in memory (states and
# diagnostics take ~0.5 kB each), integrator steps between two samples, and relative tolerances
# (below 100 eps the error control only sees round-off; at 1 or above it controls nothing).
MAX_SAMPLES = 2e7
MAX_STEPS_PER_SAMPLE = 1000


def _finite(src: str, key: str, value: Any, bounds: tuple[float, float] | None = None) -> float:
    """A finite float within ``bounds`` (default: ``BOUNDS`` of the key or of its table)."""
    if bounds is None:
        bounds = BOUNDS.get(key) or BOUNDS.get(key.rsplit(".", 1)[0]) or \
            BOUNDS.get(key.split("[", 1)[0])
    return number(src, key, value, bounds)


def _psi_table(src: str, key: str, table: dict, allowed: tuple[str, ...]) -> dict:
    out = {}
    for name, value in table.items():
        if name not in allowed:
            hint = (f"; {name} belongs to a locked cylinder" if name in PSI_NAMES else "")
            raise ReconfsimError.at(src, f"{key}.{name}", "not allowed here" + hint +
                                    "; allowed: " + ", ".join(allowed))
        out[name] = _finite(src, f"{key}.{name}", value)
    return out


def _gains(src: str, key: str, value: Any, names: tuple[str, ...], default: float) -> dict:
    if value is None:
        return {n: default for n in names}
    if isinstance(value, dict):
        gains = {n: default for n in names}
        gains.update(_psi_table(src, key, value, names))
    else:
        gains = {n: _finite(src, key, value) for n in names}
    for n, g in gains.items():
        if g < 0:
            raise ReconfsimError.at(src, key, f"gains must be >= 0, got {n} = {g:g}")
    return gains


def from_dict(raw: dict, src: str, default_name: str = "scenario") -> Scenario:
    """Validate a parsed scenario table (see the module docstring for the schema)."""
    check_keys(raw, SCHEMA, src, "")
    mode = raw.get("mode", "reconfigure")
    if mode not in MODES:
        raise ReconfsimError.at(src, "mode", f"must be one of {', '.join(MODES)}, mechanism; "
                                f"got {mode!r}")
    name = raw.get("name", default_name)
    text(src, "name", name, MAX_NAME)
    text(src, "description", raw.get("description", ""), 2000)
    unlock = raw.get("unlock", ["cyl1", "cyl2"])
    if not unlock:
        raise ReconfsimError.at(src, "unlock", "must name at least one cylinder (there is "
                                "nothing to move otherwise); allowed: " + ", ".join(CYLINDERS))
    for c in unlock:
        if c not in CYLINDERS:
            raise ReconfsimError.at(src, "unlock", f"unknown cylinder {c!r}; allowed: "
                                    + ", ".join(CYLINDERS))
    if len(set(unlock)) != len(unlock):
        raise ReconfsimError.at(src, "unlock", f"cylinders must be distinct, got {unlock}")
    unlocked = tuple(n for c in CYLINDERS if c in unlock for n, _ in CYLINDERS[c])
    on_collision = raw.get("on_collision", "warn")
    if on_collision not in ON_COLLISION:
        raise ReconfsimError.at(src, "on_collision", f"must be one of {', '.join(ON_COLLISION)}"
                                f", got {on_collision!r}")

    model_args = dict(raw.get("model", {}))
    allowed_args = xacro_defaults(default_model_path())
    for k, v in model_args.items():
        if k not in allowed_args:
            raise ReconfsimError.at(src, f"model.{k}", "unknown model argument; allowed: "
                                    + ", ".join(sorted(allowed_args)))
        model_args[k] = _finite(src, f"model.{k}", v, MODEL_BOUNDS.get(k))

    initial = raw.get("initial", {})
    theta0 = initial.get("theta", list(canonical_theta0()))
    if len(theta0) != 6:
        raise ReconfsimError.at(src, "initial.theta", f"must hold 6 angles [rad], got "
                                f"{len(theta0)}")
    theta0 = tuple(_finite(src, f"initial.theta[{i}]", x) for i, x in enumerate(theta0))
    psi0 = dict(CANONICAL_PSI0)
    psi0.update(_psi_table(src, "initial.psi", initial.get("psi", {}), PSI_NAMES))

    target: dict = {}
    if mode == "reconfigure":
        if "target" not in raw or "psi" not in raw["target"]:
            raise ReconfsimError.at(src, "target.psi", "required: targets of the unlocked "
                                    "coordinates " + ", ".join(unlocked))
        target = {n: psi0[n] for n in unlocked}
        target.update(_psi_table(src, "target.psi", raw["target"]["psi"], unlocked))
    elif "target" in raw:
        raise ReconfsimError.at(src, "target", "not used in mode 'free'")
    waypoints, speed_limit = _path(raw.get("target", {}), src, psi0, unlocked)

    control = raw.get("control", {})
    kp = _gains(src, "control.kp", control.get("kp"), unlocked, 5.0)
    kd = _gains(src, "control.kd", control.get("kd"), unlocked, 30.0)
    damping = _finite(src, "control.self_motion_damping",
                      control.get("self_motion_damping", SELF_MOTION_DAMPING))
    est = raw.get("estimator", {})
    gain = _finite(src, "estimator.gain", est.get("gain", 10.0))
    if gain < 0:
        raise ReconfsimError.at(src, "estimator.gain", f"must be >= 0 [1/s], got {gain:g}")
    initial_error = {n: 0.0 for n in unlocked}
    initial_error.update(_psi_table(src, "estimator.initial_error",
                                    est.get("initial_error", {}), unlocked))

    free = raw.get("free", {})
    kinetic_energy = _finite(src, "free.kinetic_energy", free.get("kinetic_energy", 0.032))
    if not kinetic_energy > 0:
        raise ReconfsimError.at(src, "free.kinetic_energy", f"must be > 0 [J], got "
                                f"{kinetic_energy:g}")
    psi_rate = {n: 1.0 if n.startswith("L") else 0.1 for n in unlocked}
    if "psi_rate" in free:
        psi_rate = {n: 0.0 for n in unlocked}
        psi_rate.update(_psi_table(src, "free.psi_rate", free["psi_rate"], unlocked))
    if mode == "free" and not any(psi_rate.values()):
        raise ReconfsimError.at(src, "free.psi_rate", "must not be all zero")
    if any(psi_rate.values()):  # a direction: scaled to max |.| = 1, so 1e-320 is one too
        largest = max(abs(x) for x in psi_rate.values())
        psi_rate = {n: x / largest for n, x in psi_rate.items()}

    sim = raw.get("sim", {})
    numbers = {}
    for key, default in (("duration", 80.0), ("dt", 0.005), ("rtol", None), ("atol", None),
                         ("max_step", None)):
        if key not in sim and default is None:
            numbers[key] = None  # the integrator's own default
            continue
        value = sim.get(key, default)
        if key == "max_step" and isinstance(value, float) and value == math.inf:
            numbers[key] = value  # no limit: Radau's default
            continue
        # the usual mistake, said plainly (NaN falls through to "must be finite")
        if is_number(value) and value == value and not value > 0:
            raise ReconfsimError.at(src, f"sim.{key}", f"must be > 0, got {show(value)}")
        numbers[key] = _finite(src, f"sim.{key}", value,
                               RTOL_RANGE if key == "rtol" else None)
    if numbers["dt"] > numbers["duration"]:
        raise ReconfsimError.at(src, "sim.dt", f"must be <= sim.duration = "
                                f"{numbers['duration']:g} s, got {numbers['dt']:g}")
    steps = numbers["duration"] / numbers["dt"]
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        # samples fall on t = k dt: a duration between two of them would be silently rounded
        below, above = math.floor(steps) * numbers["dt"], math.ceil(steps) * numbers["dt"]
        raise ReconfsimError.at(src, "sim.duration", f"{numbers['duration']:g} s is not a "
                                f"multiple of sim.dt = {numbers['dt']:g} s; nearest allowed: "
                                f"{below:.12g} s or {above:.12g} s")
    if numbers["duration"] / numbers["dt"] > MAX_SAMPLES:
        raise ReconfsimError.at(src, "sim.dt", f"gives {numbers['duration'] / numbers['dt']:.3g} "
                                f"samples; allowed: at most {MAX_SAMPLES:.0e}, i.e. dt >= "
                                f"{numbers['duration'] / MAX_SAMPLES:.3g} s")
    rtol = numbers["rtol"]
    if rtol is not None and not RTOL_RANGE[0] <= rtol < RTOL_RANGE[1]:
        raise ReconfsimError.at(src, "sim.rtol", f"must be in [{RTOL_RANGE[0]:g}, "
                                f"{RTOL_RANGE[1]:g}), got {rtol:g}")
    max_step = numbers["max_step"]
    if max_step is not None and max_step < numbers["dt"] / MAX_STEPS_PER_SAMPLE:
        floor = numbers["dt"] / MAX_STEPS_PER_SAMPLE
        raise ReconfsimError.at(src, "sim.max_step", f"must be >= sim.dt / "
                                f"{MAX_STEPS_PER_SAMPLE} = {floor:g} s, got {max_step:g}")
    # reconfiguration is stiff (PHYSICS.md section 2): Radau; the free system is conservative, and
    # an L-stable method damps its fast modes: RK4, as in the paper's energy test
    integrator = sim.get("integrator", "radau" if mode == "reconfigure" else "rk4")
    if integrator not in INTEGRATORS:
        raise ReconfsimError.at(src, "sim.integrator", f"must be one of "
                                f"{', '.join(INTEGRATORS)}, got {integrator!r}")
    gravity = list(sim.get("gravity", [0.0, 0.0, 0.0]))
    if len(gravity) != 3:
        raise ReconfsimError.at(src, "sim.gravity", f"must hold 3 numbers [m/s^2], got "
                                f"{len(gravity)}")
    gravity = tuple(_finite(src, f"sim.gravity[{i}]", g) for i, g in enumerate(gravity))

    directions = raw.get("dock", {}).get("directions", list(DIRECTIONS))
    if not all(isinstance(d, str) for d in directions):
        raise ReconfsimError.at(src, "dock.directions", "must be an array of strings from "
                                + ", ".join(DIRECTIONS))
    rows = direction_rows(directions, src)
    closures = _closures(raw, src)
    check_counts(6, len(unlock), len(rows) + sum(len(c["directions"]) for c in closures), src,
                 "closure" if closures else "dock.directions")

    return Scenario(
        name=name, source=src, description=raw.get("description", ""),
        mode=mode, unlock=tuple(c for c in CYLINDERS if c in unlock), model_args=model_args,
        theta0=theta0, psi0=psi0, target=target, kp=kp, kd=kd,
        printed_sign=bool(control.get("printed_sign", False)),
        saturate=bool(control.get("saturate", True)), self_motion_damping=damping,
        estimator_gain=gain,
        initial_error=initial_error, kinetic_energy=kinetic_energy, psi_rate=psi_rate,
        integrator=integrator, gravity=gravity,
        drift_compensation=bool(sim.get("drift_compensation", True)),
        directions=tuple(DIRECTIONS[i] for i in rows), on_collision=on_collision,
        waypoints=waypoints, speed_limit=speed_limit, closures=closures, **numbers)


def _closures(raw: dict, src: str) -> tuple[dict, ...]:
    """The [[closure]] tables (structure and kinds; the frames are checked on the model)."""
    from ..chain.closures import KINDS, POINT_DIRECTIONS, WELD_DIRECTIONS

    items = raw.get("closure", [])
    out = []
    for i, c in enumerate(items):
        check_keys(c, CLOSURE_KEYS, src, f"closure[{i}].")
        if "frame" not in c:
            raise ReconfsimError.at(src, f"closure[{i}].frame", "required: a frame of the arm")
        kind = c.get("kind", "point")
        if kind not in KINDS:
            raise ReconfsimError.at(src, f"closure[{i}].kind", f"must be one of "
                                    f"{', '.join(KINDS)}, got {show(kind)}")
        for key in ("name", "frame", "to"):
            if key in c:
                text(src, f"closure[{i}].{key}", c[key], MAX_NAME)
        axes = WELD_DIRECTIONS if kind == "weld" else POINT_DIRECTIONS
        directions = c.get("directions", axes)
        if (not directions or len(set(directions)) != len(directions)
                or not set(directions) <= set(axes)):
            raise ReconfsimError.at(src, f"closure[{i}].directions", f"must be distinct, "
                                    f"non-empty, from {', '.join(axes)}; got {show(directions)}")
        out.append({"name": c.get("name", f"closure{i}"), "frame": c["frame"],
                    "to": c.get("to"), "kind": kind, "directions": tuple(directions)})
    return tuple(out)


def _path(target: dict, src: str, psi0: dict, unlocked: tuple[str, ...]) -> tuple[tuple, dict]:
    """(waypoints, speed_limit) of ``[target]``: each waypoint completed from the previous one
    (the first from psi0); the limits > 0 per unlocked coordinate."""
    raw_points = target.get("waypoints", [])
    if raw_points and "speed_limit" not in target:
        raise ReconfsimError.at(src, "target.speed_limit", "required with target.waypoints: "
                                "a number or a table per coordinate [m/s, rad/s]")
    limits: dict = {}
    if "speed_limit" in target:
        value = target["speed_limit"]
        limits = (_psi_table(src, "target.speed_limit", value, unlocked)
                  if isinstance(value, dict) else
                  {n: _finite(src, "target.speed_limit", value) for n in unlocked})
        missing = [n for n in unlocked if n not in limits]
        if missing:
            raise ReconfsimError.at(src, "target.speed_limit", "needs every unlocked "
                                    "coordinate; missing " + ", ".join(missing))
        for n, v in limits.items():
            if not v > 0:
                raise ReconfsimError.at(src, "target.speed_limit", f"must be > 0, got "
                                        f"{n} = {v:g}")
    points, previous = [], {n: psi0[n] for n in unlocked}
    for i, wp in enumerate(raw_points):
        if not isinstance(wp, dict):
            raise ReconfsimError.at(src, f"target.waypoints[{i}]", "must be a table, e.g. "
                                    "{ L1 = 1.5, alpha1 = 1.0 }")
        previous = {**previous, **_psi_table(src, f"target.waypoints[{i}]", wp, unlocked)}
        points.append(previous)
    return tuple(points), limits
