"""A whole cycle of Fig. 1 as data: a scenario with an ordered ``[[phase]]`` list, validated once
at load into a frozen :class:`Mission` (the runner is :mod:`reconfsim.mission.runner`).

Schema (SI units, radians; unknown keys are errors)::

    name, description
    on_collision = "warn" | "stop"   (a contact with the satellite or between the arm's bodies
               is reported; "stop" also ends the mission there, partial, exit 3)
    [model]    xacro argument overrides
    [initial]  theta = [6 x rad], psi = {L1, alpha1, L2, alpha2}, psi_hat_error = {...}
               (the controller's belief psi_hat(0) - psi(0)), docked = false (true: start
               docked where the EE is, both cylinders locked; no dock.position then)
    [sim]      dt [s] (sampling; the RK4 step of the motion phases), gravity = [3 x m/s^2],
               integrator = "radau" | "rk4" | "adaptive" (reconfiguration), rtol, atol, max_step
    [dock]     position = [3 x m], rpy = [3 x rad] (the port pose D in B), directions = [...],
               capture = {position [m], angle [rad], speed [m/s], angular_speed [rad/s]}
    [[phase]]  kind = one of PHASE_KINDS, name = "..." (default: the kind), and per kind:
      move         duration [s], goal = "dock" | {dock = true, seed = [6]} | {theta = [6]} |
                   {position = [3], rpy = [3] (optional: position only without), seed = [6]
                   (the IK start; default the current theta)}, kp [1/s^2],
                   kd [1/s], settle [s] (held at the goal after the path)
      dock         (capture; the envelope is dock.capture)
      unlock       cylinders = ["cyl1", "cyl2"] (default: both)
      reconfigure  duration [s], target = {psi of the unlocked cylinders}, kp, kd (a number or
                   a table per coordinate), estimator_gain [1/s], self_motion_damping
                   [N m s/rad] (r < n, as control.self_motion_damping of a run)
      lock         psi_tolerance, rate_tolerance [m or rad, per s], dwell [s], timeout [s]
                   (locks every unlocked cylinder once |psi_hat - psi_d| and |psi_hat'| have stayed
                   below the tolerances for the dwell time)
      undock, hold (duration [s]: keep still, undocked or docked, both cylinders locked)

The sequence is checked as a state machine: a ``move`` needs the arm undocked with both
cylinders locked, ``dock`` undocked and locked, ``unlock`` docked, ``reconfigure`` docked with a
cylinder unlocked, ``lock`` right after a ``reconfigure``, ``undock`` docked and locked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..arm.control import SELF_MOTION_DAMPING
from ..arm.dock import DIRECTIONS, check_counts, direction_rows
from ..arm.events import Envelope
from ..arm.model import CANONICAL_PSI0, CYLINDERS, default_model_path, xacro_defaults
from ..chain.stepping import INTEGRATORS
from ..core.errors import ReconfsimError
from ..core.validation import BOUNDS as ARM_BOUNDS
from ..core.validation import MODEL_BOUNDS, ON_COLLISION, RTOL_RANGE, number, show, text

PHASE_KINDS = ("move", "dock", "unlock", "reconfigure", "lock", "undock", "hold")
PSI_NAMES = tuple(n for pairs in CYLINDERS.values() for n, _ in pairs)
TOP_KEYS = {"name", "description", "on_collision", "model", "initial", "sim", "dock", "phase"}
TABLE_KEYS = {
    "initial": {"theta", "psi", "psi_hat_error", "docked"},
    "sim": {"dt", "gravity", "integrator", "rtol", "atol", "max_step"},
    "dock": {"position", "rpy", "directions", "capture"},
}
PHASE_KEYS = {
    "move": {"duration", "goal", "kp", "kd", "settle"},
    "dock": set(), "unlock": {"cylinders"}, "undock": set(), "hold": {"duration"},
    "reconfigure": {"duration", "target", "kp", "kd", "estimator_gain", "self_motion_damping"},
    "lock": {"psi_tolerance", "rate_tolerance", "dwell", "timeout"},
}
# Computed-torque gains: double pole at -sqrt(kp) = -10 1/s (critically damped with kd = 20).
MOVE_KP, MOVE_KD, MOVE_SETTLE = 100.0, 20.0, 1.0
MAX_SAMPLES = 2e7
MAX_NAME = 100  # characters of a name (it names the result folder), as the arm's
# Physical bounds (lo, hi) by key, SI units: the arm's (validation.BOUNDS) where the key means
# the same, else ranges that keep the arithmetic finite and admit any sensible mission (a phase
# key is named without its index: "phase.duration", "phase.goal.position").
_DURATION = ARM_BOUNDS["sim.duration"]
BOUNDS: dict[str, tuple[float, float]] = {
    **{f"sim.{k}": ARM_BOUNDS[f"sim.{k}"] for k in ("dt", "atol", "max_step", "gravity")},
    "sim.rtol": RTOL_RANGE,
    "initial.theta": ARM_BOUNDS["initial.theta"], "initial.psi": ARM_BOUNDS["initial.psi"],
    "initial.psi_hat_error": ARM_BOUNDS["estimator.initial_error"],
    "dock.position": (-1e3, 1e3), "dock.rpy": (-100.0, 100.0),             # [m], [rad]
    "dock.capture": (0.0, 1e3),                      # [m], [rad], [m/s], [rad/s]; and > 0
    "phase.duration": _DURATION, "phase.settle": (0.0, _DURATION[1]),      # [s]
    "phase.dwell": _DURATION, "phase.timeout": _DURATION,                  # [s]
    "phase.kp": ARM_BOUNDS["control.kp"], "phase.kd": ARM_BOUNDS["control.kd"],
    "phase.estimator_gain": ARM_BOUNDS["estimator.gain"],                  # [1/s]
    "phase.self_motion_damping": ARM_BOUNDS["control.self_motion_damping"],  # [N m s/rad]
    "phase.target": ARM_BOUNDS["target.psi"],                              # [m, rad]
    "phase.psi_tolerance": (0.0, 100.0), "phase.rate_tolerance": (0.0, 1e3),
    "phase.goal.theta": ARM_BOUNDS["initial.theta"], "phase.goal.seed": ARM_BOUNDS["initial.theta"],
    "phase.goal.position": (-1e3, 1e3), "phase.goal.rpy": (-100.0, 100.0),
}
# RK4 (the motion phases) is stable for a real pole s with |s| dt < 2.78 and along the
# imaginary axis up to 2.83; computed torque's poles are the roots of s^2 + kd s + kp
RK4_REACH = 2.5


@dataclass(frozen=True)
class Phase:
    """One validated phase; fields not used by its kind keep their defaults.

    Attributes:
        index, kind, name: position in the list, one of :data:`PHASE_KINDS`, label.
        duration: move (path time), reconfigure, hold [s].
        goal: move: ``("dock", seed | None)``, ``("theta", (6,))`` or ``("pose", position, rpy | None,
            seed | None)``.
        kp, kd: move: scalars [1/s^2], [1/s]; reconfigure: by psi name.
        settle: move: time held at the goal after the path [s].
        cylinders: unlock: the cylinders freed.
        target, estimator_gain: reconfigure: psi_d by name [m, rad]; K_omega = gain I_r [1/s].
        self_motion_damping: reconfigure: the law's self-motion damping (r < n) [N m s/rad].
        psi_tolerance, rate_tolerance, dwell, timeout: lock's settle test [m or rad], [per s], [s].
    """

    index: int
    kind: str
    name: str
    duration: float = 0.0
    goal: tuple = ()
    kp: Any = MOVE_KP
    kd: Any = MOVE_KD
    settle: float = MOVE_SETTLE
    cylinders: tuple[str, ...] = ()
    target: dict = field(default_factory=dict)
    estimator_gain: float = 10.0
    self_motion_damping: float = SELF_MOTION_DAMPING
    psi_tolerance: float = 1e-3
    rate_tolerance: float = 1e-3
    dwell: float = 1.0
    timeout: float = 60.0


@dataclass(frozen=True)
class Mission:
    """A validated multi-phase scenario (see the module docstring for the meaning of fields)."""

    name: str
    source: str
    description: str
    model_args: dict
    theta0: tuple[float, ...]
    psi0: dict
    psi_hat_error: dict
    docked0: bool
    dock_position: tuple[float, float, float] | None
    dock_rpy: tuple[float, float, float]
    directions: tuple[str, ...]
    envelope: Envelope
    dt: float
    gravity: tuple[float, float, float]
    integrator: str
    rtol: float | None
    atol: float | None
    max_step: float | None
    phases: tuple[Phase, ...]
    on_collision: str = "warn"
    mode: str = "mission"


class _Reader:
    """Typed reads from one table with errors ``file: key: what is allowed``."""

    def __init__(self, src: str, prefix: str, table: Any, allowed: set[str],
                 family: str | None = None):
        if not isinstance(table, dict):
            raise ReconfsimError.at(src, prefix.rstrip(".") or "toml", "must be a table, got "
                                    + show(table))
        for key in table:
            if key not in allowed:
                raise ReconfsimError.at(src, prefix + key, "unknown key; allowed: "
                                        + (", ".join(sorted(allowed)) or "none"))
        self.src, self.prefix, self.table = src, prefix, table
        self.family = prefix if family is None else family  # the key in BOUNDS, indices dropped

    def where(self, key: str) -> str:
        return self.prefix + key

    def number(self, key: str, default: float | None = None, positive: bool = False) -> float:
        value = self.table.get(key, default)
        if value is None:
            raise ReconfsimError.at(self.src, self.where(key), "required: a number")
        bounds = BOUNDS.get(self.family + key) or BOUNDS.get(self.family.rstrip("."))
        x = number(self.src, self.where(key), value, bounds)
        if positive and not x > 0:
            raise ReconfsimError.at(self.src, self.where(key), f"must be > 0, got {x:g}")
        return x

    def vector(self, key: str, n: int, default: Any = None) -> tuple[float, ...] | None:
        value = self.table.get(key, default)
        if value is None:
            return None
        if not isinstance(value, list) or len(value) != n:
            raise ReconfsimError.at(self.src, self.where(key), f"must be an array of {n} "
                                    f"numbers, got {show(value)}")
        sub = _Reader(self.src, self.where(key), {f"[{i}]": x for i, x in enumerate(value)},
                      {f"[{i}]" for i in range(n)}, self.family + key + ".")
        return tuple(sub.number(f"[{i}]") for i in range(n))

    def psi(self, key: str, allowed: tuple[str, ...], default: dict | None = None) -> dict:
        table = self.table.get(key, default if default is not None else {})
        sub = _Reader(self.src, self.where(key) + ".", table, set(allowed),
                      self.family + key + ".")
        return {n: sub.number(n) for n in table}

    def cylinders(self, key: str) -> tuple[str, ...]:
        value = self.table.get(key, list(CYLINDERS))
        if (not isinstance(value, list) or not value
                or not all(isinstance(c, str) and c in CYLINDERS for c in value)
                or len(set(value)) != len(value)):
            raise ReconfsimError.at(self.src, self.where(key), "must be a non-empty list of "
                                    "distinct cylinders from " + ", ".join(CYLINDERS)
                                    + f", got {show(value)}")
        return tuple(c for c in CYLINDERS if c in value)


def _gains(r: _Reader, key: str, names: tuple[str, ...], default: float) -> dict:
    value = r.table.get(key, default)
    if isinstance(value, dict):
        gains = {n: default for n in names}
        gains.update(r.psi(key, names))
    else:
        gains = {n: r.number(key) if key in r.table else default for n in names}
    for n, g in gains.items():
        if g < 0:
            raise ReconfsimError.at(r.src, r.where(key), f"gains must be >= 0, got {n} = {g:g}")
    return gains


def from_dict(raw: dict, src: str, default_name: str = "mission") -> Mission:
    """Validate a parsed multi-phase scenario (see the module docstring)."""
    _Reader(src, "", raw, TOP_KEYS)  # the top level's keys, checked
    for key in ("name", "description"):
        if key in raw and not isinstance(raw[key], str):
            raise ReconfsimError.at(src, key, f"must be a string, got {show(raw[key])}")
    text(src, "name", raw.get("name", default_name), MAX_NAME)
    text(src, "description", raw.get("description", ""), 2000)
    on_collision = raw.get("on_collision", "warn")
    if on_collision not in ON_COLLISION:
        raise ReconfsimError.at(src, "on_collision", f"must be one of {', '.join(ON_COLLISION)}"
                                f", got {show(on_collision)}")
    allowed_args = xacro_defaults(default_model_path())
    model = _Reader(src, "model.", raw.get("model", {}), set(allowed_args))
    model_args = {k: number(src, f"model.{k}", v, MODEL_BOUNDS.get(k))
                  for k, v in model.table.items()}

    ini = _Reader(src, "initial.", raw.get("initial", {}), TABLE_KEYS["initial"])
    theta0 = ini.vector("theta", 6)
    if theta0 is None:
        raise ReconfsimError.at(src, "initial.theta", "required: 6 angles [rad]")
    psi0 = dict(CANONICAL_PSI0)
    psi0.update(ini.psi("psi", PSI_NAMES))
    psi_hat_error = {n: 0.0 for n in PSI_NAMES}
    psi_hat_error.update(ini.psi("psi_hat_error", PSI_NAMES))
    docked0 = ini.table.get("docked", False)
    if not isinstance(docked0, bool):
        raise ReconfsimError.at(src, "initial.docked", f"must be true or false, got "
                                f"{show(docked0)}")

    sim = _Reader(src, "sim.", raw.get("sim", {}), TABLE_KEYS["sim"])
    dt = sim.number("dt", 0.005, positive=True)
    gravity = sim.vector("gravity", 3, [0.0, 0.0, 0.0])
    integrator = sim.table.get("integrator", "radau")
    if not isinstance(integrator, str) or integrator not in INTEGRATORS:
        raise ReconfsimError.at(src, "sim.integrator", f"must be one of {', '.join(INTEGRATORS)}"
                                f", got {show(integrator)}")
    tols = {k: sim.number(k, positive=True) if k in sim.table else None
            for k in ("rtol", "atol", "max_step")}

    dock = _Reader(src, "dock.", raw.get("dock", {}), TABLE_KEYS["dock"])
    position = dock.vector("position", 3)
    rpy = dock.vector("rpy", 3, [0.0, 0.0, 0.0])
    if docked0 and ("position" in dock.table or "rpy" in dock.table):
        raise ReconfsimError.at(src, "dock.position", "not allowed with initial.docked = true "
                                "(the port is where the EE starts)")
    directions = dock.table.get("directions", list(DIRECTIONS))
    if not isinstance(directions, list) or not all(isinstance(d, str) for d in directions):
        raise ReconfsimError.at(src, "dock.directions", "must be an array of strings from "
                                + ", ".join(DIRECTIONS))
    rows = direction_rows(directions, src)
    cap = _Reader(src, "dock.capture.", dock.table.get("capture", {}),
                  {"position", "angle", "speed", "angular_speed"})
    base = Envelope()
    envelope = Envelope(**{k: cap.number(k, getattr(base, k), positive=True)
                           for k in ("position", "angle", "speed", "angular_speed")})

    phase_list = raw.get("phase")
    if not isinstance(phase_list, list) or not phase_list:
        raise ReconfsimError.at(src, "phase", "must be a non-empty array of tables [[phase]]")
    phases = _phases(src, phase_list, docked0, position is not None, len(rows), dt)
    total = sum(p.duration + (p.settle if p.kind == "move" else 0.0)
                + (p.timeout if p.kind == "lock" else 0.0) for p in phases)
    if total / dt > MAX_SAMPLES:
        raise ReconfsimError.at(src, "sim.dt", f"gives up to {total / dt:.3g} samples; allowed: "
                                f"at most {MAX_SAMPLES:.0e}")
    return Mission(
        name=raw.get("name", default_name), source=src, description=raw.get("description", ""),
        model_args=model_args, theta0=theta0, psi0=psi0, psi_hat_error=psi_hat_error,
        docked0=docked0, dock_position=position, dock_rpy=rpy,
        directions=tuple(DIRECTIONS[i] for i in rows), envelope=envelope, dt=dt,
        gravity=gravity, integrator=integrator, phases=phases, on_collision=on_collision,
        **tols)


def _phases(src: str, items: list, docked: bool, has_port: bool, r: int,
            dt: float) -> tuple[Phase, ...]:
    """Read every phase and run the sequence through the state machine."""
    locked = set(CYLINDERS)
    counts = {k: sum(1 for t in items if isinstance(t, dict) and t.get("kind") == k)
              for k in PHASE_KINDS}
    seen = {k: 0 for k in PHASE_KINDS}
    out: list[Phase] = []
    for i, item in enumerate(items):
        kind = item.get("kind") if isinstance(item, dict) else None
        if not isinstance(kind, str) or kind not in PHASE_KINDS:
            raise ReconfsimError.at(src, f"phase[{i}].kind", f"must be one of "
                                    f"{', '.join(PHASE_KINDS)}, got {show(kind)}")
        here = f"phase[{i}] ({kind})"
        rd = _Reader(src, here + ".", item, PHASE_KEYS[kind] | {"kind", "name"}, "phase.")
        seen[kind] += 1
        name = item.get("name", kind if counts[kind] == 1 else f"{kind}-{seen[kind]}")
        if not isinstance(name, str):
            raise ReconfsimError.at(src, here + ".name", f"must be a string, got {show(name)}")
        text(src, here + ".name", name, MAX_NAME)

        def need(ok: bool, why: str) -> None:
            if not ok:
                raise ReconfsimError.at(src, here, why)

        unlocked = tuple(n for c in CYLINDERS if c not in locked for n, _ in CYLINDERS[c])
        kw: dict[str, Any] = {}
        if kind == "move":
            need(not docked and not unlocked, "a move needs the arm undocked with both "
                 "cylinders locked" + (" (add an undock)" if docked else " (add a lock)"))
            kw["duration"] = rd.number("duration", positive=True)
            kw["goal"] = _goal(rd, has_port)
            kw["kp"] = rd.number("kp", MOVE_KP, positive=True)
            kw["kd"] = rd.number("kd", MOVE_KD, positive=True)
            kw["settle"] = rd.number("settle", MOVE_SETTLE)
            need(kw["settle"] >= 0, "settle must be >= 0 [s]")

        elif kind == "dock":
            need(not docked, "already docked")
            need(not unlocked, "docking needs both cylinders locked")
            need(has_port, "needs dock.position (the port pose)")
            docked = True
        elif kind == "unlock":
            need(docked, "unlocking needs the arm docked (the closed chain holds the passive "
                 "joints); add a dock before it")
            cyl = rd.cylinders("cylinders")
            need(all(c in locked for c in cyl), f"{', '.join(c for c in cyl if c not in locked)}"
                 " already unlocked")
            locked -= set(cyl)
            check_counts(6, len(CYLINDERS) - len(locked), r, src)
            kw["cylinders"] = cyl
        elif kind == "reconfigure":
            need(docked and unlocked, "a reconfigure needs a prior dock and unlock")
            kw["duration"] = rd.number("duration", positive=True)
            if "target" not in item:
                raise ReconfsimError.at(src, here + ".target", "required: targets of "
                                        + ", ".join(unlocked))
            kw["target"] = rd.psi("target", unlocked)
            kw["kp"] = _gains(rd, "kp", unlocked, 5.0)
            kw["kd"] = _gains(rd, "kd", unlocked, 30.0)
            kw["estimator_gain"] = rd.number("estimator_gain", 10.0)
            need(kw["estimator_gain"] >= 0, "estimator_gain must be >= 0 [1/s]")
            kw["self_motion_damping"] = rd.number("self_motion_damping", SELF_MOTION_DAMPING)
        elif kind == "lock":
            need(bool(out) and out[-1].kind == "reconfigure", "a lock must follow a reconfigure "
                 "(its settle test compares psi_hat with that target)")
            for key, default in (("psi_tolerance", 1e-3), ("rate_tolerance", 1e-3),
                                 ("dwell", 1.0), ("timeout", 60.0)):
                kw[key] = rd.number(key, default, positive=True)
            need(kw["dwell"] < kw["timeout"], "dwell must be shorter than timeout")
            kw["cylinders"] = tuple(c for c in CYLINDERS if c not in locked)
            locked = set(CYLINDERS)
        elif kind == "undock":
            need(docked, "not docked")
            need(not unlocked, "undocking needs both cylinders locked (add a lock)")
            docked = False
        elif kind == "hold":
            need(not unlocked, "hold needs both cylinders locked")
            kw["duration"] = rd.number("duration", positive=True)
        if kind == "move" or (kind == "hold" and not docked):  # RK4 on the free arm
            kp, kd = kw.get("kp", MOVE_KP), kw.get("kd", MOVE_KD)
            reach = max(abs(s) for s in _poles(kp, kd)) * dt
            need(reach <= RK4_REACH, f"kp = {kp:g}, kd = {kd:g} put a pole of the motion loop "
                 f"at |s| dt = {reach:.3g}: RK4 at sim.dt = {dt:g} s needs <= {RK4_REACH}; "
                 "lower kp and kd or sim.dt")
        for key in ("duration", "dwell", "timeout"):
            if key in kw:
                need(kw[key] >= dt, f"{key} must be >= sim.dt = {dt:g} s, got {kw[key]:g}")
        out.append(Phase(index=i, kind=kind, name=name, **kw))
    return tuple(out)


def _poles(kp: float, kd: float) -> tuple[complex, complex]:
    """The roots of s^2 + kd s + kp [1/s]: the computed-torque loop's poles."""
    root = (complex(kd * kd - 4.0 * kp)) ** 0.5
    return (-kd + root) / 2.0, (-kd - root) / 2.0


