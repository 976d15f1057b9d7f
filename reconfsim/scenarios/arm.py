"""Scenario files: TOML -> a frozen :class:`Scenario`, validated once at load.

Every table and key is optional unless noted; unknown keys are errors. SI units, radians.
``--scenario`` takes a built-in name (a ``.toml`` shipped in ``reconfsim/scenario_files``) or a path.
Schema (see README.md for the full example)::

    name, description, mode = "reconfigure" | "free", unlock = [lock groups] (default: all;
    the canonical arm's: "cyl1", "cyl2"), on_collision = "warn" | "stop"
    [arm]        the arm (default: the canonical arm of PHYSICS.md section 2): file (a URDF or
                 xacro, relative to the scenario file), args = {xacro arguments}, active =
                 [the motors, in theta order], ee = the docking frame, [arm.locks] a lock group
                 -> [its passive 1-DOF joints] (see reconfsim.arm.description)
    [model]      the canonical arm's xacro argument overrides, e.g. tube_density = 2.0
    [initial]    theta = [n_a x rad] (arm.active order) or {joint = rad}, psi = {label = m or
                 rad} (the canonical arm's labels: L1, alpha1, L2, alpha2; any other arm's:
                 its passive joints' names)
    [target]     psi = {...}  (reconfigure: required, the unlocked coordinates only),
                 waypoints = [{...}, ...] (passed in order before psi), speed_limit = number or
                 {...} [m/s, rad/s] (a quintic setpoint path; without it: a step to psi)
    [control]    kp, kd: a number or a table per coordinate; printed_sign = false;
                 saturate = true (clip each motor at its URDF effort),
                 self_motion_damping = 3.0 [N m s/rad] (when the dock and closures leave the
                 arm a self-motion, r < n: the joint damping of the motions that keep psi still),
                 rate [Hz] (a digital controller: law and estimator sampled, torques held;
                 absent: continuous), delay = false (one period of computation delay),
                 seed = 0 (of the sensor and torque noise)
    [sensors]    (needs control.rate) resolution = counts per revolution (revolute motors) or
                 per metre (prismatic), a number or a table by motor (0: exact); noise = sigma
                 [rad or m], a number or a table by motor; rate = "difference" | "filter",
                 bandwidth [rad/s] (of "filter")
    [actuators]  torque_noise = sigma [N m] (needs control.rate), viscous [N m s/rad], coulomb
                 [N m]: each a number or a table by motor (the motors' friction)
    [friction]   the unlocked passive joints' friction: viscous [N s/m, N m s/rad], coulomb
                 [N, N m], each a number or a table by coordinate; velocity_scale [m/s, rad/s]
                 of the Coulomb part's tanh (default 1e-4); over the URDF's <dynamics damping
                 friction> (reconfsim.arm.friction)
    [estimator]  gain [1/s] (K_omega = gain I_r), initial_error = {...}
    [free]       kinetic_energy [J], psi_rate = {...} (the direction of the initial rates)
    [sim]        duration [s], integrator = "rk4" | "adaptive" | "radau", dt [s], rtol, atol,
                 max_step [s],
                 gravity = [3 x m/s^2], drift_compensation = true
    [dock]       directions = subset of ["x", "y", "z", "rx", "ry", "rz"]
    [[obstacle]] fixed shapes in B the clearance checks like the satellite: name, shape = "box"
                 | "cylinder" | "sphere", size ([x, y, z] | [radius, length] | [radius], m),
                 position [3 x m], rpy [3 x rad] (reconfsim.arm.obstacles)
    [timed_path] instead of target.speed_limit: a timed setpoint with its feedforward
                 (``plan --time-optimal --write``; its keys: reconfsim.scenarios.timed_path)
    [[closure]]  further loop closures after the dock, each held where it is at the initial
                 configuration: frame (a frame of the arm), to (a frame, or none: the world),
                 kind = "point" | "weld", directions, name (see reconfsim.chain.closures)

Every value is checked here, once, against :data:`SCHEMA` (typed keys of
:mod:`reconfsim.core.validation`): its structure (a number, an array of strings, a table of
numbers, ...), finiteness and physical bounds (each key's; :data:`MODEL_BOUNDS` for the xacro
arguments), so that any malformed value becomes one :class:`ReconfsimError` naming the file, the
key and what is allowed. The joint ranges and the initial singularity test need the model:
``experiment.prepare``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

from ..arm.control import SELF_MOTION_DAMPING
from ..arm.digital import RATE_ESTIMATES
from ..arm.friction import VELOCITY_SCALE
from ..arm.dock import DIRECTIONS, check_counts, direction_rows
from ..arm.description import CANONICAL, ArmDescription, check_roles, defaults_from
from ..arm.model import default_model_path, xacro_defaults
from ..arm.obstacles import SIZES, Obstacle
from ..chain.closures import KINDS, POINT_DIRECTIONS, WELD_DIRECTIONS
from ..chain.stepping import INTEGRATORS
from ..core.errors import ReconfsimError
from ..core.validation import (Choice, Either, Fields, Flag, Groups, Integer, Number, Numbers,
                               NumberTable, Strings, Subset, Table, Tables, Text, show)
from .model_file import read_model_file
from .timed_path import TIMED_PATH, read_timed_path

PSI_NAMES = CANONICAL.labels  # the canonical arm's: L1 alpha1 L2 alpha2
MODES = ("reconfigure", "free")
# on_collision: a contact is reported; or it also stops the run there (partial, exit 3)
ON_COLLISION = ("warn", "stop")
MAX_NAME = 100          # characters of a scenario name (it names the result folder)

# Physical bounds of the values, SI units, declared with their keys below. They keep every
# run's arithmetic finite and its meaning physical: gains and rates 1e5 times the paper's
# (Kp = 5, Kd = 30, K_omega = 10 1/s) are still allowed; a step below 1 us resolves nothing the
# closed loop has (its fastest pole is about -214 1/s); an absolute tolerance below 1e-15 is
# below the round-off of the O(1) m, rad, m/s states; relative tolerances below 100 eps see only
# round-off, and at 1 or above they control nothing.
RTOL_RANGE = (100 * 2.220446049250313e-16, 1.0)
# Bounds of the xacro arguments ([m], [kg/m], [kg], [kg m^2], [rad]): below them the inertia
# matrix loses its digits (a 1e-300 kg joint makes K = NaN), above them nothing is an arm.
# ``model.check_model_args`` then checks the construction (length_max reachable, ...).
MODEL_BOUNDS: dict[str, tuple[float, float]] = {
    **{k: (0.0, 100.0) for k in ("d1", "d4", "d5", "d6")},
    **{k: (1e-3, 100.0) for k in ("outer_length", "inner_length", "housing_length",
                                  "length_min", "length_max", "satellite_size")},
    "tube_radius": (1e-4, 10.0), "tube_density": (1e-3, 1e5), "joint_mass": (1e-3, 1e5),
    "joint_inertia": (1e-9, 1e5), "angle_limit": (1e-3, 100.0), "extra_modules": (0, 64),
}


class Labels(tuple):
    """The psi labels allowed in a table, with ``every`` label of the arm (a label of a locked
    group is said to be one)."""

    every: tuple[str, ...] = ()

    @classmethod
    def of(cls, names, every) -> "Labels":
        out = cls(names)
        out.every = tuple(every)
        return out


class PsiTable(NumberTable):
    """Values by psi label (``L1`` ...): a label of a locked group is said to be one."""

    def refusal(self, name: str, names: Sequence[str], none: str) -> str:
        if name not in getattr(names, "every", ()):
            return super().refusal(name, names, none)
        return (f"not allowed here; {name} belongs to a locked group; allowed: "
                + ", ".join(names))


# theta: an array in arm.active order or a table by motor (prepare checks the joint ranges)
THETA = Either(Numbers(Number((-100.0, 100.0))), NumberTable(Number((-100.0, 100.0)),
                                                             "unknown motor"))
PSI = PsiTable(Number((-100.0, 100.0)))                       # [m, rad]; likewise
GAIN = Number((0.0, 1e6))                 # kp [N/m, N m/rad], kd [N s/m, N m s/rad], [1/s]
GAINS = Either(GAIN, PsiTable(GAIN))      # one for every unlocked coordinate, or by name


def per_motor(item: Number) -> Either:
    """One number for every motor, or a table by motor joint name."""
    return Either(item, NumberTable(item, "unknown motor"))


# Friction coefficients [N s/m, N m s/rad] and [N, N m]: 1e4 times a harmonic drive's are allowed
FRICTION = Number((0.0, 1e4))
# The [sim] table of every kind of scenario (a mission's has no duration and no
# drift_compensation)
SIM = Table({
    "duration": Number((1e-6, 1e7), positive=True),                    # [s]
    "integrator": Choice(INTEGRATORS),
    "dt": Number((1e-6, 1e3), positive=True),                          # [s]; and <= duration
    "rtol": Number(RTOL_RANGE, positive=True, open_above=True),
    "atol": Number((1e-15, 1.0), positive=True),
    "max_step": Number((1e-9, math.inf), positive=True, unlimited=True),  # [s]; >= dt / 1000
    "gravity": Numbers(Number((-1e3, 1e3)), 3, "numbers [m/s^2]"),   # ~100 g per component
    "drift_compensation": Flag(),
})
NAME, DESCRIPTION = Text(MAX_NAME), Text(2000)
MODEL = NumberTable({k: Number(b) for k, b in MODEL_BOUNDS.items()}, "unknown model argument")
CLOSURE = Table({"name": Text(MAX_NAME), "frame": Text(MAX_NAME), "to": Text(MAX_NAME),
                 "kind": Choice(KINDS), "directions": Strings()})
OBSTACLE = Table({"name": Text(MAX_NAME), "shape": Choice(tuple(SIZES)),
                  "size": Numbers(Number((1e-6, 1e3), positive=True)),           # [m]
                  "position": Numbers(Number((-1e3, 1e3)), 3, "numbers [m]"),
                  "rpy": Numbers(Number((-100.0, 100.0)), 3, "angles [rad]")})
SCHEMA = Table({
    "name": NAME, "description": DESCRIPTION,
    "mode": Choice(MODES, note=" (an arm scenario's modes; a mechanism is a file of its own, "
                   "with mode = \"mechanism\")"),
    "unlock": Strings(),   # lock groups of the arm (read with it)
    "on_collision": Choice(ON_COLLISION),
    "arm": Table({"file": Text(1000), "args": NumberTable(unknown="unknown xacro argument"),
                  "active": Strings(), "ee": Text(MAX_NAME), "locks": Groups()}),
    "model": MODEL,
    "initial": Table({"theta": THETA, "psi": PSI}),
    "target": Table({"psi": PSI, "waypoints": Tables(PSI, "array of tables of numbers"),
                     "speed_limit": Either(Number((0.0, 1e3)),                 # [m/s, rad/s]
                                           PsiTable(Number((0.0, 1e3))))}),   # and > 0
    "control": Table({"kp": GAINS, "kd": GAINS, "printed_sign": Flag(), "saturate": Flag(),
                      "self_motion_damping": Number((0.0, 1e6)),           # [N m s/rad]
                      "rate": Number((1e-2, 1e5), positive=True),           # [Hz]
                      "delay": Flag(), "seed": Integer(0)}),
    "sensors": Table({"resolution": per_motor(Number((0.0, 1e12))),  # counts per rev or per m
                      "noise": per_motor(Number((0.0, 1.0))),         # [rad, m]
                      "rate": Choice(RATE_ESTIMATES),
                      "bandwidth": Number((1e-3, 1e9), positive=True)}),   # [rad/s]
    "actuators": Table({"torque_noise": per_motor(Number((0.0, 1e4))),     # [N m]
                        "viscous": per_motor(FRICTION), "coulomb": per_motor(FRICTION)}),
    "friction": Table({"viscous": Either(FRICTION, PsiTable(FRICTION)),
                       "coulomb": Either(FRICTION, PsiTable(FRICTION)),
                       "velocity_scale": Number((1e-9, 1.0), positive=True)}),  # [m/s, rad/s]
    "estimator": Table({"gain": GAIN,
                        "initial_error": PsiTable(Number((-10.0, 10.0)))}),   # [m, rad]
    "free": Table({"kinetic_energy": Number((1e-12, 1e3)),   # [J]; the paper's K0 = 3.2e-2 J
                   "psi_rate": PsiTable(Number((-1e6, 1e6)))}),  # a direction: only ratios
    "sim": SIM,
    "dock": Table({"directions": Strings(DIRECTIONS)}),
    "closure": Tables(CLOSURE),
    "obstacle": Tables(OBSTACLE),
    "timed_path": TIMED_PATH,
})


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. psi-valued fields map psi labels (``L1`` ...) to values.

    Attributes:
        source: the file it came from (named in every error message).
        arm: the arm's roles (``[arm]``; default the canonical arm); arm_urdf: its checked
            URDF when ``[arm]`` gives one (None: the canonical xacro with ``model_args``).
        unlock: the lock groups unlocked.
        model_args: the xacro arguments (``[model]`` or ``arm.args``).
        theta0: initial motor angles in ``arm.active`` order [rad].
        psi0: initial passive coordinates, every one [m, rad] (locked ones stay there).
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
        obstacles: :class:`reconfsim.arm.obstacles.Obstacle` s in B (``[[obstacle]]``).
        control_rate: the digital controller's rate [Hz]; None: continuous; control_delay:
            one period of computation delay; seed: of the noise.
        sensors: None (the true theta, theta'), or {"resolution", "noise"} by motor [counts
            per rev or per m, rad or m], "rate", "bandwidth" [rad/s].
        torque_noise: sigma by motor [N m] (empty: none).
        friction: {"viscous", "coulomb"}: by passive label (unlocked) and by motor joint name,
            the values given (the others keep the URDF's); "velocity_scale" [m/s, rad/s].
        on_collision: "warn" (contacts are reported) or "stop" (the run also stops, partial).
        waypoints: intermediate setpoints, each a full psi dict of the unlocked coordinates
            (a coordinate left out holds its previous value); speed_limit: per unlocked
            coordinate [m/s, rad/s]; empty: a step to ``target``.
        timed_path: ``[timed_path]`` (None: none): {"t": knot times [s], "psi", "rate",
            "force_start", "force_end": by unlocked label, "torque_start", "torque_end": by
            motor [N m]}, each a tuple.
    """

    name: str
    source: str
    description: str = ""
    mode: str = "reconfigure"
    unlock: tuple[str, ...] = CANONICAL.groups
    model_args: dict = field(default_factory=dict)
    theta0: tuple[float, ...] = CANONICAL.theta0
    psi0: dict = field(default_factory=lambda: dict(CANONICAL.psi0))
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
    timed_path: dict | None = None
    closures: tuple = ()
    obstacles: tuple = ()
    arm: ArmDescription = CANONICAL
    arm_urdf: str | None = field(default=None, repr=False)
    control_rate: float | None = None
    control_delay: bool = False
    seed: int = 0
    sensors: dict | None = None
    torque_noise: dict = field(default_factory=dict)
    friction: dict = field(default_factory=lambda: {"viscous": {}, "coulomb": {},
                                                    "velocity_scale": VELOCITY_SCALE})

    @property
    def unlocked_names(self) -> tuple[str, ...]:
        """The psi labels of the unlocked groups, in psi order."""
        return self.arm.unlocked_labels(self.unlock)


