"""What an arm is, as data: its model file, the motors, the docking frame and the lock groups.

A reconfigurable arm (the paper's Eqs. 1-13 hold for any of them) is a serial chain of n_a
motors (theta, Eq. 2) and m passive 1-DOF joints (psi: prismatic or revolute, no sensor), the
passive joints grouped into *lock groups*, each locked or freed as one (the paper's arm: two
cylinders, each a twist and a slide along its link). A scenario's ``[arm]`` table gives one
(:func:`from_table`); without it, :data:`CANONICAL`, the arm of PHYSICS.md section 2.

Names: joints and frames are the URDF's. psi is labelled per passive joint: the canonical arm
keeps the paper's labels (``L1 alpha1 L2 alpha2``), any other arm's labels are its joint names.
psi order is the lock groups' order, then each group's joint order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Mapping

import numpy as np

from ..core.errors import ReconfsimError


@dataclass(frozen=True)
class ArmDescription:
    """The roles of an arm's joints.

    Attributes:
        path: the URDF or xacro file (None: the canonical ``reconf6.urdf.xacro``).
        active: the motors' joint names, in the order of theta.
        ee: the docking frame (a URDF link or frame name).
        locks: lock group -> ((psi label, joint name), ...), in psi order.
        prismatic: the labels of the prismatic passive joints (their unit is m, else rad).
        theta0: the default initial theta [rad] (active order).
        psi0: the default initial (and locked) value of every passive joint by label [m, rad].
        canonical: True for the paper's arm (its xacro arguments are the ``[model]`` table).
    """

    path: Path | None
    active: tuple[str, ...]
    ee: str
    locks: Mapping[str, tuple[tuple[str, str], ...]]
    prismatic: frozenset = frozenset()
    theta0: tuple[float, ...] = ()
    psi0: Mapping[str, float] = field(default_factory=dict)
    canonical: bool = False

    @property
    def model_path(self) -> Path:
        """The model file (the canonical xacro when ``path`` is None)."""
        if self.path is not None:
            return self.path
        return Path(str(resources.files("reconfsim.models") / "reconf6.urdf.xacro"))

    @property
    def groups(self) -> tuple[str, ...]:
        """The lock groups' names, in psi order."""
        return tuple(self.locks)

    @property
    def labels(self) -> tuple[str, ...]:
        """Every passive joint's psi label, in psi order."""
        return tuple(label for pairs in self.locks.values() for label, _ in pairs)

    @property
    def passive_joints(self) -> tuple[str, ...]:
        """Every passive joint's name, in psi order."""
        return tuple(joint for pairs in self.locks.values() for _, joint in pairs)

    def unlocked_labels(self, unlocked) -> tuple[str, ...]:
        """The psi labels of the groups in ``unlocked``, in psi order."""
        return tuple(label for g, pairs in self.locks.items() if g in unlocked
                     for label, _ in pairs)

    def unit(self, label: str) -> str:
        """``"m"`` for a prismatic passive joint, else ``"rad"``."""
        return "m" if label in self.prismatic else "rad"


def _canonical_theta0() -> tuple[float, ...]:
    """theta0 = [0, -phi, 2 phi, -phi, 0, 0], phi = acos(0.75) [rad]: the docked start of
    PHYSICS.md section 2 (the EE 1 m in front of the shoulder, both links 1 m)."""
    phi = math.acos(0.75)
    return (0.0, -phi, 2 * phi, -phi, 0.0, 0.0)


CANONICAL = ArmDescription(
    path=None, active=("th1", "th2", "th3", "th4", "th5", "th6"), ee="ee",
    locks={"cyl1": (("L1", "cyl1_length"), ("alpha1", "cyl1_twist")),
           "cyl2": (("L2", "cyl2_length"), ("alpha2", "cyl2_twist"))},
    prismatic=frozenset({"L1", "L2"}), theta0=_canonical_theta0(),
    psi0={"L1": 1.0, "alpha1": 0.0, "L2": 1.0, "alpha2": 0.0}, canonical=True)

# Pinocchio's 1-DOF joint models: the only passive (and active) joints the method takes.
REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
ROLES_ALLOWED = "revolute or prismatic joints of the URDF (not continuous, floating or planar)"
# What a URDF calls the joints Pinocchio builds as these models (named in the refusal)
URDF_KIND = {"JointModelRUBX": "continuous", "JointModelRUBY": "continuous",
             "JointModelRUBZ": "continuous", "JointModelRevoluteUnboundedUnaligned": "continuous",
             "JointModelFreeFlyer": "floating", "JointModelPlanar": "planar"}


