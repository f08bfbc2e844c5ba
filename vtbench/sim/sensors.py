"""The hand's sensors as the ReFlex driver reports them.

- **Pressure** (38 TakkTile barometers): a spring model. The object compresses the rubber pad by
  ``pen(s)`` at pad point ``s``; a sensor under the rubber feels the strongest compression
  nearby, attenuated with distance by a Gaussian of reach ``rubber_spread_m``:
  ``p_i = k * max_s pen(s) * exp(-|x_s - x_i|^2 / (2 r^2))`` over the pad points of the sensor's
  own link (the rubber of one link does not press on the next). One contact between two
  sensors therefore loads both, by amounts that depend on where it is: the situation the
  paper's eq. (9) interpolates. The driver's values are offset-subtracted: a residual offset per
  sensor (drawn once per trial) plus white noise per sample remain, and can be negative.
- **Contact flags**: ``pressure > threshold`` (default 20), as the driver sets them.
- **Encoders**: only the proximal joints are measured, quantised to ``2 pi / (2^bits - 1)``
  (14 bits: 2 pi / 16383). The driver estimates the distal angle as
  ``distal_approx = max(0, motor_angle - proximal)``.

The *true* contact of a sensor (written to ``truth/hand.csv``) is the noise-free, offset-free
pressure above the threshold: the sensor is pressed by the object. With zero noise and offsets
the reported flags equal the truth exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vtbench.io.trial import N_SENSORS
from vtbench.sim.scenario import SensorCfg

Array = NDArray[np.float64]


def encoder_step(bits: int) -> float:
    """Angle of one encoder count: ``2 pi / (2^bits - 1)`` (14 bits: 2 pi / 16383)."""
    return 2.0 * np.pi / (2**int(bits) - 1)


def quantise(angle: ArrayLike, bits: int) -> Array:
    """Angles (rad) as the encoder reports them: rounded to whole counts."""
    q = encoder_step(bits)
    return np.round(np.asarray(angle, dtype=float) / q) * q


def distal_approx(motor: Array, proximal_measured: Array) -> Array:
    """The driver's distal estimate ``max(0, motor_angle - proximal)`` (elementwise)."""
    return np.maximum(0.0, np.asarray(motor, float) - np.asarray(proximal_measured, float))


def spring_pressures(
    pen: Array, sample_xyz: Array, sample_group: NDArray[np.int64],
    sensor_xyz: Array, sensor_group: NDArray[np.int64], stiffness: float, reach_m: float,
) -> Array:
    """True (noise-free) pressures of the sensors from pad compressions.

    ``pen`` (N, S) compression of the pad at S pad points (m, <= 0 means no contact) for N
    samples; ``sample_xyz`` (S, 3) and ``sensor_xyz`` (38, 3) in one common frame per group
    (positions only enter through distances within a group); ``*_group`` the link each point
    belongs to. Returns (N, 38).
    """
    pen = np.maximum(np.asarray(pen, dtype=float), 0.0)
    d2 = ((sensor_xyz[:, None, :] - sample_xyz[None, :, :]) ** 2).sum(-1)  # (38, S)
    w = np.exp(-d2 / (2.0 * reach_m**2)) * (sensor_group[:, None] == sample_group[None, :])
    # max over pad points of pen * weight -> (N, 38)
    return stiffness * (pen[:, None, :] * w[None, :, :]).max(axis=2)


@dataclass
class SensorNoise:
    """Per-trial residual offsets (38,) and the noise level, drawn from ``rng``."""

    offsets: Array
    noise_sigma: float
    threshold: float

    @staticmethod
    def draw(cfg: SensorCfg, rng: np.random.Generator) -> SensorNoise:
        return SensorNoise(rng.normal(0.0, cfg.offset_sigma, N_SENSORS), cfg.noise_sigma, cfg.threshold)

    def measure(self, p_true: Array, rng: np.random.Generator) -> tuple[Array, NDArray[np.bool_]]:
        """Reported pressures and contact flags for true pressures (N, 38)."""
        p = np.asarray(p_true, dtype=float) + self.offsets[None, :]
        if self.noise_sigma > 0:
            p = p + rng.normal(0.0, self.noise_sigma, p.shape)
        return p, p > self.threshold

    def truth(self, p_true: Array) -> NDArray[np.bool_]:
        """True contact: the noise-free pressure exceeds the threshold."""
        return np.asarray(p_true) > self.threshold
