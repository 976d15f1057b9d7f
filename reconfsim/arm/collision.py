"""Clearance: the URDF's collision geometry as a Pinocchio ``GeometryModel``, signed distances by
coal (``pin.computeDistances``), the pairs worth checking, and contact intervals along a run.

Frames: B (Pinocchio's universe) carries the satellite, the base link's collision box; every
other geometry is the arm's. Distances are signed [m]: negative is penetration depth (coal's
EPA), positive the gap between the two shapes.

Which pairs are checked (:func:`pair_rule`), computed from the model, not listed by hand:

* A *link* is a set of bodies between two active (revolute) joints: a telescoping link's
  proximal body (its drum and outer tube), its housing and its inner tube are one link, since
  a cylinder's twist and slide act inside it and its tubes and housing nest by design. The
  satellite is the link of the universe. Geometries of one link are never paired.
* Every other pair is checked except (a) pairs whose distance no joint motion changes
  (sampled over the joint ranges when the model is built: a drum turning about its own axis on
  its mount, like the shoulder drum 2 cm above the satellite: a design dimension, not a
  clearance), and (b) pairs on two links joined by one active joint that touch (d <= 0) in the
  stowed reference configuration (PHYSICS.md section 2: psi = [1, 0, 1, 0] m/rad, theta0):
  they meet at that joint by construction (the drum of th3 holds link 2's outer tube and sits
  against link 1's housing while the telescope is retracted).
  This is the MoveIt Setup Assistant's "adjacent / collision by default / always" matrix,
  restricted to adjacent links, so a contact that a motion creates is never hidden: link 1 in
  the satellite, the shoulder drum in link 1, the two links folded onto each other stay in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from ..core import checkpoints
from ..core.errors import SingularConfigurationError
from .model import Arm

# Configurations sampled to find pairs whose distance is constant, and the spread below which
# it is (coal's GJK between curved shapes scatters by ~4e-7 m; a real dependence moves
# distances by cm).
RULE_SAMPLES = 48
CHECKPOINT_EVERY = 256  # samples between two passes of the test hook's "clearance" point
CONSTANT_SPREAD = 1e-5  # [m]


class ContactStop(SingularConfigurationError):
    """A contact in a run whose scenario says ``on_collision = "stop"``: handled like a
    singularity (the run stops, the computed part is written, marked partial, exit 3)."""


@dataclass(frozen=True)
class Pair:
    """One checked pair of collision geometries.

    Attributes:
        first, second: geometry indices in the collision model.
        names: the two bodies (URDF link names), the arm's first.
        satellite: True when one of them is the satellite.
    """

    first: int
    second: int
    names: tuple[str, str]
    satellite: bool

    @property
    def label(self) -> str:
        """``"link1_outer_tube / base_link"``."""
        return " / ".join(self.names)


def _link_of(model: pin.Model, active: tuple[str, ...]) -> list[int]:
    """For each joint, the active joint (a motor of ``active``, or 0, the universe) its body's
    link starts at."""
    out = [0] * model.njoints
    for j in range(1, model.njoints):
        out[j] = j if model.names[j] in active else out[model.parents[j]]
    return out


def _body_name(model: pin.Model, geom: pin.GeometryObject) -> str:
    return model.frames[geom.parentFrame].name


def reference_q(arm: Arm) -> np.ndarray:
    """The reference configuration of the pair rule: the arm's default start (canonical: the
    stowed theta0 and psi0 of PHYSICS.md section 2)."""
    return arm.reference_q()


def _sample_configurations(model: pin.Model, n: int, seed: int) -> np.ndarray:
    """n configurations uniform in the joint ranges, angles in [-pi, pi] (one period)."""
    rng = np.random.default_rng(seed)
    lo = np.maximum(model.lowerPositionLimit, -math.pi)
    hi = np.minimum(model.upperPositionLimit, math.pi)
    return lo + (hi - lo) * rng.random((n, model.nq))


def _all_distances(model, geom_model, q_list) -> np.ndarray:
    data, gdata = model.createData(), pin.GeometryData(geom_model)
    out = np.empty((len(q_list), len(geom_model.collisionPairs)))
    for i, q in enumerate(q_list):
        pin.computeDistances(model, data, geom_model, gdata, q)
        out[i] = [r.min_distance for r in gdata.distanceResults]
    return out


def pair_rule(arm: Arm, seed: int = 0) -> tuple[list[Pair], dict[str, str]]:
    """The checked pairs and the excluded ones with their reason (see the module docstring).

    Returns:
        (pairs, excluded): ``excluded`` maps ``"body / body"`` to ``"same link"``,
        ``"constant distance"`` or ``"meet at <joint>"``.
    """
    model, objs = arm.model, arm.collision_model.geometryObjects
    link = _link_of(model, arm.description.active)
    candidates, excluded = [], {}
    for a in range(len(objs)):
        for b in range(a + 1, len(objs)):
            # the geometry further out first, so the satellite (joint 0) is always second
            first, second = (b, a) if objs[b].parentJoint >= objs[a].parentJoint else (a, b)
            names = (_body_name(model, objs[first]), _body_name(model, objs[second]))
            if link[objs[first].parentJoint] == link[objs[second].parentJoint]:
                excluded[" / ".join(names)] = "same link"
                continue
            candidates.append(Pair(first, second, names, objs[second].parentJoint == 0))
    gm = arm.collision_model.copy()
    gm.removeAllCollisionPairs()
    for p in candidates:
        gm.addCollisionPair(pin.CollisionPair(p.first, p.second))
    q_ref = reference_q(arm)
    samples = _sample_configurations(model, RULE_SAMPLES, seed)
    d = _all_distances(model, gm, np.vstack([q_ref, samples]))
    pairs = []
    for k, p in enumerate(candidates):
        la, lb = link[objs[p.first].parentJoint], link[objs[p.second].parentJoint]
        adjacent = link[model.parents[la]] == lb or link[model.parents[lb]] == la
        if np.ptp(d[:, k]) < CONSTANT_SPREAD:
            excluded[p.label] = "constant distance"
        elif adjacent and d[0, k] <= 0.0:
            excluded[p.label] = f"meet at {model.names[max(la, lb)]}"
        else:
            pairs.append(p)
    return pairs, excluded


@dataclass
class ClearanceSamples:
    """Clearances along a trajectory (N samples).

    Attributes:
        satellite, self: the minimum signed distance [m] to the satellite and between two arm
            geometries, per sample (N,).
        satellite_pair, self_pair: index into ``Clearance.pairs`` of the closest pair (N,).
        distances: the checked pairs' signed distances (N, n_pairs) [m]; NaN where a pair was
            not recomputed (:meth:`Clearance.along`: it could be neither in contact nor the
            closest of its kind there).
    """

    satellite: np.ndarray
    self: np.ndarray
    satellite_pair: np.ndarray
    self_pair: np.ndarray
    distances: np.ndarray


class Clearance:
    """Signed distances of the checked pairs of one arm (:func:`pair_rule`).

    Args:
        arm: the loaded arm; its ``collision_model`` is copied (the arm's own is left alone).
    """

    def __init__(self, arm: Arm, seed: int = 0):
        self.arm = arm
        self.pairs, self.excluded = pair_rule(arm, seed)
        self.geom_model = arm.collision_model.copy()
        self.geom_model.removeAllCollisionPairs()
        for p in self.pairs:
            self.geom_model.addCollisionPair(pin.CollisionPair(p.first, p.second))
        self.data = arm.model.createData()
        self.geom_data = pin.GeometryData(self.geom_model)
        self._results = list(self.geom_data.distanceResults)
        self.satellite_mask = np.array([p.satellite for p in self.pairs], bool)
        self._sat = np.flatnonzero(self.satellite_mask)
        self._self = np.flatnonzero(~self.satellite_mask)

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Signed distance [m] of every checked pair at q (n_pairs,)."""
        pin.computeDistances(self.arm.model, self.data, self.geom_model, self.geom_data, q)
        return np.array([r.min_distance for r in self._results])

    def minima(self, q: np.ndarray) -> tuple[float, float]:
        """(satellite clearance, self clearance) [m] at q: the smallest signed distances."""
        d = self.distances(q)
        return (float(d[self._sat].min()) if len(self._sat) else math.inf,
                float(d[self._self].min()) if len(self._self) else math.inf)

    def along(self, Q: np.ndarray) -> ClearanceSamples:
        """Clearances at each row of Q (N, nq), with the same minima and contacts as
        :meth:`minima` at every row, but coal called only for the pairs that can matter.

        A pair's distance is 1-Lipschitz in the motion of its shapes, and no point of a
        geometry moves more than ``levers[k] . |q - q_k|`` from the configuration q_k where its
        pair was last computed (:meth:`_levers`). So d_k(q) lies within that bound of the last
        exact value; a pair is recomputed when its lower bound is below 0 (a possible contact)
        or below the smallest upper bound of its kind (a possible minimum). Entries of
        ``distances`` not recomputed at a row are NaN.
        """
        model, gm, gd = self.arm.model, self.geom_model, self.geom_data
        n, npairs = len(Q), len(self.pairs)
        Q = np.ascontiguousarray(Q, dtype=float)
        d = np.full((n, npairs), np.nan)
        last_d = self.distances(Q[0])
        d[0] = last_d
        last_q = np.repeat(Q[:1], npairs, axis=0)
        levers = self._levers()
        for i in range(1, n):
            if i % CHECKPOINT_EVERY == 0:
                checkpoints.reached("clearance")
            pin.updateGeometryPlacements(model, self.data, gm, gd, Q[i])
            for k in _pairs_to_check(Q[i], last_q, levers, last_d, self.satellite_mask):
                value = pin.computeDistance(gm, gd, k).min_distance
                _record(i, k, value, Q[i], d, last_d, last_q)
        return self._summarize(d)

    def _levers(self) -> np.ndarray:
        """(n_pairs, nq): how far [m per m or rad] a point of either geometry of pair k can move
        relative to the other per unit change of q_j, whatever the configuration.

        Only joints between the two bodies count (those above both move them together). For a
        revolute joint, a point's distance to its axis is at most the sum of the joint offsets
        down to the geometry, the slides' upper limits, the geometry's offset and its bounding
        radius (triangle inequality); a prismatic joint moves it by 1 m per m.
        """
        if getattr(self, "_lever_cache", None) is not None:
            return self._lever_cache
        model, objs = self.arm.model, self.geom_model.geometryObjects

        def chain(j):  # joints from the universe down to j (j included, 0 excluded)
            out = []
            while j > 0:
                out.append(j)
                j = model.parents[j]
            return out[::-1]

        def reach(j, g):  # bound on the distance from joint j's origin to points of geometry g
            path = chain(g.parentJoint)
            below = path[path.index(j) + 1:]
            r = sum(np.linalg.norm(model.jointPlacements[i].translation) for i in below)
            r += sum(model.upperPositionLimit[model.joints[i].idx_q] for i in [j] + below
                     if model.joints[i].shortname().startswith("JointModelP"))
            g.geometry.computeLocalAABB()
            return (r + np.linalg.norm(g.placement.act(g.geometry.aabb_center))
                    + g.geometry.aabb_radius)

        W = np.zeros((len(self.pairs), model.nq))
        for k, p in enumerate(self.pairs):
            ga, gb = objs[p.first], objs[p.second]
            sa, sb = set(chain(ga.parentJoint)), set(chain(gb.parentJoint))
            for j in sa ^ sb:
                g = ga if j in sa else gb
                prismatic = model.joints[j].shortname().startswith("JointModelP")
                W[k, model.joints[j].idx_q] = 1.0 if prismatic else reach(j, g)
        self._lever_cache = W
        return W

    def _summarize(self, d: np.ndarray) -> ClearanceSamples:
        def closest(cols):
            if not len(cols):
                return np.full(len(d), math.inf), np.full(len(d), -1)
            k = np.nan_to_num(d[:, cols], nan=np.inf).argmin(axis=1)  # NaN: not computed
            return d[np.arange(len(d)), cols[k]], cols[k]

        (s, si), (a, ai) = closest(self._sat), closest(self._self)
        return ClearanceSamples(s, a, si, ai, d)

    def in_contact(self, q: np.ndarray) -> set[str]:
        """Names of the collision geometries in contact (d < 0) at q, e.g. for a replay."""
        objs = self.geom_model.geometryObjects
        return {objs[i].name for k in np.flatnonzero(self.distances(q) < 0.0)
                for i in (self.pairs[k].first, self.pairs[k].second)}

    def monitor(self, x: np.ndarray, t: float) -> None:
        """Raise :class:`ContactStop` if the configuration in x (q first) is in contact."""
        d = self.distances(x[:self.arm.model.nq])
        k = int(d.argmin())
        if d[k] < 0.0:
            raise ContactStop(f"contact at t = {t:g} s: {self.pairs[k].label}, "
                              f"{-d[k] * 100:.3g} cm deep (on_collision = \"stop\")")


@njit(cache=True)
def _pairs_to_check(q, last_q, levers, last_d, satellite):
    """Indices of the pairs whose distance may be negative or the smallest of its kind (satellite
    or self) at q, from the bound |d_k(q) - last_d[k]| <= levers[k] . |q - last_q[k]|."""
    n = last_d.shape[0]
    lower, upper = np.empty(n), np.empty(n)
    best = np.array([np.inf, np.inf])  # smallest upper bound: satellite, self
    for k in range(n):
        drift = 0.0
        for j in range(q.shape[0]):
            drift += levers[k, j] * abs(q[j] - last_q[k, j])
        lower[k], upper[k] = last_d[k] - drift, last_d[k] + drift
        kind = 0 if satellite[k] else 1
        best[kind] = min(best[kind], upper[k])
    out = []
    for k in range(n):
        # <=: the pair that sets the best upper bound is always recomputed, also when nothing
        # moved (drift 0, lower = upper = best): each kind's minimum is then exact at every row
        if lower[k] < 0.0 or lower[k] <= best[0 if satellite[k] else 1]:
            out.append(k)
    return out


@njit(cache=True)
def _record(i, k, value, q, d, last_d, last_q):
    d[i, k] = last_d[k] = value
    last_q[k, :] = q


def contact_intervals(t: np.ndarray, samples: ClearanceSamples, pairs: list[Pair]) -> list[dict]:
    """Every interval of consecutive samples in which a pair is in contact (d < 0).

    Returns:
        dicts with ``bodies`` (two names), ``satellite`` (bool), ``start_s``, ``end_s`` (the
        first and last sample in contact) [s], ``max_depth_m`` and ``deepest_at_s``; sorted by
        start.
    """
    out = []
    for k, p in enumerate(pairs):
        inside = samples.distances[:, k] < 0.0
        if not inside.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate(([0], inside.view(np.int8), [0]))))
        for start, stop in zip(edges[::2], edges[1::2]):
            seg = samples.distances[start:stop, k]
            deepest = start + int(seg.argmin())
            out.append({"bodies": list(p.names), "satellite": p.satellite,
                        "start_s": float(t[start]), "end_s": float(t[stop - 1]),
                        "max_depth_m": float(-seg.min()), "deepest_at_s": float(t[deepest])})
    return sorted(out, key=lambda c: (c["start_s"], c["bodies"]))


