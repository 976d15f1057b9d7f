"""An all-pairs clearance reference for the tests, built with Pinocchio and coal directly from a
URDF string, with the tests' own rule of which pairs to skip (not
:func:`reconfsim.arm.collision.pair_rule`).

The tests' rule, from the construction (PHYSICS.md sections 2 and 7, the xacro model):

* Bodies joined by a fixed joint or by a cylinder's twist or slide form one *rigid group* (a
  telescoping link: its drum, outer tube, housing and inner tube nest by design). Geometries of
  one group are never paired. The groups are found from the URDF's joint tree (union of the
  links across every joint that is not one of the six active ``th*``).
* :data:`DESIGN_CONTACTS`: the pairs that touch at an active joint by construction, written out
  by hand with the dimension that makes them touch.
* Pairs whose distance no motion changes (a drum turning about its own axis): found by this
  module's own sampling of the joint ranges (:func:`constant_pairs`, ``CONSTANT_SAMPLES``
  configurations over the full URDF ranges).

Every other pair of geometries is checked. Distances are coal's signed distances [m] between the
shapes placed by ``pin.updateGeometryPlacements``, GJK run to :data:`GJK_TOL`.
"""

from __future__ import annotations

import functools
import itertools
import xml.etree.ElementTree as ET

import coal
import numpy as np
import pinocchio as pin

ACTIVE = ("th1", "th2", "th3", "th4", "th5", "th6")  # PHYSICS.md section 2
SATELLITE = "base_link"
# Pairs that touch at an active joint by construction (xacro: each joint's drum, radius 8 cm, is
# centred on its joint; a cylinder's housing, 10 cm long, is centred on the end of the 0.95 m
# outer tube, so at L = 1 m its face is at the next joint; an inner tube is 1.0 m long and ends
# at the distal joint, so at L = 1 m its other end is at the proximal joint; a link's outer tube
# starts at its joint and ends 5 cm short of the next one, inside that joint's drum).
DESIGN_CONTACTS = frozenset(frozenset(p) for p in (
    # at th3: link 1's housing face, inner tube end and outer tube end against link 2's drum,
    # outer tube start and (at L2 = 1 m) inner tube end
    ("link2", "cyl1_housing"), ("link2_outer_tube", "cyl1_housing"),
    ("link2_distal_inner_tube", "cyl1_housing"), ("link2_outer_tube", "link1_distal_inner_tube"),
    ("link2_distal_inner_tube", "link1_distal_inner_tube"), ("link2", "link1_outer_tube"),
    # at th4: link 2's housing face and outer tube end inside the wrist-pitch drum
    ("wrist_pitch", "cyl2_housing"), ("wrist_pitch", "link2_outer_tube"),
))
# coal's default GJK tolerance (1e-6, which reconfsim keeps) stops up to ~4e-6 m short of the
# converged distance on these curved shapes; 1e-10 converges (a constant pair then scatters by
# < 1e-10 m over the samples). EPA (penetration) keeps its default 1e-6: tighter, it runs out of
# iterations and returns no depth.
GJK_TOL = 1e-10
CONSTANT_SAMPLES = 300
# A pair is "constant" when its sampled distances spread by less than this [m]: GJK at 1e-10
# leaves < 1e-10 m and EPA's depths (the nested drum/tube pairs) repeat to 1e-15 on congruent
# poses, while a real dependence moves a distance by centimetres over the joint ranges.
CONSTANT_TOL = 1e-6


def random_configurations(model: pin.Model, n: int, seed: int) -> np.ndarray:
    """n configurations uniform within the URDF joint ranges (all of them, +-2 pi for angles)."""
    rng = np.random.default_rng(seed)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    return lo + (hi - lo) * rng.random((n, model.nq))


