"""The operator's hand path: smooth approach, tremor, lift and move, set down, retract.

The path is a sequence of key poses of the wrist in the world frame joined by minimum-jerk
segments (the smooth profile of human reaching movements: position follows
``10 s^3 - 15 s^4 + 6 s^5``, rotation the same profile along the geodesic), plus a hand tremor
(physiological tremor: a few sinusoids at 7-11 Hz of sub-millimetre amplitude) and a slow drift.
All random choices (tremor phases, directions, frequencies) come from the generator passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from vtbench import pose

Array = NDArray[np.float64]


def min_jerk(s: Array) -> Array:
    """Minimum-jerk profile on [0, 1]: 0 at s <= 0, 1 at s >= 1, zero velocity and acceleration
    at both ends."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


@dataclass(frozen=True)
class Segment:
    """A move from key pose ``T0`` to ``T1`` (4x4, world frame) between ``t0`` and ``t1`` seconds."""

    t0: float
    t1: float
    T0: Array
    T1: Array


class Tremor:
    """Sum of sinusoids in translation (m) and rotation (rad, wrist frame): (N,) -> (N, 6).

    ``amp_m``/``rot_rad`` are the RMS amplitudes of the tremor, ``freq_hz`` its band; ``drift_m``
    a slow sway at ``drift_hz``. Deterministic for a given ``rng`` state.
    """

    def __init__(self, rng: np.random.Generator, amp_m: float, rot_rad: float,
                 freq_hz: tuple[float, float], drift_m: float, drift_hz: float, n: int = 3):
        lo, hi = float(min(freq_hz)), float(max(freq_hz))
        self.freq = rng.uniform(lo, hi, size=(n, 6))
        self.phase = rng.uniform(0, 2 * np.pi, size=(n, 6))
        # RMS of a sum of n unit sinusoids is sqrt(n/2): scale each to reach the RMS amplitude
        scale = np.sqrt(2.0 / n)
        self.amp = np.concatenate([np.full(3, amp_m), np.full(3, rot_rad)]) * scale
        self.amp = self.amp[None, :] * rng.uniform(0.6, 1.0, size=(n, 6))
        self.drift_f = drift_hz * rng.uniform(0.7, 1.3, size=3)
        self.drift_phase = rng.uniform(0, 2 * np.pi, size=3)
        self.drift_amp = drift_m * rng.uniform(0.5, 1.0, size=3)

    def __call__(self, t: Array) -> Array:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = np.sin(2 * np.pi * self.freq[None] * t[:, None, None] + self.phase[None])  # (N, n, 6)
        out = (w * self.amp[None]).sum(axis=1)
        out[:, :3] += self.drift_amp * np.sin(2 * np.pi * self.drift_f * t[:, None] + self.drift_phase)
        return out


class HandPath:
    """``T_world_wrist(t)`` of a held hand: key-pose segments + tremor.

    Between segments the hand holds the last key pose. ``tremor`` may be None (a fixed mount).
    """

    def __init__(self, T_start: Array, segments: list[Segment], tremor: Tremor | None = None):
        self.T_start = np.asarray(T_start, dtype=float)
        self.segments = sorted(segments, key=lambda s: s.t0)
        self.tremor = tremor

    def nominal(self, t: Array) -> Array:
        """Key-pose path without tremor: (N,) seconds -> (N, 4, 4)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.repeat(self.T_start[None], len(t), axis=0)
        for seg in self.segments:
            after = t >= seg.t0
            if not after.any():
                continue
            dur = max(seg.t1 - seg.t0, 1e-9)
            s = min_jerk((t[after] - seg.t0) / dur)
            out[after] = _interp(seg.T0, seg.T1, s)
        return out

    def __call__(self, t: Array) -> Array:
        """``T_world_wrist`` at times ``t`` (N,) seconds -> (N, 4, 4)."""
        T = self.nominal(t)
        if self.tremor is None:
            return T
        d = self.tremor(t)  # (N, 6) wrist-frame [dt, drot]
        D = pose.exp6(d)
        return T @ D


def _interp(T0: Array, T1: Array, s: Array) -> Array:
    """Geodesic interpolation between two poses at fractions ``s`` (N,) -> (N, 4, 4)."""
    rel = Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).as_rotvec()
    R = Rotation.from_rotvec(s[:, None] * rel[None]).as_matrix() @ T0[:3, :3]
    out = np.zeros((len(s), 4, 4))
    out[:, :3, :3] = R
    out[:, :3, 3] = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
    out[:, 3, 3] = 1.0
    return out


def look_rotation(forward: Array, up: Array) -> Array:
    """Rotation (3, 3) whose z column is ``forward`` and whose y column is as close to ``up`` as
    possible (x = y cross z): the wrist orientation for an approach direction."""
    z = np.asarray(forward, dtype=float)
    z = z / np.linalg.norm(z)
    y = np.asarray(up, dtype=float)
    y = y - z * np.dot(y, z)
    n = np.linalg.norm(y)
    if n < 1e-9:
        raise ValueError("up is parallel to forward")
    y = y / n
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def camera_look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> Array:
    """``T_world_cam`` of an OpenCV camera at ``eye`` looking at ``target`` (x right, y down,
    z forward), world ``up`` shown up in the image."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight down/up: pick any right vector
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pose.make(np.stack([x, y, z], axis=1), eye)