def _goal(rd: _Reader, has_port: bool) -> tuple:
    """A move's goal: ("dock",), ("theta", theta) or ("pose", position, rpy | None, seed | None)."""
    goal = rd.table.get("goal")
    where = rd.where("goal")
    if goal == "dock":
        if not has_port:
            raise ReconfsimError.at(rd.src, where, "'dock' needs dock.position")
        return ("dock", None)
    if not isinstance(goal, dict):
        raise ReconfsimError.at(rd.src, where, "required: \"dock\", {theta = [6]} or "
                                "{position = [3], rpy = [3], seed = [6]}")
    g = _Reader(rd.src, where + ".", goal, {"theta", "position", "rpy", "seed", "dock"},
                "phase.goal.")
    if "dock" in goal:
        if goal["dock"] is not True or not set(goal) <= {"dock", "seed"}:
            raise ReconfsimError.at(rd.src, where, "dock = true takes only a seed = [6]")
        if not has_port:
            raise ReconfsimError.at(rd.src, where, "dock = true needs dock.position")
        return ("dock", g.vector("seed", 6))
    if "theta" in goal:
        if set(goal) != {"theta"}:
            raise ReconfsimError.at(rd.src, where, "theta excludes position, rpy and seed")
        return ("theta", g.vector("theta", 6))
    if "position" not in goal:
        raise ReconfsimError.at(rd.src, where, "needs theta or position")
    return ("pose", g.vector("position", 3), g.vector("rpy", 3), g.vector("seed", 6))