# Bounds that keep a run finite in memory and time: samples held in memory (states and
# diagnostics take ~0.5 kB each) and integrator steps between two samples.
MAX_SAMPLES = 2e7
MAX_STEPS_PER_SAMPLE = 1000


def per_coordinate(fields: Fields, key: str, names: tuple[str, ...]) -> dict:
    """The value of ``key`` by psi name: one number for every name in ``names``, or a table of
    some of them."""
    if isinstance(fields.get(key), dict):
        return fields.read(key, None, names)
    value = fields.read(key)
    return {n: value for n in names}


def gains(fields: Fields, key: str, names: tuple[str, ...], default: float) -> dict:
    """A value ``key`` by name (a gain kp, kd by unlocked coordinate; an encoder's resolution
    by motor), one number or a table; a name not given keeps ``default``."""
    given = per_coordinate(fields, key, names) if key in fields else {}
    return {**{n: default for n in names}, **given}


def from_dict(raw: dict, src: str, default_name: str = "scenario",
              folder: Path | None = None) -> Scenario:
    """Validate a parsed scenario table (see the module docstring for the schema); ``folder``:
    the scenario file's, where ``arm.file`` is found (default: the working directory)."""
    # the mode says what the file is: read first, so that another kind's file is refused there
    mode = SCHEMA.fields["mode"].read(src, "mode", raw.get("mode", "reconfigure"))
    SCHEMA.check(src, "", raw)
    top = SCHEMA.open(src, "", raw)
    name, description = top.read("name", default_name), top.read("description", "")
    arm, arm_urdf, model_args = read_arm(top, Path(".") if folder is None else folder)
    unlock = Subset(arm.groups, "lock group", "there is nothing to move otherwise").read(
        src, "unlock", top.get("unlock", list(arm.groups)))
    unlocked = Labels.of(arm.unlocked_labels(unlock), arm.labels)
    on_collision = top.read("on_collision", "warn")
    initial = top.table("initial")
    theta0 = read_theta(initial, arm)
    psi0 = {**arm.psi0, **initial.read("psi", {}, arm.labels)}
    target = _target(top, mode, psi0, unlocked)
    waypoints, speed_limit = _path(top.table("target"), psi0, unlocked)
    timed_path = read_timed_path(top, mode, psi0, target, unlocked, arm)
    control = top.table("control")
    est = top.table("estimator")
    kp, kd = gains(control, "kp", unlocked, 5.0), gains(control, "kd", unlocked, 30.0)
    damping = control.read("self_motion_damping", SELF_MOTION_DAMPING)
    gain = est.read("gain", 10.0)
    initial_error = {**{n: 0.0 for n in unlocked}, **est.read("initial_error", {}, unlocked)}
    kinetic_energy, psi_rate = _free(top.table("free"), mode, unlocked, arm)
    sim = _sim(top.table("sim"), mode)
    flown = _as_flown(top, control, mode, unlocked, arm)
    rate = flown["control_rate"]
    for key in ("rtol", "atol", "max_step"):
        if rate is not None and sim[key] is not None:
            raise ReconfsimError.at(src, f"sim.{key}", "not used with control.rate: the plant "
                                    "is stepped by RK4 between the controller's instants (its "
                                    "step follows the plant's poles)")
    if rate is not None and rate * sim["dt"] > MAX_STEPS_PER_SAMPLE:
        raise ReconfsimError.at(src, "control.rate", f"{flown['control_rate']:g} Hz gives "
                                f"{flown['control_rate'] * sim['dt']:.3g} controller periods per "
                                f"sample of sim.dt = {sim['dt']:g} s; allowed: at most "
                                f"{MAX_STEPS_PER_SAMPLE} (lower the rate or sim.dt)")
    rows = direction_rows(top.table("dock").get("directions", list(DIRECTIONS)), src)
    closures = _closures(top)
    check_counts(len(arm.active), len(unlocked),
                 len(rows) + sum(len(c["directions"]) for c in closures), src,
                 "closure" if closures else "dock.directions")
    return Scenario(
        name=name, source=src, description=description, mode=mode, unlock=unlock,
        model_args=model_args, theta0=theta0, psi0=psi0, target=target, kp=kp, kd=kd,
        printed_sign=control.read("printed_sign", False),
        saturate=control.read("saturate", True), self_motion_damping=damping,
        estimator_gain=gain, initial_error=initial_error, kinetic_energy=kinetic_energy,
        psi_rate=psi_rate, directions=tuple(DIRECTIONS[i] for i in rows),
        on_collision=on_collision, waypoints=waypoints, speed_limit=speed_limit,
        timed_path=timed_path, closures=closures, obstacles=read_obstacles(top), arm=arm,
        arm_urdf=arm_urdf,
        **flown, **sim)


