"""A whole cycle of Fig. 1 as data: a scenario with an ordered ``[[phase]]`` list, validated once
at load into a frozen :class:`Mission` (the runner is :mod:`reconfsim.mission.runner`).

Schema (SI units, radians; unknown keys are errors)::

    name, description
    on_collision = "warn" | "stop"   (a contact with the satellite or between the arm's bodies
               is reported; "stop" also ends the mission there, partial, exit 3)
    [arm]      the arm, as in a single run (default: the canonical arm); [[obstacle]] too
    [model]    the canonical arm's xacro argument overrides
    [initial]  theta = [n_a x rad] (arm.active order) or {motor = rad}, psi = {label = m or rad}
               (canonical: L1, alpha1, L2, alpha2), psi_hat_error = {...} (the controller's
               belief psi_hat(0) - psi(0)), docked = false (true: start docked where the EE
               is, every lock group locked; no dock.position then)
    [sim]      dt [s] (sampling; the RK4 step of the motion phases), gravity = [3 x m/s^2],
               integrator = "radau" | "rk4" | "adaptive" (reconfiguration), rtol, atol, max_step
    [dock]     position = [3 x m], rpy = [3 x rad] (the port pose D in B), directions = [...],
               capture = {position [m], angle [rad], speed [m/s], angular_speed [rad/s]}
    [[phase]]  kind = one of PHASE_KINDS, name = "..." (default: the kind), and per kind:
      move         duration [s], goal = "dock" | {dock = true, seed = [n_a]} | {theta = [n_a]} |
                   {position = [3], rpy = [3] (optional: position only without), seed = [n_a]
                   (the IK start; default the current theta)}, kp [1/s^2],
                   kd [1/s], settle [s] (held at the goal after the path)
      dock         (capture; the envelope is dock.capture)
      unlock       groups = [lock groups] (default: all; the canonical arm's "cyl1", "cyl2";
                   ``cylinders`` is the same key by the canonical arm's word)
      reconfigure  duration [s], target = {psi of the unlocked groups}, kp, kd (a number or
                   a table per coordinate), estimator_gain [1/s], self_motion_damping
                   [N m s/rad] (r < n, as control.self_motion_damping of a run)
      lock         psi_tolerance, rate_tolerance [m or rad, per s], dwell [s], timeout [s]
                   (locks every unlocked group once |psi_hat - psi_d| and |psi_hat'| have stayed
                   below the tolerances for the dwell time)
      undock, hold (duration [s]: keep still, undocked or docked, every lock group locked)

The sequence is checked as a state machine: a ``move`` needs the arm undocked with every lock
group locked, ``dock`` undocked and locked, ``unlock`` docked, ``reconfigure`` docked with a
group unlocked, ``lock`` right after a ``reconfigure``, ``undock`` docked and locked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..arm.control import SELF_MOTION_DAMPING
from ..arm.dock import DIRECTIONS, check_counts, direction_rows
from ..arm.description import CANONICAL, ArmDescription
from ..arm.events import Envelope
from ..core.errors import ReconfsimError
from ..core.validation import (Choice, Either, Fields, Flag, Number, Numbers, Strings, Subset,
                               Table, Tables, Text)
from .arm import GAIN, GAINS, MAX_NAME, MAX_SAMPLES, MODEL, NAME, PSI, THETA, Labels
from .arm import SCHEMA as ARM_SCHEMA
from .arm import SIM, gains, read_arm, read_obstacles, read_theta

PHASE_KINDS = ("move", "dock", "unlock", "reconfigure", "lock", "undock", "hold")
# Computed-torque gains: double pole at -sqrt(kp) = -10 1/s (critically damped with kd = 20).
MOVE_KP, MOVE_KD, MOVE_SETTLE = 100.0, 20.0, 1.0
# RK4 (the motion phases) is stable for a real pole s with |s| dt < 2.78 and along the
# imaginary axis up to 2.83; computed torque's poles are the roots of s^2 + kd s + kp
RK4_REACH = 2.5

# The keys of a mission, SI units: the arm's (scenarios.arm) where a key means the same, else
# bounds that keep the arithmetic finite and admit any sensible mission.
DURATION = SIM.fields["duration"]                     # [s], > 0
POSITION = Numbers(Number((-1e3, 1e3)), 3)           # [m]
RPY = Numbers(Number((-100.0, 100.0)), 3)            # [rad]
CAPTURE = Number((0.0, 1e3), positive=True)          # [m], [rad], [m/s], [rad/s]
ANGLES = Numbers(Number((-100.0, 100.0)), None, "angles [rad]")  # one per motor (checked)
GOAL = Table({"theta": ANGLES, "position": POSITION, "rpy": RPY, "seed": ANGLES,
              "dock": Flag()})
MISSION = Table({
    "name": NAME, "description": ARM_SCHEMA.fields["description"],
    "on_collision": ARM_SCHEMA.fields["on_collision"], "model": MODEL,
    "arm": ARM_SCHEMA.fields["arm"], "obstacle": ARM_SCHEMA.fields["obstacle"],
    "initial": Table({"theta": THETA, "psi": PSI,
                      "psi_hat_error": ARM_SCHEMA.fields["estimator"].fields["initial_error"],
                      "docked": Flag()}),
    "sim": Table({k: SIM.fields[k] for k in ("dt", "gravity", "integrator", "rtol", "atol",
                                             "max_step")}),
    "dock": Table({"position": POSITION, "rpy": RPY, "directions": Strings(DIRECTIONS),
                   "capture": Table({k: CAPTURE for k in ("position", "angle", "speed",
                                                          "angular_speed")})}),
    "phase": Tables(label="array of tables ([[phase]])"),
})
KIND = Choice(PHASE_KINDS)
# Each kind of phase: its keys besides kind and name (those a --set phase[N].KEY may name)
PHASE_KEYS: dict[str, dict] = {
    "move": {"duration": DURATION, "goal": Either(Choice(("dock",)), GOAL),
             "kp": Number(GAIN.bounds, positive=True),                 # [1/s^2]
             "kd": Number(GAIN.bounds, positive=True),                 # [1/s]
             "settle": Number((0.0, DURATION.bounds[1]))},             # [s]
    "dock": {}, "undock": {}, "hold": {"duration": DURATION},
    "unlock": {"groups": Strings(), "cylinders": Strings()},  # lock groups (read with the arm)
    "reconfigure": {"duration": DURATION, "target": PSI, "kp": GAINS, "kd": GAINS,
                    "estimator_gain": GAIN,
                    "self_motion_damping": ARM_SCHEMA.fields["control"].fields[
                        "self_motion_damping"]},
    "lock": {"psi_tolerance": Number((0.0, 100.0), positive=True),   # [m or rad]
             "rate_tolerance": Number((0.0, 1e3), positive=True),    # [m/s or rad/s]
             "dwell": DURATION, "timeout": DURATION},                # [s]
}
PHASES = {kind: Table({"kind": KIND, "name": Text(MAX_NAME), **keys})
          for kind, keys in PHASE_KEYS.items()}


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
        groups: unlock, lock: the lock groups freed or locked.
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
    groups: tuple[str, ...] = ()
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
    arm: ArmDescription = CANONICAL
    arm_urdf: str | None = field(default=None, repr=False)
    obstacles: tuple = ()


def from_dict(raw: dict, src: str, default_name: str = "mission",
              folder: Path | None = None) -> Mission:
    """Validate a parsed multi-phase scenario (see the module docstring); ``folder``: the
    file's, where ``arm.file`` is found (default: the working directory)."""
    top = MISSION.open(src, "", raw)
    name, description = top.read("name", default_name), top.read("description", "")
    on_collision = top.read("on_collision", "warn")
    arm, arm_urdf, model_args = read_arm(top, Path(".") if folder is None else folder)
    labels = Labels.of(arm.labels, arm.labels)
    ini = top.table("initial")
    if "theta" not in ini:
        raise ReconfsimError.at(src, "initial.theta", f"required: {len(arm.active)} angles "
                                f"[rad] (arm.active order)")
    theta0 = read_theta(ini, arm)
    psi0 = {**arm.psi0, **ini.read("psi", {}, labels)}
    psi_hat_error = {**{n: 0.0 for n in labels}, **ini.read("psi_hat_error", {}, labels)}
    docked0 = ini.read("docked", False)
    sim = top.table("sim")
    dt = sim.read("dt", 0.005)
    gravity = sim.read("gravity", [0.0, 0.0, 0.0])
    integrator = sim.read("integrator", "radau")
    tols = {k: sim.read(k) if k in sim else None for k in ("rtol", "atol", "max_step")}
    position, rpy, rows, envelope = _dock(top.table("dock"), docked0)

    phase_list = raw.get("phase")
    if not isinstance(phase_list, list) or not phase_list:
        raise ReconfsimError.at(src, "phase", "must be a non-empty array of tables [[phase]]")
    phases = _phases(src, phase_list, _Cycle(arm, docked0, position is not None, len(rows)),
                     dt)
    total = sum(p.duration + (p.settle if p.kind == "move" else 0.0)
                + (p.timeout if p.kind == "lock" else 0.0) for p in phases)
    if total / dt > MAX_SAMPLES:
        raise ReconfsimError.at(src, "sim.dt", f"gives up to {total / dt:.3g} samples; allowed: "
                                f"at most {MAX_SAMPLES:.0e}")
    return Mission(
        name=name, source=src, description=description,
        model_args=model_args, theta0=theta0, psi0=psi0, psi_hat_error=psi_hat_error,
        docked0=docked0, dock_position=position, dock_rpy=rpy,
        directions=tuple(DIRECTIONS[i] for i in rows), envelope=envelope, dt=dt,
        gravity=gravity, integrator=integrator, phases=phases, on_collision=on_collision,
        arm=arm, arm_urdf=arm_urdf, obstacles=read_obstacles(top), **tols)


