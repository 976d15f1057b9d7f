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
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..chain.closures import POINT_DIRECTIONS, WELD_DIRECTIONS, Closure
from ..chain.forces import JointTorque, Spring
from ..chain.mechanism import Mechanism, MechanismSystem, initial_state
from ..chain.stepping import IntegratorSettings
from ..core.errors import ReconfsimError
from ..core.validation import (Fields, Number, Numbers, NumberTable, Strings, Table, Tables, Text,
                               one_of, show)
from .arm import DESCRIPTION, MAX_NAME, NAME, SIM
from .model_file import read_model_file

if TYPE_CHECKING:  # annotations only: scenarios.load imports this module
    from .. import scenarios

# The keys of a mechanism, SI units, with bounds that keep the arithmetic finite (a 1e308 N/m
# spring overflows its energy) and admit every laboratory mechanism (Andrews': c0 = 4530 N/m,
# mom = 0.033 N m, q''(0) ~ 1.4e4 rad/s^2). A closure's kind and directions, and the frames, are
# checked on the model (reconfsim.chain.closures).
LABEL = Text(MAX_NAME)  # the name of a frame, a joint, a closure, a reference's coordinate
NO_JOINTS = "none (the model has no joints)"
CLOSURE = Table({"name": LABEL, "frame": LABEL, "to": LABEL, "kind": Text(),
                 "directions": Strings(),
                 "position": Numbers(Number((-1e3, 1e3)), 3),                # [m]
                 "rpy": Numbers(Number((-100.0, 100.0)), 3)})                # [rad]
SPRING = Table({"a": LABEL, "b": LABEL,
                "stiffness": Number((0.0, 1e9)), "rest_length": Number((0.0, 1e3)),  # [N/m], [m]
                "damping": Number((0.0, 1e9))})                                     # [N s/m]
TORQUE = Table({"joint": Text(),
                "value": Number((-1e6, 1e6)), "amplitude": Number((-1e6, 1e6)),      # [N m]
                "frequency": Number((0.0, 1e4)), "phase": Number((-100.0, 100.0))})  # [Hz], [rad]
SCHEMA = Table({
    "name": NAME, "description": DESCRIPTION, "mode": Text(),  # from_dict says what it must be
    "model": Table({"file": Text(), "args": NumberTable(unknown="unknown xacro argument")}),
    "closure": Tables(CLOSURE), "spring": Tables(SPRING), "torque": Tables(TORQUE),
    "initial": Table({"q": NumberTable(Number((-100.0, 100.0)), "unknown joint"),  # [rad or m]
                      "v": NumberTable(Number((-1e3, 1e3)), "unknown joint"),      # per s
                      "testset_q": Numbers(Number((-100.0, 100.0)))}),
    "testset": Table({"names": Strings(), "joints": Strings(),
                      "offsets": Numbers(Number((-100.0, 100.0))),   # [rad or m]
                      "t": Number((0.0, 1e7)),                       # [s]
                      "q": Numbers(Number((-1e6, 1e6))),             # the reference's values
                      "qdd0": Numbers(Number((-1e12, 1e12))),
                      "lambda0": Numbers(Number((-1e12, 1e12))),
                      "lambda_sign": Number((-1.0, 1.0)), "source": DESCRIPTION}),
    "branch": Table({"point": LABEL, "source": DESCRIPTION}),
    "sim": SIM,
})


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