def _as_flown(top: Fields, control: Fields, mode: str, unlocked: tuple[str, ...],
              arm: ArmDescription) -> dict:
    """The controller's rate, the sensors, the actuators and the joints' friction
    (``[control]`` rate, delay and seed; ``[sensors]``, ``[actuators]``, ``[friction]``)."""
    src = top.src
    rate = control.read("rate") if "rate" in control else None
    sensors, actuators, friction = (top.table(k) for k in ("sensors", "actuators", "friction"))
    if mode == "free":
        for key, where in (("control", top), ("sensors", top), ("torque_noise", actuators)):
            if key in where:
                name = key if where is top else f"actuators.{key}"
                raise ReconfsimError.at(src, name, "not used in mode 'free' (no controller)")
    if rate is None:
        for name, key, where in (("sensors", "sensors", top),
                                 ("actuators.torque_noise", "torque_noise", actuators),
                                 ("control.delay", "delay", control),
                                 ("control.seed", "seed", control)):
            if key in where:
                raise ReconfsimError.at(src, name, "needs control.rate: sensors and noise are "
                                        "read at a digital controller's sampling instants")
    read_sensors = None
    if "sensors" in top:
        read_sensors = {"resolution": gains(sensors, "resolution", arm.active, 0.0),
                        "noise": gains(sensors, "noise", arm.active, 0.0),
                        "rate": sensors.read("rate", "difference"),
                        "bandwidth": (sensors.read("bandwidth") if "bandwidth" in sensors
                                      else math.inf)}
        if read_sensors["rate"] == "filter" and "bandwidth" not in sensors:
            raise ReconfsimError.at(src, "sensors.bandwidth", "required with rate = \"filter\": "
                                    "the filter's bandwidth [rad/s]")
        if read_sensors["rate"] != "filter" and "bandwidth" in sensors:
            raise ReconfsimError.at(src, "sensors.bandwidth", "only with rate = \"filter\"")
    torque_noise = (gains(actuators, "torque_noise", arm.active, 0.0)
                    if "torque_noise" in actuators else {})
    coefficients = {}
    for key in ("viscous", "coulomb"):
        coefficients[key] = {**(per_coordinate(friction, key, unlocked) if key in friction
                                else {}),
                             **(per_coordinate(actuators, key, arm.active) if key in actuators
                                else {})}
    return {"control_rate": rate, "control_delay": control.read("delay", False),
            "seed": control.read("seed", 0), "sensors": read_sensors,
            "torque_noise": torque_noise,
            "friction": {**coefficients,
                         "velocity_scale": friction.read("velocity_scale", VELOCITY_SCALE)}}


