"""What sits between the true motion and what a controller sees, and between volts and thrust.

Optional realism, all off by default (an ideal twin measures the true state):

* encoder quantization: the original AERO's encoders have 2048 counts/rev on pitch and 4096 on yaw
  (Quanser AERO user manual); angles are rounded to whole counts;
* rates from differentiated encoder angles, through a first-order low-pass (Quanser's own AERO
  controllers differentiate the encoder angle through a filter; 50 Hz here, user-settable);
* white sensor noise on the angles with a seed;
* a first-order rotor lag from commanded to effective voltage (time constant ``rotor_tau_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Counts per revolution of the original AERO's (pitch, yaw) encoders (Quanser AERO user manual).
AERO_ENCODER_COUNTS = (2048, 4096)


@dataclass(frozen=True)
class Realism:
    """Which imperfections a plant adds. All off by default.

    Attributes
    ----------
    encoder_counts : tuple of int or None
        Counts per revolution (pitch, yaw); ``None`` for exact angles.
    rate_from_encoder : bool
        Measured rates are filtered differences of the measured angles instead of the true rates.
    rate_filter_hz : float
        Cut-off of the first-order low-pass on the differentiated angles, Hz.
    noise_std_rad : float
        Standard deviation of white noise added to each measured angle, rad.
    seed : int
        Seed of the noise generator (runs are repeatable for a seed).
    rotor_tau_s : float
        First-order lag from commanded to effective rotor voltage, s; 0 for none.
    """

    encoder_counts: tuple[int, int] | None = None
    rate_from_encoder: bool = False
    rate_filter_hz: float = 50.0
    noise_std_rad: float = 0.0
    seed: int = 0
    rotor_tau_s: float = 0.0

    @classmethod
    def realistic(cls, seed: int = 0, rotor_tau_s: float = 0.0) -> "Realism":
        """The sensors of a real AERO: encoder counts and differentiated, filtered rates."""
        return cls(encoder_counts=AERO_ENCODER_COUNTS, rate_from_encoder=True, seed=seed, rotor_tau_s=rotor_tau_s)

    @property
    def ideal(self) -> bool:
        """True when the measurement is the true state and the rotors have no lag."""
        return (self.encoder_counts is None and not self.rate_from_encoder
                and self.noise_std_rad == 0.0 and self.rotor_tau_s == 0.0)


class SensorModel:
    """Turns true angles and rates into measured ones, one control period at a time.

    Works on one rollout (arrays of shape ``(2,)``) or a batch (``(n, 2)``) alike: a batch shares
    one noise stream, so every rollout sees the noise its single run would see.

    Parameters
    ----------
    realism : Realism
    dt : float
        Sampling period, s (the control period).
    """

    def __init__(self, realism: Realism, dt: float):
        self.realism = realism
        self.dt = dt
        self._rng = np.random.default_rng(realism.seed)
        #: Encoder resolution (pitch, yaw), rad per count; None for exact angles.
        self.resolution = None
        if realism.encoder_counts is not None:
            self.resolution = 2.0 * math.pi / np.asarray(realism.encoder_counts, dtype=float)
        #: Coefficient of the rate filter, ``1 - exp(-2 pi f_c dt)``.
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * realism.rate_filter_hz * dt)
        self._prev_angles = None
        self._rate = np.zeros(2)

    def reset(self, angles, rates) -> tuple[np.ndarray, np.ndarray]:
        """Start from a known state (the filter starts at the true rate) and return its measurement."""
        self._rng = np.random.default_rng(self.realism.seed)
        meas = self._angles(angles)
        self._prev_angles = meas
        self._rate = np.array(rates, dtype=float)
        return meas, self._rate.copy()

    def measure(self, angles, rates) -> tuple[np.ndarray, np.ndarray]:
        """Measured ``(angles, rates)`` for the true ones at this sample."""
        meas = self._angles(angles)
        if self.realism.rate_from_encoder:
            raw = (meas - self._prev_angles) / self.dt
            self._rate = self._rate + self.alpha * (raw - self._rate)
            out_rates = self._rate.copy()
        else:
            out_rates = np.array(rates, dtype=float)
        self._prev_angles = meas
        return meas, out_rates

    def noise(self, k: int) -> np.ndarray:
        """The next ``k`` samples' angle noise, shape (k, 2), rad: what ``k`` measurements would draw.

        For the compiled loop, which adds them itself; the stream goes on from there.
        """
        return self._rng.normal(0.0, self.realism.noise_std_rad, size=(k, 2))

    def export_state(self) -> dict:
        """What carries from one sample to the next: the last measured angles and the filtered rate."""
        return {"prev_angles": np.array(self._prev_angles, dtype=float), "rate": np.array(self._rate, dtype=float)}

    def import_state(self, state: dict) -> None:
        """Go on from a state of :meth:`export_state`."""
        self._prev_angles = np.array(state["prev_angles"], dtype=float)
        self._rate = np.array(state["rate"], dtype=float)

    def _angles(self, angles) -> np.ndarray:
        a = np.array(angles, dtype=float)
        if self.realism.noise_std_rad > 0.0:
            a = a + self._rng.normal(0.0, self.realism.noise_std_rad, size=2)
        if self.resolution is not None:
            a = np.round(a / self.resolution) * self.resolution
        return a


class RotorLag:
    """First-order lag ``tau v_eff' = v_cmd - v_eff``, discretized exactly for a held input.

    Parameters
    ----------
    tau_s : float
        Time constant, s; 0 passes the input through.
    dt : float
        Step over which the commanded voltage is held, s.
    shape : tuple of int
        ``(2,)`` for one rollout, ``(n, 2)`` for a batch.
    """

    def __init__(self, tau_s: float, dt: float, shape: tuple = (2,)):
        #: True when there is a lag (``tau_s > 0``).
        self.active = tau_s > 0.0
        #: ``1 - exp(-dt / tau_s)``: the fraction of the gap closed in one step (1 without lag).
        self.beta = 1.0 if tau_s <= 0.0 else 1.0 - math.exp(-dt / tau_s)
        self.shape = tuple(shape)
        self.v = np.zeros(self.shape)

    def reset(self) -> None:
        """Rotors at rest."""
        self.v = np.zeros(self.shape)

    def step(self, v_cmd: np.ndarray) -> np.ndarray:
        """Effective voltage at the end of a step with ``v_cmd`` held."""
        self.v = self.v + self.beta * (v_cmd - self.v)
        return self.v
