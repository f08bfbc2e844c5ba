"""The hand's sensors as the ReFlex driver reports them.

- **Pressure** (38 TakkTile barometers): a spring model. The object compresses the rubber pad by
  ``pen(s)`` at pad point ``s``; a sensor under the rubber feels the strongest compression
  nearby, attenuated with distance by a Gaussian of reach ``rubber_spread_m``:
  ``p_i = k * max_s pen(s) * exp(-|x_s - x_i|^2 / (2 r^2))`` over the pad points of the sensor's
  own link (the rubber of one link does not press on the next). One contact between two
  sensors therefore loads both, by amounts that depend on where it is: the situation the
  paper's eq. (9) interpolates. The driver's values are offset-subtracted: a residual offset per
  sensor (drawn once per trial) plus white noise per sample remain, and can be negative.
- **Imperfections** of real TakkTile cells (each off unless its ``SensorCfg`` knob is set; the
  magnitudes and their sources are in ``docs/sim.md``): a zero-offset drift per sensor (a
  linear ramp of up to ``drift_max`` counts over the trial: temperature), isolated bad I2C reads
  (``spike_rate_hz``: one absurd sample), ADC saturation (``saturation``), stuck cells
  (``dead_sensors``: constant at their offset) and crosstalk between neighbouring sensors of one
  link (``crosstalk``).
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


SPIKE_COUNTS = (-900.0, 900.0)  # a bad I2C read: thousands of kPa off, i.e. far outside the ADC's span


def neighbour_matrix(sensor_link: NDArray[np.int64]) -> Array:
    """(38, 38) 1 where two sensors are adjacent on the same link (consecutive indices)."""
    link = np.asarray(sensor_link)
    n = len(link)
    M = np.zeros((n, n))
    for i in range(n - 1):
        if link[i] == link[i + 1]:
            M[i, i + 1] = M[i + 1, i] = 1.0
    return M


@dataclass
class SensorNoise:
    """Per-trial residual offsets (38,), drift (38,), stuck sensors and the noise level."""

    offsets: Array
    noise_sigma: float
    threshold: float
    drift: Array | None = None  # (38,) drift over the whole trial [counts]
    dead: NDArray[np.int64] | None = None  # indices of stuck sensors
    cfg: SensorCfg | None = None

    @staticmethod
    def draw(cfg: SensorCfg, rng: np.random.Generator) -> SensorNoise:
        offsets = rng.normal(0.0, cfg.offset_sigma, N_SENSORS)
        # further draws only when a knob asks for them, so clean trials keep their numbers
        drift = rng.uniform(-cfg.drift_max, cfg.drift_max, N_SENSORS) if cfg.drift_max > 0 else None
        dead = rng.choice(N_SENSORS, int(cfg.dead_sensors), replace=False) if cfg.dead_sensors > 0 else None
        return SensorNoise(offsets, cfg.noise_sigma, cfg.threshold, drift, dead, cfg)

    def measure(self, p_true: Array, rng: np.random.Generator, t_s: Array | None = None,
                sensor_link: NDArray[np.int64] | None = None) -> tuple[Array, NDArray[np.bool_]]:
        """Reported pressures and contact flags for true pressures (N, 38) at times ``t_s`` (N,)
        (needed for drift and spikes) of sensors on links ``sensor_link`` (38,) (crosstalk)."""
        p = np.asarray(p_true, dtype=float)
        cfg = self.cfg
        if cfg is not None and cfg.crosstalk > 0 and sensor_link is not None:
            p = p + cfg.crosstalk * p @ neighbour_matrix(sensor_link)
        p = p + self.offsets[None, :]
        if self.drift is not None and t_s is not None and len(t_s) > 1:
            frac = (np.asarray(t_s) - t_s[0]) / max(float(t_s[-1] - t_s[0]), 1e-9)
            p = p + frac[:, None] * self.drift[None, :]
        if self.noise_sigma > 0:
            p = p + rng.normal(0.0, self.noise_sigma, p.shape)
        if cfg is not None and cfg.saturation > 0:
            p = np.minimum(p, cfg.saturation)
        if cfg is not None and cfg.spike_rate_hz > 0 and t_s is not None and len(t_s) > 1:
            rate = (len(t_s) - 1) / float(t_s[-1] - t_s[0])
            hit = rng.random(p.shape) < cfg.spike_rate_hz / rate
            p = np.where(hit, rng.uniform(*SPIKE_COUNTS, p.shape), p)
        if self.dead is not None:
            p[:, self.dead] = np.round(self.offsets[self.dead])
        return p, p > self.threshold

    def truth(self, p_true: Array) -> NDArray[np.bool_]:
        """True contact: the noise-free pressure exceeds the threshold."""
        return np.asarray(p_true) > self.threshold
