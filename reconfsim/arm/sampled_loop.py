"""Stability of the digital controller's loop: the closed chain linearized at a state, sampled with
a zero-order hold, closed by the sampled law and estimator, its eigenvalues against the unit
circle.

Coordinates. On the constraint manifold the plant moves along an orthonormal basis N (nv x d) of
null(A(q)) (d = nv - r; the canonical arm's d = 4): q = q0 + N a (projected), q' = q0' + N a'. Its
linearization under a held torque tau (n,) of the motors is

    s' = A_p s + B_p tau,  s = [a; a'],  A_p = [[0, I], [d a''/d a, d a''/d a']],
    B_p = [[0], [d a''/d tau]],  a'' = N^T q''(q, q', tau)   (Eq. 9, with the plant's friction),

by central differences. Sampled with a zero-order hold of period T: s_k+1 = Phi s_k + Gamma
tau_k with [Phi Gamma; 0 I] = expm([A_p B_p; 0 0] T) (scipy). The controller reads theta_k =
theta0 + N_theta a_k and theta'_k (exact: N_theta a'_k; a finite difference (theta_k -
theta_k-1) / T, or that difference low-passed), computes tau_k = L_tau [theta; theta'; psi_hat]
and psi_hat_k+1 = psi_hat_k + T L_psi [theta; theta'; psi_hat] (the law and the estimator
linearized at the same state, central differences), and applies tau_k at once or one period
later. The loop is the linear map w_k+1 = F w_k of w = [s, psi_hat, the last reading, the rate
filter, the pending torque] (those the controller has); its perturbations grow at the rate
ln rho(F) / T [1/s], rho the spectral radius. As T -> 0 that rate tends to the continuous loop's
largest Re(lambda).

Away from an equilibrium the same linearization gives the growth of small perturbations of the
run: the canonical unfold's fast pole (-88 1/s at the start, -214 1/s unfolded, PHYSICS.md
section 2) makes the unfolded configuration the one that needs the highest rate. There, as the
arm accelerates, the continuous linearization itself can have a slowly growing mode (+0.02 1/s
at t = 0.5 s of the unfold: a transient of the nonlinear motion, not an instability of the
loop); so the sampling is what destabilizes the loop when the sampled growth exceeds the
continuous one, or 0 if that is below, by more than :data:`GROWTH_MARGIN`: rho > 1 to within
that margin when the continuous loop decays.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm, null_space

from ..chain.stability import StepSizeError
from ..core.errors import ReconfsimError

# Central-difference steps [m, rad, m/s, rad/s, N m]: the loop's terms are smooth at these scales
# (a regularized Coulomb friction is not below its velocity scale, whose stiffness is the plant's
# own; it is resolved at 1e-7 of v_s).
FD_STEP = 1e-6
# [1/s]: the sampled growth ln rho / T above the continuous loop's (or 0) by more than this is an
# instability of the sampling: an e-fold in 100 s, slower than any run, yet above the round-off
# of ln rho / T (1e-12 / T) and the O(lambda^2 T) < 1e-4 1/s by which sampling moves the
# loop's slow poles (-0.1 1/s). It moves the stable rates it finds by < 0.01 %.
GROWTH_MARGIN = 0.01
# How often [s of simulated time] the monitor re-checks along a run.
CHECK_PERIOD = 0.5


class ControlRateError(StepSizeError):
    """The digital controller's sampled loop is unstable at its rate (a step-size limit of the
    controller's own: a run stops on it as on RK4's).

    Attributes:
        details: {"t_s", "rate_hz", "spectral_radius", "stable_above_hz"} for the summary.
    """

    key = "control_rate"


class SampledLoop:
    """The continuous linearization of a digital loop at one state, and its sampled map for any
    period.

    Args:
        system: a :class:`reconfsim.arm.closed_loop.ClosedLoop` with a law (digital or not:
            its plant and its law are what is linearized; the rate estimate and the delay that
            :meth:`map` takes by default are those of ``system.digital``, when there is one, else
            the exact rate without delay).
        x: the state [q, q', psi_hat] (on the manifold).
        t: the time [s] (a setpoint path's law depends on it).
    """

    def __init__(self, system, x: np.ndarray, t: float = 0.0):
        self.system = system
        nq, nv = system.nq, system.nv
        active, k = system.arm.active, system.k
        n = len(active)
        q0, v0 = x[:nq], x[nq:nq + nv]
        N = null_space(system.velocity_jacobian(q0))
        d = N.shape[1]
        self.d, self.n, self.k = d, n, k
        tau0 = system.control(x, t)[0].copy() if system.law is not None else np.zeros(nv)

        def accel(a, ad, tau_active):
            q, v = q0 + N @ a, v0 + N @ ad
            q, v, _ = system.constraint.project(q, v)
            tau = tau0.copy()
            tau[active] = tau_active
            return N.T @ system.plant_acceleration(q, v, tau)

        zero_d, base_tau = np.zeros(d), tau0[active]
        # a regularized Coulomb friction's slope lives on its velocity scale v_s: resolve it
        friction = system.friction
        dv = FD_STEP if friction is None else min(FD_STEP, 1e-2 * friction.velocity_scale)
        A_p = np.zeros((2 * d, 2 * d))
        A_p[:d, d:] = np.eye(d)
        B_p = np.zeros((2 * d, n))
        for j in range(d):
            e = np.zeros(d)
            e[j] = FD_STEP
            A_p[d:, j] = (accel(e, zero_d, base_tau) - accel(-e, zero_d, base_tau)) / (2 * FD_STEP)
            ev = e * (dv / FD_STEP)
            A_p[d:, d + j] = ((accel(zero_d, ev, base_tau) - accel(zero_d, -ev, base_tau))
                              / (2 * dv))
        for j in range(n):
            e = np.zeros(n)
            e[j] = FD_STEP
            B_p[d:, j] = ((accel(zero_d, zero_d, base_tau + e)
                           - accel(zero_d, zero_d, base_tau - e)) / (2 * FD_STEP))
        self.A_p, self.B_p = A_p, B_p
        self.N_theta = N[active]

        # the law and the estimator against what the controller reads: theta, theta', psi_hat
        inputs = np.concatenate((active, nq + active, nq + nv + np.arange(k)))
        L = np.zeros((n + k, len(inputs)))
        for j, index in enumerate(inputs):
            up, down = x.copy(), x.copy()
            up[index] += FD_STEP
            down[index] -= FD_STEP
            (tu, eu), (td, ed) = system.control(up, t), system.control(down, t)
            L[:n, j] = (tu[active] - td[active]) / (2 * FD_STEP)
            L[n:, j] = (eu - ed) / (2 * FD_STEP)
        self.L = L
        self._continuous = None
        self.how = how_of(system.digital) if system.digital is not None else {}

    def map(self, period: float, **how) -> np.ndarray:
        """F of w_k+1 = F w_k at sampling period T [s].

        Args:
            how: rate: "exact" (theta' read at the instant), "difference" or "filter" (of the
                readings, :mod:`reconfsim.arm.digital`); bandwidth [rad/s] of "filter";
                delay: the torque is applied one period after it is computed. Each one not
                given is the system's controller's (``self.how``), else exact and no delay.
        """
        how = {"rate": "exact", "bandwidth": math.inf, "delay": False, **self.how, **how}
        rate, bandwidth, delay = how["rate"], how["bandwidth"], how["delay"]
        d, n, k, T = self.d, self.n, self.k, period
        big = np.zeros((2 * d + n, 2 * d + n))
        big[:2 * d, :2 * d], big[:2 * d, 2 * d:] = self.A_p * T, self.B_p * T
        E = expm(big)
        Phi, Gamma = E[:2 * d, :2 * d], E[:2 * d, 2 * d:]
        # the state w: s (2d), psi_hat (k), then the memories the controller has
        sizes = {"s": 2 * d, "psi": k}
        if rate in ("difference", "filter"):
            sizes["last"] = n
        if rate == "filter":
            sizes["rate"] = n
        if delay:
            sizes["pending"] = n
        offsets, at = {}, 0
        for name, size in sizes.items():
            offsets[name] = slice(at, at + size)
            at += size
        F = np.zeros((at, at))
        a = -math.expm1(-bandwidth * T) if rate == "filter" else 1.0
        for j in range(at):
            w = np.zeros(at)
            w[j] = 1.0
            s, psi = w[offsets["s"]], w[offsets["psi"]]
            theta = self.N_theta @ s[:d]
            if rate == "exact":
                theta_rate = self.N_theta @ s[d:]
            else:
                theta_rate = (theta - w[offsets["last"]]) / T
                if rate == "filter":
                    theta_rate = w[offsets["rate"]] + a * (theta_rate - w[offsets["rate"]])
            out = self.L @ np.concatenate((theta, theta_rate, psi))
            tau, psi_rate = out[:n], out[n:]
            applied = w[offsets["pending"]] if delay else tau
            nxt = np.zeros(at)
            nxt[offsets["s"]] = Phi @ s + Gamma @ applied
            nxt[offsets["psi"]] = psi + T * psi_rate
            if "last" in offsets:
                nxt[offsets["last"]] = theta
            if "rate" in offsets:
                nxt[offsets["rate"]] = theta_rate
            if delay:
                nxt[offsets["pending"]] = tau
            F[:, j] = nxt
        return F

    def spectral_radius(self, period: float, **how) -> float:
        """rho(F) at period T [s] (``how``: as :meth:`map`)."""
        return float(np.abs(np.linalg.eigvals(self.map(period, **how))).max())

    def growth(self, period: float, **how) -> float:
        """ln rho(F) / T [1/s]: how fast the sampled loop's perturbations grow (< 0: decay)."""
        return math.log(self.spectral_radius(period, **how)) / period

    def continuous_growth(self) -> float:
        """max Re(lambda) [1/s] of the continuous loop."""
        if self._continuous is None:
            self._continuous = float(self.continuous_poles().real.max())
        return self._continuous

    def unstable(self, period: float, **how) -> bool:
        """True when sampling at period T [s] makes the loop unstable: its growth exceeds the
        continuous loop's (or 0) by more than :data:`GROWTH_MARGIN`."""
        return self.growth(period, **how) > max(self.continuous_growth(), 0.0) + GROWTH_MARGIN

    def continuous_poles(self) -> np.ndarray:
        """The continuous loop's poles [1/s] (tau and psi_hat' as the continuous law gives them,
        theta' exact): what the sampled loop tends to as T -> 0."""
        d, n = self.d, self.n
        theta = np.hstack((self.N_theta, np.zeros((n, d))))
        rate = np.hstack((np.zeros((n, d)), self.N_theta))
        L_s = self.L[:, :n] @ theta + self.L[:, n:2 * n] @ rate
        L_psi = self.L[:, 2 * n:]
        top = np.hstack((self.A_p + self.B_p @ L_s[:n], self.B_p @ L_psi[:n]))
        bottom = np.hstack((L_s[n:], L_psi[n:]))
        return np.linalg.eigvals(np.vstack((top, bottom)))

    def stable_above(self, highest: float = 1e5, lowest: float = 1e-2, **how) -> float:
        """The lowest rate [Hz] above which the sampled loop is stable (the largest unstable
        rate below ``highest``, to 1e-4 relative): 0 if it is stable down to ``lowest``, inf if
        unstable at ``highest``."""
        def unstable(rate):
            return self.unstable(1.0 / rate, **how)

        if unstable(highest):
            return math.inf
        hi = highest
        lo = hi / 1.25
        while not unstable(lo):
            hi, lo = lo, lo / 1.25
            if lo < lowest:
                return 0.0
        for _ in range(60):  # bisection: stable at hi, unstable at lo
            mid = math.sqrt(lo * hi)
            if unstable(mid):
                lo = mid
            else:
                hi = mid
            if hi / lo - 1.0 < 1e-4:
                break
        return hi


def how_of(digital) -> dict:
    """:meth:`SampledLoop.map`'s keywords for a :class:`reconfsim.arm.digital.DigitalControl`."""
    s = digital.sensors
    return {"rate": "exact" if s is None else s.rate,
            "bandwidth": math.inf if s is None else s.bandwidth, "delay": digital.delay}


class SampledLoopMonitor:
    """Checks along a run that the digital controller's sampled loop stays stable at its rate:
    at t = 0 and every :data:`CHECK_PERIOD` s (each check: ~60 evaluations of the plant and the
    law, a 14 x 14 expm and the eigenvalues of F, up to 30 x 30: ~3 ms)."""

    def __init__(self, system):
        self.system, self.digital = system, system.digital
        self.next_t, self.checks = 0.0, 0

    def loop(self, x: np.ndarray, t: float) -> SampledLoop:
        evaluations = self.system.evaluations
        loop = SampledLoop(self.system, x, t)
        self.system.evaluations = evaluations  # a check is not the run's work
        return loop

    def error(self, loop: SampledLoop, t: float, diverged: bool = False) -> ControlRateError:
        how, rate = how_of(self.digital), self.digital.rate
        rho = loop.spectral_radius(self.digital.period, **how)
        above = loop.stable_above(**how)
        what = "the state diverged" if diverged else "the sampled loop is unstable"
        return ControlRateError(
            f"control rate: {what} at t = {t:g} s: at control.rate = {rate:g} Hz the sampled "
            f"loop's spectral radius is {rho:.6g} (perturbations grow at "
            f"{math.log(rho) * rate:.3g} 1/s); here it needs control.rate > {above:.4g} Hz",
            {"t_s": t, "rate_hz": rate, "spectral_radius": rho, "stable_above_hz": above})

    def check(self, x: np.ndarray, t: float) -> None:
        """Raise ControlRateError if the loop is unstable at x; schedule the next check."""
        loop = self.loop(x, t)
        self.checks += 1
        self.next_t = t + CHECK_PERIOD
        if loop.unstable(self.digital.period, **how_of(self.digital)):
            raise self.error(loop, t)

    def explain(self, x: np.ndarray, t: float) -> ControlRateError | None:
        """After a failure at time t: the control-rate error if the loop is unstable at the last
        good state x, else None."""
        try:
            loop = self.loop(x, t)
            unstable = loop.unstable(self.digital.period, **how_of(self.digital))
        except (ReconfsimError, np.linalg.LinAlgError, ValueError):
            return None
        return self.error(loop, t, diverged=True) if unstable else None


def check_initial_rate(source: str, system, x0: np.ndarray) -> None:
    """Raise a one-line ReconfsimError on ``control.rate`` if the digital controller's sampled
    loop is unstable already at x0 (bad input, as an RK4 step unstable from the start is)."""
    monitor = SampledLoopMonitor(system)
    loop = monitor.loop(x0, 0.0)
    how = how_of(system.digital)
    if loop.unstable(system.digital.period, **how):
        rho = loop.spectral_radius(system.digital.period, **how)
        raise ReconfsimError.at(source, "control.rate", f"{system.digital.rate:g} Hz makes the "
                                f"sampled loop unstable at the start (spectral radius "
                                f"{rho:.6g}); allowed: control.rate > "
                                f"{loop.stable_above(**how):.4g} Hz")