def read_arm(top: Fields, folder: Path) -> tuple[ArmDescription, str | None, dict]:
    """(the roles, the checked URDF or None, the xacro arguments) of ``[arm]`` and ``[model]``:
    without ``[arm]`` the canonical arm with ``[model]``'s arguments; with it, the roles checked
    on the model (:func:`reconfsim.arm.description.check_roles`) and ``[model]`` refused."""
    if "arm" not in top:
        return CANONICAL, None, top.read("model", {}, sorted(xacro_defaults(default_model_path())))
    src, table = top.src, top.table("arm")
    if "model" in top:
        raise ReconfsimError.at(src, "model", "the canonical arm's xacro arguments; with [arm], "
                                "give the arm's own as arm.args")
    for key in ("active", "ee", "locks"):
        if key not in table:
            raise ReconfsimError.at(src, f"arm.{key}", "required with [arm]: "
                                    + {"active": "the motors' joint names, in theta order",
                                       "ee": "the docking frame (a link or frame name)",
                                       "locks": "lock groups, e.g. seg1 = [\"ext1\"]"}[key])
    urdf, path, args = read_model_file(table, folder)
    locks = {g: tuple((j, j) for j in joints) for g, joints in table.read("locks").items()}
    desc = ArmDescription(path=path.resolve(), active=tuple(table.read("active")),
                          ee=table.read("ee"), locks=locks)
    try:
        import pinocchio as pin

        full = pin.buildModelFromXML(urdf)
    except (ValueError, RuntimeError) as exc:
        raise ReconfsimError.at(src, "arm.file", f"Pinocchio cannot build a model from it "
                                f"({exc})") from None
    check_roles(desc, full, src)
    theta0, psi0, prismatic = defaults_from(full, desc.active, locks)
    return replace(desc, theta0=theta0, psi0=psi0, prismatic=prismatic), urdf, args


