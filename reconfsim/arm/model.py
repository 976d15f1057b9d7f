"""The arm model: xacro expansion, URDF check, Pinocchio models, joint index arrays, locking.

Frames: B = Pinocchio's universe (the satellite or platform), EE = the description's ``ee``
frame. Joint order is Pinocchio's (depth first; the canonical arm's: ``th1, th2, cyl1_twist,
cyl1_length, th3, cyl2_twist, cyl2_length, th4, th5, th6``). The paper's q = [theta; psi]
(Eq. 2) is a view through :attr:`Arm.active` and :attr:`Arm.passive`; q itself is never
reordered. psi is ordered as the unlocked lock groups of the arm's description
(:mod:`reconfsim.arm.description`; canonical: ``[L1, alpha1, L2, alpha2]``).
"""

from __future__ import annotations

import io
import math
import xml.dom.minidom
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ..core.cache import cache_dir  # expanded URDFs go to cache_dir() / "urdf"
from ..core.errors import ReconfsimError
from ..core.validation import one_of
from .description import CANONICAL, ArmDescription, check_roles
from .obstacles import add_obstacles



def default_model_path() -> Path:
    """The canonical ``models/reconf6.urdf.xacro`` shipped with the package."""
    return CANONICAL.model_path


def xacro_defaults(path: Path) -> dict[str, str]:
    """The ``<xacro:arg>`` names of a xacro file with their default values (as strings)."""
    try:
        dom = xml.dom.minidom.parse(str(path))
    except (OSError, Exception) as exc:  # expat raises its own ExpatError
        raise ReconfsimError.at(str(path), "model", f"cannot read the xacro file ({exc})") from None
    return {
        el.getAttribute("name"): el.getAttribute("default")
        for el in dom.getElementsByTagName("xacro:arg")
    }