def check_roles(desc: ArmDescription, model, src: str) -> None:
    """The roles against the full (nothing locked) Pinocchio ``model`` of the arm's URDF.

    Refused, each in one line naming the key: an unknown joint, a joint in two roles (active and
    passive, or two lock groups), a joint that is not 1-DOF revolute or prismatic (continuous,
    floating, planar), a movable joint in no role, an empty lock group, an ``ee`` frame the
    model does not have.
    """
    kinds = {model.names[j]: model.joints[j].shortname() for j in range(1, model.njoints)}
    seen: dict[str, str] = {}

    def claim(joint: str, key: str) -> None:
        if joint not in kinds:
            raise ReconfsimError.at(src, key, f"unknown joint {joint!r}; allowed: "
                                    + ", ".join(kinds))
        if joint in seen:
            raise ReconfsimError.at(src, key, f"joint {joint!r} is already {seen[joint]}; a "
                                    "joint has one role")
        if kinds[joint] not in REVOLUTE + PRISMATIC:
            kind = URDF_KIND.get(kinds[joint], f"a {kinds[joint]}")
            raise ReconfsimError.at(src, key, f"joint {joint!r} is {kind}; allowed: "
                                    f"{ROLES_ALLOWED}")
        seen[joint] = "in arm.active" if key == "arm.active" else f"in {key}"

    for joint in desc.active:
        claim(joint, "arm.active")
    for group, pairs in desc.locks.items():
        if not pairs:
            raise ReconfsimError.at(src, f"arm.locks.{group}", "an empty lock group; allowed: "
                                    "a list of passive joints")
        for _, joint in pairs:
            claim(joint, f"arm.locks.{group}")
    idle = [n for n in kinds if n not in seen]
    if idle:
        raise ReconfsimError.at(src, "arm", f"movable joints {', '.join(idle)} are in neither "
                                "arm.active nor arm.locks; every movable joint is a motor or a "
                                "passive joint (make the others fixed in the URDF)")
    if not model.existFrame(desc.ee):
        frames = [f.name for f in model.frames if f.name != "universe"]
        raise ReconfsimError.at(src, "arm.ee", f"no frame {desc.ee!r} in the model; allowed: "
                                "a link or frame name, e.g. " + ", ".join(frames[-4:]))


def defaults_from(model, active, locks) -> tuple[tuple[float, ...], dict, frozenset]:
    """(theta0, psi0 by label, prismatic labels) of an arm without stated ones: every joint at 0
    or, when 0 is outside its range, at the nearer end of its range."""
    def start(joint: str) -> float:
        i = model.joints[model.getJointId(joint)].idx_q
        lo, hi = float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i])
        return float(np.clip(0.0, lo, hi))

    theta0 = tuple(start(j) for j in active)
    psi0 = {label: start(joint) for pairs in locks.values() for label, joint in pairs}
    prismatic = frozenset(label for pairs in locks.values() for label, joint in pairs
                          if model.joints[model.getJointId(joint)].shortname() in PRISMATIC)
    return theta0, psi0, prismatic


def to_json(desc: ArmDescription) -> str:
    """The roles as JSON (stored with a result, so that a replay rebuilds the arm from its
    URDF alone); the model file's path is not stored (the URDF is)."""
    import json

    return json.dumps({"active": list(desc.active), "ee": desc.ee,
                       "locks": {g: [list(p) for p in pairs] for g, pairs in desc.locks.items()},
                       "prismatic": sorted(desc.prismatic), "theta0": list(desc.theta0),
                       "psi0": dict(desc.psi0), "canonical": desc.canonical})


def from_json(text: str) -> ArmDescription:
    """The inverse of :func:`to_json` (``path`` None: the URDF comes with the result)."""
    import json

    d = json.loads(text)
    return ArmDescription(path=None, active=tuple(d["active"]), ee=d["ee"],
                          locks={g: tuple((a, j) for a, j in pairs)
                                 for g, pairs in d["locks"].items()},
                          prismatic=frozenset(d["prismatic"]), theta0=tuple(d["theta0"]),
                          psi0=dict(d["psi0"]), canonical=bool(d["canonical"]))
