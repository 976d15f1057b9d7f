"""The parallelogram N-four-bar through its singular positions, against its exact 1-DOF solution
(README's table; ``tests/test_singular_passage.py`` asserts on it, ``python -m reconfsim docs``
renders it).

N four-bar windows (``models/n_four_bar.urdf.xacro``): N + 1 cranks pinned to the ground 1 m
apart, N couplers joining their tips; 2N + 1 uniform thin rods of L = 1 m and m = 1 kg; gravity
-y. At every horizontal passage (crank angle 0 or pi) each window's closure loses one row of
rank: the mechanism has N + 1 instantaneous DOF, and the anti-parallelogram (and, at 0, the
folded) branch crosses the parallelogram one. With no impulse the motion stays on the
parallelogram branch: every crank at the same angle theta, every coupler translating. There the
mechanism has one DOF. Cranks turn about their pivots (kinetic energy 1/2 m L^2 / 3 theta'^2
each, centre of mass at height L/2 sin theta); couplers translate with the crank tips
(1/2 m L^2 theta'^2 each, centre at height L sin theta). So

    J theta'' = -g m L ((N + 1)/2 + N) cos theta,   J = (N + 1) m L^2 / 3 + N m L^2,

integrated tightly (DOP853, rtol 1e-12) as the reference (:func:`exact_crank`; the test checks
J and the gravity term against Pinocchio's CRBA and RNEA of the open chain).

Joint ordering: Pinocchio's, theta0 first (crank 0), as the xacro declares the joints.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

G, L, MASS = 9.81, 1.0, 1.0  # [m/s^2], [m], [kg]: the xacro's rods
THETA0, OMEGA0 = math.pi / 2, -1.0  # A02's start: cranks vertical, B0's x velocity 1 m/s
XACRO = Path(str(resources.files("reconfsim.models") / "n_four_bar.urdf.xacro"))
NEAR_S = 0.05  # "near a passage": within 0.05 s (~0.25 rad at the passage speed, ~6 steps)


def four_bar(n: int):
    """(system, crank indices, coupler indices) of the N-four-bar with N = n: a
    :class:`~reconfsim.chain.mechanism.MechanismSystem` whose closures are the windows' tip
    points (2-D, x and y)."""
    import pinocchio as pin

    from ..arm.model import expand_urdf
    from ..chain.closures import Closure
    from ..chain.mechanism import Mechanism, MechanismSystem

    model = pin.buildModelFromXML(expand_urdf({"N": n}, XACRO))
    model.gravity = pin.Motion(np.array([0.0, -G, 0.0]), np.zeros(3))
    closures = tuple(Closure(f"coupler{i}_end", f"B{i + 1}", "point", ("x", "y"),
                             name=f"window{i}") for i in range(n))
    system = MechanismSystem(Mechanism(model, closures))

    def index(name):
        return model.joints[model.getJointId(name)].idx_q

    return (system, np.array([index(f"theta{i}") for i in range(n + 1)]),
            np.array([index(f"phi{i}") for i in range(n)]))


def on_branch(system, cranks, couplers, theta: float, omega: float):
    """(q, v) on the parallelogram branch: cranks at theta [rad], couplers horizontal."""
    q, v = np.zeros(system.nv), np.zeros(system.nv)
    q[cranks], q[couplers] = theta, -theta
    v[cranks], v[couplers] = omega, -omega
    return q, v


def exact_crank(n: int, t_end: float):
    """theta(t) on the parallelogram branch from A02's start (module docstring): the dense
    output of DOP853 at rtol = atol = 1e-12 on [0, t_end] [s]."""
    from scipy.integrate import solve_ivp

    J = (n + 1) * MASS * L**2 / 3 + n * MASS * L**2
    c = G * MASS * L * ((n + 1) / 2 + n)
    sol = solve_ivp(lambda _, y: [y[1], -c * math.cos(y[0]) / J], (0.0, t_end),
                    [THETA0, OMEGA0], method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    return sol.sol


@dataclass
class PassageRun:
    """One run of the N-four-bar from A02's start, against :func:`exact_crank`.

    Attributes:
        trajectory: the run's samples (``simulate``'s Trajectory).
        cranks, couplers: their indices in q.
        crank_error_rad: max over samples of |theta0 - theta_exact|.
        spread_rad: max |theta_i - theta0| over cranks and samples (0 on the branch).
        tilt_rad: max |phi_i + theta_i| over couplers and samples (couplers horizontal: 0).
        turns: crank turns over the run.
        passages: times of the horizontal passages [s] (crank angle a multiple of pi).
        rate_near, rate_away: right-hand-side evaluations per simulated second within
            :data:`NEAR_S` of a passage and away from them (from the crank angle of each
            evaluation mapped to the exact solution's time: theta decreases monotonically).
        wall_s: wall time of ``simulate`` [s].
    """

    trajectory: object
    cranks: np.ndarray
    couplers: np.ndarray
    crank_error_rad: float
    spread_rad: float
    tilt_rad: float
    turns: float
    passages: np.ndarray
    rate_near: float
    rate_away: float
    wall_s: float


def ten_turns(n: int) -> PassageRun:
    """The run README's table shows and tests/test_singular_passage.py asserts on: 20 s from
    A02's start (>= 10 turns, 20 passages), Dormand-Prince at rtol 1e-11, atol 1e-13."""
    from ..chain.stepping import IntegratorSettings

    settings = IntegratorSettings(method="adaptive", dt=0.01, rtol=1e-11, atol=1e-13)
    return run_through_passages(n, 20.0, settings, budget=60000)


def run_through_passages(n: int, duration: float, settings, budget: int) -> PassageRun:
    """Simulate the N-four-bar for ``duration`` [s] from A02's start with ``settings``
    (:class:`~reconfsim.chain.stepping.IntegratorSettings`), recording the crank angle of every
    right-hand-side evaluation; stopped (as partial) after ``budget`` evaluations, so a stall
    ends instead of hanging."""
    from ..chain.mechanism import initial_state
    from ..chain.stepping import simulate
    from ..core.errors import SingularConfigurationError

    system, cranks, couplers = four_bar(n)
    x0 = initial_state(system, *on_branch(system, cranks, couplers, THETA0, OMEGA0))
    rhs, angles = system.rhs, []

    def counted(x):
        if system.evaluations >= budget:
            raise SingularConfigurationError(f"evaluation budget {budget} spent")
        angles.append(x[cranks[0]])
        return rhs(x)

    system.rhs = counted
    start = time.perf_counter()
    traj = simulate(system, x0, duration, settings)
    wall = time.perf_counter() - start
    q = traj.x[:, :system.nv]
    exact = exact_crank(n, float(traj.t[-1]))
    theta = exact(traj.t)[0]
    fine = np.linspace(0.0, traj.t[-1], 200001)
    th = exact(fine)[0]
    if not np.all(np.diff(th) < 0):
        raise ValueError("the exact crank angle is not monotonic: the passages are not defined")
    when = np.interp(-np.array(angles), -th, fine)
    k = np.arange(math.ceil(th[-1] / math.pi), math.floor(th[0] / math.pi) + 1)
    passages = np.interp(-k * math.pi, -th, fine)
    near = np.zeros(len(when), dtype=bool)
    for t_k in passages:
        near |= np.abs(when - t_k) < NEAR_S
    t_near = 2 * NEAR_S * len(passages)
    return PassageRun(
        trajectory=traj, cranks=cranks, couplers=couplers,
        crank_error_rad=float(np.abs(q[:, cranks[0]] - theta).max()),
        spread_rad=float(np.abs(q[:, cranks] - q[:, cranks[:1]]).max()),
        tilt_rad=float(np.abs(q[:, couplers] + q[:, cranks[:-1]]).max()),
        turns=float((theta[0] - theta[-1]) / (2 * math.pi)), passages=passages,
        rate_near=float(near.sum() / t_near),
        rate_away=float((~near).sum() / (traj.t[-1] - t_near)), wall_s=wall)