def _dock(dock: Fields, docked0: bool) -> tuple:
    """(port position [m] or None, rpy [rad], the constrained rows, the capture envelope) of
    ``[dock]``."""
    position = dock.read("position") if "position" in dock else None
    rpy = dock.read("rpy", [0.0, 0.0, 0.0])
    if docked0 and ("position" in dock or "rpy" in dock):
        raise ReconfsimError.at(dock.src, "dock.position", "not allowed with initial.docked = "
                                "true (the port is where the EE starts)")
    rows = direction_rows(dock.read("directions", list(DIRECTIONS)), dock.src)
    capture, base = dock.table("capture"), Envelope()
    envelope = Envelope(**{k: capture.read(k, getattr(base, k))
                           for k in ("position", "angle", "speed", "angular_speed")})
    return position, rpy, rows, envelope


@dataclass
class _Cycle:
    """The state of the arm along the phase list: the arm, docked, the locked groups, the port
    (whether ``dock.position`` gives one), the dock's constrained rows, the phases so far."""

    arm: ArmDescription
    docked: bool
    has_port: bool
    rows: int
    locked: set = field(default_factory=set)
    phases: list = field(default_factory=list)

    def __post_init__(self):
        self.locked = set(self.arm.groups)

    @property
    def unlocked(self) -> tuple[str, ...]:
        """The psi labels of the unlocked groups (an array a table reads: :class:`Labels`)."""
        names = self.arm.unlocked_labels([g for g in self.arm.groups if g not in self.locked])
        return Labels.of(names, self.arm.labels)


