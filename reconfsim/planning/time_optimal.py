"""The fastest timing of a planned path: time-optimal path parameterization (TOPP-RA, the
``toppra`` library) of each straight segment of psi, at the motors' efforts and the joints'
speed limits, from rest to rest.

Each segment psi_a -> psi_b is timed alone: the path's tangent turns at a waypoint, so the
joints' speeds are continuous there only at rest. On a grid of s in [0, 1] the constraints are
those of :mod:`reconfsim.planning.path_dynamics` (the torque zonotope, exact for the six motors
and their two internal forces) and |q'_j(s)| s. <= v_j for every joint (URDF ``velocity``:
motors, twists and lengths), given to TOPP-RA as canonical linear constraints at the grid
points in its first-order ("interpolation") discretization: each interval's constant s.. is
feasible at both of its ends. The timing between grid points is that constant acceleration,
dt_i = 2 ds / (s._i + s._i+1).

The lower bound: on each segment, the largest |s..| any feasible (s.., s.^2) allows anywhere on
it and the largest s. (the limit curve's peak) give the bang-bang (or trapezoidal) time of the
whole segment, rest to rest: no timing is faster. Frames and orders as in the path dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import ReconfsimError
from .path_dynamics import (PathPoints, force_zonotope, internal_forces, minimax_split,
                            segment_points, split_torque)

# The grid: the largest psi change between grid points [m, rad] and the intervals of a segment
# at least. The feedforward is linear between grid points, so a path tracks to O(step^2): on
# unfold-safe's own path (a twist of pi, then both lengths by 0.9 m) the largest tracking error
# was 1.7 mm at 200 intervals and 0.36 mm at 800 (Radau, the feedforward then linear in time;
# the lengths' segment needs the intervals: its motors turn several times as far as its lengths
# move).
GRID_STEP = 0.005
MIN_INTERVALS = 800
# The search ranks paths on a grid four times coarser (its timings are within ~0.5 % of the
# fine grid's: 1.391 and 1.923 s against 1.385 and 1.918 s); the fastest is timed again on the
# fine one.
SEARCH_GRID_STEP = 0.02
SEARCH_MIN_INTERVALS = 100
AT_LIMIT = 0.999       # a motor or a joint speed at this fraction of its limit limits the motion
TRACKING_HEADROOM = 0.05  # of each motor's effort kept for the feedback by a written timing


@dataclass
class SegmentTiming:
    """One segment's optimal timing on its grid.

    Attributes:
        points: the path's terms (:class:`reconfsim.planning.path_dynamics.PathPoints`).
        sd: s. at the grid points (N,) [1/s]; sdd: s.. on each interval (N - 1,) [1/s^2].
        t: the time at the grid points (N,) [s], from the segment's start.
        limit: the limit curve, the largest s. a point allows (N,) [1/s].
        torque_start, torque_end: the motors' torques at each interval's ends (N - 1, n_a)
            [N m] (:func:`reconfsim.planning.path_dynamics.split_torque`), filled by
            :meth:`Timing.split`.
        bound: the segment's bang-bang lower bound [s] (see the module docstring).
    """

    points: PathPoints
    sd: np.ndarray
    sdd: np.ndarray
    t: np.ndarray
    limit: np.ndarray
    torque_start: np.ndarray | None = None
    torque_end: np.ndarray | None = None
    bound: float = math.nan

    @property
    def duration(self) -> float:
        return float(self.t[-1])


@dataclass
class Timing:
    """The optimal timing of a path of straight segments, rest to rest.

    Attributes:
        segments: one :class:`SegmentTiming` per segment.
        effort: the motors' limits used [N m] (the URDF's, times ``effort_scale``).
        speed: the joints' speed limits used (nv,) [m/s, rad/s].
        active, passive: theta's and psi's indices in v.
        limit: the motors' own limits [N m] (the URDF's; ``effort`` is a fraction of them in a
            timing with headroom).
    """

    segments: list[SegmentTiming]
    effort: np.ndarray
    speed: np.ndarray
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    passive: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    limit: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))

    @property
    def lower_bound(self) -> float:
        """The bang-bang bound on the duration [s] (see the module docstring)."""
        return float(sum(s.bound for s in self.segments))

    def split(self) -> None:
        """The motors' torques at both ends of every interval: at each grid point, the split of
        the more demanding of its two forces (the intervals' before and after it differ in
        s..; :func:`reconfsim.planning.path_dynamics.split_torque`) fixes the internal forces
        there, and each force takes them with its own minimum-norm part. A point's torques so
        differ by the minimum-norm torque of a s.. step only: where the timing runs along the
        limit curve, one of the two sits on the zonotope's boundary (three motors at their
        limits) and the other just inside it, whose own split would be the far-off minimum-norm
        one: the torques would saw-tooth from one interval to the next."""
        for seg in self.segments:
            p, x = seg.points, seg.sd ** 2
            n = len(p.s)
            u_minus = np.concatenate(([np.nan], seg.sdd))  # s.. arriving at each point
            u_plus = np.concatenate((seg.sdd, [np.nan]))   # s.. leaving it
            f_minus = p.a * u_minus[:, None] + p.b * x[:, None] + p.c
            f_plus = p.a * u_plus[:, None] + p.b * x[:, None] + p.c
            f_minus[0], f_plus[-1] = f_plus[0], f_minus[-1]
            t_minus = minimax_split(p.Q, f_minus, self.effort)[1]
            t_plus = minimax_split(p.Q, f_plus, self.effort)[1]
            demanding = np.where((t_minus >= t_plus)[:, None], f_minus, f_plus)
            tau = split_torque(p.Q, demanding, self.effort,
                               np.where(t_minus >= t_plus, t_minus, t_plus))[0]
            N = internal_forces(p.Q)
            internal = np.einsum("nam,nbm,nb->na", N, N, tau)
            QtQ = np.einsum("nak,nal->nkl", p.Q, p.Q)

            def min_norm(f):
                return np.einsum("nak,nk->na", p.Q, np.linalg.solve(QtQ, f[..., None])[..., 0])

            for key, f, t_own, part in (("torque_start", f_plus, t_plus, slice(0, n - 1)),
                                        ("torque_end", f_minus, t_minus, slice(1, n))):
                tau_f = min_norm(f) + internal
                # where the s.. step is large (a switch between accelerating and braking) the
                # shared internal forces can take the other force past a limit: its own split
                # (a written timing keeps headroom: only the motors' own limits count)
                hard = self.limit if self.limit is not None else self.effort
                bound = np.maximum(1.0, t_own * np.max(self.effort / hard))
                over = (np.abs(tau_f) / hard).max(axis=1) > bound + 1e-9
                if over.any():
                    tau_f[over] = split_torque(p.Q[over], f[over], self.effort, t_own[over])[0]
                setattr(seg, key, tau_f[part])

    def knots(self) -> dict[str, np.ndarray]:
        """The whole path as a :class:`reconfsim.arm.setpoint.TimedPath`'s knots: "times" (n,),
        "points", "rates" (n, k), and the feedforward at each interval's ends, "torque_start",
        "torque_end" (n - 1, n_a) [N m] and "force_start", "force_end" (n - 1, k) [N, N m] (the
        generalized force on psi they give): the segments one after another, the waypoint's
        knot shared (at rest). The torques are the motors' whole torques on the path, gravity's
        share included (the law takes them in place of its gravity compensation while the path
        lasts, :class:`reconfsim.arm.closed_loop.ClosedLoop`)."""
        if self.segments[0].torque_start is None:
            self.split()
        out: dict[str, list] = {k: [] for k in ("times", "points", "rates", "torque_start",
                                                 "torque_end", "force_start", "force_end")}
        offset = 0.0
        for n_seg, seg in enumerate(self.segments):
            p, first = seg.points, (0 if n_seg == 0 else 1)
            d = p.psi[-1] - p.psi[0]
            out["times"].append(offset + seg.t[first:])
            out["points"].append(p.psi[first:])
            out["rates"].append(np.outer(seg.sd[first:], d))
            x = seg.sd ** 2
            for key, tau, j in (("start", seg.torque_start, np.arange(len(p.s) - 1)),
                                ("end", seg.torque_end, np.arange(1, len(p.s)))):
                out["torque_" + key].append(tau)
                out["force_" + key].append(p.a[j] * seg.sdd[:, None] + p.b[j] * x[j, None]
                                           + p.c[j])
            offset += seg.duration
        return {k: np.concatenate(v) if k == "times" else np.vstack(v) for k, v in out.items()}


def _grid(d: np.ndarray, coarse: bool = False) -> np.ndarray:
    step, least = ((SEARCH_GRID_STEP, SEARCH_MIN_INTERVALS) if coarse
                   else (GRID_STEP, MIN_INTERVALS))
    n = max(least, int(math.ceil(np.abs(d).max() / step)))
    return np.linspace(0.0, 1.0, n + 1)


def constraint_rows(p: PathPoints, effort: np.ndarray, speed: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(alpha, beta, gamma) (N, m): the feasible (u, x) of every grid point, alpha u + beta x <=
    gamma: the torque zonotope's rows, the joints' speeds (one row: the slowest's, x <=
    min_j v_j^2 / q'_j^2) and x >= 0."""
    F, g = force_zonotope(p.Q, effort)  # (N, 2 m, k), (N, 2 m)
    n = len(p.s)
    with np.errstate(divide="ignore"):
        top = np.min(np.where(p.dq ** 2 > 0, speed ** 2 / np.maximum(p.dq ** 2, 1e-300), np.inf),
                     axis=1)
    alpha = np.concatenate((np.einsum("nrk,nk->nr", F, p.a), np.zeros((n, 2))), axis=1)
    beta = np.concatenate((np.einsum("nrk,nk->nr", F, p.b), np.ones((n, 1)), -np.ones((n, 1))),
                          axis=1)
    gamma = np.concatenate((g - np.einsum("nrk,nk->nr", F, p.c),
                            np.minimum(top, 1e12)[:, None], np.zeros((n, 1))), axis=1)
    return alpha, beta, gamma