def read_theta(initial: Fields, arm: ArmDescription) -> tuple[float, ...]:
    """``initial.theta``: an array in ``arm.active`` order or a table by motor (the others at
    the arm's default)."""
    if "theta" not in initial:
        return tuple(arm.theta0)
    if isinstance(initial.get("theta"), dict):
        given = initial.read("theta", None, arm.active)
        return tuple(given.get(j, x) for j, x in zip(arm.active, arm.theta0))
    theta = initial.read("theta")
    if len(theta) != len(arm.active):
        raise ReconfsimError.at(initial.src, "initial.theta", f"must be {len(arm.active)} angles "
                                f"[rad] (one per motor of arm.active: {', '.join(arm.active)}), "
                                f"got {len(theta)}")
    return tuple(theta)


def _target(top: Fields, mode: str, psi0: dict, unlocked: tuple[str, ...]) -> dict:
    """``target.psi``: required in mode "reconfigure" (the coordinates left out hold psi0),
    refused in mode "free"."""
    if mode == "free":
        if "target" in top:
            raise ReconfsimError.at(top.src, "target", "not used in mode 'free'")
        return {}
    target = top.table("target")
    if "psi" not in target:
        raise ReconfsimError.at(top.src, "target.psi", "required: targets of the unlocked "
                                "coordinates " + ", ".join(unlocked))
    return {**{n: psi0[n] for n in unlocked}, **target.read("psi", None, unlocked)}


