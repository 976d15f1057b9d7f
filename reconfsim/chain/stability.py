"""Step-size safety of fixed-step RK4: the closed loop's eigenvalues, from a finite-difference
Jacobian of the right-hand side, against RK4's region of absolute stability |R(h lambda)| <= 1,
R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24.

The reconfiguration loop is stiff and its fast pole moves as the arm unfolds (about -88 1/s at
the canonical start, -214 1/s unfolded, PHYSICS.md section 2), so a step that is stable at t = 0
may not be later: :class:`StepSizeMonitor` re-checks along the run.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..core.errors import ReconfsimError

# Forward-difference step relative to max(1, |x_j|): truncation and round-off both ~1e-8 relative,
# far finer than the pole's change along a run.
FD_STEP = 1e-7
# How often [s] the monitor re-checks: often when dt is within a factor 2 of the bound, rarely
# when far inside (the poles change over seconds; a check costs nx + 1 evaluations).
CHECK_PERIOD_NEAR = 0.1
CHECK_PERIOD_FAR = 1.0


class StepSizeError(ReconfsimError):
    """Fixed-step RK4 is outside its stability region for the closed loop's fastest pole.

    Attributes:
        details: {"t_s", "dt_s", "stable_bound_s", "pole_re_1_s", "pole_im_1_s"} for the summary.
    """

    key = "step_size"  # where the trajectory's extra and the summary keep the details

    def __init__(self, message: str, details: dict | None = None):
        super().__init__(message)
        self.details = details or {}


def rk4_amplification(z: complex) -> float:
    """|R(z)| of classical RK4 for the test equation y' = lambda y, z = h lambda."""
    return abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))))


def rhs_eigenvalues(rhs: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                    basis: np.ndarray | None = None) -> np.ndarray:
    """Eigenvalues [1/s] of d rhs / dx at x, from a forward-difference Jacobian.

    Args:
        basis: an orthonormal basis B (nx x d) of the directions the solution can move in
            (the tangent space of the constraint manifold, for a closed chain); the eigenvalues
            are then those of B^T J B (d + 1 calls). Directions off the manifold are not modes of
            the projected dynamics: the drift compensation removes them after every step, and
            with a redundant closure their FD "poles" (~-6000 1/s) are artefacts of the rank cut.
            None: all of x (nx + 1 calls).
    """
    f0 = rhs(x)
    B = np.eye(len(x)) if basis is None else basis
    JB = np.empty((len(f0), B.shape[1]))
    for j in range(B.shape[1]):
        h = FD_STEP * max(1.0, float(np.abs(x[B[:, j] != 0]).max(initial=0.0)))
        JB[:, j] = (rhs(x + h * B[:, j]) - f0) / h
    return np.linalg.eigvals(JB if basis is None else B.T @ JB)


def tangent_basis(system, x: np.ndarray) -> np.ndarray | None:
    """Orthonormal basis of the state's tangent directions for a system with a closure:
    (dq, dv) in null(A(q)) x null(A(q)), every other state (estimate, clock) free; None for a
    system without ``velocity_jacobian``."""
    jacobian = getattr(system, "velocity_jacobian", None)
    if jacobian is None:
        return None
    from scipy.linalg import null_space

    nq, nv = system.nq, system.nv
    N = null_space(jacobian(x[:nq]))
    rest = len(x) - nq - nv
    B = np.zeros((len(x), 2 * N.shape[1] + rest))
    B[:nq, :N.shape[1]] = N
    B[nq:nq + nv, N.shape[1]:2 * N.shape[1]] = N
    B[nq + nv:, 2 * N.shape[1]:] = np.eye(rest)
    return B


def stable_step(lam: complex) -> float:
    """The largest h [s] with |R(s lambda)| <= 1 for all s in (0, h]; inf for Re lambda >= 0 (a
    mode that does not decay is no step-size matter)."""
    if lam.real >= 0.0:
        return math.inf
    # |R| < 1 just off 0 for Re lambda < 0, and > 1 beyond |z| = 3 (the region lies in |z| < 3)
    lo, hi = 0.0, 3.0 / abs(lam)
    while rk4_amplification(hi * lam) <= 1.0:
        hi *= 2.0
    for _ in range(60):  # bisection to double precision
        mid = 0.5 * (lo + hi)
        if rk4_amplification(mid * lam) <= 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def step_bound(eigenvalues: np.ndarray) -> tuple[float, complex]:
    """(h_max [s], the eigenvalue that sets it): RK4 is stable for dt <= h_max."""
    best, limiting = math.inf, 0j
    for lam in eigenvalues:
        h = stable_step(complex(lam))
        if h < best:
            best, limiting = h, complex(lam)
    return best, limiting