def polygon_extremes(alpha: np.ndarray, beta: np.ndarray, gamma: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(max u, min u, max x) (N,) over each point's polygon alpha u + beta x <= gamma (its
    vertices: every pair of rows' intersection that keeps all rows); NaN where it is empty."""
    n, m = alpha.shape
    i, j = np.triu_indices(m, 1)
    det = alpha[:, i] * beta[:, j] - alpha[:, j] * beta[:, i]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)  # parallel rows meet nowhere
    u = (gamma[:, i] * beta[:, j] - gamma[:, j] * beta[:, i]) / det
    x = (alpha[:, i] * gamma[:, j] - alpha[:, j] * gamma[:, i]) / det
    slack = gamma[:, None, :] - alpha[:, None, :] * u[..., None] - beta[:, None, :] * x[..., None]
    scale = 1e-9 * (1.0 + np.abs(gamma)).max(axis=1)[:, None]
    ok &= (slack >= -scale[..., None]).all(axis=2)
    pick = lambda v, f, fill: np.where(ok.any(axis=1), f(np.where(ok, v, fill), axis=1),  # noqa
                                       np.nan)
    return pick(u, np.max, -np.inf), pick(u, np.min, np.inf), pick(x, np.max, -np.inf)


class _Given:
    """A canonical linear constraint of TOPP-RA with its coefficients given per grid point."""

    @staticmethod
    def make(a, b, c, F, g):
        from toppra.constraint import (DiscretizationType, LinearConstraint,
                                       canlinear_colloc_to_interpolate)

        class Given(LinearConstraint):
            def __init__(self):
                super().__init__()
                self.discretization_type = DiscretizationType.Interpolation
                self.identical = F.ndim == 2  # one F, g for every grid point

            def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
                # each interval's s.. feasible at both of its ends (the constraint's own job)
                return canlinear_colloc_to_interpolate(a, b, c, F, g, None, None, gridpoints,
                                                       identical=self.identical)

        return Given()