def _free(free: Fields, mode: str, unlocked: tuple[str, ...], arm: ArmDescription
          ) -> tuple[float, dict]:
    """(K0 [J], the direction of psi'(0) scaled to max |.| = 1) of ``[free]``; by default
    1 m/s on each prismatic joint, 0.1 rad/s on each revolute one."""
    kinetic_energy = free.read("kinetic_energy", 0.032)
    psi_rate = {n: 1.0 if arm.unit(n) == "m" else 0.1 for n in unlocked}
    if "psi_rate" in free:
        psi_rate = {**{n: 0.0 for n in unlocked}, **free.read("psi_rate", None, unlocked)}
    if mode == "free" and not any(psi_rate.values()):
        raise ReconfsimError.at(free.src, "free.psi_rate", "must not be all zero")
    if any(psi_rate.values()):  # a direction: scaled to max |.| = 1, so 1e-320 is one too
        largest = max(abs(x) for x in psi_rate.values())
        psi_rate = {n: x / largest for n, x in psi_rate.items()}
    return kinetic_energy, psi_rate


def _sim(sim: Fields, mode: str) -> dict:
    """The integration fields of a :class:`Scenario` from ``[sim]``: each key's own checks,
    then those between them (dt <= duration, samples on the duration, their count, the
    smallest max_step)."""
    src = sim.src
    duration, dt = sim.read("duration", 80.0), sim.read("dt", 0.005)
    # absent: the integrator's own default
    tols = {k: sim.read(k) if k in sim else None for k in ("rtol", "atol", "max_step")}
    if dt > duration:
        raise ReconfsimError.at(src, "sim.dt", f"must be <= sim.duration = {duration:g} s, got "
                                f"{dt:g}")
    steps = duration / dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        # samples fall on t = k dt: a duration between two of them would be silently rounded
        below, above = math.floor(steps) * dt, math.ceil(steps) * dt
        raise ReconfsimError.at(src, "sim.duration", f"{duration:g} s is not a multiple of "
                                f"sim.dt = {dt:g} s; nearest allowed: {below:.12g} s or "
                                f"{above:.12g} s")
    if steps > MAX_SAMPLES:
        raise ReconfsimError.at(src, "sim.dt", f"gives {steps:.3g} samples; allowed: at most "
                                f"{MAX_SAMPLES:.0e}, i.e. dt >= {duration / MAX_SAMPLES:.3g} s")
    max_step = tols["max_step"]
    if max_step is not None and max_step < dt / MAX_STEPS_PER_SAMPLE:
        raise ReconfsimError.at(src, "sim.max_step", f"must be >= sim.dt / "
                                f"{MAX_STEPS_PER_SAMPLE} = {dt / MAX_STEPS_PER_SAMPLE:g} s, got "
                                f"{max_step:g}")
    # reconfiguration is stiff (PHYSICS.md section 2): Radau; the free system is conservative, and
    # an L-stable method damps its fast modes: RK4, as in the paper's energy test
    integrator = sim.read("integrator", "radau" if mode == "reconfigure" else "rk4")
    return {"duration": duration, "dt": dt, **tols, "integrator": integrator,
            "gravity": sim.read("gravity", [0.0, 0.0, 0.0]),
            "drift_compensation": sim.read("drift_compensation", True)}


