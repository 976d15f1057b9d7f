"""reconfsim itself on the peers' problems: the projection dynamics (9) with drift compensation
(15)-(19) after every step, under its RK4 (fixed step) or Radau IIA (error-controlled), through
:func:`reconfsim.chain.stepping.simulate`.

The free case is the ``energy`` scenario's closed loop without a law (tau = 0); the driven case
is :class:`OpenLoop`, the same loop with tau(t) given (no controller, no estimator).
"""

from __future__ import annotations

import numpy as np

from .problem import SAMPLE_S, Problem


def _open_loop(problem: Problem):
    from ..arm.closed_loop import ClosedLoop

    class OpenLoop(ClosedLoop):
        """x = [q, v]; x' = [v, q''(q, v, tau(t))] of Eq. (9): the docked arm under a given
        torque function (Pinocchio's joint order)."""

        def __init__(self, arm, constraint):
            super().__init__(arm, constraint)
            self.timed = True  # the rhs reads t (ClosedLoop sets it for a setpoint path only)

        def rhs(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:
            self.evaluations += 1
            n = self.nv
            qdd = self.dynamics.acceleration(x[:n], x[n:2 * n], problem.tau(t))
            return np.concatenate((x[n:2 * n], qdd))

    return OpenLoop


def experiment(problem: Problem):
    """(system, x0) for the problem: the built-in scenario's arm and dock."""
    from ..docked.experiment import prepare
    from ..scenarios.load import load

    exp = prepare(load("energy" if problem.name == "free" else "unfold"))
    if problem.tau is None:
        system = exp.system
    else:
        system = _open_loop(problem)(exp.arm, exp.constraint)
    n = system.nq
    x0 = np.concatenate((problem.q0, problem.v0))
    if not (np.array_equal(exp.x0[:n], problem.q0) and np.array_equal(exp.x0[n:2 * n],
                                                                       problem.v0)):
        raise ValueError("the scenario's start is not the problem's")
    return system, x0


def simulate(problem: Problem, method: str, value: float):
    """(Q, V) at the sample times and the integration's wall time [s]: ``method`` "rk4" with
    step ``value`` [s] (samples every step, kept every :data:`SAMPLE_S`), or "radau" /
    "adaptive" with rtol ``value`` (atol = rtol / 100) sampled every :data:`SAMPLE_S`."""
    from ..chain.stepping import IntegratorSettings, simulate as integrate

    system, x0 = experiment(problem)
    if method == "rk4":
        settings = IntegratorSettings(method="rk4", dt=value)
    else:
        settings = IntegratorSettings(method=method, dt=SAMPLE_S, rtol=value, atol=value / 100)
    system.warm_up(x0)
    traj = integrate(system, x0, problem.duration, settings)
    if traj.partial:
        raise RuntimeError(f"reconfsim {method} {value:g}: {traj.message}")
    keep = round(SAMPLE_S / settings.dt)
    X = traj.x[::keep]
    n = system.nq
    return X[:, :n], X[:, n:2 * n], traj.wall_s