def _testset(ts: Fields, joint_names: list[str]) -> TestSet | None:
    """The published reference of ``[testset]`` (None without one), its joints the model's."""
    if not ts.values:
        return None
    src = ts.src
    for key in ("names", "joints", "offsets"):
        if key not in ts:
            raise ReconfsimError.at(src, f"testset.{key}", "required with [testset]")
    names, joints = ts.get("names"), ts.get("joints")
    n = len(names)
    if not n:
        raise ReconfsimError.at(src, "testset.names", "must name at least one reference "
                                "coordinate")
    if len(joints) != n:
        raise ReconfsimError.at(src, "testset.joints", f"must name one joint per reference "
                                f"coordinate ({n})")
    for key, items in (("names", names), ("joints", joints)):
        for i, x in enumerate(items):
            LABEL.read(src, f"testset.{key}[{i}]", x)
            if x in items[:i]:  # two coordinates compared with the same one: meaningless
                raise ReconfsimError.at(src, f"testset.{key}[{i}]", f"{x!r} is also "
                                        f"testset.{key}[{items.index(x)}]; allowed: distinct "
                                        f"{key}")
    offsets = ts.read("offsets", None, n)
    if ("t" in ts) != ("q" in ts):
        raise ReconfsimError.at(src, "testset.t", "testset.t and testset.q go together")
    t = ts.read("t") if "t" in ts else None
    vectors = {k: ts.read(k, None, n) if k in ts else None for k in ("q", "qdd0")}
    # its length is the closures' row count, checked by prepare once they are built
    vectors["lambda0"] = ts.read("lambda0") if "lambda0" in ts else None
    for k in ("qdd0", "lambda0"):  # reported relative to the reference's largest entry
        if vectors[k] is not None and max(map(abs, vectors[k]), default=0.0) < 1e-12:
            raise ReconfsimError.at(src, f"testset.{k}", ("is empty" if not vectors[k] else
                                                          "is zero") + ": its error is reported "
                                    "relative to the reference's largest entry; allowed: a "
                                    "reference with an entry of magnitude >= 1e-12, or no "
                                    f"testset.{k}")
    sign = ts.read("lambda_sign", 1.0)
    if sign not in (1.0, -1.0):
        raise ReconfsimError.at(src, "testset.lambda_sign", f"must be 1 or -1, got {sign:g}")
    source = ts.read("source", "")
    for i, j in enumerate(joints):
        if j not in joint_names:
            raise ReconfsimError.at(src, f"testset.joints[{i}]", f"no joint {j!r}; allowed: "
                                    + one_of(joint_names, NO_JOINTS))
    return TestSet(tuple(names), tuple(joints), offsets, t, vectors["q"], vectors["qdd0"],
                   vectors["lambda0"], sign, source)


def from_dict(raw: dict, src: str, folder: Path, default_name: str,
              settings: "scenarios.Scenario") -> MechanismScenario:
    """Validate a parsed mechanism scenario (see the module docstring) whose keys
    :func:`reconfsim.scenarios.load.load` checked against :data:`SCHEMA` and whose ``[sim]`` it
    validated into ``settings``."""
    SCHEMA.check(src, "", raw)
    if raw.get("mode") != "mechanism":  # a --set mode=... after the kind was chosen
        raise ReconfsimError.at(src, "mode", f"must be \"mechanism\" in a mechanism scenario, "
                                f"got {show(raw.get('mode'))}; allowed: \"mechanism\" (an arm "
                                "scenario is another file)")
    top = SCHEMA.open(src, "", raw)
    name, description = top.read("name", default_name), top.read("description", "")
    urdf, _, _ = read_model_file(top.table("model"), folder)
    model_file = str(top.table("model").get("file"))
    joint_names = list(_build_model(src, urdf).names)[1:]
    closures, springs = _closures(top), _springs(top)
    torques = _torques(top, joint_names)
    testset = _testset(top.table("testset"), joint_names)
    q0, v0, testset_q0 = _initial(top.table("initial"), joint_names, testset)
    branch = _branch(top, urdf)
    if testset is not None and testset.t is not None:
        k = round(testset.t / settings.dt)
        if not (abs(k * settings.dt - testset.t) <= 1e-9 * testset.t
                and testset.t <= settings.duration * (1 + 1e-12)):
            raise ReconfsimError.at(src, "testset.t", f"{testset.t:g} s must be a sample time "
                                    f"(a multiple of sim.dt) within sim.duration")
    return MechanismScenario(
        name=name, source=src, description=description,
        urdf=urdf, closures=closures, springs=springs, torques=torques,
        q0=q0, v0=v0, testset_q0=testset_q0, testset=testset, sim=settings,
        model_file=model_file, branch=branch)