def time_segment(p: PathPoints, effort: np.ndarray, speed: np.ndarray) -> SegmentTiming:
    """TOPP-RA on one segment's grid, rest to rest, and the segment's lower bound.

    Raises:
        ReconfsimError: no timing exists (a point where even rest needs more than the motors
            give: only under gravity).
    """
    import toppra
    import toppra.algorithm

    s = p.s
    alpha, beta, gamma = constraint_rows(p, effort, speed)
    # the rows as toppra's  a u + b x + c = v, F v <= g: v = alpha u + beta x - gamma <= 0
    m = alpha.shape[1]
    con = _Given.make(alpha, beta, -gamma, np.eye(m), np.zeros(m))
    path = toppra.SplineInterpolator(s, np.outer(1.0 - s, p.psi[0]) + np.outer(s, p.psi[-1]),
                                     bc_type="natural")
    solver = toppra.algorithm.TOPPRA([con], path, gridpoints=s, solver_wrapper="seidel")
    solver.compute_parameterization(0.0, 0.0)
    data = solver.problem_data
    if data.sd_vec is None or data.return_code != toppra.algorithm.ParameterizationReturnCode.Ok:
        raise ReconfsimError.at("timing", "path", f"no timing of the segment from "
                                f"{np.round(p.psi[0], 3).tolist()} to "
                                f"{np.round(p.psi[-1], 3).tolist()}: {data.return_code}")
    sd = np.maximum(np.asarray(data.sd_vec, float), 0.0)
    sd[0] = sd[-1] = 0.0
    ds = np.diff(s)
    sdd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)
    t = np.concatenate(([0.0], np.cumsum(2.0 * ds / (sd[1:] + sd[:-1]))))
    up, down, top = polygon_extremes(alpha, beta, gamma)
    limit = np.sqrt(np.maximum(top, 0.0))
    return SegmentTiming(p, sd, sdd, t, limit, bound=_bang_bang(up, down, top))


