"""Mechanism scenarios (``mode = "mechanism"``): any URDF/xacro model, loop closures, force
elements and an initial state, in TOML; validated once at load, built by :func:`prepare`.

Schema (every key optional unless noted; unknown keys are errors; SI units, radians)::

    name, description, mode = "mechanism" (required)
    [model]      file (required): a model shipped in reconfsim/models or a path relative to the
                 scenario file (.urdf or .xacro); args = {xacro argument overrides}
    [[closure]]  frame (required), to (a frame; omit for the world), kind = "point" | "weld",
                 directions (point: subset of x y z, world axes, default all three; weld: all
                 six, the default, or rx ry rz),
                 position = [3 x m], rpy = [3 x rad]: the reference pose in `to`'s frame or,
                 for the world, in B (default: coincident with `to`'s frame; for the world,
                 `frame`'s pose at the initial configuration), name
    [[spring]]   a, b (frames, required), stiffness [N/m], rest_length [m], damping [N s/m]
    [[torque]]   joint (required), value [N m], amplitude [N m], frequency [Hz], phase [rad]:
                 tau(t) = value + amplitude sin(2 pi frequency t + phase)
    [initial]    q = {joint = value}, v = {joint = value} (joints left out: 0); or
                 testset_q = [...] in the [testset] coordinates (then q is not allowed)
    [testset]    a published reference in its own coordinates: names, joints (one per name),
                 offsets [rad or m]: joint coordinate = reference coordinate + offset;
                 t [s] and q at t (required together), qdd0 and lambda0 (at t = 0;
                 lambda0 one per closure row; neither all zero: errors are relative),
                 lambda_sign: lambda_reference = lambda_sign * lambda (default 1), source
    [branch]     the exact 1-DOF solution on a straight branch: the closures hold along the
                 line q(s) = q(0) + s u through the initial state along its velocity,
                 u = q'(0) / |q'(0)| (checked over a turn of the fastest joint), so the motion
                 on it is s'' = u^T (tau - C q' - G) / (u^T M u), integrated tightly on the open
                 chain (the N-four-bar's parallelogram branch: cranks turn, couplers
                 translate); point (a frame, required): its position is compared with that
                 solution at every sample; source
    [sim]        as the arm's: duration, integrator (default "radau"), dt, rtol, atol,
                 max_step, gravity, drift_compensation
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ..arm.model import check_urdf, expand_urdf, xacro_defaults
from ..chain.closures import POINT_DIRECTIONS, WELD_DIRECTIONS, Closure
from ..chain.forces import JointTorque, Spring
from ..chain.mechanism import Mechanism, MechanismSystem, initial_state
from ..chain.stepping import IntegratorSettings
from ..core.errors import ReconfsimError
from ..core.validation import (NUMBER, NUMBER_TABLE, NUMBERS, SIM_SCHEMA, STRING, STRINGS, TABLES,
                               check_keys, number, one_of, show, text)

if TYPE_CHECKING:  # annotations only: scenarios.load imports this module
    from .. import scenarios

CLOSURE_KEYS = {"name": STRING, "frame": STRING, "to": STRING, "kind": STRING,
                "directions": STRINGS, "position": NUMBERS, "rpy": NUMBERS}
SPRING_KEYS = {"a": STRING, "b": STRING, "stiffness": NUMBER, "rest_length": NUMBER,
               "damping": NUMBER}
TORQUE_KEYS = {"joint": STRING, "value": NUMBER, "amplitude": NUMBER, "frequency": NUMBER,
               "phase": NUMBER}
SCHEMA: dict[str, Any] = {
    "name": STRING, "description": STRING, "mode": STRING,
    "model": {"file": STRING, "args": NUMBER_TABLE},
    "closure": TABLES, "spring": TABLES, "torque": TABLES,
    "initial": {"q": NUMBER_TABLE, "v": NUMBER_TABLE, "testset_q": NUMBERS},
    "testset": {"names": STRINGS, "joints": STRINGS, "offsets": NUMBERS, "t": NUMBER,
                "q": NUMBERS, "qdd0": NUMBERS, "lambda0": NUMBERS, "lambda_sign": NUMBER,
                "source": STRING},
    "branch": {"point": STRING, "source": STRING},
    "sim": SIM_SCHEMA,
}
# Physical bounds (lo, hi) of a mechanism's numbers, SI units, by key without its index: they
# keep the arithmetic finite (a 1e308 N/m spring overflows its energy) and admit every
# laboratory mechanism (Andrews': c0 = 4530 N/m, mom = 0.033 N m, q''(0) ~ 1.4e4 rad/s^2).
BOUNDS: dict[str, tuple[float, float]] = {
    "closure.position": (-1e3, 1e3), "closure.rpy": (-100.0, 100.0),        # [m], [rad]
    "spring.stiffness": (0.0, 1e9), "spring.rest_length": (0.0, 1e3),       # [N/m], [m]
    "spring.damping": (0.0, 1e9),                                           # [N s/m]
    "torque.value": (-1e6, 1e6), "torque.amplitude": (-1e6, 1e6),           # [N m]
    "torque.frequency": (0.0, 1e4), "torque.phase": (-100.0, 100.0),        # [Hz], [rad]
    "initial.q": (-100.0, 100.0), "initial.v": (-1e3, 1e3),                 # [rad or m](/s)
    "initial.testset_q": (-100.0, 100.0), "testset.offsets": (-100.0, 100.0),
    "testset.t": (0.0, 1e7), "testset.q": (-1e6, 1e6),                      # [s], reference
    "testset.qdd0": (-1e12, 1e12), "testset.lambda0": (-1e12, 1e12),
    "testset.lambda_sign": (-1.0, 1.0),
}
MAX_NAME = 100  # characters of a name (it names the result folder), as the arm's


def _finite(src: str, key: str, value: Any) -> float:
    """A finite float within :data:`BOUNDS` of ``key`` (its indices dropped) or of its table."""
    plain = re.sub(r"\[\d+\]", "", key)
    return number(src, key, value, BOUNDS.get(plain) or BOUNDS.get(plain.rsplit(".", 1)[0]))


@dataclass(frozen=True)
class TestSet:
    """A published reference solution and the map to it: joint = reference + offset.

    Attributes:
        names: the reference's coordinate names; joints: the joint behind each; offsets [rad, m].
        t: the reference time [s]; q: the coordinates there (or None); qdd0, lambda0: q'' and the
        multipliers at t = 0 (or None); lambda_sign: lambda_reference = sign * lambda; source.
    """

    __test__ = False  # not a pytest class

    names: tuple[str, ...]
    joints: tuple[str, ...]
    offsets: tuple[float, ...]
    t: float | None = None
    q: tuple[float, ...] | None = None
    qdd0: tuple[float, ...] | None = None
    lambda0: tuple[float, ...] | None = None
    lambda_sign: float = 1.0
    source: str = ""


@dataclass(frozen=True)
class Branch:
    """The exact solution on the straight branch through the initial state (module docstring).

    Attributes:
        point: the frame whose position is compared [m]; source: where the problem comes from.
    """

    point: str
    source: str = ""


@dataclass(frozen=True)
class MechanismScenario:
    """A validated mechanism scenario (see the module docstring)."""

    name: str
    source: str
    description: str
    urdf: str
    closures: tuple[dict, ...]
    springs: tuple[Spring, ...]
    torques: tuple[JointTorque, ...]
    q0: dict
    v0: dict
    testset_q0: tuple[float, ...] | None
    testset: TestSet | None
    sim: scenarios.Scenario  # only its integration fields are used
    branch: Branch | None = None
    mode: str = "mechanism"
    model_file: str = ""

    @property
    def duration(self) -> float:
        return self.sim.duration

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def integrator(self) -> str:
        return self.sim.integrator


def _numbers(src: str, key: str, value: Any, n: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list) or (n is not None and len(value) != n):
        raise ReconfsimError.at(src, key, f"must be an array of {n or 'some'} numbers, got "
                                f"{show(value)}")
    return tuple(_finite(src, f"{key}[{i}]", x) for i, x in enumerate(value))


def _table_list(raw: dict, key: str, keys: dict, src: str) -> list[dict]:
    items = raw.get(key, [])
    if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
        raise ReconfsimError.at(src, key, f"must be an array of tables ([[{key}]])")
    for i, item in enumerate(items):
        check_keys(item, keys, src, f"{key}[{i}].")
    return items


def _model_urdf(src: str, folder: Path, table: dict) -> tuple[str, str]:
    if "file" not in table:
        raise ReconfsimError.at(src, "model.file", "required: a .urdf or .xacro file")
    name = table["file"]
    shipped = Path(str(resources.files("reconfsim.models") / name))
    path = shipped if shipped.is_file() and "/" not in name else folder / name
    if not path.is_file():
        raise ReconfsimError.at(src, "model.file", f"no such file {name!r} (neither in "
                                "reconfsim/models nor next to the scenario)")
    args = table.get("args", {})
    if path.name.endswith(".xacro"):
        declared = xacro_defaults(path)
        for k, v in args.items():  # named here, by the scenario's key, not by the xacro file
            if k not in declared:
                raise ReconfsimError.at(src, f"model.args.{k}", "unknown xacro argument; "
                                        "allowed: " + one_of(sorted(declared), f"none ({name} "
                                                             "declares no <xacro:arg>)"))
            number(src, f"model.args.{k}", v)
        return expand_urdf(args, path), name
    if args:
        raise ReconfsimError.at(src, "model.args", "only a .xacro model takes arguments")
    try:
        urdf = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReconfsimError.at(src, "model.file", f"cannot read: {exc}") from None
    check_urdf(urdf, src, "model.file")
    return urdf, name


def _build_model(src: str, urdf: str) -> pin.Model:
    """Pinocchio's model of a checked URDF, with a mass matrix that is positive definite at
    q = 0 (a joint that moves no mass or inertia leaves q'' undetermined)."""
    try:
        model = pin.buildModelFromXML(urdf)
    except (ValueError, RuntimeError) as exc:
        raise ReconfsimError.at(src, "model.file", f"Pinocchio cannot build a model from it "
                                f"({exc}); allowed: a URDF of fixed, revolute and prismatic "
                                "joints") from None
    if model.nv:
        M = pin.crba(model, model.createData(), pin.neutral(model))
        M = np.triu(M) + np.triu(M, 1).T
        if not np.all(np.isfinite(M)) or np.linalg.eigvalsh(M).min() <= 1e-12 * max(
                1.0, float(np.abs(M).max())):
            joint = list(model.names)[1 + int(np.argmin(np.abs(np.diag(M))))]
            raise ReconfsimError.at(src, "model.file", f"the mass matrix at q = 0 is singular "
                                    f"(joint {joint!r} moves too little mass or inertia); "
                                    "allowed: links with mass > 0 and inertia beyond every "
                                    "joint")
    return model


def _testset(src: str, table: dict) -> TestSet | None:
    if not table:
        return None
    for key in ("names", "joints", "offsets"):
        if key not in table:
            raise ReconfsimError.at(src, f"testset.{key}", "required with [testset]")
    names = table["names"]
    n = len(names)
    if not n:
        raise ReconfsimError.at(src, "testset.names", "must name at least one reference "
                                "coordinate")
    joints = table["joints"]
    if not all(isinstance(x, str) for x in names + joints) or len(joints) != n:
        raise ReconfsimError.at(src, "testset.joints", f"must name one joint per reference "
                                f"coordinate ({n})")
    for key, items in (("names", names), ("joints", joints)):
        for i, x in enumerate(items):
            text(src, f"testset.{key}[{i}]", x, MAX_NAME)
            if x in items[:i]:  # two coordinates compared with the same one: meaningless
                raise ReconfsimError.at(src, f"testset.{key}[{i}]", f"{x!r} is also "
                                        f"testset.{key}[{items.index(x)}]; allowed: distinct "
                                        f"{key}")
    offsets = _numbers(src, "testset.offsets", table["offsets"], n)
    if ("t" in table) != ("q" in table):
        raise ReconfsimError.at(src, "testset.t", "testset.t and testset.q go together")
    t = _finite(src, "testset.t", table["t"]) if "t" in table else None
    vectors = {k: _numbers(src, f"testset.{k}", table[k], n) if k in table else None
               for k in ("q", "qdd0")}
    # its length is the closures' row count, checked by prepare once they are built
    vectors["lambda0"] = (_numbers(src, "testset.lambda0", table["lambda0"])
                          if "lambda0" in table else None)
    for k in ("qdd0", "lambda0"):  # reported relative to the reference's largest entry
        if vectors[k] is not None and max(map(abs, vectors[k]), default=0.0) < 1e-12:
            raise ReconfsimError.at(src, f"testset.{k}", ("is empty" if not vectors[k] else
                                                          "is zero") + ": its error is reported "
                                    "relative to the reference's largest entry; allowed: a "
                                    "reference with an entry of magnitude >= 1e-12, or no "
                                    f"testset.{k}")
    sign = _finite(src, "testset.lambda_sign", table.get("lambda_sign", 1.0))
    if sign not in (1.0, -1.0):
        raise ReconfsimError.at(src, "testset.lambda_sign", f"must be 1 or -1, got {sign:g}")
    text(src, "testset.source", str(table.get("source", "")), 2000)
    return TestSet(tuple(names), tuple(joints), offsets, t, vectors["q"], vectors["qdd0"],
                   vectors["lambda0"], sign, str(table.get("source", "")))


def from_dict(raw: dict, src: str, folder: Path, default_name: str,
              settings: "scenarios.Scenario") -> MechanismScenario:
    """Validate a parsed mechanism scenario (see the module docstring) whose keys
    :func:`reconfsim.scenarios.load.load` checked against :data:`SCHEMA` and whose ``[sim]`` it
    validated into ``settings``."""
    check_keys(raw, SCHEMA, src, "")
    if raw.get("mode") != "mechanism":  # a --set mode=... after the kind was chosen
        raise ReconfsimError.at(src, "mode", f"must be \"mechanism\" in a mechanism scenario, "
                                f"got {show(raw.get('mode'))}; allowed: \"mechanism\" (an arm "
                                "scenario is another file)")
    name = raw.get("name", default_name)
    text(src, "name", name, MAX_NAME)
    text(src, "description", raw.get("description", ""), 2000)
    urdf, model_file = _model_urdf(src, folder, raw.get("model", {}))
    model = _build_model(src, urdf)
    joint_names = list(model.names)[1:]
    joints_allowed = one_of(joint_names, "none (the model has no joints)")

    closures = []
    for i, c in enumerate(_table_list(raw, "closure", CLOSURE_KEYS, src)):
        if "frame" not in c:
            raise ReconfsimError.at(src, f"closure[{i}].frame", "required")
        for key in ("name", "frame", "to"):
            if key in c:
                text(src, f"closure[{i}].{key}", c[key], MAX_NAME)
        named, label = [x["name"] for x in closures], c.get("name", f"closure{i}")
        if label in named:  # rows and results are labelled by name
            raise ReconfsimError.at(src, f"closure[{i}].name", f"{label!r} is also "
                                    f"closure[{named.index(label)}]'s; allowed: distinct names")
        kind = c.get("kind", "point")
        spec = {"name": c.get("name", f"closure{i}"), "frame": c["frame"], "to": c.get("to"),
                "kind": kind, "directions": tuple(c.get("directions", WELD_DIRECTIONS if kind
                                                          == "weld" else POINT_DIRECTIONS)),
                "position": _numbers(src, f"closure[{i}].position", c["position"], 3)
                if "position" in c else None,
                "rpy": _numbers(src, f"closure[{i}].rpy", c["rpy"], 3) if "rpy" in c else None}
        closures.append(spec)
    springs = []
    for i, s in enumerate(_table_list(raw, "spring", SPRING_KEYS, src)):
        for key in ("a", "b"):
            if key not in s:
                raise ReconfsimError.at(src, f"spring[{i}].{key}", "required: a frame name")
            text(src, f"spring[{i}].{key}", s[key], MAX_NAME)
        values = {k: _finite(src, f"spring[{i}].{k}", s.get(k, 0.0))
                  for k in ("stiffness", "rest_length", "damping")}
        for k, x in values.items():
            if x < 0:
                raise ReconfsimError.at(src, f"spring[{i}].{k}", f"must be >= 0, got {x:g}")
        springs.append(Spring(s["a"], s["b"], **values))
    torques = []
    for i, tq in enumerate(_table_list(raw, "torque", TORQUE_KEYS, src)):
        if tq.get("joint") not in joint_names:
            raise ReconfsimError.at(src, f"torque[{i}].joint", "required, one of "
                                    + joints_allowed)
        values = {k: _finite(src, f"torque[{i}].{k}", tq.get(k, 0.0))
                  for k in ("value", "amplitude", "frequency", "phase")}
        torques.append(JointTorque(tq["joint"], **values))

    testset = _testset(src, raw.get("testset", {}))
    if testset is not None:
        for i, j in enumerate(testset.joints):
            if j not in joint_names:
                raise ReconfsimError.at(src, f"testset.joints[{i}]", f"no joint {j!r}; "
                                        "allowed: " + joints_allowed)
    initial = raw.get("initial", {})
    q0, v0 = {}, {}
    for key, out in (("q", q0), ("v", v0)):
        for j, x in initial.get(key, {}).items():
            if j not in joint_names:
                raise ReconfsimError.at(src, f"initial.{key}.{j}", "unknown joint; allowed: "
                                        + joints_allowed)
            out[j] = _finite(src, f"initial.{key}.{j}", x)
    testset_q0 = None
    if "testset_q" in initial:
        if testset is None or q0:
            raise ReconfsimError.at(src, "initial.testset_q", "needs [testset] and excludes "
                                    "initial.q")
        testset_q0 = _numbers(src, "initial.testset_q", initial["testset_q"],
                              len(testset.names))

    branch = None
    if "branch" in raw:
        table = raw["branch"]
        if "point" not in table:
            raise ReconfsimError.at(src, "branch.point", "required with [branch]: a frame name")
        if not model.existFrame(table["point"]):
            raise ReconfsimError.at(src, "branch.point", f"no frame {table['point']!r} in the "
                                    "model")
        text(src, "branch.source", table.get("source", ""), 2000)
        branch = Branch(table["point"], table.get("source", ""))
    if testset is not None and testset.t is not None:
        k = round(testset.t / settings.dt)
        if not (abs(k * settings.dt - testset.t) <= 1e-9 * testset.t
                and testset.t <= settings.duration * (1 + 1e-12)):
            raise ReconfsimError.at(src, "testset.t", f"{testset.t:g} s must be a sample time "
                                    f"(a multiple of sim.dt) within sim.duration")
    return MechanismScenario(
        name=name, source=src, description=raw.get("description", ""),
        urdf=urdf, closures=tuple(closures), springs=tuple(springs), torques=tuple(torques),
        q0=q0, v0=v0, testset_q0=testset_q0, testset=testset, sim=settings,
        model_file=model_file, branch=branch)


@dataclass
class MechanismExperiment:
    """A mechanism scenario made concrete: the system, x0 and the integrator settings."""

    scenario: MechanismScenario
    system: MechanismSystem
    x0: np.ndarray
    settings: IntegratorSettings
    testset_index: np.ndarray | None  # indices into q of the reference's coordinates
    branch_direction: np.ndarray | None = None  # u of [branch]: q(s) = x0[:nv] + s u

    def to_testset(self, q: np.ndarray) -> np.ndarray:
        """Reference coordinates (..., n) of joint coordinates q (..., nv)."""
        ts = self.scenario.testset
        return q[..., self.testset_index] - np.asarray(ts.offsets)


def prepare(sc: MechanismScenario) -> MechanismExperiment:
    """Build the model, the closures (fixed references at the initial pose) and x0 on the
    manifold; every check happens here, before anything is written."""
    src = sc.source
    model = pin.buildModelFromXML(sc.urdf)
    model.gravity = pin.Motion(np.asarray(sc.sim.gravity, dtype=float), np.zeros(3))
    index = None
    q0 = np.zeros(model.nq)
    if sc.testset is not None:
        index = np.array([model.joints[model.getJointId(j)].idx_q for j in sc.testset.joints])
    if sc.testset_q0 is not None:
        q0[index] = np.asarray(sc.testset_q0) + np.asarray(sc.testset.offsets)
    for j, x in sc.q0.items():
        q0[model.joints[model.getJointId(j)].idx_q] = x
    v0 = np.zeros(model.nv)
    for j, x in sc.v0.items():
        v0[model.joints[model.getJointId(j)].idx_v] = x

    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    closures = []
    for i, c in enumerate(sc.closures):
        if c["to"] is None and c["position"] is None and c["rpy"] is None:
            if not model.existFrame(c["frame"]):
                raise ReconfsimError.at(src, f"closure[{i}].frame", f"no frame {c['frame']!r} "
                                        "in the model")
            placement = data.oMf[model.getFrameId(c["frame"])]  # closed where it starts
        else:
            placement = pin.SE3(pin.rpy.rpyToMatrix(np.array(c["rpy"] or (0.0, 0.0, 0.0))),
                                np.array(c["position"] or (0.0, 0.0, 0.0)))
        closures.append(Closure(c["frame"], c["to"], c["kind"], c["directions"],
                                pin.SE3(placement), c["name"]))
    system = MechanismSystem(Mechanism(model, tuple(closures), sc.springs, sc.torques, src))
    ts = sc.testset
    if ts is not None and ts.lambda0 is not None and len(ts.lambda0) != system.m:
        # compared with the multipliers, one per closure row; another length compares nothing
        raise ReconfsimError.at(src, "testset.lambda0", f"must hold one multiplier per closure "
                                f"row ({system.m}), got {len(ts.lambda0)}")
    x0 = initial_state(system, q0, v0, src)
    s = sc.sim
    settings = IntegratorSettings(method=s.integrator, dt=s.dt, rtol=s.rtol, atol=s.atol,
                                  max_step=s.max_step, drift_compensation=s.drift_compensation)
    if not math.isfinite(x0 @ x0):
        raise ReconfsimError.at(src, "initial", "the initial state is not finite")
    direction = None if sc.branch is None else straight_branch(system, x0, src)
    return MechanismExperiment(sc, system, x0, settings, index, direction)


# The closures must hold to this [m, rad] along a [branch] line: it is exact there, so only
# round-off is left (measured 4e-15 on the N-four-bar's parallelogram branch, N = 40).
BRANCH_RESIDUAL = 1e-9


def straight_branch(system: MechanismSystem, x0: np.ndarray, src: str) -> np.ndarray:
    """u = q'(0) / |q'(0)| of a [branch], after checking that the closures hold along
    q(0) + s u over a full turn of the fastest joint (16 points).

    Raises:
        ReconfsimError: q'(0) = 0, or the line leaves the closures (the branch is not straight).
    """
    nv = system.nv
    q0, v0 = x0[:nv], x0[nv:2 * nv]
    speed = float(np.linalg.norm(v0))
    if not speed > 0.0:
        raise ReconfsimError.at(src, "branch", "needs a non-zero initial velocity: the branch "
                                "is the line through the initial state along it")
    u = v0 / speed
    reach = 2.0 * math.pi / float(np.abs(u).max())  # s of one turn of the fastest joint
    for s in np.linspace(0.0, reach, 17)[1:]:
        g = float(np.abs(system.residual(q0 + s * u)).max()) if system.m else 0.0
        if not g <= BRANCH_RESIDUAL:
            raise ReconfsimError.at(src, "branch", f"the closures do not hold along the line "
                                    f"through the initial state along its velocity (|g| = "
                                    f"{g:.2e} at s = {s:.3g}): that branch is not straight")
    return u