def _branch(top: Fields, urdf: str) -> "Branch | None":
    """[branch]: the frame whose path is compared with the exact solution (checked on the
    model), and where the benchmark comes from."""
    if "branch" not in top:
        return None
    table = top.table("branch")
    point = table.read("point")  # required
    if not _build_model(top.src, urdf).existFrame(point):
        raise ReconfsimError.at(top.src, "branch.point", f"no frame {point!r} in the model")
    return Branch(point, table.read("source", ""))


def _closures(top: Fields) -> tuple[dict, ...]:
    """The [[closure]] tables, by distinct names (their kinds, directions and frames are checked
    on the model, when the closure set is built)."""
    out: list[dict] = []
    entries = SCHEMA.fields["closure"].entries(top.src, "closure", top.get("closure", []))
    for i, c in enumerate(entries):
        if "frame" not in c:
            raise ReconfsimError.at(c.src, c.at("frame"), "required")
        texts = {key: c.read(key) for key in ("name", "frame", "to") if key in c}
        named, label = [x["name"] for x in out], texts.get("name", f"closure{i}")
        if label in named:  # rows and results are labelled by name
            raise ReconfsimError.at(c.src, c.at("name"), f"{label!r} is also "
                                    f"closure[{named.index(label)}]'s; allowed: distinct names")
        kind = c.get("kind", "point")
        axes = WELD_DIRECTIONS if kind == "weld" else POINT_DIRECTIONS
        out.append({"name": label, "frame": texts["frame"], "to": texts.get("to"), "kind": kind,
                    "directions": tuple(c.get("directions", axes)),
                    "position": c.read("position") if "position" in c else None,
                    "rpy": c.read("rpy") if "rpy" in c else None})
    return tuple(out)


def _springs(top: Fields) -> tuple[Spring, ...]:
    """The [[spring]] tables (their frames are checked on the model)."""
    springs = []
    for s in SCHEMA.fields["spring"].entries(top.src, "spring", top.get("spring", [])):
        for key in ("a", "b"):
            if key not in s:
                raise ReconfsimError.at(s.src, s.at(key), "required: a frame name")
            s.read(key)
        values = {k: s.read(k, 0.0) for k in ("stiffness", "rest_length", "damping")}
        springs.append(Spring(s.get("a"), s.get("b"), **values))
    return tuple(springs)


def _torques(top: Fields, joint_names: list[str]) -> tuple[JointTorque, ...]:
    """The [[torque]] tables, each on a joint of the model."""
    torques = []
    for tq in SCHEMA.fields["torque"].entries(top.src, "torque", top.get("torque", [])):
        if tq.get("joint") not in joint_names:
            raise ReconfsimError.at(tq.src, tq.at("joint"), "required, one of "
                                    + one_of(joint_names, NO_JOINTS))
        values = {k: tq.read(k, 0.0) for k in ("value", "amplitude", "frequency", "phase")}
        torques.append(JointTorque(tq.get("joint"), **values))
    return tuple(torques)


def _initial(initial: Fields, joint_names: list[str], testset: TestSet | None) -> tuple:
    """(q0, v0 by joint name, the initial coordinates in the reference's or None) of
    ``[initial]``."""
    q0, v0 = (initial.read(key, {}, joint_names, NO_JOINTS) for key in ("q", "v"))
    if "testset_q" not in initial:
        return q0, v0, None
    if testset is None or q0:
        raise ReconfsimError.at(initial.src, "initial.testset_q", "needs [testset] and excludes "
                                "initial.q")
    return q0, v0, initial.read("testset_q", None, len(testset.names))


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
