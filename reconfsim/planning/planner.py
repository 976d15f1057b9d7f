"""``python -m reconfsim plan``: margins along a reconfiguration path before moving, a search for
a path that keeps them, and, if none exists from the dock, a search for a dock.

Quasi-static continuation: along the commanded psi path (straight lines in psi between the
waypoints, the geometry of the quintic setpoint), theta(psi) solves Phi(theta, psi) = 0
(Eq. 5) by Gauss-Newton from the previous theta, in steps of at most ``PSI_STEP``. At every
step it reports the satellite and self clearance (:mod:`reconfsim.arm.collision`),
sigma_min(A_theta), sigma_min(A_psi), the active joints' distance to their limits, and the
assembly mode (the sign of the elbow, the third motor: canonical th3; with r = n_a, as on the
canonical arm, there is no self-motion, so a path can change it only through a singularity of
A_theta, which the margins exclude).

Candidate paths from a dock: each revolute passive joint's (twist's) target or a 2 pi
equivalent inside the joint range (at most a full turn away), moved together with the
prismatic ones (lengths), lengths first, or twists first.
Candidate docks: EE positions on a grid (orientation of the scenario's dock), reached from the
stowed start by moving the EE along a straight line with the stowed arm (inverse kinematics
by continuation), clear of the satellite and of itself all the way.
Frames: positions in B [m]; psi in the arm's order (canonical: L1, alpha1, L2, alpha2); SI
units.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..arm.collision import Clearance
from ..arm.dock import DockConstraint, singular_values
from ..core.errors import ReconfsimError, SingularConfigurationError
from ..docked.experiment import prepare
from ..scenarios.arm import Scenario

PSI_STEP = 0.02          # largest change of any psi coordinate per continuation step [m, rad]
JOINT_STEP = 0.02        # checks of the stowed arm's clearance: at most this joint motion [rad]
GN_TOL = 1e-10           # |Phi| at which a continuation step has converged [m, rad]
GN_MAX_ITER = 30
IK_MAX_ITER = 200
IK_DAMPING = 1e-3        # damped least squares: the damping floor is its square
IK_STEP = 0.3            # the largest joint step of an IK iteration [rad]
# Continuation steps' Gauss-Newton on theta: the rank cut of numpy's lstsq (eps max(m, n))
LSTSQ_RTOL = 6 * np.finfo(float).eps
SPEED_LIMIT = {"m": 0.05, "rad": 0.1}   # of a written path, by unit [m/s], [rad/s]
SETTLE_S = 40.0          # simulated time after the path ends in a written scenario [s]
DOCK_CANDIDATES = 3      # docks printed


@dataclass(frozen=True)
class Margins:
    """What a planned path keeps, everywhere along it.

    Attributes:
        satellite, self: clearance [m]; sigma_theta, sigma_psi: sigma_min(A_theta),
        sigma_min(A_psi); joint: distance of every active joint to its limits [rad].
    """

    satellite: float = 0.05
    self: float = 0.05
    sigma_theta: float = 0.2
    sigma_psi: float = 0.3
    joint: float = 0.3

    # range a margin may take (a clearance beyond 1 m or a sigma beyond 10 keeps nothing useful)
    BOUNDS = {"satellite": (0.0, 1.0), "self": (0.0, 1.0), "sigma_theta": (0.0, 10.0),
              "sigma_psi": (0.0, 10.0), "joint": (0.0, math.pi)}


QUANTITIES = ("satellite", "self", "sigma_theta", "sigma_psi", "joint")


@dataclass
class PathReport:
    """Minima along one candidate path (quasi-static).

    Attributes:
        waypoints: psi after the start, the last is the target (n, k).
        minima: the smallest value of each quantity of :data:`QUANTITIES` along the path.
        where: the psi at which each minimum occurs.
        theta_end: theta at the target [rad]; assembly: "th3 > 0" or "th3 < 0" there.
        complete: the continuation reached the target (not stopped by a singularity).
        stopped: why it stopped early, or which margin it broke first.
    """

    waypoints: np.ndarray
    minima: dict = field(default_factory=dict)
    where: dict = field(default_factory=dict)
    theta_end: np.ndarray | None = None
    assembly: str = ""
    complete: bool = False
    stopped: str = ""
    self_floor: float = math.inf
    end: dict = field(default_factory=dict)

    def margin(self, margins: Margins, k: str) -> float:
        """The margin of quantity k on this path: the self margin is lowered to the start's own
        self clearance when that is smaller (the stowed elbow and wrist sit closer than 5 cm by
        design: the path must not bring them closer still)."""
        return min(margins.self, self.self_floor) if k == "self" else getattr(margins, k)

    def slack(self, margins: Margins) -> float:
        """The smallest (minimum - margin) / margin over the quantities: >= 0 keeps them all.
        A lowered self margin is kept (or -inf) but does not rank paths: its slack is ~0."""
        if not self.complete:
            return -math.inf
        own = self.minima["self"] - self.margin(margins, "self")
        if own < 0:
            return own / margins.self if margins.self > 0 else -math.inf
        return min((self.minima[k] - self.margin(margins, k)) / max(getattr(margins, k), 1e-3)
                   for k in QUANTITIES if k != "self" or self.self_floor >= margins.self)

    def broken(self, margins: Margins) -> list[str]:
        return [k for k in QUANTITIES
                if self.minima.get(k, -math.inf) < self.margin(margins, k)]


class Continuation:
    """theta(psi) on the manifold Phi = 0 of one dock, with the margins at each point."""

    def __init__(self, arm, constraint: DockConstraint, clearance: Clearance):
        self.arm, self.c, self.clearance = arm, constraint, clearance
        self.elbow = arm.motor_along_chain(2)  # its sign is the assembly mode
        self.elbow_index = arm.description.active.index(self.elbow)  # in theta
        model = arm.model
        self.lo = model.lowerPositionLimit[arm.active]
        self.hi = model.upperPositionLimit[arm.active]

    def solve(self, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """theta with Phi(theta, psi) = 0, by the closures' Gauss-Newton on theta alone from
        ``theta`` (:meth:`reconfsim.chain.closures.ClosureSet.solve`, psi held).

        Raises:
            SingularConfigurationError: no convergence (a singularity or out of reach).
        """
        arm = self.arm
        q, _, norm = self.c.solve(arm.q_from(theta, psi), GN_TOL, GN_MAX_ITER,
                                  columns=arm.active, rank_rtol=LSTSQ_RTOL, strict=False)
        if norm < GN_TOL:
            return q[arm.active]
        raise SingularConfigurationError(f"no closed-chain configuration near psi = "
                                         f"{np.round(psi, 3).tolist()}")

    def measure(self, theta: np.ndarray, psi: np.ndarray) -> dict[str, float]:
        """The quantities of :data:`QUANTITIES` at (theta, psi)."""
        q = self.arm.q_from(theta, psi)
        sat, own = self.clearance.minima(q)
        s_theta, s_psi = singular_values(self.c.velocity_jacobian(q), self.arm)
        joint = float(np.min(np.minimum(theta - self.lo, self.hi - theta)))
        return {"satellite": sat, "self": own, "sigma_theta": s_theta, "sigma_psi": s_psi,
                "joint": joint}

    def trace(self, theta0: np.ndarray, psi0: np.ndarray, waypoints: np.ndarray,
              margins: Margins, stop_early: bool = True) -> PathReport:
        """Follow psi0 -> waypoints[0] -> ...; with ``stop_early``, stop at the first broken
        margin (a dock search), else go on to the end (to say why a dock has no path)."""
        report = PathReport(np.asarray(waypoints))
        theta, psi = np.array(theta0, float), np.array(psi0, float)
        minima = {k: math.inf for k in QUANTITIES}
        where: dict = {}
        report.minima, report.where = minima, where

        def record(theta, psi):
            m = self.measure(theta, psi)
            for k, v in m.items():
                if v < minima[k]:
                    minima[k], where[k] = v, psi.copy()
            return m

        # tolerance of the lowered self margin: GJK's ~1e-6 m scatter
        report.self_floor = record(theta, psi)["self"] - 1e-5
        for target in waypoints:
            n = max(1, int(math.ceil(np.abs(target - psi).max() / PSI_STEP)))
            start = psi
            for i in range(1, n + 1):
                psi = start + (target - start) * (i / n)
                try:
                    theta = self.solve(theta, psi)
                except SingularConfigurationError as exc:
                    report.stopped = str(exc)
                    return report
                report.end = record(theta, psi)
                broken = report.broken(margins)
                if broken and not report.stopped:
                    report.stopped = (f"{broken[0]} below its margin at psi = "
                                      f"{np.round(psi, 3).tolist()}")
                    if stop_early:
                        report.theta_end = theta
                        report.assembly = _assembly(theta, self.elbow, self.elbow_index)
                        return report
        report.complete = True
        report.theta_end = theta
        report.assembly = _assembly(theta, self.elbow, self.elbow_index)
        return report


def _assembly(theta: np.ndarray, elbow: str, index: int = 2) -> str:
    """The assembly mode: the sign of the elbow (the third motor along the chain, ``theta[index]``,
    named ``elbow``), its angle taken in (-pi, pi]."""
    angle = math.remainder(float(theta[min(index, len(theta) - 1)]), 2 * math.pi)
    return f"{elbow} > 0" if angle > 0 else f"{elbow} < 0"


def candidate_paths(psi0: np.ndarray, target: np.ndarray, twist: np.ndarray,
                    lo: np.ndarray, hi: np.ndarray, turn: float = 2 * math.pi) -> list[np.ndarray]:
    """Waypoint lists (each ends at a target equivalent): twist targets (``twist``: the mask of
    the revolute passive joints) +- 2 pi inside the range and at most ``turn`` from the start
    (2 pi: every direction and full turn; pi: the two shortest directions); lengths and twists
    together, lengths first, twists first."""
    twist = np.asarray(twist, bool)
    choices = []
    for i in range(len(twist)):
        if twist[i]:
            opts = [target[i] + 2 * math.pi * k for k in (0, -1, 1)]
            opts = [a for a in opts if lo[i] <= a <= hi[i] and abs(a - psi0[i]) <= turn + 1e-12]
            choices.append(opts or [target[i]])
        else:
            choices.append([target[i]])
    out = []
    for end in itertools.product(*choices):
        end = np.array(end)
        lengths_first = np.where(twist, psi0, end)
        twists_first = np.where(twist, end, psi0)
        for wps in ([end], [lengths_first, end], [twists_first, end]):
            if len(wps) == 2 and (np.allclose(wps[0], psi0) or np.allclose(wps[0], end)):
                continue
            out.append(np.array(wps))
    return out


@dataclass
class DockPlan:
    """The best path from one dock."""

    dock: pin.SE3
    theta0: np.ndarray
    best: PathReport
    tried: list
    rows: int = 6  # r, the dock's and the closures' constrained rows


def plan_from_dock(cont: Continuation, theta0, psi0, target, names, lo, hi,
                   margins: Margins, stop_early: bool = True,
                   turn: float = 2 * math.pi) -> DockPlan:
    """Every candidate path from this dock; the best one (largest slack)."""
    twist = np.array([cont.arm.description.unit(n) == "rad" for n in names])
    reports = [cont.trace(theta0, psi0, wps, margins, stop_early)
               for wps in candidate_paths(psi0, target, twist, lo, hi, turn)]
    best = max(reports, key=lambda r: _rank(r, target, margins))
    return DockPlan(cont.c.oM_dock, np.array(theta0), best, reports, cont.c.r)


def _rank(r: PathReport, target: np.ndarray, margins: Margins) -> tuple:
    """Paths that keep the margins first; among them the commanded target itself before a 2 pi
    equivalent; then the largest slack."""
    slack = r.slack(margins)
    return (slack >= 0, bool(np.allclose(r.waypoints[-1], target)), slack)


def why_not(dock_plan: DockPlan, margins: Margins) -> str:
    """One line: why no path from this dock keeps the margins (traced to their ends)."""
    done = [r for r in dock_plan.tried if r.complete]
    if done:
        at_end = [set(k for k in QUANTITIES if r.end[k] < r.margin(margins, k)) for r in done]
        common = set.intersection(*at_end)
        if common:
            k = sorted(common, key=QUANTITIES.index)[0]
            best = max(r.end[k] for r in done)
            what = {"satellite": "colliding with the satellite", "self": "colliding with itself",
                    "sigma_theta": "singular (A_theta)", "sigma_psi": "singular (A_psi)",
                    "joint": "at a joint limit"}[k]
            modes = " / ".join(sorted({r.assembly for r in done}))
            n_a, r = len(dock_plan.theta0), dock_plan.rows
            fixed = (f"; with r = n_a = {r}, theta is fixed by psi up to that mode and no path "
                     "changes it") if r == n_a else ""
            return (f"every path from this dock ends in an assembly mode {what} ({modes}: "
                    f"{k} {best:.3f} at best at the target, margin {getattr(margins, k):g})"
                    + fixed)
    firsts = sorted({r.stopped.split(" below")[0] for r in dock_plan.tried if r.stopped})
    return ("every path from this dock breaks a margin on the way (" + ", ".join(firsts)
            + "), though some end clear")


def stowed_ik(cont: "Continuation", seed: np.ndarray, psi: np.ndarray) -> np.ndarray | None:
    """theta of the (stowed) arm at psi with its EE at ``cont.c``'s dock: the closures'
    damped least squares (:meth:`reconfsim.chain.closures.ClosureSet.solve`, Sugihara's damping
    with a
    floor) from ``seed`` in steps of at most 0.3 rad; None if it does not converge or ends outside
    the joint ranges."""
    arm = cont.arm
    q, _, norm = cont.c.solve(arm.q_from(seed, psi), GN_TOL, IK_MAX_ITER, columns=arm.active,
                              damping=IK_DAMPING ** 2, max_step=IK_STEP, strict=False)
    theta = q[arm.active]
    if norm < GN_TOL and np.all((theta >= cont.lo) & (theta <= cont.hi)):
        return theta
    return None


def clear_joint_motion(arm, clearance: Clearance, theta_a, theta_b, psi) -> bool:
    """The stowed arm moves on a straight line in joint space from theta_a to theta_b without a
    contact (checked every JOINT_STEP of the largest joint motion)."""
    steps = max(1, int(math.ceil(np.abs(theta_b - theta_a).max() / JOINT_STEP)))
    for s in range(steps + 1):
        sat, own = clearance.minima(arm.q_from(theta_a + (theta_b - theta_a) * s / steps, psi))
        if sat <= 0.0 or own <= 0.0:
            return False
    return True


def elbow_seeds(theta0: np.ndarray) -> list[np.ndarray]:
    """The start and its other elbow (the second to fourth motors mirrored; canonical: th2, th3,
    th4, the same EE pose): seeds of both assembly modes."""
    mirrored = np.array(theta0, float)
    mirrored[1:4] *= -1.0
    return [np.array(theta0, float), mirrored]


@dataclass(frozen=True)
class Region:
    """Dock positions searched: a grid in B [m] (inclusive bounds)."""

    x: tuple[float, float] = (1.2, 1.8)
    y: tuple[float, float] = (0.2, 0.2)
    z: tuple[float, float] = (0.4, 1.2)
    step: float = 0.2

    @classmethod
    def around(cls, centre, half: float = 0.4, step: float = 0.2) -> "Region":
        """The box of half-width ``half`` [m] in x and z about ``centre`` at its y: an arm's own
        default (the canonical arm's is the class default)."""
        x, y, z = (float(v) for v in centre)
        return cls((x - half, x + half), (y, y), (z - half, z + half), step)

    def points(self) -> np.ndarray:
        axes = [np.arange(lo, hi + 1e-9, self.step) if hi > lo else np.array([lo])
                for lo, hi in (self.x, self.y, self.z)]
        return np.array(list(itertools.product(*axes)))


@dataclass
class PlanResult:
    scenario: Scenario
    here: DockPlan
    feasible_here: bool
    reason: str = ""
    docks: list = field(default_factory=list)   # (DockPlan, slack), best first
    reachable: int = 0
    region: Region = field(default_factory=Region)  # the dock positions searched


def plan(sc: Scenario, margins: Margins = Margins(), region: Region | float | None = Region(),
         search_docks: bool = True) -> PlanResult:
    """Check the scenario's path; search paths, then docks (see the module docstring).
    ``region`` None or a grid step [m]: :meth:`Region.around` the scenario's dock."""
    exp = prepare(sc)
    arm, c, names = exp.arm, exp.constraint, exp.arm.passive_names
    if not isinstance(region, Region):
        region = Region.around(c.oM_dock.translation, step=region or Region.step)
    clearance = exp.clearance
    full_limits = {n: (arm.model.lowerPositionLimit[j], arm.model.upperPositionLimit[j])
                   for n, j in zip(names, arm.passive)}
    lo = np.array([full_limits[n][0] for n in names])
    hi = np.array([full_limits[n][1] for n in names])
    psi0 = np.array([sc.psi0[n] for n in names])
    target = np.array([sc.target[n] for n in names])
    theta0 = np.array(sc.theta0)
    cont = Continuation(arm, c, clearance)
    commanded = np.array([[p[n] for n in names] for p in sc.waypoints] + [target])
    given = cont.trace(theta0, psi0, commanded, margins, stop_early=False)
    here = plan_from_dock(cont, theta0, psi0, target, names, lo, hi, margins, stop_early=False)
    here.tried.insert(0, given)
    if given.complete and given.slack(margins) >= 0:
        here.best = given
    ok = here.best.complete and here.best.slack(margins) >= 0
    result = PlanResult(sc, here, ok, region=region)
    if ok or not search_docks:
        if not ok:
            result.reason = why_not(here, margins)
        return result
    result.reason = why_not(here, margins)

    # docks: the stowed arm (psi0, undocked) moves in joint space from its start to an IK
    # solution of each grid point, in either elbow mode, without a contact
    found = []
    R = c.oM_dock.rotation
    for p in region.points():
        goal = DockConstraint(arm, pin.SE3(R, np.asarray(p, float)), sc.directions)
        cont_d = Continuation(arm, goal, clearance)
        reached = False
        for seed in elbow_seeds(theta0):
            theta_dock = stowed_ik(cont_d, seed, psi0)
            if theta_dock is None or not clear_joint_motion(arm, clearance, theta0,
                                                            theta_dock, psi0):
                continue
            reached = True
            dp = plan_from_dock(cont_d, theta_dock, psi0, target, names, lo, hi, margins,
                                turn=math.pi)  # the two shortest twist directions
            found.append((dp, dp.best.slack(margins)))
        result.reachable += reached
    if not result.reachable:
        raise ReconfsimError.at(sc.source, "--dock-region", f"the stowed arm cannot reach any "
                                f"dock position in x {region.x}, y {region.y}, z {region.z} m "
                                f"(step {region.step:g} m) clear of the satellite and itself")
    found.sort(key=lambda item: _rank(item[0].best, target, margins), reverse=True)
    result.docks = found
    return result