def check_initial_step(source: str, system, x0: np.ndarray, dt: float) -> None:
    """Raise a one-line ReconfsimError on ``sim.dt`` if RK4 at dt is unstable already at x0.

    Args:
        system: the closed loop (its ``rhs`` is evaluated nx + 1 times; its count is restored).
    """
    evaluations = system.evaluations
    h_max, pole = step_bound(rhs_eigenvalues(system.rhs, x0, tangent_basis(system, x0)))
    system.evaluations = evaluations
    if dt > h_max:
        raise ReconfsimError.at(source, "sim.dt", f"{dt:g} s is outside RK4's stability region "
                                f"at the start (fastest closed-loop pole {_pole(pole)}); "
                                f"allowed: dt <= {h_max:.4g} s, or sim.integrator = \"radau\"")


def _pole(lam: complex) -> str:
    if abs(lam.imag) <= 1e-6 * abs(lam):
        return f"{lam.real:.1f} 1/s"
    return f"{lam.real:.1f} +- {abs(lam.imag):.1f}i 1/s"


class StepSizeMonitor:
    """Checks along a fixed-step RK4 run that dt stays inside the stability region.

    Args:
        rhs: the right-hand side x' = f(x) (counts as evaluations like any other call).
        dt: the RK4 step [s].
        system: the system, for its tangent space (:func:`tangent_basis`); None: all of x.
        name: what the step is called in the error message; advice: what it says to do.
        choose: when the stepper picks its step from the poles (a digital controller's plant
            steps): dt = choose(the bound [s], its pole [1/s], t [s]) at every check (it may
            raise); None: dt is fixed.
    """

    def __init__(self, rhs: Callable[[np.ndarray], np.ndarray], dt: float, system=None,
                 name: str = "sim.dt",
                 advice: str = "use sim.dt <= that bound or sim.integrator = \"radau\"",
                 choose: Callable[[float, complex, float], float] | None = None):
        self.rhs, self.dt, self.system, self.name = rhs, dt, system, name
        self.advice = advice
        self.choose = choose
        self.next_t = 0.0
        self.checks = 0
        self.h_max, self.pole = math.inf, 0j

    def bound(self, x: np.ndarray, t: float = 0.0) -> tuple[float, complex]:
        """(h_max [s], limiting pole [1/s]) at state x and time t [s] (a setpoint path makes
        the right-hand side depend on t: which motors saturate, for one)."""
        timed = getattr(self.system, "timed", False)
        rhs = (lambda y: self.system.rhs(y, t)) if timed else self.rhs
        return step_bound(rhs_eigenvalues(rhs, x, tangent_basis(self.system, x)))

    def error(self, t: float, h_max: float, pole: complex,
              diverged: bool = False) -> StepSizeError:
        """The StepSizeError naming dt, the stable bound and the pole."""
        what = "the state diverged" if diverged else "RK4 is unstable here"
        return StepSizeError(
            f"step size: {what} at t = {t:g} s: {self.name} = {self.dt:g} s exceeds RK4's stable "
            f"bound {h_max:.4g} s for the closed loop's fastest pole {_pole(pole)} "
            f"(|R(dt lambda)| = {rk4_amplification(self.dt * pole):.6g} > 1); {self.advice}",
            {"t_s": t, "dt_s": self.dt, "stable_bound_s": h_max, "pole_re_1_s": pole.real,
             "pole_im_1_s": pole.imag})

    def check(self, x: np.ndarray, t: float) -> None:
        """Raise StepSizeError if dt is outside RK4's region at x; schedule the next check.
        With ``choose``, dt is first set from the bound found here."""
        self.h_max, self.pole = self.bound(x, t)
        if self.choose is not None:
            self.dt = self.choose(self.h_max, self.pole, t)
        self.checks += 1
        if self.dt > self.h_max:
            raise self.error(t, self.h_max, self.pole)
        near = self.dt > 0.5 * self.h_max
        self.next_t = t + (CHECK_PERIOD_NEAR if near else CHECK_PERIOD_FAR)

    def explain(self, x: np.ndarray, t: float) -> StepSizeError | None:
        """After a failure at time t: a step-size error if dt is outside RK4's region at the
        last good state x or at the last check (the run diverged for that reason), else None."""
        try:
            h_max, pole = self.bound(x, t)
        except (ReconfsimError, np.linalg.LinAlgError, ValueError):
            h_max, pole = math.inf, 0j
        if self.dt > h_max:
            return self.error(t, h_max, pole, diverged=True)
        if self.dt > self.h_max:
            return self.error(t, self.h_max, self.pole, diverged=True)
        return None