def _number(path: Path, key: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ReconfsimError.at(str(path), key, f"must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ReconfsimError.at(str(path), key, f"must be finite, got {value!r}")
    return x


def check_model_args(path: Path, args: Mapping[str, float]) -> None:
    """Reject arguments the canonical construction cannot build (PHYSICS.md section 2).

    The inner tube must stay in the housing's bearing at full extension, so
    ``0 < length_min < length_max <= outer_length + housing_length / 2 + inner_length``.
    """
    src = str(path)
    positive = ("outer_length", "inner_length", "tube_radius", "housing_length",
                "tube_density", "joint_mass", "joint_inertia", "angle_limit", "satellite_size",
                "shoulder_effort", "wrist_effort", "length", "mass")
    for key in positive:
        if key in args and not args[key] > 0:
            raise ReconfsimError.at(src, key, f"must be > 0, got {args[key]!r}")
    if "N" in args and not (1 <= args["N"] <= 1000 and float(args["N"]).is_integer()):
        # the N-four-bar's windows (models/n_four_bar.urdf.xacro)
        raise ReconfsimError.at(src, "N", f"must be an integer from 1 to 1000, got {args['N']!r}")
    if "extra_modules" in args and not (args["extra_modules"] >= 0
                                        and float(args["extra_modules"]).is_integer()):
        raise ReconfsimError.at(src, "extra_modules", f"must be an integer >= 0, got "
                                f"{args['extra_modules']!r}")
    for key in ("d1", "d4", "d5", "d6"):
        if key in args and args[key] < 0:
            raise ReconfsimError.at(src, key, f"must be >= 0 [m], got {args[key]!r}")
    if {"length_min", "length_max", "outer_length", "inner_length", "housing_length"} <= set(args):
        lo, hi = args["length_min"], args["length_max"]
        reach = args["outer_length"] + args["housing_length"] / 2 + args["inner_length"]
        if not 0 < lo < hi:
            raise ReconfsimError.at(src, "length_min", f"need 0 < length_min < length_max, got "
                                    f"length_min={lo:g}, length_max={hi:g}")
        if hi > reach + 1e-12:
            raise ReconfsimError.at(src, "length_max", f"the tubes cannot reach {hi:g} m: need "
                                    f"length_max <= outer_length + housing_length/2 + "
                                    f"inner_length = {reach:g} m")


def expand_urdf(overrides: Mapping[str, float] | None = None, path: Path | None = None) -> str:
    """Expand the xacro model to a URDF string and check it with yourdfpy.

    Args:
        overrides: xacro argument values (SI units), e.g. ``{"tube_density": 2.0}``.
        path: the xacro file; default :func:`default_model_path`.

    Raises:
        ReconfsimError: unknown argument, a value the construction cannot build, or a URDF
            that xacro or yourdfpy rejects.
    """
    path = Path(path) if path is not None else default_model_path()
    defaults = xacro_defaults(path)
    overrides = dict(overrides or {})
    for key in overrides:
        if key not in defaults:
            raise ReconfsimError.at(str(path), key, "unknown model argument; allowed: "
                                    + one_of(sorted(defaults), f"none ({path.name} declares "
                                              "no <xacro:arg>)"))
    args = {k: _number(path, k, v) for k, v in {**defaults, **overrides}.items()}
    check_model_args(path, args)
    mappings = {k: repr(v) for k, v in sorted(args.items())}
    key = _expansion_key(path, mappings)
    urdf = _EXPANDED.get(key) or _read_cached(key)
    if urdf is not None:
        _EXPANDED[key] = urdf
        return urdf
    import xacro

    try:
        doc = xacro.process_file(str(path), mappings=mappings)
        urdf = doc.toprettyxml(indent="  ")
    except Exception as exc:  # xacro raises bare XacroException/NameError/... with context
        raise ReconfsimError.at(str(path), "model", f"xacro failed: {exc}") from None
    check_urdf(urdf, str(path))
    _EXPANDED[key] = urdf
    _write_cached(key, urdf)
    return urdf


# Expanded, validated URDFs by _expansion_key: in memory for this process (a sweep worker expands
# each model-argument set once) and on disk for the next one (xacro and yourdfpy take ~0.4 s).
_EXPANDED: dict[str, str] = {}


def _expansion_key(path: Path, mappings: Mapping[str, str]) -> str:
    """sha256 of the xacro file's bytes, its arguments and the xacro version: the inputs that
    decide the expansion."""
    import hashlib
    from importlib.metadata import version

    h = hashlib.sha256(path.read_bytes())
    h.update(repr((sorted(mappings.items()), version("xacro"))).encode())
    return h.hexdigest()


def _read_cached(key: str) -> str | None:
    try:
        return (cache_dir() / "urdf" / f"{key}.urdf").read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def _write_cached(key: str, urdf: str) -> None:
    """Write atomically (temporary name, then rename); a cache that cannot be written is skipped."""
    import os

    folder = cache_dir() / "urdf"
    tmp = folder / f".{key}.tmp{os.getpid()}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp.write_text(urdf, encoding="utf-8")
        os.replace(tmp, folder / f"{key}.urdf")
    except OSError:
        tmp.unlink(missing_ok=True)


URDF_ALLOWED = ("a URDF: <robot name=\"...\"> holding a tree of uniquely named <link> and <joint> "
                "elements (one root link; each joint's parent and child a link)")


def check_urdf(urdf: str, source: str, key: str = "model") -> None:
    """Check a URDF string before Pinocchio builds it; raise a one-line error if it is not one.

    In order: well-formed XML whose root is ``<robot name="...">``; a tree of uniquely named links
    and joints (one root link, every joint's parent and child a declared link, each link the
    child of at most one joint); physical inertias (finite, mass >= 0 [kg], a positive
    semi-definite inertia matrix [kg m^2]); then yourdfpy's validation (joint types and limits).

    Args:
        urdf: the URDF text.
        source: the file named in the message (the scenario, or the xacro file).
        key: the key named in the message, e.g. ``"model.file"``.

    Raises:
        ReconfsimError: ``source: key: what is wrong; allowed: ...``.
    """
    import xml.etree.ElementTree as ET

    def refuse(problem: str) -> ReconfsimError:
        kind = "" if problem.startswith("invalid URDF") else "malformed URDF: "
        return ReconfsimError.at(source, key, f"{kind}{problem}; allowed: {URDF_ALLOWED}")

    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:  # the parser's own words (line and column), not a library's
        raise refuse(f"not well-formed XML ({exc})") from None
    if root.tag != "robot" or not root.get("name"):
        raise refuse(f"the root element is <{root.tag}>" if root.tag != "robot"
                     else "<robot> has no name")
    links = [el.get("name") for el in root.findall("link")]
    if not links:
        raise refuse("<robot> has no <link>")
    _check_tree(links, root.findall("joint"), refuse)
    for link in root.findall("link"):
        _check_inertial(link, refuse)
    _check_with_yourdfpy(urdf, refuse)


def _check_tree(links: list, joints: list, refuse) -> None:
    """Links and joints form one tree: unique names, parent and child declared, one root."""
    for kind, names in (("link", links), ("joint", [j.get("name") for j in joints])):
        if any(not n for n in names):
            raise refuse(f"a <{kind}> has no name")
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            raise refuse(f"two <{kind}> elements are named {dup!r}")
    parent_of: dict[str, str] = {}
    for j in joints:
        ends = {}
        for end in ("parent", "child"):
            el = j.find(end)
            ends[end] = el.get("link") if el is not None else None
            if ends[end] not in links:
                raise refuse(f"joint {j.get('name')!r}: its {end} "
                             + (f"link {ends[end]!r} is not declared" if ends[end]
                                else "is missing"))
        if ends["child"] in parent_of:
            raise refuse(f"link {ends['child']!r} is the child of two joints")
        parent_of[ends["child"]] = ends["parent"]
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise refuse("no root link (the joints form a loop; close loops with [[closure]])"
                     if not roots else f"{len(roots)} root links ({', '.join(roots[:4])}): "
                     "the links are not one tree")
    for n in links:  # every link reaches the root (no loop among the others)
        seen = {n}
        while n in parent_of:
            n = parent_of[n]
            if n in seen:
                raise refuse(f"the joints form a loop through link {n!r} (close loops with "
                             "[[closure]])")
            seen.add(n)


def _check_inertial(link, refuse) -> None:
    """A link's mass and inertia: finite, mass >= 0 [kg], inertia matrix PSD [kg m^2]."""
    inertial = link.find("inertial")
    if inertial is None:
        return
    where = f"link {link.get('name')!r}"
    mass = inertial.find("mass")
    values = {"mass": mass.get("value") if mass is not None else "0"}
    inertia = inertial.find("inertia")
    for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
        values[k] = inertia.get(k, "0") if inertia is not None else "0"
    numbers = {}
    for k, v in values.items():
        try:
            numbers[k] = float(v)
        except (TypeError, ValueError):
            raise refuse(f"{where}: {k} = {v!r} is not a number") from None
        if not math.isfinite(numbers[k]):
            raise refuse(f"{where}: {k} = {v!r} is not finite")
    if numbers["mass"] < 0:
        raise refuse(f"{where}: mass = {numbers['mass']:g} kg is negative")
    n = numbers
    matrix = np.array([[n["ixx"], n["ixy"], n["ixz"]], [n["ixy"], n["iyy"], n["iyz"]],
                       [n["ixz"], n["iyz"], n["izz"]]])
    scale = max(1.0, float(np.abs(matrix).max()))
    if np.linalg.eigvalsh(matrix).min() < -1e-12 * scale:
        raise refuse(f"{where}: the inertia matrix is not positive semi-definite")


def _check_with_yourdfpy(urdf: str, refuse) -> None:
    """yourdfpy's validation (joint types, limits); it logs its problems instead of raising, and
    keeps them in ``_errors``: both go into the message."""
    import logging

    import yourdfpy

    problems: list[str] = []

    class _Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            problems.append(record.getMessage())

    log = logging.getLogger("yourdfpy.urdf")
    handler = _Collect(level=logging.WARNING)
    log.addHandler(handler)
    try:  # bytes: lxml reports a parse error of a text stream as "must return bytes"
        robot = yourdfpy.URDF.load(io.BytesIO(urdf.encode("utf-8")), build_scene_graph=False,
                                   load_meshes=False, build_collision_scene_graph=False)
        ok = robot.validate()
    except Exception as exc:  # yourdfpy raises KeyError, ValueError, lxml errors, ...
        raise refuse(f"{type(exc).__name__}: {exc}") from None
    finally:
        log.removeHandler(handler)
    if not ok:
        problems += [str(e) for e in getattr(robot, "_errors", [])]
        raise refuse("invalid URDF: " + ("; ".join(dict.fromkeys(problems)) or
                                         "yourdfpy's validation failed without a reason"))


@dataclass(frozen=True)
class Arm:
    """A loaded arm: Pinocchio model (locked groups removed), geometry and index arrays.

    Attributes:
        urdf: the exact expanded URDF the full model was built from.
        model: Pinocchio model of the unlocked system, nq = nv = n_a + m.
        visual_model, collision_model: geometry of ``model``.
        unlocked: names of the unlocked lock groups, e.g. ``("cyl1", "cyl2")``.
        locked_q: values [m, rad] at which locked passive joints were frozen, by joint name.
        ee_frame: frame id of the description's ``ee`` in ``model``.
        active: indices into v (= into q) of the motors, in theta order.
        passive: indices into v of psi, in psi order.
        passive_names: the psi labels, e.g. ``("L1", "alpha1", "L2", "alpha2")``.
        passive_joints: the joint names behind ``passive_names``.
        description: the roles (:class:`reconfsim.arm.description.ArmDescription`).
    """

    urdf: str
    model: pin.Model
    visual_model: pin.GeometryModel
    collision_model: pin.GeometryModel
    unlocked: tuple[str, ...]
    locked_q: dict[str, float] = field(default_factory=dict)
    ee_frame: int = -1
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    passive: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    passive_names: tuple[str, ...] = ()
    passive_joints: tuple[str, ...] = ()
    description: ArmDescription = CANONICAL

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names in Pinocchio (q) order."""
        return tuple(self.model.names[1:])

    def motor_along_chain(self, k: int) -> str:
        """The k-th motor from the base along the chain (Pinocchio's order, not ``active``'s;
        the last one if there are fewer): k = 1 the shoulder, k = 2 the elbow."""
        chain = sorted(self.description.active, key=self.model.getJointId)
        return chain[min(k, len(chain) - 1)]

    def q_from(self, theta: Sequence[float], psi: Sequence[float]) -> np.ndarray:
        """Assemble q (Pinocchio order) from theta [rad] and psi (psi order) [m, rad]; Eq. (2)."""
        q = np.empty(self.model.nq)
        q[self.active] = theta
        q[self.passive] = psi
        return q

    def reference_q(self) -> np.ndarray:
        """q at the description's default start (theta0, psi0): the canonical arm's stowed,
        docked configuration of PHYSICS.md section 2."""
        d = self.description
        return self.q_from(d.theta0, [d.psi0[n] for n in self.passive_names])


def read_urdf(path: Path, model_args: Mapping[str, float] | None = None,
              source: str | None = None, key: str = "arm.file",
              args_key: str = "arm.args") -> str:
    """The checked URDF text of a model file: a xacro expanded with ``model_args``
    (:func:`expand_urdf`), or a URDF read as it is (it takes no arguments); errors name
    ``source`` (default the file) and ``key`` / ``args_key``."""
    src = str(path) if source is None else source
    if path.name.endswith(".xacro"):
        return expand_urdf(model_args, path)
    if model_args:
        raise ReconfsimError.at(src, args_key, "only a .xacro model takes arguments")
    try:
        urdf = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReconfsimError.at(src, key, f"cannot read: {exc}") from None
    check_urdf(urdf, src, key)
    return urdf


def load_arm(model_args: Mapping[str, float] | None = None,
             unlocked: Sequence[str] | None = None,
             locked_psi: Mapping[str, float] | None = None,
             path: Path | None = None,
             urdf: str | None = None,
             gravity: Sequence[float] = (0.0, 0.0, 0.0),
             description: ArmDescription = CANONICAL,
             obstacles: Sequence = ()) -> Arm:
    """Build the arm with the given lock groups unlocked; the others are locked (Pinocchio's
    reduced model, ``buildReducedModel``).

    Args:
        model_args: xacro argument overrides (ignored when ``urdf`` is given).
        unlocked: lock groups left free, a subset of ``description.groups`` (None: all).
        locked_psi: values of the locked joints by psi label, e.g. ``{"L2": 1.0,
            "alpha2": 0.0}``; default the description's ``psi0`` (canonical: stowed 1 m, 0 rad).
        path: the xacro file (default: the description's).
        urdf: an already expanded URDF (e.g. read back from a result file).
        gravity: gravitational acceleration in B [m/s^2]; zero on orbit (Pinocchio's own
            default is -9.81 z, so it is always set here).
        description: the roles of the joints (default: the canonical arm).
        obstacles: :class:`reconfsim.arm.obstacles.Obstacle` s added to the geometry models
            (fixed in B, beside the root link's own collision geometry).
    """
    d = description
    source = str(path or d.model_path)
    unlocked = d.groups if unlocked is None else tuple(unlocked)
    for name in unlocked:
        if name not in d.locks:
            raise ReconfsimError.at(source, "unlock", f"unknown lock group {name!r}; allowed: "
                                    + ", ".join(d.groups))
    if d.canonical and dict(model_args or {}).get("extra_modules", 0) != 0:
        raise ReconfsimError.at(source, "extra_modules", "the reconfigurable arm has exactly six "
                                "motors and two cylinders; extra modules are for the bench's "
                                "model-size study (allowed: 0)")
    if urdf is None:
        urdf = read_urdf(path or d.model_path, model_args)
    full = pin.buildModelFromXML(urdf)
    check_roles(d, full, source)
    full.gravity = pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))
    visual = pin.buildGeomFromUrdfString(full, urdf, pin.GeometryType.VISUAL)
    collision = pin.buildGeomFromUrdfString(full, urdf, pin.GeometryType.COLLISION)
    add_obstacles(full, [visual, collision], obstacles)

    locked_values = {**d.psi0, **dict(locked_psi or {})}
    q_ref = pin.neutral(full)
    lock_ids, locked_q = [], {}
    for group, pairs in d.locks.items():
        if group in unlocked:
            continue
        for label, joint in pairs:
            jid = full.getJointId(joint)
            q_ref[full.joints[jid].idx_q] = locked_values[label]
            lock_ids.append(jid)
            locked_q[joint] = float(locked_values[label])
    if lock_ids:
        model, (visual, collision) = pin.buildReducedModel(full, [visual, collision],
                                                           sorted(lock_ids), q_ref)
    else:
        model = full

    def v_index(joint: str) -> int:
        return model.joints[model.getJointId(joint)].idx_v

    pairs = [pair for g in d.locks if g in unlocked for pair in d.locks[g]]
    return Arm(
        urdf=urdf, model=model, visual_model=visual, collision_model=collision,
        unlocked=tuple(g for g in d.locks if g in unlocked), locked_q=locked_q,
        ee_frame=model.getFrameId(d.ee),
        active=np.array([v_index(j) for j in d.active], dtype=np.intp),
        passive=np.array([v_index(j) for _, j in pairs], dtype=np.intp),
        passive_names=tuple(n for n, _ in pairs),
        passive_joints=tuple(j for _, j in pairs), description=d,
    )


def canonical_theta0() -> np.ndarray:
    """The canonical docked start theta0 = [0, -phi, 2 phi, -phi, 0, 0], phi = acos(0.75) [rad]."""
    return np.array(CANONICAL.theta0)