def along_or_stop(clearance: "Clearance", q: np.ndarray) -> tuple[object | None, tuple | None]:
    """(the clearances of every sample, None), or (None, the stop) when a Ctrl-C comes while
    they are computed: a run's other diagnostics are whole, so only these are left out."""
    try:
        return clearance.along(q), None
    except KeyboardInterrupt:
        return None, ("interrupted", "interrupted while computing the clearances: every "
                      "sample's other diagnostics are kept, the clearances are left out")


def clearance_arrays(samples: ClearanceSamples, clearance: Clearance) -> dict[str, np.ndarray]:
    """The per-sample clearances as trajectory.npz stores them (a run's and a mission's)."""
    return {"clearance_satellite": samples.satellite, "clearance_self": samples.self,
            "clearance_satellite_pair": samples.satellite_pair,
            "clearance_self_pair": samples.self_pair,
            "clearance_pairs": np.array([p.label for p in clearance.pairs])}


def clearance_summary(t: np.ndarray, samples: ClearanceSamples, clearance: Clearance) -> dict:
    """The clearance figures of summary.json: minima with the closest pairs, contact intervals
    and the pair rule's count."""
    pairs = clearance.pairs

    def worst(values, idx):
        if not np.isfinite(values).any():
            return {"min_m": None, "pair": None, "at_s": None}
        i = int(values.argmin())
        return {"min_m": float(values[i]), "pair": list(pairs[idx[i]].names),
                "at_s": float(t[i])}

    return {"satellite": worst(samples.satellite, samples.satellite_pair),
            "self": worst(samples.self, samples.self_pair),
            "contacts": contact_intervals(t, samples, pairs),
            "pairs_checked": len(pairs), "pairs_excluded": len(clearance.excluded)}
