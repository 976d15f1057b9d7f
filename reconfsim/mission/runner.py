"""Run a :class:`~reconfsim.scenarios.mission.Mission`: every phase in order, with the mode
switches of
:mod:`reconfsim.arm.events` between them, into one result.

Modes (PHYSICS.md section 6): undocked and locked, the 6-DOF reduced model under computed torque
(:mod:`reconfsim.arm.motion`); docked and unlocked, a single run's reconfiguration (``ClosedLoop`` +
``simulate``, Eqs. 9-19). The controller only knows theta, theta' and its belief psi_hat, which
carries across phases: the motion controller's model is built at psi_hat, the plant at the true
psi. The state is carried in the full arm's joint order (Pinocchio's, every lock group
unlocked); locked joints hold their values with zero rate. The arm is the mission's
(:class:`reconfsim.arm.description.ArmDescription`; default the canonical one).

Surroundings (PHYSICS.md sections 6-7): every motor is clipped at its URDF effort, in the
moves as in the docked phases; the clearances to the satellite and between the arm's bodies
(:mod:`reconfsim.arm.collision`) are computed at every sample of the result, and with
``on_collision = "stop"`` a contact also ends the mission where it is found.

Sampling: every ``dt`` from t = 0. A timed phase's first sample would repeat the previous one's
last (same time): it is dropped, so an event sits between the sample at its time (the state
just before it) and the next one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..arm import events, motion
from ..arm.closed_loop import ClosedLoop, ControlLaw
from ..arm.collision import Clearance
from ..arm.dock import DockConstraint
from ..arm.estimator import estimator_gain
from ..arm.model import Arm, load_arm
from ..arm.setpoint import QuinticPath
from ..chain.stepping import IntegratorSettings, simulate
from ..core import checkpoints
from ..core.errors import ReconfsimError
from ..scenarios.mission import Mission, Phase

LOCK_CHUNK = 10.0  # [s] the lock phase simulates this long, then checks the settle test


class MissionStopped(Exception):
    """A phase could not complete (singularity, divergence, a lock that never settled): the
    run so far is kept and marked partial."""


@dataclass
class _Log:
    """Per-sample records (full joint order) and the events."""

    t: list = field(default_factory=list)
    q: list = field(default_factory=list)
    v: list = field(default_factory=list)
    tau: list = field(default_factory=list)
    phase: list = field(default_factory=list)
    docked: list = field(default_factory=list)
    locked: list = field(default_factory=list)
    psi_hat: list = field(default_factory=list)
    events: list = field(default_factory=list)
    spans: list = field(default_factory=list)

    def add(self, t, q, v, tau, phase, docked, locked, psi_hat):
        self.t.append(t)
        self.q.append(q)
        self.v.append(v)
        self.tau.append(tau)
        self.phase.append(phase)
        self.docked.append(docked)
        self.locked.append(locked)
        self.psi_hat.append(psi_hat)


class Runner:
    """The mission's state between phases, and one method per phase kind.

    Attributes:
        full: the arm with every lock group unlocked (its joint order is the result's).
        clearance: the full arm's checked pairs (:class:`reconfsim.arm.collision.Clearance`).
        q, v: the full-order state; psi_hat: the controller's belief (psi order, every
            passive joint).
        docked, locked: the mode; oM_dock: the port pose D in B.
    """

    def __init__(self, mission: Mission, warm_up: bool = True):
        m = self.mission = mission
        d = self.desc = m.arm
        self.full = load_arm(m.model_args, None, urdf=m.arm_urdf, gravity=m.gravity,
                             description=d, obstacles=m.obstacles)
        self.names = self.full.joint_names
        self.jidx = {n: i for i, n in enumerate(self.names)}
        self.psi_idx = np.array([self.jidx[j] for j in d.passive_joints])
        self.clearance = Clearance(self.full)
        psi0 = [m.psi0[n] for n in d.labels]
        self.q = self.full.q_from(m.theta0, psi0)
        self.v = np.zeros(len(self.names))
        self.psi_hat = np.array([m.psi0[n] + m.psi_hat_error[n] for n in d.labels])
        self.docked, self.locked = m.docked0, {c: True for c in d.groups}
        self._check_ranges()
        if m.docked0:  # the port is where the EE starts (computed as the single-phase runs do)
            self.oM_dock = motion.ee_pose(self.full, self.q)
        else:
            self.oM_dock = pin.SE3(pin.rpy.rpyToMatrix(np.array(m.dock_rpy)),
                                   np.array(m.dock_position)) if m.dock_position else None
        self.settings = IntegratorSettings(method=m.integrator, dt=m.dt, rtol=m.rtol,
                                           atol=m.atol, max_step=m.max_step)
        self.log = _Log()
        self.goals: list[np.ndarray] = []
        self.moves: list[dict] = []
        self.t = 0.0
        self.reconf = None  # (arm, constraint, system, psi_d) of the last reconfigure
        self.sim_wall = 0.0
        self.current = 0  # the index of the phase running
        # called with (mission time [s], the docked phase's state) during its integration
        self.progress = None
        self._phase_start = 0.0  # [s] when it started (a lock integrates in chunks after it)
        if warm_up:
            self._warm_up()

    def _warm_up(self) -> None:
        """Load (or compile) the numba kernels of the docked loop once, before any clock runs:
        a one-off cost of the process, as in ``simulate``'s own warm-up."""
        arm = load_arm(urdf=self.full.urdf, gravity=self.mission.gravity, description=self.desc)
        q = events.to_model(arm, self.names, self.q)
        c = DockConstraint(arm, motion.ee_pose(arm, q), self.mission.directions)
        m = len(arm.passive)
        law = ControlLaw(psi_d=np.zeros(m), kp=np.ones(m), kd=np.ones(m),
                         K_omega=estimator_gain(1.0, c.r))
        ClosedLoop(arm, c, law).warm_up(np.concatenate((q, np.zeros(arm.model.nv),
                                                        q[arm.passive])))

    # --- helpers --------------------------------------------------------------------------
    def _check_ranges(self) -> None:
        m, model = self.mission, self.full.model
        lo, hi = model.lowerPositionLimit, model.upperPositionLimit
        for i, name in enumerate(self.names):
            if not lo[i] <= self.q[i] <= hi[i]:
                key = (f"initial.theta[{list(self.full.active).index(i)}]" if i in self.full.active
                       else f"initial.psi.{self.desc.labels[list(self.psi_idx).index(i)]}")
                raise ReconfsimError.at(m.source, key, f"{self.q[i]:g} is outside the joint "
                                        f"range [{lo[i]:g}, {hi[i]:g}]")
        # the phases' targets, as a single run's target.psi: refused before anything moves
        for p in m.phases:
            goals = {}
            if p.kind == "reconfigure":
                goals = {f"target.{n}": (self.psi_idx[self.desc.labels.index(n)], v)
                         for n, v in p.target.items()}
            elif p.kind == "move" and p.goal and p.goal[0] == "theta":
                goals = {f"goal.theta[{k}]": (j, v)
                         for k, (j, v) in enumerate(zip(self.full.active, p.goal[1]))}
            for key, (i, v) in goals.items():
                if not lo[i] <= v <= hi[i]:
                    raise ReconfsimError.at(m.source, f"phase[{p.index}].{key}", f"{v:g} is "
                                            f"outside the joint range [{lo[i]:g}, {hi[i]:g}]")

    @property
    def psi(self) -> np.ndarray:
        """The true psi (psi order)."""
        return self.q[self.psi_idx]

    def current_arm(self) -> Arm:
        """The plant as it is: locked groups removed at their true values."""
        unlocked = tuple(c for c in self.desc.groups if not self.locked[c])
        return load_arm(urdf=self.full.urdf, unlocked=unlocked, description=self.desc,
                        locked_psi=motion.psi_dict(self.psi, self.desc),
                        gravity=self.mission.gravity)

    def _belief(self) -> Arm:
        """The controller's model of the locked arm: every group locked at psi_hat."""
        return motion.locked_arm(self.full.urdf, motion.psi_dict(self.psi_hat, self.desc),
                                 self.mission.gravity, self.desc)

    def _locked_flags(self) -> tuple[bool, ...]:
        return tuple(self.locked[c] for c in self.desc.groups)

    def _contact_monitor(self, arm: Arm):
        """With ``on_collision = "stop"``, ``check(x, t)`` for a phase on ``arm``: raises
        :class:`~reconfsim.arm.collision.ContactStop` if the arm-order configuration (x's first
        nq entries; locked joints at their values) is in contact. None otherwise."""
        if self.mission.on_collision != "stop":
            return None
        nq = arm.model.nq

        def check(x: np.ndarray, t: float) -> None:
            self.clearance.monitor(events.from_model(arm, self.names, x[:nq], self.q), t)
        return check

    def _stopped(self, p: Phase, message: str, t0: float) -> MissionStopped:
        """The stop of phase p with a message whose times count from ``t0`` [s of the mission]
        (the phase's start, or a lock's later chunk's)."""
        since = "the phase's start" if t0 == self._phase_start else "this part of the phase"
        return MissionStopped(f"phase[{p.index}] ({p.kind}): {message}; t from {since}, at "
                              f"{t0:g} s of the mission")

    def _progress(self, t0: float):
        """The integrator's progress callback for a docked phase starting at ``t0`` [s]:
        :attr:`progress` with the mission's time, or the checkpoint alone."""
        if self.progress is None:
            return lambda t, x: checkpoints.reached("progress")
        return lambda t, x: self.progress(t0 + t, x)

    def _where(self, p: Phase) -> str:
        return f"{self.mission.source}: phase[{p.index}] ({p.kind})"

    def record(self, p: Phase, t, q, v, tau, first: bool) -> None:
        """Append samples (arrays in full order); drop the first unless it is the run's first."""
        locked = self._locked_flags()
        start = 0 if first else 1
        for k in range(start, len(t)):
            self.log.add(t[k], q[k], v[k], tau[k], p.index, self.docked, locked,
                         self.psi_hat.copy())

    # --- phases ---------------------------------------------------------------------------
    def keep_initial(self) -> None:
        """A run stopped before its first sample keeps the state it is in as one."""
        if not self.log.t:
            self.log.add(self.t, self.q.copy(), self.v.copy(), np.zeros_like(self.v),
                         self.current, self.docked, self._locked_flags(),
                         self.psi_hat.copy())

    def run(self) -> tuple[bool, str]:
        """Run every phase; (partial, message). A Ctrl-C or a stop keeps the samples recorded
        (every phase before the one running; in a docked phase, its samples too)."""
        first = True
        try:
            for p in self.mission.phases:
                self.current = p.index
                checkpoints.reached("phase")  # the test hook: a signal at a phase's start
                t0 = self._phase_start = self.t
                start = time.perf_counter()
                try:
                    getattr(self, "_" + p.kind)(p, first)
                finally:  # a stopped phase is listed too, to where it stopped
                    self.sim_wall += time.perf_counter() - start
                    self.log.spans.append({"index": p.index, "name": p.name, "kind": p.kind,
                                           "t_start_s": t0, "t_end_s": self.t})
                if p.kind in ("move", "reconfigure", "lock", "hold"):
                    first = False
        except MissionStopped as exc:
            self.keep_initial()
            return True, str(exc)
        except KeyboardInterrupt:
            self.keep_initial()
            p = self.mission.phases[self.current]
            return True, (f"interrupted in phase[{p.index}] ({p.kind}) {p.name}, at t = "
                          f"{self.log.t[-1]:g} s")
        return False, ""

    def _full_samples(self, arm: Arm, Q, V):
        """Arm-order samples to full order (locked entries from the current state, rate 0)."""
        return (events.from_model(arm, self.names, Q, self.q),
                events.from_model(arm, self.names, V, np.zeros_like(self.v)))

    def _motion(self, p: Phase, first: bool, q_goal: np.ndarray, duration: float):
        plant = self.current_arm()
        hat = self._belief()
        theta = events.to_model(plant, self.names, self.q)
        dtheta = events.to_model(plant, self.names, self.v)
        path = QuinticPath.between(theta, q_goal, duration)
        # the plant's motors: the law's torque clipped at their URDF effort
        law = motion.ComputedTorque(hat.model, path, p.kp, p.kd,
                                    effort=plant.model.effortLimit.copy())
        run = motion.simulate_motion(plant.model, law, theta, dtheta,
                                     duration + (p.settle if p.kind == "move" else 0.0),
                                     self.mission.dt, monitor=self._contact_monitor(plant))
        q, v = self._full_samples(plant, run.q, run.v)
        tau = events.from_model(plant, self.names, run.tau, np.zeros_like(self.v))
        self.record(p, self.t + run.t, q, v, tau, first)
        self.q, self.v, self.t = q[-1].copy(), v[-1].copy(), self.t + run.t[-1]
        if run.stopped is not None:
            raise self._stopped(p, run.stopped, self._phase_start)
        return plant, hat

    def _move(self, p: Phase, first: bool) -> None:
        hat = self._belief()
        theta = events.to_model(hat, self.names, self.q)
        where = f"phase[{p.index}] ({p.kind}).goal"
        kind = p.goal[0]
        def in_model_order(theta):  # the scenario's theta (arm.active order) as hat's q
            q = np.empty(hat.model.nq)
            q[hat.active] = theta
            return q

        if kind == "theta":
            q_goal = in_model_order(p.goal[1])
            oM_goal = motion.ee_pose(hat, q_goal)
            orientation = True
        else:
            if kind == "dock":
                oM_goal, seed, orientation = self.oM_dock, p.goal[1], True
            else:
                _, position, rpy, seed = p.goal
                R = np.eye(3) if rpy is None else pin.rpy.rpyToMatrix(np.array(rpy))
                oM_goal, orientation = pin.SE3(R, np.array(position)), rpy is not None
            seed = theta if seed is None else in_model_order(seed)
            q_goal = motion.solve_ik(hat, oM_goal, seed, orientation, self.mission.source, where)
        plant, _ = self._motion(p, first, q_goal, p.duration)
        oM_end = motion.ee_pose(plant, events.to_model(plant, self.names, self.q))
        self.goals.append(oM_goal.homogeneous)
        d = oM_goal.translation - oM_end.translation
        shoulder = motion.shoulder_position(plant)
        self.moves.append({
            "phase": p.index, "name": p.name, "goal_position_m": oM_goal.translation.tolist(),
            "goal_orientation": orientation,
            "goal_distance_from_shoulder_m": float(np.linalg.norm(oM_goal.translation
                                                                  - shoulder)),
            "theta_goal_rad": q_goal[hat.active].tolist(),  # arm.active order
            "final_ee_error_m": float(np.linalg.norm(d)),
            "final_ee_angle_error_rad": float(np.linalg.norm(pin.log3(
                oM_goal.rotation.T @ oM_end.rotation))) if orientation else None,
            "psi_hat_error": float(np.abs(self.psi_hat - self.psi).max()),
        })

    def _hold(self, p: Phase, first: bool) -> None:
        if self.docked:  # docked, every group locked: the arm holds still (r = 6 rows hold it)
            n = int(round(p.duration / self.mission.dt)) + 1
            t = self.t + self.mission.dt * np.arange(n)
            Q, Z = np.tile(self.q, (n, 1)), np.zeros((n, len(self.q)))
            check = self._contact_monitor(self.full)  # one configuration: one check
            if check is not None:
                try:
                    check(self.q, 0.0)
                except ReconfsimError as exc:
                    self.record(p, t[:1], Q[:1], Z[:1], Z[:1], first)
                    raise self._stopped(p, str(exc), self.t) from None
            self.record(p, t, Q, Z, Z, first)
            self.t = t[-1]
            return
        theta = events.to_model(self.current_arm(), self.names, self.q)
        self._motion(p, first, theta, p.duration)

    def _dock(self, p: Phase, first: bool) -> None:
        arm = self.current_arm()
        c = DockConstraint(arm, self.oM_dock, self.mission.directions)
        q, v = events.to_model(arm, self.names, self.q), events.to_model(arm, self.names, self.v)
        q_plus, v_plus, ev = events.capture(arm, c, q, v, self.mission.envelope, self.t,
                                            p.index, self._where(p))
        self.q = events.from_model(arm, self.names, q_plus, self.q)
        self.v = events.from_model(arm, self.names, v_plus, np.zeros_like(self.v))
        self.docked = True
        self.log.events.append(ev)

    def _unlock(self, p: Phase, first: bool) -> None:
        for c in p.groups:
            self.locked[c] = False
        # the passive joints join the model at their locked values with zero rate; the estimator
        # starts from the controller's last belief (PHYSICS.md section 6)
        self.log.events.append(events.Event(self.t, "unlock", p.index,
                                            extra={"groups": list(p.groups)}))

    def _undock(self, p: Phase, first: bool) -> None:
        speed = float(np.abs(self.v).max())
        self.v[:] = 0.0  # docked with every group locked the arm is at rest: v = 0 already
        self.docked = False
        self.log.events.append(events.Event(self.t, "undock", p.index,
                                            extra={"max_joint_rate_before": speed}))

    def _system(self, p: Phase) -> tuple:
        arm = self.current_arm()
        c = DockConstraint(arm, self.oM_dock, self.mission.directions)
        names = arm.passive_names
        law = ControlLaw(psi_d=np.array([p.target.get(n, self.psi[self.desc.labels.index(n)])
                                         for n in names]),
                         kp=np.array([p.kp[n] for n in names]),
                         kd=np.array([p.kd[n] for n in names]),
                         K_omega=estimator_gain(p.estimator_gain, c.r),
                         self_motion_damping=p.self_motion_damping,
                         # the motors saturate at their URDF effort, as in a single-phase run
                         effort=arm.model.effortLimit[arm.active].copy())
        system = ClosedLoop(arm, c, law)
        system.monitor = self._contact_monitor(arm)
        return arm, c, system

    def _simulate_docked(self, p: Phase, duration: float, first: bool, stop=None):
        """Simulate the reconfiguration loop for ``duration``; record samples up to the index
        ``stop(samples) -> k | None`` returns (all of them if None)."""
        arm, c, system = self.reconf
        t0 = self.t
        hat_idx = np.array([self.desc.labels.index(n) for n in arm.passive_names])
        x0 = np.concatenate((events.to_model(arm, self.names, self.q),
                             events.to_model(arm, self.names, self.v), self.psi_hat[hat_idx]))
        traj = simulate(system, x0, duration, self.settings, self._progress(t0))
        nq, nv = system.nq, system.nv
        controls = [system.control(x) for x in traj.x]
        tau_arm = np.array([u[0] for u in controls])
        rates = np.array([u[1] for u in controls])
        end = None if stop is None else stop(traj, rates)
        k = len(traj.t) if end is None else end + 1
        q, v = self._full_samples(arm, traj.x[:k, :nq], traj.x[:k, nq:nq + nv])
        tau = events.from_model(arm, self.names, tau_arm[:k], np.zeros_like(self.v))
        locked = self._locked_flags()
        for i in range(0 if first else 1, k):
            self.psi_hat[hat_idx] = traj.x[i, nq + nv:]
            self.log.add(self.t + traj.t[i], q[i], v[i], tau[i], p.index, True, locked,
                         self.psi_hat.copy())
        self.q, self.v, self.t = q[k - 1].copy(), v[k - 1].copy(), self.t + traj.t[k - 1]
        self.psi_hat[hat_idx] = traj.x[k - 1, nq + nv:]
        # a stop after the sample ``stop`` chose (a lock that settled first) is not reached
        if traj.partial and end is None:
            raise self._stopped(p, traj.message, t0)
        return end, traj, rates

    def _reconfigure(self, p: Phase, first: bool) -> None:
        arm, c, system = self._system(p)
        self.reconf = (arm, c, system)
        self._simulate_docked(p, p.duration, first)

    def _lock(self, p: Phase, first: bool) -> None:
        arm, c, system = self.reconf
        psi_d, need = system.law.psi_d, max(1, int(round(p.dwell / self.mission.dt)))
        hat = arm.model.nq + arm.model.nv
        streak = 0
        worst = (math.inf, math.inf)

        def settled(traj, rates):
            nonlocal streak, worst
            err = np.abs(traj.x[:, hat:] - psi_d).max(axis=1)
            rate = np.abs(rates).max(axis=1)
            worst = (float(err[-1]), float(rate[-1]))
            for i in range(1, len(traj.t)):
                ok = err[i] <= p.psi_tolerance and rate[i] <= p.rate_tolerance
                streak = streak + 1 if ok else 0
                if streak >= need:
                    return i
            return None

        remaining = p.timeout
        while True:
            chunk = min(LOCK_CHUNK, remaining)
            end, _, _ = self._simulate_docked(p, chunk, first, settled)
            first = False
            if end is not None:
                break
            remaining -= chunk
            if remaining <= 1e-9:
                raise MissionStopped(
                    f"phase[{p.index}] ({p.kind}): the reconfiguration did not settle within "
                    f"the {p.timeout:g} s timeout: at its end max |psi_hat - psi_d| = "
                    f"{worst[0]:.3g} (tolerance {p.psi_tolerance:g}), max |psi_hat'| = "
                    f"{worst[1]:.3g} (tolerance {p.rate_tolerance:g}); both must stay within "
                    f"their tolerances for the dwell, {p.dwell:g} s")
        q = events.to_model(arm, self.names, self.q)
        v = events.to_model(arm, self.names, self.v)
        v_plus, ev = events.lock(arm, c, q, v, self.t, p.index)
        ev.extra["psi_locked"] = dict(zip(self.desc.labels, self.psi.tolist()))
        ev.extra["psi_hat_error"] = dict(zip(self.desc.labels,
                                             (self.psi_hat - self.psi).tolist()))
        self.v = events.from_model(arm, self.names, v_plus, np.zeros_like(self.v))
        for group in p.groups:
            self.locked[group] = True
        self.log.events.append(ev)
