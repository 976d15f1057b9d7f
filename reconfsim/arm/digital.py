"""The controller as flown: the law (12) and the estimator (13) run on a computer at a fixed rate,
read encoders and hold their torques between samples.

At every sampling instant t_k = k T (T = 1 / rate):

1. the encoders are read: theta_s = quantize(theta + n), n ~ N(0, sigma^2) per motor, to the
   encoder's quantum (2 pi / counts per revolution for a revolute motor, 1 / counts per metre
   for a prismatic one); the rate theta'_s is the finite difference (theta_s,k - theta_s,k-1) / T
   or that difference through a first-order low-pass filter of bandwidth w_b [rad/s]
   (w_k = w_k-1 + (1 - exp(-w_b T)) (d_k - w_k-1)); without ``[sensors]`` the controller reads
   the true theta and theta' at the instant;
2. the law gives tau_k from (theta_s, theta'_s, psi_hat_k), plus the motors' torque noise
   (N(0, sigma_tau^2) per motor, held with it), clipped at the motors' efforts;
3. the estimator steps by forward Euler: psi_hat_k+1 = psi_hat_k + T psi_hat'(theta_s,
   theta'_s, psi_hat_k) (Eq. 13 discretized);
4. tau_k is held over [t_k, t_k+1) (zero-order hold) or, with a computation delay of one
   period, over [t_k+1, t_k+2) (tau = 0 over the first period: nothing is computed yet).

The plant between instants is integrated by fixed-step RK4 whose steps end on every sampling
instant and every output sample (:func:`reconfsim.chain.stepping.simulate`), so no step straddles
a discontinuity of the held torque. The noise generator is numpy's PCG64 seeded by ``seed``: a
run is reproducible bit for bit. What the run's results report (psi, the torques, the wrench) is
the true plant; the sensed motor angles are recorded beside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

RATE_ESTIMATES = ("difference", "filter")


@dataclass(frozen=True)
class Sensors:
    """The motors' encoders, in theta order (``Arm.active``).

    Attributes:
        quantum: the encoder's resolution per motor (n,) [rad or m]; 0: not quantized.
        noise: white noise sigma per motor (n,) [rad or m] (added before quantization).
        rate: how theta' is estimated: "difference" (of two readings) or "filter" (that
            difference low-passed at ``bandwidth``).
        bandwidth: the filter's w_b [rad/s] (used by "filter").
    """

    quantum: np.ndarray
    noise: np.ndarray
    rate: str = "difference"
    bandwidth: float = math.inf


@dataclass(frozen=True)
class DigitalControl:
    """A sampled controller and estimator.

    Attributes:
        rate: sampling rate [Hz]; period = 1 / rate [s].
        delay: the torque computed at t_k is applied one period later.
        sensors: the encoders; None: the controller reads the true theta, theta'.
        torque_noise: sigma of each motor's torque noise (n,) [N m]; None: none.
        seed: the noise generator's seed.
    """

    rate: float
    delay: bool = False
    sensors: Sensors | None = None
    torque_noise: np.ndarray | None = None
    seed: int = 0

    @property
    def period(self) -> float:
        """T [s]."""
        return 1.0 / self.rate


@dataclass
class Sampler:
    """The controller's memory between instants: the generator, the last reading, the rate
    filter, the torque waiting out its delay and the next estimate.

    Args:
        system: the closed loop (:class:`reconfsim.arm.closed_loop.ClosedLoop`).
        digital: its :class:`DigitalControl`.
    """

    system: object
    digital: DigitalControl
    rng: np.random.Generator = field(init=False)

    def __post_init__(self):
        self.reset()

    def reset(self) -> None:
        """Back to t = 0: a new run draws the same noise."""
        self.rng = np.random.default_rng(self.digital.seed)
        self._previous = self._rate = self._pending = self._next_psi_hat = None
        self.sensed = None

    def read(self, theta: np.ndarray, theta_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(theta_s, theta'_s): what the controller sees of the true motor angles and rates."""
        s, T = self.digital.sensors, self.digital.period
        if s is None:
            return theta, theta_rate
        reading = theta.copy()
        if np.any(s.noise):  # a draw only with noise: the stream is the torque noise's alone
            reading += s.noise * self.rng.standard_normal(theta.shape[0])
        quantized = s.quantum > 0
        reading[quantized] = s.quantum[quantized] * np.round(reading[quantized]
                                                             / s.quantum[quantized])
        previous = reading if self._previous is None else self._previous
        difference = (reading - previous) / T
        if s.rate == "filter":
            a = -math.expm1(-s.bandwidth * T)  # 1 - exp(-w_b T), exact for any w_b T
            self._rate = difference if self._rate is None else self._rate + a * (difference
                                                                                 - self._rate)
            difference = self._rate
        self._previous = reading
        return reading, difference

    def tick(self, x: np.ndarray, t: float) -> np.ndarray:
        """The instant t [s]: read, compute, hold. Returns x with psi_hat advanced to this
        instant's estimate; sets ``system.held_tau``."""
        system, d = self.system, self.digital
        active, nq, nv = system.arm.active, system.nq, system.nv
        x = x.copy()
        if self._next_psi_hat is not None:
            x[nq + nv:] = self._next_psi_hat
        theta_s, rate_s = self.read(x[active], x[nq + active])
        self.sensed = theta_s
        seen = x.copy()
        seen[active], seen[nq + active] = theta_s, rate_s
        tau, psi_hat_rate = system.control(seen, t)
        tau = tau.copy()
        if d.torque_noise is not None:
            tau[active] += d.torque_noise * self.rng.standard_normal(len(active))
            effort = system.gains[-1]
            tau[active] = np.clip(tau[active], -effort, effort)
        self._next_psi_hat = x[nq + nv:] + d.period * psi_hat_rate
        if d.delay:
            held = np.zeros(nv) if self._pending is None else self._pending
            self._pending = tau
        else:
            held = tau
        system.held_tau = held
        return x