def read_obstacles(top: Fields) -> tuple[Obstacle, ...]:
    """The ``[[obstacle]]`` tables: each shape with its size's length, names unique."""
    out = []
    entries = SCHEMA.fields["obstacle"].entries(top.src, "obstacle", top.get("obstacle", []))
    for i, ob in enumerate(entries):
        for key in ("shape", "size", "position"):
            if key not in ob:
                raise ReconfsimError.at(ob.src, ob.at(key), "required: " + {
                    "shape": "one of " + ", ".join(SIZES), "size": "[m], by shape: box [x, y, "
                    "z], cylinder [radius, length], sphere [radius]",
                    "position": "[x, y, z] of its centre in B [m]"}[key])
        shape, size = ob.read("shape"), ob.read("size")
        if len(size) != SIZES[shape]:
            raise ReconfsimError.at(ob.src, ob.at("size"), f"a {shape} takes {SIZES[shape]} "
                                    f"numbers, got {len(size)}")
        name = ob.read("name") if "name" in ob else str(i)
        if name in (o.name for o in out):
            raise ReconfsimError.at(ob.src, ob.at("name"), f"{name!r} names two obstacles")
        out.append(Obstacle(name, shape, tuple(size), tuple(ob.read("position")),
                            tuple(ob.read("rpy", [0.0, 0.0, 0.0]))))
    return tuple(out)