def _bang_bang(up: np.ndarray, down: np.ndarray, top: np.ndarray) -> float:
    """The rest-to-rest time over s in [0, 1] with |s..| <= the largest acceleration and s. <= the
    largest speed any point allows [s]: a lower bound on every timing's."""
    a = float(np.nanmax(np.maximum(up, -down)))
    v = math.sqrt(max(float(np.nanmax(top)), 0.0))
    if not (a > 0 and v > 0):
        return math.inf
    return 2.0 / math.sqrt(a) if v * v >= a else 1.0 / v + v / a


def time_path(cont, theta0: np.ndarray, points: np.ndarray, effort_scale: float = 1.0,
              speed_limit: np.ndarray | None = None, coarse: bool = False) -> Timing:
    """The optimal timing of psi through ``points`` (n, k) (points[0] the start) from theta0.

    Args:
        cont: the planner's continuation at the dock
            (:class:`reconfsim.planning.planner.Continuation`).
        effort_scale: the fraction of each motor's URDF effort the timing may use.
        speed_limit: the joints' speed limits (nv,) [m/s, rad/s]; default the URDF's.
        coarse: on the search's coarser grid (``SEARCH_GRID_STEP``).
    """
    model, arm = cont.arm.model, cont.arm
    effort = model.effortLimit[arm.active] * effort_scale
    speed = model.velocityLimit.copy() if speed_limit is None else np.asarray(speed_limit, float)
    segments = []
    theta = np.asarray(theta0, float)
    for a, b in zip(points[:-1], points[1:]):
        if np.allclose(a, b):
            continue
        p = segment_points(cont, theta, a, b, _grid(b - a, coarse))
        segments.append(time_segment(p, effort, speed))
        theta = p.theta[-1]
    return Timing(segments, effort, speed, arm.active, arm.passive,
                  model.effortLimit[arm.active].copy())


def limiting(timing: Timing, seg: SegmentTiming, names_v: tuple[str, ...],
             motors: tuple[str, ...]) -> list[tuple[float, float, str, list]]:
    """What limits the motion along a segment: runs (s from, s to, phase, [(name, share)]) of
    the grid's intervals by phase, "accelerating" or "braking" at the motors' effort (the
    motors at ``AT_LIMIT`` of it in the split), "speed" (a joint at its speed limit) or "free";
    each name with the share of the run's intervals it limits, largest first."""
    if seg.torque_start is None:
        timing.split()
    p = seg.points
    frac = np.maximum(np.abs(seg.torque_start), np.abs(seg.torque_end)) / timing.effort
    x = np.maximum(seg.sd[:-1], seg.sd[1:]) ** 2
    fast = p.dq[:-1] ** 2 * x[:, None] >= AT_LIMIT * timing.speed ** 2
    at = frac >= AT_LIMIT
    phase = np.where(at.any(axis=1), np.where(seg.sdd > 0, "accelerating", "braking"),
                     np.where(fast.any(axis=1), "speed", "free"))
    runs, start = [], 0
    for i in range(1, len(phase) + 1):
        if i < len(phase) and phase[i] == phase[start]:
            continue
        block = slice(start, i)
        flags, names = (at, motors) if phase[start] != "speed" else (fast, names_v)
        share = flags[block].mean(axis=0)
        who = sorted(((names[j], float(share[j])) for j in np.nonzero(share)[0]),
                     key=lambda item: -item[1])
        runs.append((float(p.s[start]), float(p.s[i]), str(phase[start]), who))
        start = i
    return runs


# The reconfigurations a time-optimal one is compared with, on the canonical arm: unfold-safe's
# run (its planned path tracked at 0.05 m/s and 0.1 rad/s, then 40 s to settle) is read from its
# scenario file; the PD unfold's settling time (1 % band) is the built-in unfold's, measured by
# ``run --scenario unfold`` (tests/test_time_optimal.py checks it).
PD_UNFOLD_SETTLING_S = 27.1