def _need(phase: Fields, ok: bool, why: str) -> None:
    """The sequence's rule: refused at the phase (``phase[2] (unlock): ...``) unless ``ok``."""
    if not ok:
        raise ReconfsimError.at(phase.src, phase.where, why)


def _move(rd: Fields, cycle: _Cycle) -> dict:
    _need(rd, not cycle.docked and not cycle.unlocked, "a move needs the arm undocked with "
          "every lock group locked" + (" (add an undock)" if cycle.docked else " (add a lock)"))
    return {"duration": rd.read("duration"), "goal": _goal(rd, cycle.has_port,
                                                          len(cycle.arm.active)),
            "kp": rd.read("kp", MOVE_KP), "kd": rd.read("kd", MOVE_KD),
            "settle": rd.read("settle", MOVE_SETTLE)}


def _dock_phase(rd: Fields, cycle: _Cycle) -> dict:
    _need(rd, not cycle.docked, "already docked")
    _need(rd, not cycle.unlocked, "docking needs every lock group locked")
    _need(rd, cycle.has_port, "needs dock.position (the port pose)")
    cycle.docked = True
    return {}


def _unlock(rd: Fields, cycle: _Cycle) -> dict:
    _need(rd, cycle.docked, "unlocking needs the arm docked (the closed chain holds the passive "
          "joints); add a dock before it")
    key = "cylinders" if "cylinders" in rd else "groups"
    _need(rd, not ("cylinders" in rd and "groups" in rd), "give groups or cylinders (the same "
          "key), not both")
    groups = Subset(cycle.arm.groups, "lock group", "there is nothing to unlock otherwise").read(
        rd.src, rd.at(key), rd.get(key, list(cycle.arm.groups)))
    _need(rd, all(c in cycle.locked for c in groups),
          f"{', '.join(c for c in groups if c not in cycle.locked)} already unlocked")
    cycle.locked -= set(groups)
    check_counts(len(cycle.arm.active), len(cycle.unlocked), cycle.rows, rd.src)
    return {"groups": groups}