def _closures(top: Fields) -> tuple[dict, ...]:
    """The [[closure]] tables (structure and kinds; the frames are checked on the model)."""
    out = []
    entries = SCHEMA.fields["closure"].entries(top.src, "closure", top.get("closure", []))
    for i, c in enumerate(entries):
        if "frame" not in c:
            raise ReconfsimError.at(c.src, c.at("frame"), "required: a frame of the arm")
        kind = c.read("kind", "point")
        texts = {key: c.read(key) for key in ("name", "frame", "to") if key in c}
        axes = WELD_DIRECTIONS if kind == "weld" else POINT_DIRECTIONS
        directions = c.read("directions", list(axes))
        if (not directions or len(set(directions)) != len(directions)
                or not set(directions) <= set(axes)):
            raise ReconfsimError.at(c.src, c.at("directions"), f"must be distinct, non-empty, "
                                    f"from {', '.join(axes)}; got {show(directions)}")
        out.append({"name": texts.get("name", f"closure{i}"), "frame": texts["frame"],
                    "to": texts.get("to"), "kind": kind, "directions": tuple(directions)})
    return tuple(out)


def _path(target: Fields, psi0: dict, unlocked: tuple[str, ...]) -> tuple[tuple, dict]:
    """(waypoints, speed_limit) of ``[target]``: each waypoint completed from the previous one
    (the first from psi0); the limits > 0 per unlocked coordinate."""
    src = target.src
    raw_points = target.get("waypoints", [])
    if raw_points and "speed_limit" not in target:
        raise ReconfsimError.at(src, "target.speed_limit", "required with target.waypoints: "
                                "a number or a table per coordinate [m/s, rad/s]")
    limits: dict = {}
    if "speed_limit" in target:
        limits = per_coordinate(target, "speed_limit", unlocked)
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
        previous = {**previous, **PSI.read(src, f"target.waypoints[{i}]", wp, unlocked)}
        points.append(previous)
    return tuple(points), limits