@dataclass
class TimedCandidate:
    """One path timed in the search: its dock, its waypoints (after the start) and the optimal
    duration [s] (inf with the reason when it has none)."""

    dock: object
    waypoints: np.ndarray
    duration: float
    why: str = ""


@dataclass
class TimedPlan:
    """The fastest of the planned paths that keep the margins, timed.

    Attributes:
        dock: the chosen :class:`reconfsim.planning.planner.DockPlan`; waypoints: its path.
        optimal: the timing at the motors' full effort (with the lower bound, the split).
        written: the timing at (1 - headroom) of it, what ``--write`` writes, and its knots.
        tried: every path timed (:class:`TimedCandidate`), fastest first.
        headroom: the fraction of each motor's effort the written timing leaves the feedback.
        joint_names: the model's joints in v order (what ``limiting`` names); urdf_speed:
            their URDF speed limits (nv,) [rad/s, m/s].
    """

    dock: object
    waypoints: np.ndarray
    optimal: Timing
    written: Timing
    knots: dict
    tried: list
    headroom: float
    joint_names: tuple = ()
    urdf_speed: np.ndarray | None = None
    wall_s: float = 0.0


def time_optimal_plan(planned, headroom: float = TRACKING_HEADROOM, search: bool = True,
                      speed_limit: np.ndarray | None = None) -> TimedPlan:
    """Time every path of ``planned`` (a :class:`reconfsim.planning.report.Planned`) that keeps
    the margins: from this dock when one does, else from each dock found that has one; the
    fastest is timed again at (1 - headroom) of each motor's effort for the written scenario.
    ``search`` False: the scenario's own path only (when it keeps the margins from its dock).
    ``speed_limit``: every joint's speed limit (nv,) [m/s, rad/s]; default the URDF's.

    Raises:
        ReconfsimError: the scenario's chain cannot be timed
            (:func:`reconfsim.planning.path_dynamics.check_timeable`), or no path keeps the
            margins.
    """
    import time

    import pinocchio as pin

    from ..arm.dock import DockConstraint
    from ..docked.experiment import prepare
    from .path_dynamics import check_timeable
    from .planner import Continuation

    start = time.perf_counter()
    sc, margins, res = planned.scenario, planned.margins, planned.result
    exp = prepare(sc)
    check_timeable(exp)
    names = exp.arm.passive_names
    psi0 = np.array([sc.psi0[n] for n in names])
    docks = ([res.here] if res.feasible_here else [dp for dp, s in res.docks if s >= 0])
    if not search:
        given = res.here.tried[0]  # the scenario's own path, first of this dock's
        docks = [res.here] if given.complete and given.slack(margins) >= 0 else []
    if not docks:
        raise ReconfsimError.at(sc.source, "--time-optimal", "no planned path keeps the "
                                "margins, so there is none to time (see the plan above)")
    tried, conts = [], {}
    for dp in docks:
        here = dp is res.here
        con = exp.constraint if here else DockConstraint(exp.arm, pin.SE3(dp.dock),
                                                         sc.directions)
        cont = conts[id(dp)] = Continuation(exp.arm, con, exp.clearance)
        seen = []
        for r in (dp.tried if search else dp.tried[:1]):
            if not (r.complete and r.slack(margins) >= 0):
                continue
            if any(w.shape == r.waypoints.shape and np.allclose(w, r.waypoints) for w in seen):
                continue
            seen.append(r.waypoints)
            try:
                duration = time_path(cont, dp.theta0, np.vstack([psi0, r.waypoints]),
                                     speed_limit=speed_limit, coarse=True).duration
                tried.append(TimedCandidate(dp, r.waypoints, duration))
            except ReconfsimError as exc:
                tried.append(TimedCandidate(dp, r.waypoints, math.inf, str(exc)))
    tried.sort(key=lambda c: c.duration)
    best = tried[0]
    if not math.isfinite(best.duration):
        raise ReconfsimError.at(sc.source, "--time-optimal", f"no path can be timed: "
                                f"{best.why}")
    cont, points = conts[id(best.dock)], np.vstack([psi0, best.waypoints])
    optimal = time_path(cont, best.dock.theta0, points, speed_limit=speed_limit)
    optimal.split()
    written = time_path(cont, best.dock.theta0, points, effort_scale=1.0 - headroom,
                        speed_limit=speed_limit)
    return TimedPlan(best.dock, best.waypoints, optimal, written, written.knots(), tried,
                     headroom, exp.arm.joint_names, exp.arm.model.velocityLimit.copy(),
                     time.perf_counter() - start)