def _reconfigure(rd: Fields, cycle: _Cycle) -> dict:
    unlocked = cycle.unlocked
    _need(rd, cycle.docked and bool(unlocked), "a reconfigure needs a prior dock and unlock")
    duration = rd.read("duration")
    if "target" not in rd:
        raise ReconfsimError.at(rd.src, rd.at("target"), "required: targets of "
                                + ", ".join(unlocked))
    return {"duration": duration, "target": rd.read("target", None, unlocked),
            "kp": gains(rd, "kp", unlocked, 5.0), "kd": gains(rd, "kd", unlocked, 30.0),
            "estimator_gain": rd.read("estimator_gain", 10.0),
            "self_motion_damping": rd.read("self_motion_damping", SELF_MOTION_DAMPING)}


def _lock(rd: Fields, cycle: _Cycle) -> dict:
    _need(rd, bool(cycle.phases) and cycle.phases[-1].kind == "reconfigure", "a lock must "
          "follow a reconfigure (its settle test compares psi_hat with that target)")
    kw = {key: rd.read(key, default) for key, default in (
        ("psi_tolerance", 1e-3), ("rate_tolerance", 1e-3), ("dwell", 1.0), ("timeout", 60.0))}
    _need(rd, kw["dwell"] < kw["timeout"], "dwell must be shorter than timeout")
    kw["groups"] = tuple(c for c in cycle.arm.groups if c not in cycle.locked)
    cycle.locked = set(cycle.arm.groups)
    return kw


def _undock(rd: Fields, cycle: _Cycle) -> dict:
    _need(rd, cycle.docked, "not docked")
    _need(rd, not cycle.unlocked, "undocking needs every lock group locked (add a lock)")
    cycle.docked = False
    return {}


def _hold(rd: Fields, cycle: _Cycle) -> dict:
    _need(rd, not cycle.unlocked, "hold needs every lock group locked")
    return {"duration": rd.read("duration")}


# each kind's reading and its rule in the sequence, from the state of the cycle before it
STEPS = {"move": _move, "dock": _dock_phase, "unlock": _unlock, "reconfigure": _reconfigure,
         "lock": _lock, "undock": _undock, "hold": _hold}


