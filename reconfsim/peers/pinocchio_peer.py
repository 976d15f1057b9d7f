"""Pinocchio's own constrained dynamics: ``pin.constraintDynamics`` (a 6-D rigid constraint of
the EE frame to the dock pose, its proximal solver) with Baumgarte stabilization, integrated by
scipy's DOP853 (error-controlled) or a classical RK4 (fixed step), with no projection onto the
manifold: what a user of Pinocchio would write without reconfsim.

Baumgarte: the constraint's acceleration is asked to be -Kd Phi' - Kp Phi with Kp = omega^2,
Kd = 2 omega (critically damped drift), omega = :data:`OMEGA` 1/s: fast against the arm's
motion (~1 rad/s) and slow against the steps (omega h <= 0.1 at 5 ms), so it does not make
the equations stiff for the explicit integrators.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from .problem import Problem

OMEGA = 20.0  # [1/s]


class ProximalDock:
    """x' = [v, q''] of the docked arm, q'' by ``pin.constraintDynamics`` with Baumgarte
    stabilization (:class:`reconfsim.chain.oracles.ProximalWeld`)."""

    def __init__(self, problem: Problem, omega: float = OMEGA):
        from ..chain.oracles import ProximalWeld

        model = pin.buildModelFromXML(problem.urdf)
        model.gravity = pin.Motion.Zero()
        self.weld = ProximalWeld(model, model.getFrameId(problem.ee_link), problem.dock,
                                 baumgarte=(omega**2, 2.0 * omega))
        self.tau = problem.tau
        self.nv = model.nv
        self.zero = np.zeros(self.nv)

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        n = self.nv
        tau = self.zero if self.tau is None else self.tau(t)
        return np.concatenate((x[n:], self.weld.acceleration(x[:n], x[n:], tau)))


def simulate_dop853(problem: Problem, rtol: float):
    """(Q, V) at the sample times and the wall time [s]; atol = rtol / 100 [m, rad, /s]."""
    from scipy.integrate import solve_ivp

    system = ProximalDock(problem)
    x0 = np.concatenate((problem.q0, problem.v0))
    times = problem.sample_times
    start = time.perf_counter()
    sol = solve_ivp(system.rhs, (0.0, times[-1]), x0, method="DOP853", t_eval=times,
                    rtol=rtol, atol=rtol / 100)
    wall = time.perf_counter() - start
    if not sol.success:
        raise RuntimeError(f"DOP853 failed: {sol.message}")
    n = system.nv
    return sol.y[:n].T, sol.y[n:].T, wall


def simulate_rk4(problem: Problem, step: float):
    """(Q, V) at the sample times and the wall time [s]: classical RK4 at a fixed step."""
    from ..core.integrate import rk4_step

    system = ProximalDock(problem)
    times = problem.sample_times
    per_sample = problem.steps_per_sample(step)
    x = np.concatenate((problem.q0, problem.v0))
    X = np.empty((len(times), len(x)))
    X[0] = x
    f, t = (lambda x, t: system.rhs(t, x)), 0.0
    start = time.perf_counter()
    for k in range(1, len(times)):
        for _ in range(per_sample):
            x = rk4_step(f, x, step, t)
            t += step
        X[k] = x
    wall = time.perf_counter() - start
    n = system.nv
    return X[:, :n], X[:, n:], wall