def rigid_groups(urdf: str) -> dict[str, str]:
    """URDF link -> the root link of its rigid group (merged across every non-active joint)."""
    root = ET.fromstring(urdf)
    parent = {link.get("name"): link.get("name") for link in root.iter("link")}

    def find(x):
        while parent[x] != x:
            x = parent[x]
        return x

    for joint in root.iter("joint"):
        if joint.get("name") not in ACTIVE:
            a, b = find(joint.find("parent").get("link")), find(joint.find("child").get("link"))
            parent[b] = a
    return {name: find(name) for name in parent}


class CoalReference:
    """Signed distances of every pair the tests' rule keeps, at any configuration.

    Args:
        urdf: the expanded URDF of the full arm (10 joints), e.g. ``Arm.urdf`` or a result's
            ``model_urdf``.
    """

    def __init__(self, urdf: str):
        self.model = pin.buildModelFromXML(urdf)
        self.geom = pin.buildGeomFromUrdfString(self.model, urdf, pin.GeometryType.COLLISION)
        self.data, self.gdata = self.model.createData(), pin.GeometryData(self.geom)
        objs = self.geom.geometryObjects
        self.body = [self.model.frames[g.parentFrame].name for g in objs]
        group = rigid_groups(urdf)
        self.request = coal.DistanceRequest()
        self.request.enable_signed_distance = True
        self.request.gjk_tolerance = GJK_TOL
        candidates = [(i, j) for i, j in itertools.combinations(range(len(objs)), 2)
                      if group[self.body[i]] != group[self.body[j]]
                      and frozenset((self.body[i], self.body[j])) not in DESIGN_CONTACTS]
        constant = constant_pairs(self, candidates)
        self.pairs = [p for p in candidates if p not in constant]
        self.constant = constant
        self.satellite = np.array([SATELLITE in (self.body[i], self.body[j])
                                   for i, j in self.pairs])

    def names(self, pair: tuple[int, int]) -> frozenset[str]:
        """The two bodies of a pair of geometry indices."""
        return frozenset((self.body[pair[0]], self.body[pair[1]]))

    def distances(self, q: np.ndarray, pairs=None) -> np.ndarray:
        """Signed distances [m] of ``pairs`` (default: the checked ones) at q."""
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata, q)
        objs, oMg = self.geom.geometryObjects, self.gdata.oMg
        out = []
        for i, j in (self.pairs if pairs is None else pairs):
            result = coal.DistanceResult()
            out.append(coal.distance(
                objs[i].geometry, coal.Transform3s(oMg[i].rotation, oMg[i].translation),
                objs[j].geometry, coal.Transform3s(oMg[j].rotation, oMg[j].translation),
                self.request, result))
        return np.array(out)

    def minima(self, q: np.ndarray) -> tuple[float, float]:
        """(satellite clearance, self clearance) [m] at q: the smallest checked distances."""
        d = self.distances(q)
        return float(d[self.satellite].min()), float(d[~self.satellite].min())

    def minima_along(self, Q: np.ndarray) -> np.ndarray:
        """(N, 2): :meth:`minima` at each row of Q."""
        return np.array([self.minima(q) for q in Q])


def constant_pairs(ref: CoalReference, pairs, seed: int = 2027) -> set[tuple[int, int]]:
    """The pairs whose distance spreads by less than CONSTANT_TOL over CONSTANT_SAMPLES random
    configurations in the full joint ranges."""
    d = np.array([ref.distances(q, pairs)
                  for q in random_configurations(ref.model, CONSTANT_SAMPLES, seed)])
    return {p for p, spread in zip(pairs, np.ptp(d, axis=0)) if spread < CONSTANT_TOL}


@functools.lru_cache(maxsize=4)
def reference(urdf: str) -> CoalReference:
    """One CoalReference per URDF for the whole test session (building it samples 300
    configurations, ~0.3 s)."""
    return CoalReference(urdf)


__all__ = ["CoalReference", "DESIGN_CONTACTS", "GJK_TOL", "CONSTANT_TOL", "constant_pairs",
           "random_configurations", "reference", "rigid_groups"]