def _phases(src: str, items: list, cycle: _Cycle, dt: float) -> tuple[Phase, ...]:
    """Read every phase and run the sequence through the state machine."""
    counts = {k: sum(1 for t in items if isinstance(t, dict) and t.get("kind") == k)
              for k in PHASE_KINDS}
    seen = {k: 0 for k in PHASE_KINDS}
    for i, item in enumerate(items):
        kind = item.get("kind") if isinstance(item, dict) else None
        KIND.check(src, f"phase[{i}].kind", kind)
        rd = PHASES[kind].open(src, f"phase[{i}] ({kind})", item)
        seen[kind] += 1
        name = rd.read("name", kind if counts[kind] == 1 else f"{kind}-{seen[kind]}")
        kw = STEPS[kind](rd, cycle)
        _check_steps(rd, kind, kw, cycle.docked, dt)
        cycle.phases.append(Phase(index=i, kind=kind, name=name, **kw))
    return tuple(cycle.phases)


def _check_steps(rd: Fields, kind: str, kw: dict, docked: bool, dt: float) -> None:
    """The phase at the sampling step dt: RK4 stable on the free arm's motion loop, and each
    duration at least one step."""
    if kind == "move" or (kind == "hold" and not docked):  # RK4 on the free arm
        kp, kd = kw.get("kp", MOVE_KP), kw.get("kd", MOVE_KD)
        reach = max(abs(s) for s in _poles(kp, kd)) * dt
        _need(rd, reach <= RK4_REACH, f"kp = {kp:g}, kd = {kd:g} put a pole of the motion loop "
              f"at |s| dt = {reach:.3g}: RK4 at sim.dt = {dt:g} s needs <= {RK4_REACH}; lower "
              "kp and kd or sim.dt")
    for key in ("duration", "dwell", "timeout"):
        if key in kw:
            _need(rd, kw[key] >= dt, f"{key} must be >= sim.dt = {dt:g} s, got {kw[key]:g}")


def _poles(kp: float, kd: float) -> tuple[complex, complex]:
    """The roots of s^2 + kd s + kp [1/s]: the computed-torque loop's poles."""
    root = (complex(kd * kd - 4.0 * kp)) ** 0.5
    return (-kd + root) / 2.0, (-kd - root) / 2.0


def _goal(rd: Fields, has_port: bool, n: int) -> tuple:
    """A move's goal: ("dock",), ("theta", theta) or ("pose", position, rpy | None, seed | None);
    theta and seed one angle per motor (``n``)."""
    goal, where = rd.get("goal"), rd.at("goal")
    for key in ("theta", "seed"):
        if isinstance(goal, dict) and isinstance(goal.get(key), list) and len(goal[key]) != n:
            raise ReconfsimError.at(rd.src, f"{where}.{key}", f"must be {n} angles [rad] (one "
                                    f"per motor), got {len(goal[key])}")
    if goal == "dock":
        if not has_port:
            raise ReconfsimError.at(rd.src, where, "'dock' needs dock.position")
        return ("dock", None)
    if not isinstance(goal, dict):
        raise ReconfsimError.at(rd.src, where, f"required: \"dock\", {{theta = [{n}]}} or "
                                f"{{position = [3], rpy = [3], seed = [{n}]}}")
    g = GOAL.open(rd.src, where, goal)
    if "dock" in goal:
        if goal["dock"] is not True or not set(goal) <= {"dock", "seed"}:
            raise ReconfsimError.at(rd.src, where, f"dock = true takes only a seed = [{n}]")
        if not has_port:
            raise ReconfsimError.at(rd.src, where, "dock = true needs dock.position")
        return ("dock", g.read("seed") if "seed" in g else None)
    if "theta" in goal:
        if set(goal) != {"theta"}:
            raise ReconfsimError.at(rd.src, where, "theta excludes position, rpy and seed")
        return ("theta", g.read("theta"))
    if "position" not in goal:
        raise ReconfsimError.at(rd.src, where, "needs theta or position")
    return ("pose", g.read("position"), *(g.read(k) if k in g else None for k in ("rpy", "seed")))
